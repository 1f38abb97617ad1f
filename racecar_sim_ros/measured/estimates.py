"""The estimate series a voltage stream holds: compact, bounded, in arrival order.

:class:`EstimateBuffer` keeps each estimate as three numbers (log time ns, voltage V, 1-sigma
uncertainty V: 24 B) in numpy arrays, at most ``capacity`` of them; when a longer series
arrives the oldest roll off and are counted in ``dropped``. Memory is at most 2 x capacity x 24 B
(the arrays are compacted instead of shifted on every append), whatever the log's length.
The counter snapshots an estimate carries when it is completed are published with it and not
kept here.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from racecar_sim_ros.measured.validate import VoltageSeriesError


@dataclass(frozen=True)
class HeldEstimate:
    """One held estimate (as :class:`.stream.Estimate`, without the counter snapshot)."""

    t_ns: int
    voltage: float
    uncertainty: float
    counters: None = None


class EstimateBuffer:
    """The newest ``capacity`` estimates (oldest first); ``dropped`` counts those rolled off."""

    def __init__(self, capacity: int) -> None:
        if not (isinstance(capacity, int) and capacity >= 2):
            raise VoltageSeriesError(f"max_estimates = {capacity!r} must be an integer >= 2")
        self.capacity = capacity
        self.dropped = 0
        self._t = np.zeros(0, dtype=np.int64)
        self._v = np.zeros(0)
        self._u = np.zeros(0)
        self._start = self._end = 0

    def __len__(self) -> int:
        return self._end - self._start

    def __bool__(self) -> bool:
        return self._end > self._start

    def __getitem__(self, i: int) -> HeldEstimate:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"estimate {i} of {n}")
        k = self._start + (i % n)
        return HeldEstimate(int(self._t[k]), float(self._v[k]), float(self._u[k]))

    def __iter__(self) -> Iterator[HeldEstimate]:
        s = slice(self._start, self._end)
        for t, v, u in zip(self._t[s].tolist(), self._v[s].tolist(), self._u[s].tolist()):
            yield HeldEstimate(t, v, u)

    def clear(self) -> None:
        """Forget the series (``dropped`` is kept: it counts what this stream rolled off)."""
        self._start = self._end = 0

    def extend(self, t_ns, voltage_v, uncertainty_v) -> None:
        """Append estimates (equal-length sequences); the oldest beyond ``capacity`` roll off."""
        t = np.asarray(t_ns, dtype=np.int64)
        v = np.asarray(voltage_v, dtype=np.float64)
        u = np.asarray(uncertainty_v, dtype=np.float64)
        k = t.size
        if k == 0:
            return
        if k > self.capacity:
            self.dropped += k - self.capacity
            t, v, u, k = t[-self.capacity:], v[-self.capacity:], u[-self.capacity:], self.capacity
        if self._end + k > self._t.size:
            self._make_room(k)
        e = self._end
        self._t[e:e + k], self._v[e:e + k], self._u[e:e + k] = t, v, u
        self._end += k
        over = len(self) - self.capacity
        if over > 0:
            self._start += over
            self.dropped += over

    def _make_room(self, k: int) -> None:
        """Room for ``k`` more after the end: grow (doubling, up to 2 x capacity), then compact."""
        n = len(self)
        size = self._t.size
        if n + k > size // 2 and size < 2 * self.capacity:
            size = min(2 * self.capacity, max(2 * size, 2 * (n + k), 1024))
        keep = min(n, self.capacity - k)  # what survives this append
        s = slice(self._end - keep, self._end)
        self.dropped += n - keep
        parts = []
        for a in (self._t, self._v, self._u):
            b = np.empty(size, dtype=a.dtype) if size != a.size else a
            b[:keep] = a[s]
            parts.append(b)
        self._t, self._v, self._u = parts
        self._start, self._end = 0, keep

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of the held series: log time (ns), voltage (V), uncertainty (V, 1 sigma)."""
        s = slice(self._start, self._end)
        return self._t[s].copy(), self._v[s].copy(), self._u[s].copy()

    def mean_voltage(self) -> float:
        """Mean of the held voltages (nan when empty)."""
        return float(np.mean(self._v[self._start:self._end])) if self else float("nan")
