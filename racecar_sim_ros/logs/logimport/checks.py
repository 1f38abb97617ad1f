"""The checks of a logger file's samples before they are written: :class:`ImportOptions` and
:func:`check_samples` (time outliers, then the voltage series through the project's validator;
time, current and speed per ``bad_samples``).

The voltage range is the project's one contract, :data:`racecar_sim_ros.measured.U_MIN_V` ..
:data:`racecar_sim_ros.measured.U_MAX_V` (filter_node's and compare-log's too); ``u_min_v`` /
``u_max_v`` override it explicitly.

Time outliers: a corrupt time stamp (a logger writing ``1e300`` once) is an isolated jump forward
that the next samples do not follow: they continue from the sample before it. The validator's
stream semantics (a sample is accepted only if newer than the last accepted one) would drop every
later sample as out of order; here such a run of at most :data:`MAX_OUTLIER_RUN` samples is one
rejected sample each, counted as "time outlier", before the validator runs. A genuine step back
in time (the samples after it stay behind for longer than the run) keeps the stream semantics.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from racecar_sim_ros.logs.logimport.logfile import LogImportError, LoggerData
from racecar_sim_ros.measured import U_MAX_V, U_MIN_V, RepairReport, VoltageSeriesError, validate_series
from racecar_sim_ros.measured.clock import KEEP, series_order_codes

BAD_SAMPLES = ("error", "drop", "keep")
#: the longest run of consecutive corrupt time stamps taken as outliers (longer: a step in time)
MAX_OUTLIER_RUN = 4


@dataclass
class ImportOptions:
    """What to do with bad samples, and how to write the MCAP (see :mod:`racecar_sim_ros.logs.logimport`).

    ``u_min_v`` / ``u_max_v`` [V]: the allowed voltage, by default the project's one range
    (:data:`racecar_sim_ros.measured.U_MIN_V`, :data:`~racecar_sim_ros.measured.U_MAX_V`)."""

    bad_samples: str = "error"  # "error" | "drop" (repair) | "keep"
    u_min_v: float = U_MIN_V
    u_max_v: float = U_MAX_V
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
        lo, hi = self.u_min_v, self.u_max_v
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
            raise LogImportError(f"voltage range u_min_v = {lo!r} .. u_max_v = {hi!r} V (--voltage-range): expected "
                                 f"finite numbers with 0 <= min < max (default {U_MIN_V:g} {U_MAX_V:g})")


class CheckedSamples(NamedTuple):
    """What :func:`check_samples` found: the rows to write, the validator's report (over the rows
    that are not time outliers) and the number of time outliers dropped."""

    mask: np.ndarray
    report: RepairReport
    time_outliers: int


def time_outliers(t: np.ndarray, max_run: int = MAX_OUTLIER_RUN) -> np.ndarray:
    """Mask of the corrupt time stamps of ``t`` (see the module docstring): a run of at most
    ``max_run`` finite samples ahead of the sample after it, where the sample before the run is
    behind that one and the next ``run + 1`` samples all stay behind the run."""
    out = np.zeros(t.size, dtype=bool)
    idx = np.flatnonzero(np.isfinite(t))
    tk = t[idx]
    if tk.size < 2:
        return out
    gone = np.zeros(tk.size, dtype=bool)
    for j in np.flatnonzero(np.diff(tk) < 0) + 1:
        if gone[j]:
            continue
        run = _outlier_run(tk, gone, int(j), max_run)
        if run:
            gone[run] = True
    out[idx[gone]] = True
    return out


def _outlier_run(tk: np.ndarray, gone: np.ndarray, j: int, max_run: int) -> list[int]:
    """The positions before ``j`` that form a forward excursion ``tk[j]`` steps back from ([] if none)."""
    run: list[int] = []
    p = j - 1
    while p >= 0 and len(run) <= max_run:
        if gone[p]:
            p -= 1
            continue
        if tk[p] < tk[j]:
            break
        run.append(p)
        p -= 1
    if not run or len(run) > max_run:
        return []
    peak = max(tk[k] for k in run)
    after = tk[j:j + len(run) + 1]
    # (<=: a sample after the run that repeats its peak is a duplicate of the corrupt stamp, not
    # the run's confirmation: [2, 1, 2, 3] ms is one outlier, where the order rule dropped two)
    return run if bool(np.all(after <= peak)) else []


def _wrap(data: LoggerData, e: Exception) -> LogImportError:
    first = data.where(0) if data.rows is not None and data.rows.size else "sample 0"
    msg = re.sub(r"np\.float(?:64|32)\(([^)]*)\)", r"\1", str(e))  # plain numbers, not numpy reprs
    msg = msg.replace("(pass repair=True for the documented, counted repair)",
                      "(repair / --repair drops them, counted; keep-bad / --keep-bad writes them as logged, counted)")
    m = _INDEX.search(msg)
    at = f"; {m.group(0)} is {data.where(int(m.group(2)))}" if m and int(m.group(2)) < data.t.size else ""
    return LogImportError(f"{data.source}: {data.name('voltage')} with {data.name('time')}: {msg}. (Indices count "
                          f"data rows from 0; row 0 is {first} of the file{at}.)")


_INDEX = re.compile(r"\b([tu])\[(\d+)\]")


def _reindex(notes: list[str], rows: np.ndarray) -> list[str]:
    """``notes`` of the validator run on ``data[rows]`` with its indices ``t[k]`` / ``u[k]`` as rows of the file data."""
    return [_INDEX.sub(lambda m: f"{m.group(1)}[{int(rows[int(m.group(2))])}]", n) for n in notes]


def _check_time(data: LoggerData) -> None:
    t = data.t
    bad = ~np.isfinite(t)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise LogImportError(f"{data.source} {data.where(k)}: {data.name('time')} = {float(t[k])!r}; expected a number "
                             f"({int(bad.sum())} such sample(s); repair drops them, counted)")
    d = np.diff(t)
    nz = d <= 0
    if not nz.any():
        return
    k = int(np.flatnonzero(nz)[0]) + 1
    out = time_outliers(t)
    if out[:k].any():
        raise _outlier_error(data, out)
    kind = "repeats" if d[k - 1] == 0 else "goes backwards"
    raise LogImportError(f"{data.source} {data.where(k)}: {data.name('time')} {kind}: t[{k}] = {float(t[k])!r} s after "
                         f"t[{k - 1}] = {float(t[k - 1])!r} s ({data.where(k - 1)}); expected strictly increasing time "
                         f"({int(nz.sum())} such step(s); repair drops the out-of-order samples, counted)")


def _outlier_error(data: LoggerData, out: np.ndarray) -> LogImportError:
    """The error for the first corrupt time stamp (``out``: :func:`time_outliers`)."""
    t = data.t
    o = int(np.flatnonzero(out)[0])
    nxt = o + 1 + int(np.argmax(~out[o + 1:]))
    if o > 0:
        what = (f"jumps forward to t[{o}] = {float(t[o])!r} s and the samples after it do not follow (t[{nxt}] = "
                f"{float(t[nxt])!r} s, {data.where(nxt)}, continues from t[{o - 1}] = {float(t[o - 1])!r} s)")
    else:
        what = f"starts at t[0] = {float(t[0])!r} s, ahead of the samples after it (t[{nxt}] = {float(t[nxt])!r} s)"
    return LogImportError(f"{data.source} {data.where(o)}: {data.name('time')} {what}: a corrupt time stamp; expected "
                          f"strictly increasing time ({int(out.sum())} such sample(s); repair drops them, counted as "
                          "time outliers)")


def _kept_mask(t: np.ndarray, u: np.ndarray, u_min: float, u_max: float) -> np.ndarray:
    """The samples validate_series(repair=True) keeps (same rules; checked against its output)."""
    keep = np.isfinite(t) & np.isfinite(u)
    with np.errstate(invalid="ignore"):
        keep &= ~((u < u_min) | (u > u_max))
    idx = np.flatnonzero(keep)
    keep[idx[series_order_codes(t[idx]) != KEEP]] = False
    return keep


def check_samples(data: LoggerData, options: ImportOptions) -> CheckedSamples:
    """Validate the voltage series with :func:`racecar_sim_ros.measured.series.validate_series`
    (after the time outliers with ``bad_samples="drop"``); returns the rows to write, the
    validator's report and the time outliers dropped. Raises :class:`LogImportError` per
    ``options.bad_samples``."""
    o = options
    if o.bad_samples != "drop":
        _check_time(data)
    try:
        checked = _validate_voltage(data, o)
    except VoltageSeriesError as e:
        raise _wrap(data, e) from None
    if o.bad_samples == "error":
        for role, arr in (("current", data.i), ("speed", data.v)):
            if arr is not None and not np.all(np.isfinite(arr)):
                k = int(np.flatnonzero(~np.isfinite(arr))[0])
                raise LogImportError(f"{data.source} {data.where(k)}: {data.name(role)} = {float(arr[k])!r}; expected a "
                                     f"number ({int((~np.isfinite(arr)).sum())} such cell(s); repair or keep-bad "
                                     f"write the current as NaN / leave the speed sample out, counted)")
    return checked


def _validate_voltage(data: LoggerData, o: ImportOptions) -> CheckedSamples:
    """All rows (error: the validator refuses any problem; keep: problems counted up to
    max_drop_fraction) or the rows the time-outlier rule and the validator's repair keep (drop)."""
    kw = dict(u_min_v=o.u_min_v, u_max_v=o.u_max_v, max_gap_s=o.max_gap_s, gap_factor=o.gap_factor,
              max_drop_fraction=o.max_drop_fraction)
    if o.bad_samples == "error":
        _, _, rep = validate_series(data.t, data.u, repair=False, **kw)
        return CheckedSamples(np.ones(data.t.size, dtype=bool), rep, 0)
    if o.bad_samples == "keep":
        kw["max_drop_fraction"] = 0.999999  # nothing is dropped: only counted
        _, _, rep = validate_series(data.t, data.u, repair=True, **kw)
        _check_fraction(rep.dropped, rep.n_in, o, rep.notes)
        rep.n_out = rep.n_in
        return CheckedSamples(np.ones(data.t.size, dtype=bool), rep, 0)
    outliers = time_outliers(data.t)
    rows = np.flatnonzero(~outliers)
    t, u = data.t[rows], data.u[rows]
    kw["max_drop_fraction"] = 0.999999  # checked below, over the outliers and the validator's drops together
    tc, uc, rep = validate_series(t, u, repair=True, **kw)
    n_out = int(outliers.sum())
    notes = ([f"{n_out} time outlier(s), first t[{int(np.flatnonzero(outliers)[0])}] = "
              f"{float(data.t[outliers][0])!r} s: a jump forward the next samples do not follow"] if n_out else [])
    if n_out:
        rep.notes = _reindex(rep.notes, rows)
    _check_fraction(rep.dropped + n_out, data.t.size, o, notes + rep.notes)
    keep = _kept_mask(t, u, o.u_min_v, o.u_max_v)
    if not (np.array_equal(t[keep], tc) and np.array_equal(u[keep], uc)):
        raise AssertionError("logimport: kept-sample mask disagrees with validate_series")  # pragma: no cover
    mask = np.zeros(data.t.size, dtype=bool)
    mask[rows[keep]] = True
    return CheckedSamples(mask, rep, n_out)


def _check_fraction(dropped: int, n: int, o: ImportOptions, notes: list[str]) -> None:
    if dropped > o.max_drop_fraction * n:
        raise VoltageSeriesError(f"{dropped} of {n} voltage samples are bad ({100 * dropped / n:.1f} %), more than "
                                 f"max_drop_fraction = {100 * o.max_drop_fraction:g} %: " + "; ".join(notes))
