"""A logger file (CSV or TDMS, by extension or given) read into :class:`LoggerData`, and its start time."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from racecar_sim_ros.logs.logimport.csv_reader import read_csv
from racecar_sim_ros.logs.logimport.logfile import FORMATS, LogImportError, LoggerData, LogMapping
from racecar_sim_ros.logs.logimport.mdf_reader import read_mdf
from racecar_sim_ros.logs.logimport.tdms_reader import read_tdms


def detect_format(path: str | Path, fmt: str | None = None) -> str:
    """``fmt`` checked, or the format the file extension says (csv/txt/tsv -> csv, tdms -> tdms)."""
    p = Path(path)
    if fmt is not None:
        f = str(fmt).lower().lstrip(".")
        if f not in FORMATS:
            raise LogImportError(f"format {fmt!r} unknown; allowed: {', '.join(FORMATS)}")
        return f
    ext = p.suffix.lower().lstrip(".")
    if ext in ("csv", "txt", "tsv"):
        return "csv"
    if ext in ("tdms",):
        return "tdms"
    if ext in ("mf4", "mf3", "mdf", "mdf4"):
        return "mdf"
    raise LogImportError(f"{p}: cannot tell the format from the extension {p.suffix!r}; pass format csv, tdms or mdf")


def read_logger_file(path: str | Path, fmt: str | None = None, mapping: LogMapping | None = None,
                     start_time: float | str | None = None, repair: bool = False) -> LoggerData:
    """Read a CSV or TDMS logger file into SI arrays (no validation of the samples yet).

    ``start_time``: absolute time (epoch s or ISO 8601) of t = 0 of a log with relative time.
    ``repair``: accept a TDMS file whose last segment is incomplete (reading what is there, noted).
    """
    p = check_input(path)
    mapping = mapping or LogMapping()
    f = detect_format(p, fmt)
    readers = {"csv": lambda: read_csv(p, mapping), "tdms": lambda: read_tdms(p, mapping, repair, leave_out_empty=True),
               "mdf": lambda: read_mdf(p, mapping, repair)}
    data = readers[f]()
    apply_start_time(data, start_time)
    return data


def apply_start_time(data: LoggerData, start_time: float | str | None) -> None:
    """``data``'s t = 0 set to ``start_time`` (absolute: epoch s or ISO 8601; None: as read); a file
    time of date-times is refused, a file's own start replaced and noted."""
    if start_time is None:
        return
    if data.absolute_time and data.columns.get("time", {}).get("unit") == "datetime":
        raise LogImportError(f"{data.source}: start_time {start_time!r} given, but the time ({data.name('time')}) is "
                             "already absolute: it holds date-times")
    if data.absolute_time:  # the file's start (TDMS wf_start_time, the MDF header): replaced, noted
        data.notes.append(f"the file's start time {_iso(data.t0_ns)} replaced by start_time {start_time!r}")
    data.t0_ns = parse_start_time(start_time)
    data.absolute_time = True


def check_input(path: str | Path) -> Path:
    """``path`` as a Path, refused unless it is a regular file."""
    p = Path(path)
    if p.is_dir():
        raise LogImportError(f"{p}: is a folder; expected a logger file (CSV, TDMS or MDF)")
    if p.exists() and not p.is_file():
        raise LogImportError(f"{p}: not a regular file (a device, pipe or socket); expected a logger file "
                             "(CSV, TDMS or MDF)")
    if not p.is_file():
        raise LogImportError(f"{p}: no such file")
    return p


def _iso(ns: int) -> str:
    return str(np.datetime64(int(ns), "ns").astype("datetime64[us]"))


def parse_start_time(value: float | str) -> int:
    """Epoch seconds (number) or an ISO 8601 date-time (UTC) -> ns since the epoch."""
    if isinstance(value, (int, float, np.floating, np.integer)):
        v = float(value)
        if not math.isfinite(v):
            raise LogImportError(f"start_time = {value!r}: must be finite (s since 1970-01-01 UTC)")
        return int(round(v * 1e9))
    s = str(value).strip()
    try:
        return int(round(float(s) * 1e9))
    except ValueError:
        pass
    try:
        return int(np.datetime64(s.rstrip("Zz"), "ns").astype(np.int64))
    except ValueError:
        raise LogImportError(f"start_time = {value!r}: expected seconds since 1970-01-01 UTC or an ISO 8601 "
                             "date-time like 2025-06-14T10:00:00") from None
