"""Validation of a measured battery-voltage series: what is refused, what is repaired, counted.

A recorded terminal-voltage series (timestamps in s, values in V) is checked, in this order, for:

* ``nan``        -- a timestamp or value that is NaN or infinite;
* ``range``      -- a value outside ``[u_min_v, u_max_v]`` (V; default :data:`U_MIN_V`, :data:`U_MAX_V`,
  the one range contract, also filter_node's and :class:`~racecar_sim_ros.measured.stream.VoltageFilter`'s);
* ``order``      -- a timestamp older than an already accepted one (time going backwards);
* ``duplicate``  -- a timestamp equal to an already accepted one;
* ``gap``        -- a time step longer than ``max_gap_s`` (default ``gap_factor`` x the median
  sample period).

With ``repair=False`` (the default) any problem raises :class:`VoltageSeriesError`, which names
the field, the index, the value and what is allowed, and lists every kind of problem found.

With ``repair=True`` the documented repairs are applied and counted in a :class:`RepairReport`:
NaN/Inf, out-of-range, out-of-order and duplicate samples are *dropped* (never clipped or
invented); out-of-order uses stream semantics: a sample is accepted only if it is newer than the
last accepted one, and a lone stamp far ahead is rejected alone (:mod:`.clock`: what the
streaming filter does, so the counts are the filter's). Gaps are
*bridged by linear interpolation* (which is what the simulation does between samples) and
reported with their start, end and total length. A repair is refused (error) when more than
``max_drop_fraction`` of the samples would be dropped, when a gap is longer than
``max_bridge_s``, or when fewer than 2 samples remain.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from racecar_sim_ros.measured.clock import AHEAD, DUPLICATE, KEEP, OLDER, series_order_codes
from racecar_sim_ros.model.errors import RacecarError

#: the plausible range of one voltage sample (V): everything outside is refused or dropped, counted
U_MIN_V = 0.0
U_MAX_V = 100.0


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


def as_1d(name: str, a) -> np.ndarray:
    """``a`` as a 1-D float64 array, else :class:`VoltageSeriesError` naming ``name``."""
    try:
        x = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise VoltageSeriesError(f"{name}: not a numeric array ({e})") from None
    if x.ndim != 1:
        raise VoltageSeriesError(f"{name}: must be a 1-D array, got shape {x.shape}")
    return x


def _first(mask: np.ndarray) -> int:
    return int(np.argmax(mask))


def check_settings(u_min_v, u_max_v, gap_factor, max_drop_fraction, max_gap_s, max_bridge_s) -> None:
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


def _drop_bad_values(t, u, u_min_v, u_max_v, rep: RepairReport, problems: list[str]) -> np.ndarray:
    """Mask of the samples with finite t, u and u in range; counts the others in ``rep``."""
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
    return keep


def _drop_out_of_order(t, keep: np.ndarray, rep: RepairReport, problems: list[str]) -> None:
    """Stream semantics (:mod:`.clock`): a sample is kept only if newer than the last kept one, and
    a lone stamp far ahead is rejected alone (``keep`` updated)."""
    idx = np.flatnonzero(keep)
    tk = t[idx]
    codes = series_order_codes(tk)
    running = np.maximum.accumulate(np.where(codes == KEEP, tk, -np.inf))
    prev = np.concatenate(([-np.inf], running[:-1]))
    older = (codes == OLDER) | (codes == AHEAD)
    dup = codes == DUPLICATE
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


def _find_gaps(tc, max_gap_s, gap_factor, repair, max_bridge_s, rep: RepairReport, problems: list[str]) -> None:
    if tc.size < 2:
        return
    steps = np.diff(tc)
    period = float(np.median(steps))
    rep.sample_period_s = period
    thr = float(max_gap_s) if max_gap_s is not None else gap_factor * period
    rep.gap_threshold_s = thr
    gi = np.flatnonzero(steps > thr)
    if not gi.size:
        return
    rep.gaps = [(float(tc[k]), float(tc[k + 1])) for k in gi]
    k = int(gi[0])
    problems.append(f"{gi.size} gap(s) longer than {thr:g} s, first from t = {tc[k]!r} s to {tc[k + 1]!r} s "
                    f"({steps[k]:g} s); allowed: time steps <= {thr:g} s (max_gap_s)")
    longest = float(steps[gi].max())
    if repair and max_bridge_s is not None and longest > max_bridge_s:
        raise VoltageSeriesError(f"t: a gap of {longest:g} s is longer than max_bridge_s = {max_bridge_s:g} s; "
                                 "it cannot be bridged by interpolation")


def validate_series(t, u, *, u_min_v: float = U_MIN_V, u_max_v: float = U_MAX_V, max_gap_s: float | None = None,
                    gap_factor: float = 10.0, repair: bool = False, max_drop_fraction: float = 0.1,
                    max_bridge_s: float | None = None) -> tuple[np.ndarray, np.ndarray, RepairReport]:
    """Check (and with ``repair=True`` repair, counted) a measured series ``t`` [s], ``u`` [V].

    Returns the clean ``(t, u, report)``; ``t`` strictly increasing, every ``u`` finite and in
    ``[u_min_v, u_max_v]``. See the module docstring for the rules.
    """
    t = as_1d("t", t)
    u = as_1d("u", u)
    if t.shape != u.shape:
        raise VoltageSeriesError(f"t and u must have the same length, got {t.size} and {u.size}")
    if t.size < 2:
        raise VoltageSeriesError(f"a measured series needs at least 2 samples, got {t.size}")
    check_settings(u_min_v, u_max_v, gap_factor, max_drop_fraction, max_gap_s, max_bridge_s)
    rep = RepairReport(n_in=int(t.size), repair=repair)
    problems: list[str] = []
    keep = _drop_bad_values(t, u, u_min_v, u_max_v, rep, problems)
    _drop_out_of_order(t, keep, rep, problems)
    tc = t[keep]
    uc = u[keep]
    _find_gaps(tc, max_gap_s, gap_factor, repair, max_bridge_s, rep, problems)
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
