"""A long measured log read in memory by the window it is used for: :func:`outline_log_mcap` (one
pass: where the voltage starts and ends, the speed, and the battery current's first and last
crossing of a threshold) and :func:`read_log_window` (a second pass keeping the samples of a
window). Cut from :func:`~racecar_sim_ros.logs.logimport.measured_log.read_log_mcap`'s log, the
window is the same arrays, value for value. The speed is kept whole (at most speed_rate_hz: a
tenth of a 1 kHz log's messages); the voltage and current only in the window.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from racecar_sim_ros.logs.logimport.log_mcap import TOPIC_BATTERY, TOPIC_SAMPLES, TOPIC_VELOCITY
from racecar_sim_ros.logs.logimport.measured_log import MeasuredLog, Collector, Decoders, read_into
from racecar_sim_ros.logs.stamps import stamp_to_ns


@dataclass
class LogOutline:
    """What one pass over a log found: the first and last voltage stamp [ns] (``t0_ns`` is the log's
    t = 0), whether the voltage is in batches, the speed (``t_v`` [s], ``v`` [m/s]) and of the
    current (positive when discharging) whether any is finite and its crossings of ``above_a``:
    ``current`` is a few (t [s], i [A]) that give the whole current's first crossing (and the
    message before it) and last one."""

    path: str
    above_a: float
    t0_ns: int
    t_last_s: float
    batched: bool
    current: tuple[np.ndarray, np.ndarray] | None
    t_v: np.ndarray | None
    v: np.ndarray | None
    info: dict = field(default_factory=dict)

    def as_log(self) -> MeasuredLog:
        """A stand-in log for the launch and end rules (their answers as on the whole log)."""
        t_i, i = self.current if self.current is not None else (None, None)
        return MeasuredLog(self.path, self.t0_ns, np.array([0.0, self.t_last_s]), np.full(2, math.nan), t_i, i,
                           self.t_v, self.v, TOPIC_SAMPLES if self.batched else TOPIC_BATTERY, self.info)

    def end_rule_exact(self, t_launch: float) -> bool:
        """Whether the end rule gives on :meth:`as_log` what it gives on the whole log after ``t_launch``
        [s]: the last crossing (file order) is after the launch, or there is none."""
        return self.current is None or self.current[0].size < 3 or bool(self.current[0][-1] > t_launch)

    def rel(self, ns: int) -> float:
        return float(np.float64(ns - self.t0_ns) * 1e-9)


class _Outline(Collector):
    """The first pass: voltage ends, the speed, the current's crossings (file order)."""

    def __init__(self, path, above_a: float):
        super().__init__(path)
        self.above_a = above_a
        self.ends = {TOPIC_BATTERY: [None, None], TOPIC_SAMPLES: [None, None]}  # topic -> [min, max] ns
        self.prev_ns = self.first_finite = self.cross = self.last_on = None
        self.finite = False

    def add_battery(self, ns: int, voltage: float, current: float) -> None:
        self._end(TOPIC_BATTERY, ns, ns)
        i = -current
        if math.isfinite(i):
            self.finite = True
            if self.first_finite is None:
                self.first_finite = (ns, i)
        if i > self.above_a:
            if self.cross is None:
                self.cross = (self.prev_ns if self.prev_ns is not None else ns, ns, i)
            self.last_on = (ns, i)
        self.prev_ns = ns

    def _add_samples(self, ns: int, msg) -> None:
        n = len(msg.samples)
        self._check_samples(msg)
        if n:
            self._end(TOPIC_SAMPLES, ns, ns + int(np.round(np.float64(n - 1) * float(msg.sample_period) * 1e9)))

    def _end(self, topic: str, lo: int, hi: int) -> None:
        e = self.ends[topic]
        e[0] = lo if e[0] is None else min(e[0], lo)
        e[1] = hi if e[1] is None else max(e[1], hi)

    def outline(self) -> LogOutline | None:
        """The outline, or None when the log has no voltage (the whole read names that)."""
        batched = self.counts.get(TOPIC_SAMPLES, 0) > 0
        lo, hi = self.ends[TOPIC_SAMPLES if batched else TOPIC_BATTERY]
        if lo is None:
            return None
        o = LogOutline(str(self.path), self.above_a, lo, 0.0, batched, None, None, None, self.info)
        o.t_last_s = o.rel(hi)
        if self.finite:
            pts = ([self.cross[0], self.cross[1], self.last_on[0]], [math.nan, self.cross[2], self.last_on[1]]) \
                if self.cross is not None else ([self.first_finite[0]], [self.first_finite[1]])
            o.current = (np.array([o.rel(x) for x in pts[0]]), np.array(pts[1], dtype=np.float64))
        if self.vel_t:
            o.t_v = (np.frombuffer(self.vel_t, dtype=np.int64) - lo).astype(np.float64) * 1e-9
            o.v = np.array(self.vel_v, dtype=np.float64)
        return o


def outline_log_mcap(path, above_a: float, allow_truncated: bool = False, note=None,
                     progress=None) -> LogOutline | None:
    """One streaming pass over a measured log (see :class:`LogOutline`); None when it has no voltage."""
    got = _Outline(path, above_a)
    read_into(path, got, Decoders(path), allow_truncated, note, progress)
    return got.outline()


class _Window(Collector):
    """The second pass: the voltage and current samples with log time in [lo, hi] s, the speed in it."""

    def __init__(self, path, outline: LogOutline, lo: float, hi: float):
        super().__init__(path)
        self.o, self.lo, self.hi = outline, lo, hi

    def _in(self, ns: int) -> bool:
        return self.lo <= self.o.rel(ns) <= self.hi

    def add_battery(self, ns: int, voltage: float, current: float) -> None:
        if self._in(ns):
            super().add_battery(ns, voltage, current)

    def add(self, topic: str, msg) -> None:
        if topic == TOPIC_VELOCITY and not self._in(stamp_to_ns(msg.header.stamp)):
            self.counts[topic] = self.counts.get(topic, 0) + 1
            return
        super().add(topic, msg)

    def _add_samples(self, ns: int, msg) -> None:
        super()._add_samples(ns, msg)
        t = (self.smp_t[-1] - self.o.t0_ns).astype(np.float64) * 1e-9
        sel = (t >= self.lo) & (t <= self.hi)
        if not sel.all():
            self.smp_t[-1], self.smp_u[-1] = self.smp_t[-1][sel], self.smp_u[-1][sel]

    def window_log(self) -> MeasuredLog:
        o = self.o
        if self.smp_t:
            tn, u, vtopic = np.concatenate(self.smp_t), np.concatenate(self.smp_u), TOPIC_SAMPLES
        else:
            tn, u, vtopic = np.frombuffer(self.bat_t, dtype=np.int64), np.array(self.bat_u, dtype=np.float64), TOPIC_BATTERY
        if np.any(tn[1:] < tn[:-1]):
            order = np.argsort(tn, kind="stable")
            tn, u = tn[order], u[order]

        def rel(a):
            return (np.asarray(a, dtype=np.int64) - o.t0_ns).astype(np.float64) * 1e-9

        out = MeasuredLog(str(self.path), o.t0_ns, rel(tn), u, voltage_topic=vtopic, info=self.info,
                          counts=self.counts)
        if o.current is not None:
            out.t_i, out.i = rel(np.frombuffer(self.bat_t, dtype=np.int64)), -np.frombuffer(self.bat_i, dtype=np.float64)
        if o.t_v is not None:
            out.t_v, out.v = rel(np.frombuffer(self.vel_t, dtype=np.int64)), np.array(self.vel_v, dtype=np.float64)
        return out


def read_log_window(path, outline: LogOutline, lo: float, hi: float, allow_truncated: bool = False, note=None,
                    progress=None) -> MeasuredLog:
    """The samples of the log ``path`` (outlined by ``outline``) with log time in [``lo``, ``hi``] s."""
    got = _Window(path, outline, lo, hi)
    read_into(path, got, Decoders(path), allow_truncated, note, progress)
    return got.window_log()

