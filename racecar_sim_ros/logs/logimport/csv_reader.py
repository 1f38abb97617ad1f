"""Reading a CSV logger file into :class:`LoggerData` (format: see :mod:`racecar_sim_ros.logs.logimport`)."""
from __future__ import annotations

import codecs
import csv
import io
import re
import unicodedata
import warnings
from pathlib import Path

import numpy as np

from racecar_sim_ros.logs.logimport.logfile import (LogImportError, LoggerData, LogMapping, declared_unit,
                                                    logger_data, resolve_names, role_units, unit_factor, unit_for)


def read_csv(p: Path, m: LogMapping) -> LoggerData:
    """The columns of the CSV file ``p`` named by ``m`` (or recognised), in SI."""
    lines = _data_lines(p)
    rows = list(csv.reader(io.StringIO("\n".join(ln for _, ln in lines)), delimiter=_delimiter(lines[0][1], m),
                           skipinitialspace=True))
    line_no = np.array([k for k, _ in lines], dtype=np.int64)
    header, names = _header(rows[0], m.decimal)
    body, body_lines = (rows[1:], line_no[1:]) if header else (rows, line_no)
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise LogImportError(f"{p}: repeated column name(s) {dup} in the header (line {line_no[0]}); "
                             f"columns found: {names}")
    idx = resolve_names(names, m, "column", f"{p}", positional=not header)
    if not body:
        raise LogImportError(f"{p}: header only, no data rows (columns found: {names}); expected one row per "
                             "sample after the header")
    _check_row_lengths(p, body, body_lines, names, idx, header)
    cols: dict[str, dict] = {}
    arrays: dict[str, np.ndarray] = {}
    t0_ns, absolute = 0, False
    for role, k in idx.items():
        name = names[k]
        unit = _column_unit(p, m, role, name, header)
        cells = [r[k].strip() for r in body]
        if role == "time" and unit == "datetime":
            ns = _parse_datetimes(cells, body_lines, p, name)
            t0_ns, absolute = int(ns[0]), True
            arrays[role] = (ns - ns[0]).astype(np.float64) * 1e-9
        else:
            x = _parse_numbers(cells, body_lines, p, name, role, unit, m.decimal)
            arrays[role] = x * unit_factor(role, unit)
        cols[role] = {"name": name, "unit": unit, "index": k + 1}
    return logger_data(str(p), "csv", arrays, cols, m, t0_ns, absolute, body_lines)


_EXPECTED = "expected a CSV text file: a header row such as 'time [s],voltage [V]' and one row per sample"


def _read_text(p: Path) -> str:
    """The text of ``p``: UTF-8 (with or without a byte-order mark), UTF-16 with a byte-order mark
    (spreadsheet "Unicode text" exports), else cp1252 / latin-1; binary data is refused."""
    raw = p.read_bytes()
    if not raw:
        raise LogImportError(f"{p}: empty file (0 bytes); {_EXPECTED}")
    if raw[:2] in (codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE):
        try:
            return raw.decode("utf-16")
        except UnicodeDecodeError as e:
            raise LogImportError(f"{p}: starts with a UTF-16 byte-order mark but is not UTF-16 text ({e.reason} at "
                                 f"byte {e.start}); {_EXPECTED}") from None
    if b"\x00" in raw[:4096]:
        raise LogImportError(f"{p}: binary data (NUL bytes), not a CSV text file; {_EXPECTED} (a TDMS file needs "
                             "format tdms)")
    for enc in ("utf-8-sig", "cp1252", "latin-1"):
        try:
            text = raw.decode(enc)
            break
        except UnicodeDecodeError:
            continue
    head = text[:4096]
    ctrl = sum(1 for c in head if unicodedata.category(c) == "Cc" and c not in "\t\r\n")
    if ctrl > max(2, 0.01 * len(head)):
        raise LogImportError(f"{p}: binary data ({ctrl} control characters in the first {len(head)}), not a CSV "
                             f"text file; {_EXPECTED} (a TDMS file needs format tdms)")
    return text


def _data_lines(p: Path) -> list[tuple[int, str]]:
    """(1-based line number, text) of the lines that are neither blank nor ``#`` comments."""
    text = _read_text(p)
    lines = [(k + 1, ln) for k, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise LogImportError(f"{p}: no data (only blank or '#' comment lines); {_EXPECTED}")
    return lines


def _delimiter(first: str, m: LogMapping) -> str:
    """The given delimiter, or the one of ',', ';', tab found most often in the first line."""
    if m.delimiter is not None:
        return m.delimiter
    counts = {d: first.count(d) for d in ((";", "\t") if m.decimal == "," else (",", ";", "\t"))}
    delim = max(counts, key=counts.get)
    if counts[delim] == 0:
        delim = ";" if m.decimal == "," else ","
    return delim


def _header(first_row: list[str], decimal: str) -> tuple[bool, list[str]]:
    """(whether the first row is a header, the column names: the header or ``1, 2, ...``)."""
    head = [c.strip() for c in first_row]
    header = not all(_is_number(c, decimal) or c == "" for c in head)
    if header and all(_looks_like_datetime(c) or _is_number(c, decimal) for c in head if c):
        header = False  # first row is data with a datetime time column
    return header, (head if header else [str(k + 1) for k in range(len(head))])


def _check_row_lengths(p: Path, body: list[list[str]], lines: np.ndarray, names: list[str], idx: dict[str, int],
                       header: bool) -> None:
    """Every row has the cells the mapped columns need, and (with a header) no non-empty cell beyond it."""
    need = max(idx.values()) + 1
    for r, ln in zip(body, lines):
        if len(r) < need:
            missing = [f"{role} {names[k]!r}" for role, k in idx.items() if k >= len(r)]
            raise LogImportError(f"{p} line {ln}: {len(r)} cell(s), but the {', '.join(missing)} column(s) need "
                                 f"at least {need} (columns found: {names})")
        if header and len(r) > len(names) and any(c.strip() for c in r[len(names):]):
            raise LogImportError(f"{p} line {ln}: {len(r)} cells but the header has {len(names)} columns ({names}); "
                                 "expected one cell per column (a decimal comma in a comma-separated file? pass "
                                 "decimal ',' with delimiter ';')")


def _column_unit(p: Path, m: LogMapping, role: str, name: str, header: bool) -> str:
    declared, raw_unit = declared_unit(role, name) if header else (None, None)
    given = getattr(m, f"{role}_unit")
    if raw_unit is not None and declared is None and given is None:
        raise LogImportError(f"{p}: {role} column {name!r} declares unit {raw_unit!r}, which is not a {role} unit; "
                             f"allowed: {', '.join(role_units(role))} (pass the {role} unit, and for raw readings a "
                             "scale)")
    return unit_for(role, given, declared, name, f"{p}")


def _is_number(cell: str, decimal: str) -> bool:
    c = cell.strip()
    if decimal == ",":
        c = c.replace(",", ".")
    try:
        float(c)
        return True
    except ValueError:
        return False


def _looks_like_datetime(c: str) -> bool:
    return bool(re.match(r"^\d{4}-\d{2}-\d{2}[T ]\d{2}:\d{2}", c.strip()))


def _parse_numbers(cells: list[str], lines: np.ndarray, p: Path, name: str, role: str, unit: str,
                   decimal: str) -> np.ndarray:
    _check_decimal_separators(cells, lines, p, name, role, decimal)
    if decimal == ",":
        cells = [c.replace(",", ".") for c in cells]
    cells = [c if c else "nan" for c in cells]
    try:
        return np.array(cells, dtype=np.float64)
    except ValueError:
        pass
    for k, c in enumerate(cells):
        try:
            float(c)
        except ValueError:
            hint = ""
            if "," in c and decimal == ".":
                hint = "; for decimal commas pass decimal ','"
            elif _looks_like_datetime(c) and role == "time":
                hint = "; for date-times pass time unit 'datetime'"
            raise LogImportError(f"{p} line {lines[k]}: {role} column {name!r} = {c!r} is not a number; "
                                 f"expected a number in {unit}{hint}") from None
    raise AssertionError("unreachable")  # pragma: no cover


_POINT = re.compile(r"^[+-]?\d*\.\d+(?:[eE][+-]?\d+)?$")
_COMMA = re.compile(r"^[+-]?\d*,\d+(?:[eE][+-]?\d+)?$")


def _check_decimal_separators(cells: list[str], lines: np.ndarray, p: Path, name: str, role: str,
                              decimal: str) -> None:
    """A column whose numbers use both a decimal point and a decimal comma is refused (a logger that
    changed locale while writing): which of them is meant cannot be told from the file."""
    if not any(("," if decimal == "." else ".") in c for c in cells):
        return
    point = next((k for k, c in enumerate(cells) if _POINT.match(c)), None)
    comma = next((k for k, c in enumerate(cells) if _COMMA.match(c)), None)
    if point is None or comma is None:
        return
    a, b = sorted((point, comma))
    raise LogImportError(f"{p} line {lines[b]}: {role} column {name!r} = {cells[b]!r} uses a decimal "
                         f"{'comma' if b == comma else 'point'}, but line {lines[a]} ({cells[a]!r}) a decimal "
                         f"{'point' if a == point else 'comma'}: mixed decimal separators; expected one separator "
                         f"throughout the column (decimal '.' or ',', given {decimal!r})")


def _parse_datetimes(cells: list[str], lines: np.ndarray, p: Path, name: str) -> np.ndarray:
    out = np.empty(len(cells), dtype=np.int64)
    for k, c in enumerate(cells):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # numpy's "no explicit representation of timezones"
                out[k] = np.datetime64(c.rstrip("Zz"), "ns").astype(np.int64)
        except ValueError:
            raise LogImportError(f"{p} line {lines[k]}: time column {name!r} = {c!r} is not an ISO 8601 date-time; "
                                 "expected e.g. 2025-06-14T10:00:00.125 (or pass a numeric time unit s/ms/us)") from None
    return out
