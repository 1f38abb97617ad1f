"""import-log of a CSV in memory independent of the log's length: the same MCAP, message for message,
as the whole-file path (:func:`racecar_sim_ros.logs.logimport.log_mcap.write_log_mcap`).

Pass 1 reads the CSV block by block into a spool (its SI columns as raw float64 files in a
temporary folder beside the output, removed at the end: 8 bytes a column a row on disk) while
:class:`racecar_sim_ros.measured.series_scan.SeriesScan` counts what the validator counts; pass 2
(and 3) judge the time order and the gaps over the spool; the last pass converts the spool block
by block into the messages (:mod:`racecar_sim_ros.logs.stream_contract`) and writes them.

Taken whole instead (:func:`whole_file_reason` says why; the result is the same, the memory
proportional to the log): ``bad_samples="drop"`` (the time-outlier rule looks at runs of
samples across the file), a file whose time is not strictly increasing or has a NaN, any
sample the options refuse (the error names the file row, which the whole path knows), a series
with more distinct time steps than :data:`~racecar_sim_ros.measured.series_scan.MAX_DISTINCT_STEPS`,
and TDMS and MDF files (their readers hand over whole channels).
"""
from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

import numpy as np

from racecar_sim_ros.logs.logimport.checks import ImportOptions
from racecar_sim_ros.logs.logimport.csv_reader import CsvBlocks, csv_encodings
from racecar_sim_ros.logs.logimport.log_mcap import MAX_STAMP_S, ImportSummary, CheckedRows, stream_plan, write_samples
from racecar_sim_ros.logs.logimport.reader import apply_start_time
from racecar_sim_ros.logs.logimport.logfile import LogImportError, LoggerData, LogMapping, apply_mapping, note_mapping
from racecar_sim_ros.logs.stream_contract import Rows, stamps_ns
from racecar_sim_ros.measured.series_scan import ScanRefused, SeriesScan
from racecar_sim_ros.measured.validate import VoltageSeriesError, check_settings

ROLES = ("time", "voltage", "current", "speed")
#: rows a pass over the spool reads at a time
SPOOL_ROWS = 65536


class _Whole(Exception):
    """The file goes the whole-file way (the reason is the message)."""


class Spool:
    """The SI columns of a logger file in raw float64 files (one per role) in ``folder``."""

    def __init__(self, folder: Path, roles: tuple[str, ...]):
        self.folder, self.roles, self.n = folder, roles, 0
        self._out = {r: open(folder / f"{r}.f64", "wb") for r in roles}

    def append(self, block: dict[str, np.ndarray]) -> None:
        for r in self.roles:
            block[r].astype(np.float64, copy=False).tofile(self._out[r])
        self.n += int(block["time"].size)

    def close(self) -> None:
        for fh in self._out.values():
            fh.close()

    def blocks(self, roles: tuple[str, ...] = ROLES, size: int | None = None) -> Iterator[dict[str, np.ndarray]]:
        """The columns ``roles`` (those spooled) in blocks of ``size`` rows (default SPOOL_ROWS)."""
        size = size or SPOOL_ROWS
        fhs = {r: open(self.folder / f"{r}.f64", "rb") for r in roles if r in self.roles}
        try:
            while True:
                block = {r: np.fromfile(fh, dtype=np.float64, count=size) for r, fh in fhs.items()}
                if not block["time"].size:
                    return
                yield block
        finally:
            for fh in fhs.values():
                fh.close()


def whole_file_reason(fmt: str, options: ImportOptions) -> str | None:
    """Why a file of format ``fmt`` is imported whole with ``options`` before reading it (None: block-wise)."""
    if fmt != "csv":
        return f"a {fmt.upper()} file is read whole (its reader hands over whole channels)"
    if options.bad_samples == "drop":
        return "bad_samples 'drop' looks for time outliers across the file"
    return None


def import_csv_blockwise(p: Path, out: Path, mapping: LogMapping, o: ImportOptions, start_time, info: dict | None,
                         progress=None) -> ImportSummary | None:
    """Import the CSV ``p`` block by block; None when it has to go the whole-file way (nothing written)."""
    try:
        check_settings(o.u_min_v, o.u_max_v, o.gap_factor, o.max_drop_fraction, o.max_gap_s, None)
    except VoltageSeriesError:
        return None
    out.parent.mkdir(parents=True, exist_ok=True)
    folder = Path(tempfile.mkdtemp(prefix=f".{out.name}.spool-", dir=out.parent))
    try:
        try:
            head, spool, scan, nan_i, nan_v = _pass1(p, mapping, o, folder)
        except (_Whole, ScanRefused):
            return None
        apply_start_time(head, start_time)
        try:
            s, rep = _checked(head, spool, scan, nan_i, nan_v, o)
        except (_Whole, ScanRefused):
            return None
        return write_samples(head, spool.n, s, rep, 0, out, o, info, progress)
    except OSError as e:
        raise LogImportError(f"{out}: writing the spool of {p.name} in {out.parent} failed ({e.strerror or e}); "
                             "expected a writable folder with room for 8 bytes a column a row") from None
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _pass1(p: Path, m: LogMapping, o: ImportOptions, folder: Path):
    encodings = csv_encodings(p)
    for k, enc in enumerate(encodings):
        try:
            return _read(p, m, o, folder, enc)
        except UnicodeDecodeError:
            if k == len(encodings) - 1:  # pragma: no cover (latin-1 decodes any byte)
                raise
    raise AssertionError("unreachable")  # pragma: no cover


def _read(p: Path, m: LogMapping, o: ImportOptions, folder: Path, enc: str):
    """Pass 1: the spool, the scan's counts, the NaN counts of current and speed; _Whole when the
    time is not strictly increasing or (bad_samples "error") a current or speed is NaN."""
    reader = CsvBlocks(p, m, enc)
    spool = scan = None
    nan_i = nan_v = 0
    last = -math.inf
    try:
        for raw in reader:
            block = apply_mapping(raw, m)
            if spool is None:
                spool = Spool(folder, tuple(r for r in ROLES if r in block))
                scan = SeriesScan(o.u_min_v, o.u_max_v, o.max_gap_s, o.gap_factor)
            t = block["time"]
            if not (np.isfinite(t).all() and t[0] > last and (t.size < 2 or (np.diff(t) > 0).all())):
                raise _Whole("time not strictly increasing")
            last = t[-1]
            nan_i += _nan(block.get("current"))
            nan_v += _nan(block.get("speed"))
            if o.bad_samples == "error" and nan_i + nan_v:
                raise _Whole("a NaN current or speed")
            scan.add(t, block["voltage"])
            spool.append(block)
    finally:
        if spool is not None:
            spool.close()
    note_mapping(reader.cols, m, "current" in reader.cols)
    head = LoggerData(str(p), "csv", np.empty(0), np.empty(0), np.empty(0) if "current" in reader.cols else None,
                      np.empty(0) if "speed" in reader.cols else None, reader.t0_ns, reader.absolute, reader.cols)
    return head, spool, scan, nan_i, nan_v


def _nan(x: np.ndarray | None) -> int:
    return 0 if x is None else int((~np.isfinite(x)).sum())


def _checked(head: LoggerData, spool: Spool, scan: SeriesScan, nan_i: int, nan_v: int, o: ImportOptions):
    """Passes 2 (3): the validator's report as check_samples makes it, and the rows to write; _Whole
    for anything check_samples or the stamps refuse (their errors name the file row)."""
    if scan.n < 2:
        raise _Whole("fewer than 2 samples")
    scan.order_pass(lambda: ((b["time"], b["voltage"]) for b in spool.blocks(("time", "voltage"))))
    rep, problems = scan.report(repair=o.bad_samples != "error")
    if rep.n_out < 2 or (problems and o.bad_samples == "error"):
        raise _Whole("the validator refuses the series")
    if o.bad_samples == "keep":
        if rep.dropped > 0.999999 * rep.n_in or rep.dropped > o.max_drop_fraction * rep.n_in:
            raise _Whole("too many bad samples")
        rep.notes = problems
        rep.n_out = rep.n_in
    first, last_t = _ends(spool)
    if first + head.t0_ns * 1e-9 < 0 or last_t + head.t0_ns * 1e-9 >= MAX_STAMP_S:
        raise _Whole("a stamp before 1970 or beyond 2038")
    period = scan.all_steps.median()

    def blocks():
        for b in spool.blocks():
            t = b["time"]
            yield Rows(t, b["voltage"], b.get("current"), b.get("speed"), stamps_ns(t, head.t0_ns))

    plan, rate = stream_plan(head, period, o, blocks)
    return CheckedRows(plan, spool.n, first, last_t, int(stamps_ns(np.array([first]), head.t0_ns)[0]), rate,
                    nan_i, nan_v), rep


def _ends(spool: Spool) -> tuple[float, float]:
    """The first and last time [s] of the spool (time increases: its minimum and maximum)."""
    path = spool.folder / "time.f64"
    t = np.memmap(path, dtype=np.float64, mode="r")
    try:
        return float(t[0]), float(t[-1])
    finally:
        del t
