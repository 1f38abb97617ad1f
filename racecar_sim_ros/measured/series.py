"""Measured battery-voltage series -> :class:`~racecar_sim_ros.model.sim.MeasuredVoltage` with an uncertainty.

This is the part of the voltage-stream processing that the filtering process needs: a recorded
terminal-voltage series (timestamps in s, values in V) is validated, optionally repaired, and its
measurement uncertainty is estimated, so that it can replace the Table 1 estimate of U.

Everything here is a pure function of its arguments (no state, no ROS), so the filter node can
reuse it on each window of a stream.

Validation (:func:`validate_series`)
------------------------------------
Problems looked for, in this order:

* ``nan``        -- a timestamp or value that is NaN or infinite;
* ``range``      -- a value outside ``[u_min_v, u_max_v]`` (V);
* ``order``      -- a timestamp older than an already accepted one (time going backwards);
* ``duplicate``  -- a timestamp equal to an already accepted one;
* ``gap``        -- a time step longer than ``max_gap_s`` (default ``gap_factor`` x the median
  sample period).

With ``repair=False`` (the default) any problem raises :class:`VoltageSeriesError`, which names
the field, the index, the value and what is allowed, and lists every kind of problem found.

With ``repair=True`` the documented repairs are applied and counted in a :class:`RepairReport`:
NaN/Inf, out-of-range, out-of-order and duplicate samples are *dropped* (never clipped or
invented); out-of-order uses stream semantics: a sample is accepted only if it is newer than the
last accepted one (what a streaming filter can do). Gaps are *bridged by linear interpolation*
(which is what the simulation does between samples) and reported with their start, end and
total length. A repair is refused (error) when more than ``max_drop_fraction`` of the samples
would be dropped, when a gap is longer than ``max_bridge_s``, or when fewer than 2 samples remain.

Uncertainty (:func:`estimate_uncertainty`)
------------------------------------------
The uncertainty that replaces Table 1's for U is the standard uncertainty of the voltage *level*:

* calibration: ``u_cal = sqrt((gain_rel * |mean U|)^2 + offset_v^2)`` (fully correlated over the
  series: a gain or offset error shifts every sample); the defaults ``gain_rel = 0.2 %`` and
  ``offset_v = 10 mV`` are assumptions for an ADC behind a resistive divider -- pass the figures of
  your logger's calibration;
* noise: the white-noise standard deviation sigma is estimated robustly from second differences
  (``sigma = 1.4826 * MAD(d2) / sqrt(6)``, insensitive to the smooth signal and to outliers), and
  its effect on the level is ``sigma / sqrt(n_eff)`` (white-noise assumption: ``n_eff`` = the
  number of samples unless given);
* total: ``sqrt(u_cal^2 + (sigma / sqrt(n_eff))^2)``.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from racecar_sim_ros.model.sim import MeasuredVoltage
from racecar_sim_ros.model.errors import RacecarError


class VoltageSeriesError(RacecarError):
    """A measured voltage series is invalid (names the field, the value and what is allowed)."""


@dataclass
class RepairReport:
    """What :func:`validate_series` found and repaired. Counts are numbers of samples."""

    n_in: int
    n_out: int = 0
    repair: bool = False
    nan_dropped: int = 0
    out_of_range_dropped: int = 0
    out_of_order_dropped: int = 0
    duplicate_dropped: int = 0
    gaps: list[tuple[float, float]] = field(default_factory=list)  # (start, end) s, bridged linearly
    gap_threshold_s: float = math.nan
    sample_period_s: float = math.nan  # median time step of the accepted samples
    notes: list[str] = field(default_factory=list)

    @property
    def dropped(self) -> int:
        return self.nan_dropped + self.out_of_range_dropped + self.out_of_order_dropped + self.duplicate_dropped

    @property
    def gap_bridged_s(self) -> float:
        return float(sum(b - a for a, b in self.gaps))

    @property
    def repaired(self) -> bool:
        return self.dropped > 0 or bool(self.gaps)

    def as_dict(self) -> dict:
        d = asdict(self)
        d.update(dropped=self.dropped, gap_bridged_s=self.gap_bridged_s, repaired=self.repaired)
        return d

    def to_json(self, path: str | Path | None = None) -> str:
        s = json.dumps(self.as_dict(), indent=2)
        if path is not None:
            Path(path).write_text(s)
        return s

    def summary(self) -> str:
        if not self.repaired:
            return f"{self.n_in} samples, no problems found"
        parts = []
        for label, n in (("NaN/Inf", self.nan_dropped), ("out of range", self.out_of_range_dropped),
                         ("out of order", self.out_of_order_dropped), ("duplicate time", self.duplicate_dropped)):
            if n:
                parts.append(f"{n} {label} dropped")
        if self.gaps:
            parts.append(f"{len(self.gaps)} gap(s) > {self.gap_threshold_s:g} s bridged linearly "
                         f"({self.gap_bridged_s:g} s in total)")
        return f"{self.n_in} samples -> {self.n_out}: " + "; ".join(parts)


def _as_1d(name: str, a) -> np.ndarray:
    try:
        x = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise VoltageSeriesError(f"{name}: not a numeric array ({e})") from None
    if x.ndim != 1:
        raise VoltageSeriesError(f"{name}: must be a 1-D array, got shape {x.shape}")
    return x


def _first(mask: np.ndarray) -> int:
    return int(np.argmax(mask))


def validate_series(t, u, *, u_min_v: float = 0.0, u_max_v: float = 1000.0, max_gap_s: float | None = None,
                    gap_factor: float = 10.0, repair: bool = False, max_drop_fraction: float = 0.1,
                    max_bridge_s: float | None = None) -> tuple[np.ndarray, np.ndarray, RepairReport]:
    """Check (and with ``repair=True`` repair, counted) a measured series ``t`` [s], ``u`` [V].

    Returns the clean ``(t, u, report)``; ``t`` strictly increasing, every ``u`` finite and in
    ``[u_min_v, u_max_v]``. See the module docstring for the rules.
    """
    t = _as_1d("t", t)
    u = _as_1d("u", u)
    if t.shape != u.shape:
        raise VoltageSeriesError(f"t and u must have the same length, got {t.size} and {u.size}")
    if t.size < 2:
        raise VoltageSeriesError(f"a measured series needs at least 2 samples, got {t.size}")
    for name, val, ok in (("u_min_v", u_min_v, math.isfinite(u_min_v) and u_min_v >= 0),
                          ("u_max_v", u_max_v, math.isfinite(u_max_v) and u_max_v > u_min_v),
                          ("gap_factor", gap_factor, math.isfinite(gap_factor) and gap_factor > 1),
                          ("max_drop_fraction", max_drop_fraction, 0 <= max_drop_fraction < 1)):
        if not ok:
            raise VoltageSeriesError(f"{name} = {val!r} is not allowed (u_min_v >= 0, u_max_v > u_min_v, "
                                     "gap_factor > 1, 0 <= max_drop_fraction < 1)")
    if max_gap_s is not None and not (math.isfinite(max_gap_s) and max_gap_s > 0):
        raise VoltageSeriesError(f"max_gap_s = {max_gap_s!r} must be a finite number > 0 s (or None)")
    if max_bridge_s is not None and not (max_bridge_s > 0):
        raise VoltageSeriesError(f"max_bridge_s = {max_bridge_s!r} must be > 0 s (or None)")

    rep = RepairReport(n_in=int(t.size), repair=repair)
    problems: list[str] = []
    keep = np.ones(t.size, dtype=bool)

    bad = ~(np.isfinite(t) & np.isfinite(u))
    if bad.any():
        i = _first(bad)
        which = "t" if not np.isfinite(t[i]) else "u"
        problems.append(f"{int(bad.sum())} NaN/Inf sample(s), first {which}[{i}] = {(t if which == 't' else u)[i]!r}; "
                        "allowed: finite numbers")
        rep.nan_dropped = int(bad.sum())
        keep &= ~bad
    with np.errstate(invalid="ignore"):
        oor = keep & ((u < u_min_v) | (u > u_max_v))
    if oor.any():
        i = _first(oor)
        problems.append(f"{int(oor.sum())} value(s) out of range, first u[{i}] = {u[i]!r} V; "
                        f"allowed: [{u_min_v:g}, {u_max_v:g}] V")
        rep.out_of_range_dropped = int(oor.sum())
        keep &= ~oor
    # time order, stream semantics: accept a sample only if newer than the last accepted one
    idx = np.flatnonzero(keep)
    tk = t[idx]
    running = np.maximum.accumulate(tk)
    prev = np.concatenate(([-np.inf], running[:-1]))
    older = tk < prev
    dup = tk == prev
    if older.any():
        j = _first(older)
        problems.append(f"{int(older.sum())} sample(s) out of time order, first t[{idx[j]}] = {tk[j]!r} s "
                        f"after t = {prev[j]!r} s; allowed: strictly increasing time")
        rep.out_of_order_dropped = int(older.sum())
    if dup.any():
        j = _first(dup)
        problems.append(f"{int(dup.sum())} repeated timestamp(s), first t[{idx[j]}] = {tk[j]!r} s; "
                        "allowed: strictly increasing time")
        rep.duplicate_dropped = int(dup.sum())
    keep[idx[older | dup]] = False

    tc = t[keep]
    uc = u[keep]
    if tc.size >= 2:
        steps = np.diff(tc)
        period = float(np.median(steps))
        rep.sample_period_s = period
        thr = float(max_gap_s) if max_gap_s is not None else gap_factor * period
        rep.gap_threshold_s = thr
        gi = np.flatnonzero(steps > thr)
        if gi.size:
            rep.gaps = [(float(tc[k]), float(tc[k + 1])) for k in gi]
            k = int(gi[0])
            problems.append(f"{gi.size} gap(s) longer than {thr:g} s, first from t = {tc[k]!r} s to {tc[k + 1]!r} s "
                            f"({steps[k]:g} s); allowed: time steps <= {thr:g} s (max_gap_s)")
            longest = float(steps[gi].max())
            if repair and max_bridge_s is not None and longest > max_bridge_s:
                raise VoltageSeriesError(f"t: a gap of {longest:g} s is longer than max_bridge_s = {max_bridge_s:g} s; "
                                         "it cannot be bridged by interpolation")
    rep.n_out = int(tc.size)
    if problems and not repair:
        raise VoltageSeriesError("measured voltage series rejected: " + "; ".join(problems)
                                 + " (pass repair=True for the documented, counted repair)")
    if repair:
        if rep.dropped > max_drop_fraction * rep.n_in:
            raise VoltageSeriesError(f"measured voltage series: {rep.dropped} of {rep.n_in} samples are bad "
                                     f"({100 * rep.dropped / rep.n_in:.1f} %), more than max_drop_fraction = "
                                     f"{100 * max_drop_fraction:g} %: " + "; ".join(problems))
        rep.notes = problems
    if tc.size < 2:
        raise VoltageSeriesError(f"measured voltage series: only {tc.size} valid sample(s) remain of {rep.n_in}; "
                                 "at least 2 are needed")
    return tc, uc, rep


def estimate_noise_sigma(u) -> float:
    """Robust white-noise standard deviation (V) of a sampled signal, from second differences.

    ``1.4826 * MAD(u[k+1] - 2 u[k] + u[k-1]) / sqrt(6)``: exact for white Gaussian noise on a
    locally linear signal, insensitive to outliers. Needs at least 5 samples.
    """
    u = _as_1d("u", u)
    if u.size < 5:
        raise VoltageSeriesError(f"u: the noise estimate needs at least 5 samples, got {u.size}")
    if not np.all(np.isfinite(u)):
        raise VoltageSeriesError("u: NaN/Inf samples; validate the series first (validate_series)")
    d2 = u[2:] - 2.0 * u[1:-1] + u[:-2]
    mad = float(np.median(np.abs(d2 - np.median(d2))))
    return 1.4826 * mad / math.sqrt(6.0)


@dataclass(frozen=True)
class VoltageUncertainty:
    """Standard uncertainty (1 sigma, V) of the measured voltage level, and its parts."""

    mean_v: float  # time-weighted mean of the series (V)
    noise_sigma_v: float  # per-sample white-noise standard deviation (V)
    n_samples: int
    n_eff: float  # independent samples assumed for the noise of the level
    noise_of_mean_v: float  # noise_sigma_v / sqrt(n_eff)
    gain_rel: float  # relative gain (calibration) uncertainty, 1 sigma
    offset_v: float  # offset (calibration) uncertainty, 1 sigma (V)
    calibration_v: float  # sqrt((gain_rel * |mean|)^2 + offset^2)
    total_v: float  # sqrt(calibration^2 + noise_of_mean^2): replaces Table 1's uncertainty of U

    @property
    def relative(self) -> float:
        return self.total_v / abs(self.mean_v) if self.mean_v else math.inf

    def as_dict(self) -> dict:
        return {**asdict(self), "relative": self.relative}


def time_weighted_mean(t, u, t_from: float | None = None, t_to: float | None = None) -> float:
    """Mean of the piecewise-linear U(t) over ``[t_from, t_to]`` (default: the whole series).

    Outside the samples U is held constant (as the simulation does)."""
    t = _as_1d("t", t)
    u = _as_1d("u", u)
    a = float(t[0]) if t_from is None else float(t_from)
    b = float(t[-1]) if t_to is None else float(t_to)
    if not b > a:
        return float(np.interp(a, t, u))
    inner = (t > a) & (t < b)
    tt = np.concatenate(([a], t[inner], [b]))
    uu = np.interp(tt, t, u)
    return float(np.trapezoid(uu, tt) / (b - a))


def estimate_uncertainty(t, u, *, gain_rel: float = 0.002, offset_v: float = 0.01,
                         noise_sigma_v: float | None = None, n_eff: float | None = None,
                         t_from: float | None = None, t_to: float | None = None) -> VoltageUncertainty:
    """Standard uncertainty of the level of a (validated) measured series; see the module docstring.

    ``t_from``/``t_to`` restrict the mean (and the noise estimate) to the part of the series the
    simulation uses."""
    t = _as_1d("t", t)
    u = _as_1d("u", u)
    if not (math.isfinite(gain_rel) and 0 <= gain_rel < 1):
        raise VoltageSeriesError(f"gain_rel = {gain_rel!r} must be in [0, 1) (relative, 1 sigma)")
    if not (math.isfinite(offset_v) and offset_v >= 0):
        raise VoltageSeriesError(f"offset_v = {offset_v!r} must be a finite number >= 0 V")
    sel = np.ones(t.size, dtype=bool)
    if t_from is not None:
        sel &= t >= t_from
    if t_to is not None:
        sel &= t <= t_to
    us = u[sel]
    if noise_sigma_v is None:
        noise_sigma_v = estimate_noise_sigma(us if us.size >= 5 else u)
    elif not (math.isfinite(noise_sigma_v) and noise_sigma_v >= 0):
        raise VoltageSeriesError(f"noise_sigma_v = {noise_sigma_v!r} must be a finite number >= 0 V")
    n = int(max(us.size, 1))
    if n_eff is None:
        n_eff = float(n)
    elif not (math.isfinite(n_eff) and n_eff >= 1):
        raise VoltageSeriesError(f"n_eff = {n_eff!r} must be a number >= 1")
    mean = time_weighted_mean(t, u, t_from, t_to)
    cal = math.hypot(gain_rel * abs(mean), offset_v)
    nm = noise_sigma_v / math.sqrt(n_eff)
    return VoltageUncertainty(mean, float(noise_sigma_v), n, float(n_eff), nm, float(gain_rel), float(offset_v),
                              cal, math.hypot(cal, nm))


@dataclass(frozen=True)
class MeasuredSeries:
    """A validated measured series ready for the simulation, with how it was obtained."""

    supply: MeasuredVoltage  # t rebased (see t_offset_s), uncertainty = uncertainty.total_v (or given)
    report: RepairReport
    uncertainty: VoltageUncertainty
    t_offset_s: float  # subtracted from the original timestamps (first sample -> t = 0)

    def as_dict(self) -> dict:
        return {"n_samples": int(self.supply.t.size), "t_end_s": float(self.supply.t[-1]),
                "uncertainty_v": self.supply.uncertainty, "t_offset_s": self.t_offset_s,
                "repair": self.report.as_dict(), "uncertainty": self.uncertainty.as_dict()}


def to_measured_voltage(t, u, *, repair: bool = False, rebase_time: bool = True,
                        uncertainty_v: float | None = None, gain_rel: float = 0.002, offset_v: float = 0.01,
                        noise_sigma_v: float | None = None, **validate_kw) -> MeasuredSeries:
    """Validate (:func:`validate_series`), estimate the uncertainty (:func:`estimate_uncertainty`)
    and build the :class:`MeasuredVoltage` the simulation and the filtering process use.

    ``rebase_time``: shift the timestamps so that the first sample is t = 0 (the start of the run).
    ``uncertainty_v``: use this standard uncertainty (V) instead of the estimate.
    """
    tc, uc, rep = validate_series(t, u, repair=repair, **validate_kw)
    off = float(tc[0]) if rebase_time else 0.0
    tc = tc - off
    unc = estimate_uncertainty(tc, uc, gain_rel=gain_rel, offset_v=offset_v, noise_sigma_v=noise_sigma_v)
    if uncertainty_v is not None:
        if not (math.isfinite(uncertainty_v) and uncertainty_v >= 0):
            raise VoltageSeriesError(f"uncertainty_v = {uncertainty_v!r} must be a finite number >= 0 V")
        total = float(uncertainty_v)
    else:
        total = unc.total_v
    return MeasuredSeries(MeasuredVoltage(tc, uc, total), rep, unc, off)


def load_voltage_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a two-column CSV ``t [s], u [V]`` (one header line allowed; extra columns ignored).

    Empty fields and ``nan`` become NaN (so that :func:`validate_series` counts them)."""
    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as e:
        raise VoltageSeriesError(f"cannot read voltage file {p}: {e.strerror}") from None
    rows_t, rows_u = [], []
    for k, line in enumerate(lines):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = [x.strip() for x in s.replace(";", ",").split(",")]
        if len(parts) < 2:
            raise VoltageSeriesError(f"{p}:{k + 1}: expected 2 columns 't [s], u [V]', got {s!r}")
        try:
            tv = float(parts[0]) if parts[0] else math.nan
            uv = float(parts[1]) if parts[1] else math.nan
        except ValueError:
            if not rows_t:  # header
                continue
            raise VoltageSeriesError(f"{p}:{k + 1}: not numbers: {s!r}") from None
        rows_t.append(tv)
        rows_u.append(uv)
    if not rows_t:
        raise VoltageSeriesError(f"{p}: no samples")
    return np.array(rows_t), np.array(rows_u)
