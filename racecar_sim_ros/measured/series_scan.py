""":func:`~racecar_sim_ros.measured.validate.validate_series`'s report of a series read in blocks,
in memory independent of its length: the same counts, gaps, thresholds, periods and notes.

The rules need three medians of the whole series (the time step of all samples, of the samples
with a valid value, of the samples kept): each is exact, from the count of every distinct step
(a logger's steps take few distinct values: its period and the rounding of its clock). A series
with more than :data:`MAX_DISTINCT_STEPS` distinct steps (a jittering clock) is not scanned
(:class:`ScanRefused`): the caller validates it whole. The scan is two or three passes:
:meth:`SeriesScan.add` over every block (values, medians), then :meth:`SeriesScan.order_pass`
(time order with :mod:`.clock`'s stream semantics, gaps), a third time only when samples were
dropped for their time order (the kept samples' median is then another).
"""
from __future__ import annotations

import math
from typing import Callable, Iterable

import numpy as np

from racecar_sim_ros.measured.clock import DUPLICATE, HELD, KEEP, OLDER, AHEAD, ahead_threshold_s, order_codes
from racecar_sim_ros.measured.validate import RepairReport

#: distinct time steps counted before a scan gives up (exact medians need them all)
MAX_DISTINCT_STEPS = 1 << 16


class ScanRefused(Exception):
    """The series cannot be scanned in bounded memory (too many distinct steps); validate it whole."""


class StepCounts:
    """The count of each distinct time step [s] seen, for an exact median."""

    def __init__(self) -> None:
        self.counts: dict[float, int] = {}
        self.n = 0

    def add(self, steps: np.ndarray) -> None:
        if not steps.size:
            return
        vals, cnt = np.unique(steps, return_counts=True)
        c = self.counts
        for x, k in zip(vals.tolist(), cnt.tolist()):
            c[x] = c.get(x, 0) + k
        self.n += int(steps.size)
        if len(c) > MAX_DISTINCT_STEPS:
            raise ScanRefused(f"more than {MAX_DISTINCT_STEPS} distinct time steps")

    def median(self) -> float:
        """``np.median`` of every step added (NaN when none)."""
        if not self.n:
            return math.nan
        keys = sorted(self.counts)
        cum = np.cumsum([self.counts[k] for k in keys])

        def at(j: int) -> float:
            return keys[int(np.searchsorted(cum, j, side="right"))]

        if self.n % 2:
            return float(at(self.n // 2))
        return float(np.mean(np.array([at(self.n // 2 - 1), at(self.n // 2)])))


class SeriesScan:
    """The report :func:`validate_series` gives for ``t`` [s], ``u`` [V] fed block by block (:meth:`add`
    for every block, then :meth:`order_pass` with a fresh pass over the blocks: :meth:`report`)."""

    def __init__(self, u_min_v: float, u_max_v: float, max_gap_s: float | None, gap_factor: float):
        self.u_min, self.u_max, self.max_gap_s, self.gap_factor = u_min_v, u_max_v, max_gap_s, gap_factor
        self.n = 0
        self.all_steps, self.valid_steps = StepCounts(), StepCounts()
        self._last_t = self._last_valid = None
        self.nan = self.oor = 0
        self.nan_first = self.oor_first = None  # (which, index, value)
        self.order: _OrderPass | None = None

    def add(self, t: np.ndarray, u: np.ndarray) -> None:
        """The next block of samples (any length)."""
        fin = np.isfinite(t) & np.isfinite(u)
        if self.nan_first is None and not fin.all():
            k = int(np.argmax(~fin))
            which = "t" if not np.isfinite(t[k]) else "u"
            self.nan_first = (which, self.n + k, (t if which == "t" else u)[k])
        self.nan += int((~fin).sum())
        with np.errstate(invalid="ignore"):
            oor = fin & ((u < self.u_min) | (u > self.u_max))
        if self.oor_first is None and oor.any():
            k = int(np.argmax(oor))
            self.oor_first = ("u", self.n + k, u[k])
        self.oor += int(oor.sum())
        tf = t[np.isfinite(t)]
        self.all_steps.add(_steps(tf, self._last_t))
        if tf.size:
            self._last_t = tf[-1]
        tk = t[fin & ~oor]
        s = _steps(tk, self._last_valid)
        self.valid_steps.add(s[s > 0])
        if tk.size:
            self._last_valid = tk[-1]
        self.n += int(t.size)

    def valid(self, t: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Mask of the samples with a finite time and value in range (as :meth:`add` judged them)."""
        ok = np.isfinite(t) & np.isfinite(u)
        with np.errstate(invalid="ignore"):
            ok &= ~((u < self.u_min) | (u > self.u_max))
        return ok

    def order_pass(self, blocks: Callable[[], Iterable[tuple[np.ndarray, np.ndarray]]]) -> None:
        """Time order and gaps over ``blocks()`` (a fresh pass over the (t, u) blocks given to :meth:`add`)."""
        p = self.valid_steps.median()
        jump = ahead_threshold_s(p if self.valid_steps.n else 0.0)
        thr = self.max_gap_s if self.max_gap_s is not None else self.gap_factor * p
        self.order = _OrderPass(jump, thr).run(self, blocks())
        if self.order.dropped and self.max_gap_s is None:  # the kept samples' median is another one
            thr = self.gap_factor * self.order.kept_steps.median()
            self.order = _OrderPass(jump, thr).run(self, blocks())

    def report(self, repair: bool) -> tuple[RepairReport, list[str]]:
        """validate_series's report (before its refusals: the caller judges the problems) and the problems."""
        o = self.order
        rep = RepairReport(n_in=self.n, repair=repair, nan_dropped=self.nan, out_of_range_dropped=self.oor,
                           out_of_order_dropped=o.older, duplicate_dropped=o.dup)
        problems = []
        if self.nan:
            which, i, val = self.nan_first
            problems.append(f"{self.nan} NaN/Inf sample(s), first {which}[{i}] = {val!r}; allowed: finite numbers")
        if self.oor:
            _, i, val = self.oor_first
            problems.append(f"{self.oor} value(s) out of range, first u[{i}] = {val!r} V; "
                            f"allowed: [{self.u_min:g}, {self.u_max:g}] V")
        problems += o.problems
        rep.n_out = o.kept
        if o.kept >= 2:
            rep.sample_period_s = o.kept_steps.median()
            rep.gap_threshold_s = float(o.thr)
            rep.gaps = o.gaps
            if o.gaps:
                problems.append(o.gap_note)
        return rep, problems


def _steps(t: np.ndarray, last) -> np.ndarray:
    """The time steps of ``t`` with ``last`` (the sample before it, None: none) in front."""
    if last is None:
        return np.diff(t)
    return np.diff(np.concatenate(([last], t)))


class _OrderPass:
    """:mod:`.clock`'s order codes of the valid samples, block by block (a held stamp carried to the
    next block), the kept samples' steps and the gaps longer than ``thr`` [s]."""

    def __init__(self, jump: float, thr: float):
        self.jump, self.thr = jump, thr
        self.last = None  # newest kept stamp
        self.held: tuple[np.ndarray, np.ndarray] | None = None  # (index, stamp) awaiting the next sample
        self.older = self.dup = self.kept = 0
        self.older_note = self.dup_note = None
        self.kept_steps = StepCounts()
        self.last_kept = None
        self.gaps: list[tuple[float, float]] = []
        self.gap_first = None

    @property
    def dropped(self) -> int:
        return self.older + self.dup

    def run(self, scan: SeriesScan, blocks: Iterable[tuple[np.ndarray, np.ndarray]]) -> "_OrderPass":
        base = 0
        pending = None
        for t, u in blocks:
            if pending is not None:
                self._block(*pending, final=False)
            idx = np.flatnonzero(scan.valid(t, u)) + base
            pending = (idx, t[idx - base])
            base += t.size
        if pending is not None:
            self._block(*pending, final=True)
        return self

    def _block(self, idx: np.ndarray, tk: np.ndarray, final: bool) -> None:
        if self.held is not None:
            idx, tk = np.concatenate((self.held[0], idx)), np.concatenate((self.held[1], tk))
            self.held = None
        if not tk.size:
            return
        codes = order_codes(tk, self.last, self.jump, final=final)
        h = np.flatnonzero(codes == HELD)  # at most one; the stamps after it are judged against self.last
        if h.size:
            self.held = (idx[h], tk[h])
            rest = codes != HELD
            idx, tk, codes = idx[rest], tk[rest], codes[rest]
        keep = codes == KEEP
        running = np.maximum.accumulate(np.where(keep, tk, -np.inf))
        prev = np.concatenate(([-np.inf], running[:-1]))
        if self.last is not None:
            prev = np.maximum(prev, self.last)
        older = (codes == OLDER) | (codes == AHEAD)
        dup = codes == DUPLICATE
        if older.any():  # the first by index (a held stamp judged late may come before)
            j = int(np.argmax(older))
            if self.older_note is None or idx[j] < self.older_note[0]:
                self.older_note = (idx[j], tk[j], prev[j])
        if dup.any() and self.dup_note is None:
            j = int(np.argmax(dup))
            self.dup_note = (idx[j], tk[j])
        self.older += int(older.sum())
        self.dup += int(dup.sum())
        tc = tk[keep]
        if tc.size:
            self._kept(tc)
            self.last = tc[-1] if self.last is None else max(self.last, tc[-1])

    def _kept(self, tc: np.ndarray) -> None:
        self.kept += int(tc.size)
        steps = _steps(tc, self.last_kept)
        pairs = tc if self.last_kept is None else np.concatenate(([self.last_kept], tc))
        self.last_kept = tc[-1]
        self.kept_steps.add(steps)
        gi = np.flatnonzero(steps > self.thr)
        if gi.size and self.gap_first is None:
            k = int(gi[0])
            self.gap_first = (pairs[k], pairs[k + 1], steps[k])
        self.gaps += [(float(pairs[k]), float(pairs[k + 1])) for k in gi.tolist()]

    @property
    def problems(self) -> list[str]:
        out = []
        if self.older:
            i, tj, pj = self.older_note
            out.append(f"{self.older} sample(s) out of time order, first t[{i}] = {tj!r} s after t = {pj!r} s; "
                       "allowed: strictly increasing time")
        if self.dup:
            i, tj = self.dup_note
            out.append(f"{self.dup} repeated timestamp(s), first t[{i}] = {tj!r} s; allowed: strictly increasing time")
        return out

    @property
    def gap_note(self) -> str:
        a, b, st = self.gap_first
        thr = self.thr
        return (f"{len(self.gaps)} gap(s) longer than {thr:g} s, first from t = {a!r} s to {b!r} s ({st:g} s); "
                f"allowed: time steps <= {thr:g} s (max_gap_s)")
