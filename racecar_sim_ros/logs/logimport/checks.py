"""The checks of a logger file's samples before they are written: :class:`ImportOptions` and
:func:`check_samples` (the voltage series through the project's validator; time, current and speed
per ``bad_samples``)."""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from racecar_sim_ros.logs.logimport.logfile import LogImportError, LoggerData
from racecar_sim_ros.measured import RepairReport, VoltageSeriesError, validate_series

BAD_SAMPLES = ("error", "drop", "keep")


@dataclass
class ImportOptions:
    """What to do with bad samples, and how to write the MCAP (see :mod:`racecar_sim_ros.logs.logimport`)."""

    bad_samples: str = "error"  # "error" | "drop" (repair) | "keep"
    u_min_v: float = 0.0
    u_max_v: float = 1000.0
    max_gap_s: float | None = None
    gap_factor: float = 10.0
    max_drop_fraction: float = 0.1
    high_rate_hz: float = 2000.0
    batch_s: float = 0.1
    speed_rate_hz: float | None = 100.0
    frame_id: str = "logger"
    chunk_size: int = 1024 * 1024

    def __post_init__(self) -> None:
        if self.bad_samples not in BAD_SAMPLES:
            raise LogImportError(f"bad_samples = {self.bad_samples!r}; allowed: {', '.join(BAD_SAMPLES)}")
        for name, val, ok in (("high_rate_hz", self.high_rate_hz, self.high_rate_hz > 0),
                              ("batch_s", self.batch_s, self.batch_s > 0),
                              ("speed_rate_hz", self.speed_rate_hz, self.speed_rate_hz is None or self.speed_rate_hz > 0)):
            if not ok or (val is not None and not math.isfinite(val)):
                raise LogImportError(f"{name} = {val!r}: must be a finite number > 0")


def _wrap(data: LoggerData, e: Exception) -> LogImportError:
    first = data.where(0) if data.rows is not None and data.rows.size else "sample 0"
    msg = re.sub(r"np\.float(?:64|32)\(([^)]*)\)", r"\1", str(e))  # plain numbers, not numpy reprs
    msg = msg.replace("pass repair=True", "pass repair=True / --repair, or keep-bad to write them as logged")
    return LogImportError(f"{data.source}: {data.name('voltage')} with {data.name('time')}: {msg}. (Indices count "
                          f"data rows from 0; row 0 is {first} of the file.)")


def _check_time(data: LoggerData) -> None:
    t = data.t
    bad = ~np.isfinite(t)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise LogImportError(f"{data.source} {data.where(k)}: {data.name('time')} = {float(t[k])!r}; expected a number "
                             f"({int(bad.sum())} such sample(s); repair drops them, counted)")
    d = np.diff(t)
    nz = d <= 0
    if nz.any():
        k = int(np.flatnonzero(nz)[0]) + 1
        kind = "repeats" if d[k - 1] == 0 else "goes backwards"
        raise LogImportError(f"{data.source} {data.where(k)}: {data.name('time')} {kind}: t[{k}] = {float(t[k])!r} s after "
                             f"t[{k - 1}] = {float(t[k - 1])!r} s ({data.where(k - 1)}); expected strictly increasing time "
                             f"({int(nz.sum())} such step(s); repair drops the out-of-order samples, counted)")


def _kept_mask(t: np.ndarray, u: np.ndarray, u_min: float, u_max: float) -> np.ndarray:
    """The samples validate_series(repair=True) keeps (same rules; checked against its output)."""
    keep = np.isfinite(t) & np.isfinite(u)
    with np.errstate(invalid="ignore"):
        keep &= ~((u < u_min) | (u > u_max))
    idx = np.flatnonzero(keep)
    tk = t[idx]
    if tk.size:
        prev = np.concatenate(([-np.inf], np.maximum.accumulate(tk)[:-1]))
        keep[idx[tk <= prev]] = False
    return keep


def check_samples(data: LoggerData, options: ImportOptions) -> tuple[np.ndarray, RepairReport]:
    """Validate the voltage series with :func:`racecar_sim_ros.measured.series.validate_series`; returns
    the mask of the rows to write and the validator's report. Raises :class:`LogImportError` per
    ``options.bad_samples``."""
    o = options
    if o.bad_samples != "drop":
        _check_time(data)
    try:
        mask, rep = _validate_voltage(data, o)
    except VoltageSeriesError as e:
        raise _wrap(data, e) from None
    if o.bad_samples == "error":
        for role, arr in (("current", data.i), ("speed", data.v)):
            if arr is not None and not np.all(np.isfinite(arr)):
                k = int(np.flatnonzero(~np.isfinite(arr))[0])
                raise LogImportError(f"{data.source} {data.where(k)}: {data.name(role)} = {float(arr[k])!r}; expected a "
                                     f"number ({int((~np.isfinite(arr)).sum())} such cell(s); repair or keep-bad "
                                     f"write the current as NaN / leave the speed sample out, counted)")
    return mask, rep


def _validate_voltage(data: LoggerData, o: ImportOptions) -> tuple[np.ndarray, RepairReport]:
    """(rows to write, report): all rows (error: the validator refuses any problem; keep: problems
    counted up to max_drop_fraction) or the rows the validator's repair keeps (drop)."""
    kw = dict(u_min_v=o.u_min_v, u_max_v=o.u_max_v, max_gap_s=o.max_gap_s, gap_factor=o.gap_factor,
              max_drop_fraction=o.max_drop_fraction)
    if o.bad_samples == "error":
        _, _, rep = validate_series(data.t, data.u, repair=False, **kw)
        return np.ones(data.t.size, dtype=bool), rep
    if o.bad_samples == "keep":
        kw["max_drop_fraction"] = 0.999999  # nothing is dropped: only counted
    tc, uc, rep = validate_series(data.t, data.u, repair=True, **kw)
    if o.bad_samples == "drop":
        mask = _kept_mask(data.t, data.u, o.u_min_v, o.u_max_v)
        if not (np.array_equal(data.t[mask], tc) and np.array_equal(data.u[mask], uc)):
            raise AssertionError("logimport: kept-sample mask disagrees with validate_series")  # pragma: no cover
        return mask, rep
    if rep.dropped > o.max_drop_fraction * rep.n_in:
        raise VoltageSeriesError(f"{rep.dropped} of {rep.n_in} voltage samples are bad "
                                 f"({100 * rep.dropped / rep.n_in:.1f} %), more than max_drop_fraction = "
                                 f"{100 * o.max_drop_fraction:g} %: " + "; ".join(rep.notes))
    rep.n_out = rep.n_in
    return np.ones(data.t.size, dtype=bool), rep
