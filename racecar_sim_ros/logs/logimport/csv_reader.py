"""Reading a CSV logger file into :class:`LoggerData` (format: see :mod:`racecar_sim_ros.logs.logimport`)."""
from __future__ import annotations

import codecs
import csv
import itertools
import re
import unicodedata
import warnings
from array import array
from pathlib import Path
from typing import Iterator

import numpy as np

from racecar_sim_ros.logs.logimport.logfile import (LogImportError, LoggerData, LogMapping, declared_unit,
                                                    logger_data, resolve_names, role_units, unit_factor, unit_for)


#: rows parsed at a time: memory holds the columns as arrays plus one block of text
BLOCK_ROWS = 16384
#: the longest cell read [characters]; a longer one is refused with its line
MAX_CELL = 1 << 20


def read_csv(p: Path, m: LogMapping) -> LoggerData:
    """The columns of the CSV file ``p`` named by ``m`` (or recognised), in SI. The file is read as a
    stream, a block of rows at a time (memory: the columns as arrays, not the text)."""
    encodings = csv_encodings(p)
    for k, enc in enumerate(encodings):
        try:
            return _read_csv(p, m, enc)
        except UnicodeDecodeError:
            if k == len(encodings) - 1:  # pragma: no cover (latin-1 decodes any byte)
                raise
    raise AssertionError("unreachable")  # pragma: no cover


def _read_csv(p: Path, m: LogMapping, encoding: str) -> LoggerData:
    blocks = CsvBlocks(p, m, encoding)
    parts: dict[str, list[np.ndarray]] = {}
    for block in blocks:
        for role, x in block.items():
            parts.setdefault(role, []).append(x)
    arrays = {role: np.concatenate(x) for role, x in parts.items()}
    rows = arrays.pop("rows")
    return logger_data(str(p), "csv", arrays, blocks.cols, m, blocks.t0_ns, blocks.absolute, rows)


class CsvBlocks:
    """The mapped columns of a CSV file as a stream of blocks (role -> SI array, and ``rows``: the
    file lines), BLOCK_ROWS at a time; the voltage divider and current sign are not applied. After
    the first block: ``cols`` (role -> name, unit, index), ``t0_ns`` and ``absolute`` (a date-time
    column: the first one); after the last, ``n`` rows."""

    def __init__(self, p: Path, m: LogMapping, encoding: str):
        self.p, self.m, self.encoding = p, m, encoding
        self.cols: dict[str, dict] = {}
        self.t0_ns, self.absolute, self.n = 0, False, 0

    def __iter__(self) -> Iterator[dict[str, np.ndarray]]:
        p, m = self.p, self.m
        with open(p, encoding=self.encoding, newline="") as fh:
            lines = _data_lines(p, fh)
            first_no, first = next(lines, (None, None))
            if first is None:
                raise LogImportError(f"{p}: no data (only blank or '#' comment lines); {_EXPECTED}")
            line_nos = array("q", [first_no])
            rows = _rows(p, itertools.chain([first], (ln for k, ln in lines if not line_nos.append(k))),
                         csv_delimiter(first, m), line_nos)
            first_row = next(rows)
            header, names = csv_header(first_row, m.decimal)
            if len(set(names)) != len(names):
                dup = sorted({n for n in names if names.count(n) > 1})
                raise LogImportError(f"{p}: repeated column name(s) {dup} in the header (line {first_no}); "
                                     f"columns found: {names}")
            idx = resolve_names(names, m, "column", f"{p}", positional=not header)
            units = {role: column_unit(p, m, role, names[k], header) for role, k in idx.items()}
            self.cols = {role: {"name": names[k], "unit": units[role], "index": k + 1} for role, k in idx.items()}
            seps = {role: [None, None] for role in idx}
            body = rows if header else itertools.chain([first_row], rows)
            n0 = 1 if header else 0  # index of the first body row in line_nos
            base = 0  # line numbers dropped from the front of line_nos (those of the rows done)
            while block := list(itertools.islice(body, BLOCK_ROWS)):
                a = n0 + self.n - base
                bl = np.array(line_nos[a:a + len(block)], dtype=np.int64)
                _check_row_lengths(p, block, bl, names, idx, header)
                out = {}
                for role, k in idx.items():
                    cells = [r[k].strip() for r in block]
                    x = _parse_block(cells, bl, p, names[k], role, units[role], m.decimal, seps[role])
                    out[role] = self._si(role, x, units[role])
                out["rows"] = bl
                self.n += len(block)
                cut = min(n0 + self.n - base, len(line_nos) - 1)  # the last one names a broken row
                if cut > 0:
                    del line_nos[:cut]
                    base += cut
                yield out
        if not self.n:
            raise LogImportError(f"{p}: header only, no data rows (columns found: {names}); expected one row per "
                                 "sample after the header")

    def _si(self, role: str, x: np.ndarray, unit: str) -> np.ndarray:
        if role == "time" and unit == "datetime":
            if not self.n:
                self.t0_ns, self.absolute = int(x[0]), True
            return (x - self.t0_ns).astype(np.float64) * 1e-9
        x *= unit_factor(role, unit)
        return x


def _rows(p: Path, lines, delimiter: str, line_nos: array) -> Iterator[list[str]]:
    """The CSV rows of ``lines``; a cell over MAX_CELL characters is refused with its line."""
    csv.field_size_limit(MAX_CELL)
    reader = csv.reader(lines, delimiter=delimiter, skipinitialspace=True)
    while True:
        try:
            yield next(reader)
        except StopIteration:
            return
        except csv.Error as e:
            raise LogImportError(f"{p} line {line_nos[-1]}: {e} (a cell longer than {MAX_CELL} characters, or a "
                                 f"broken quote); {_EXPECTED}") from None


def _parse_block(cells: list[str], lines: np.ndarray, p: Path, name: str, role: str, unit: str, decimal: str,
                 seps: list) -> np.ndarray:
    """One block of a column as numbers (ns for date-times); ``seps`` carries the first cell with a
    decimal point and with a decimal comma across the blocks."""
    if role == "time" and unit == "datetime":
        return _parse_datetimes(cells, lines, p, name)
    _check_decimal_separators(cells, lines, p, name, role, decimal, seps)
    return _parse_numbers(cells, lines, p, name, role, unit, decimal)


_EXPECTED = "expected a CSV text file: a header row such as 'time [s],voltage [V]' and one row per sample"


def csv_encodings(p: Path) -> list[str]:
    """The encodings to read ``p`` with, the likely one first: UTF-16 with a byte-order mark
    (spreadsheet "Unicode text" exports), else UTF-8 (with or without a byte-order mark), cp1252,
    latin-1; binary data (NUL or control characters at the start) is refused."""
    with open(p, "rb") as fh:
        raw = fh.read(4096)
    if not raw:
        raise LogImportError(f"{p}: empty file (0 bytes); {_EXPECTED}")
    if raw[:2] in (codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE):
        try:
            with open(p, encoding="utf-16") as fh:
                for _ in iter(lambda: fh.read(1 << 20), ""):
                    pass
        except UnicodeDecodeError as e:
            raise LogImportError(f"{p}: starts with a UTF-16 byte-order mark but is not UTF-16 text ({e.reason} at "
                                 f"byte {e.start}); {_EXPECTED}") from None
        return ["utf-16"]
    if b"\x00" in raw:
        raise LogImportError(f"{p}: binary data (NUL bytes), not a CSV text file; {_EXPECTED} (a TDMS file needs "
                             "format tdms)")
    head = raw.decode("latin-1")
    for enc in ("utf-8-sig", "cp1252"):
        try:
            head = codecs.getincrementaldecoder(enc)().decode(raw, final=False)
            break
        except UnicodeDecodeError:
            continue
    ctrl = sum(1 for c in head if unicodedata.category(c) == "Cc" and c not in "\t\r\n")
    if ctrl > max(2, 0.01 * len(head)):
        raise LogImportError(f"{p}: binary data ({ctrl} control characters in the first {len(head)}), not a CSV "
                             f"text file; {_EXPECTED} (a TDMS file needs format tdms)")
    return ["utf-8-sig", "cp1252", "latin-1"]


def _data_lines(p: Path, fh) -> Iterator[tuple[int, str]]:
    """(1-based line number, text) of the lines that are neither blank nor ``#`` comments."""
    for k, ln in enumerate(fh):
        ln = ln.rstrip("\r\n")
        if ln.strip() and not ln.lstrip().startswith("#"):
            yield k + 1, ln


def csv_delimiter(first: str, m: LogMapping) -> str:
    """The given delimiter, or the one of ',', ';', tab found most often in the first line."""
    if m.delimiter is not None:
        return m.delimiter
    counts = {d: first.count(d) for d in ((";", "\t") if m.decimal == "," else (",", ";", "\t"))}
    delim = max(counts, key=counts.get)
    if counts[delim] == 0:
        delim = ";" if m.decimal == "," else ","
    return delim


def csv_header(first_row: list[str], decimal: str) -> tuple[bool, list[str]]:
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


def column_unit(p: Path, m: LogMapping, role: str, name: str, header: bool) -> str:
    """The unit of the ``role`` column ``name``: the mapping's, else the one its header declares;
    LogImportError for a declared unit that is not one of the role."""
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
                              decimal: str, seps: list) -> None:
    """A column whose numbers use both a decimal point and a decimal comma is refused (a logger that
    changed locale while writing): which of them is meant cannot be told from the file. ``seps``:
    [(line, cell) of the first decimal point, of the first decimal comma] of the blocks so far."""
    other, (usual, rare) = (",", (0, 1)) if decimal == "." else (".", (1, 0))
    for j in (usual, rare):
        if seps[j] is None and (j == usual or any(other in c for c in cells)):
            pattern = _POINT if j == 0 else _COMMA
            k = next((k for k, c in enumerate(cells) if pattern.match(c)), None)
            if k is not None:
                seps[j] = (int(lines[k]), cells[k])
    if seps[0] is None or seps[1] is None:
        return
    (la, ca), (lb, cb) = sorted(seps)
    comma_last = (lb, cb) == seps[1]
    raise LogImportError(f"{p} line {lb}: {role} column {name!r} = {cb!r} uses a decimal "
                         f"{'comma' if comma_last else 'point'}, but line {la} ({ca!r}) a decimal "
                         f"{'point' if comma_last else 'comma'}: mixed decimal separators; expected one separator "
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
