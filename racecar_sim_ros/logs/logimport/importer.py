"""import-log's entry: a logger file -> a ROS 2 MCAP, block by block where it can
(:mod:`racecar_sim_ros.logs.logimport.blockwise`), else read whole
(:func:`~racecar_sim_ros.logs.logimport.log_mcap.write_log_mcap`); the same MCAP either way."""
from __future__ import annotations

from pathlib import Path

from racecar_sim_ros.logs.logimport import blockwise
from racecar_sim_ros.logs.logimport.checks import ImportOptions
from racecar_sim_ros.logs.logimport.log_mcap import ImportSummary, check_out, out_part, write_log_mcap
from racecar_sim_ros.logs.logimport.logfile import LogImportError, LogMapping
from racecar_sim_ros.logs.logimport.reader import check_input, detect_format, read_logger_file


def import_log(path: str | Path, out: str | Path, fmt: str | None = None, mapping: LogMapping | None = None,
               options: ImportOptions | None = None, start_time: float | str | None = None,
               info: dict | None = None, progress=None) -> ImportSummary:
    """Read a logger file (:func:`read_logger_file`) and write it as a ROS 2 MCAP (:func:`write_log_mcap`;
    ``progress(n)``: n more messages written)."""
    o = options or ImportOptions()
    out = check_out(out, path)  # never over the raw log, before reading it
    p = check_input(path)
    if blockwise.whole_file_reason(detect_format(p, fmt), o) is None and _writable(out):
        s = blockwise.import_csv_blockwise(p, out, mapping or LogMapping(), o, start_time, info, progress)
        if s is not None:
            return s
    data = read_logger_file(p, fmt, mapping, start_time=start_time, repair=o.bad_samples != "error")
    return write_log_mcap(data, out, o, info, progress)


def _writable(out: Path) -> bool:
    """Whether ``out`` can be written (else the whole-file path reads the file first, then names the problem)."""
    try:
        out_part(out)
    except LogImportError:
        return False
    return True
