"""The messages a measured logger stream becomes (no ROS): per-sample ``BatteryState`` up to
``high_rate_hz``, ``VoltageSamples`` batches above it (with a ``BatteryState`` of the batch means
when a current is logged), ``TwistStamped`` block means of the speed.

The rows come as a stream of :class:`Rows` blocks of any length (a file read block by block, or
whole arrays cut into blocks); a batch or a speed block may span two of them, so memory holds
one block and one batch, however long the log. Each stream yields ``(stamp [ns], order, topic,
message)`` in time order (:class:`LiveStream`: the same messages for rows pushed as a source
reads them); messages are the dicts mcap_ros2's encoder takes, or a BatteryState
already in CDR (:func:`racecar_sim_ros.logs.cdr_battery.battery_cdr`). Topics and types:
:mod:`racecar_sim_ros.logs.topics`.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator

import numpy as np

from racecar_sim_ros.logs import topics
from racecar_sim_ros.logs.cdr_battery import battery_cdr
from racecar_sim_ros.logs.stamps import ns_to_dict

TOPIC_BATTERY = topics.full(topics.BATTERY.name)
TOPIC_SAMPLES = topics.full(topics.BATTERY_SAMPLES.name)
TOPIC_VELOCITY = topics.full(topics.MEASURED_VELOCITY.name)
TYPE_BATTERY = topics.BATTERY.type
TYPE_SAMPLES = topics.BATTERY_SAMPLES.type
TYPE_VELOCITY = topics.MEASURED_VELOCITY.type
#: a segment ends where a time step is off the period by more than this many periods
SEGMENT_TOL = 0.25
#: message stream (MCAP log time [ns], order among equal times, topic, message as a dict or CDR bytes)
Stream = Iterator[tuple[int, int, str, object]]


@dataclass
class Rows:
    """Consecutive rows to publish: time ``t`` [s], voltage ``u`` [V], current ``i`` [A, positive when
    discharging] and speed ``v`` [m/s] (None when not logged), ``stamps`` [ns since the epoch]."""

    t: np.ndarray
    u: np.ndarray
    i: np.ndarray | None
    v: np.ndarray | None
    stamps: np.ndarray

    def __len__(self) -> int:
        return int(self.t.size)

    def part(self, a: int, b: int) -> "Rows":
        return Rows(self.t[a:b], self.u[a:b], None if self.i is None else self.i[a:b],
                    None if self.v is None else self.v[a:b], self.stamps[a:b])

    @staticmethod
    def join(parts: list["Rows"]) -> "Rows":
        if len(parts) == 1:
            return parts[0]
        cat = np.concatenate
        return Rows(cat([p.t for p in parts]), cat([p.u for p in parts]),
                    None if parts[0].i is None else cat([p.i for p in parts]),
                    None if parts[0].v is None else cat([p.v for p in parts]), cat([p.stamps for p in parts]))


@dataclass
class StreamPlan:
    """What decides the messages: the rows (``blocks()``: a fresh pass over them), the median time
    step ``period`` [s], ``batched`` (VoltageSamples above high_rate_hz), ``speed_block`` (speed
    samples per velocity message), the voltage channel name, the frame, whether there is a current
    and a speed, and the VoltageSamples batch length ``batch_s`` [s]."""

    blocks: Callable[[], Iterable[Rows]]
    period: float
    batched: bool
    speed_block: int
    chan: str
    frame: str
    current: bool
    speed: bool
    batch_s: float


def stamps_ns(t: np.ndarray, t0_ns: int) -> np.ndarray:
    """``t0_ns + round(t * 1e9)`` [ns] of times ``t`` [s] (with one temporary)."""
    ns = t * 1e9
    np.round(ns, out=ns)
    out = ns.astype(np.int64)
    out += t0_ns
    return out


def battery_msg(ns: int, u: float, i: float, frame: str, location: str) -> dict:
    """A BatteryState: voltage ``u`` [V], current ``i`` [A, positive when discharging] written negative
    (BatteryState convention; NaN: not measured), the other measurements NaN / unknown."""
    nan = math.nan
    return {"header": {"stamp": ns_to_dict(ns), "frame_id": frame}, "voltage": float(u), "temperature": nan,
            "current": nan if not math.isfinite(i) else -float(i), "charge": nan, "capacity": nan,
            "design_capacity": nan, "percentage": nan, "power_supply_status": 0, "power_supply_health": 0,
            "power_supply_technology": 0, "present": True, "cell_voltage": [], "cell_temperature": [],
            "location": location, "serial_number": ""}


def groups(blocks: Iterable[Rows], size: int) -> Iterator[Rows]:
    """The rows of ``blocks`` in consecutive groups of ``size`` (the last one shorter)."""
    pend: list[Rows] = []
    have = 0
    for b in blocks:
        n, a = len(b), 0
        if have:
            a = min(size - have, n)
            pend.append(b.part(0, a))
            have += a
            if have < size:
                continue
            yield Rows.join(pend)
            pend, have = [], 0
        while n - a >= size:
            yield b.part(a, a + size)
            a += size
        if a < n:
            pend, have = [b.part(a, n)], n - a
    if have:
        yield Rows.join(pend)


class Batcher:
    """Rows pushed block by block in batches of ``nb`` counted from the start of each segment of
    equally spaced samples (a step off ``period`` [s] by more than SEGMENT_TOL periods starts a new
    one); a batch spans pushes, :meth:`flush` ends the last one."""

    def __init__(self, period: float, nb: int):
        self.period, self.nb = period, nb
        self._pend: list[Rows] = []
        self._have = 0
        self._last: float | None = None

    def push(self, b: Rows) -> list[Rows]:
        """The batches ``b`` completes."""
        out: list[Rows] = []
        n, period = len(b), self.period
        if not n:
            return out
        d = np.empty(n)
        d[0] = b.t[0] - self._last if self._last is not None else period
        d[1:] = np.diff(b.t)
        self._last = b.t[-1]
        starts = np.flatnonzero(np.abs(d - period) > SEGMENT_TOL * period).tolist()
        pos = 0
        for s in starts + [n]:
            while pos < s:
                take = min(self.nb - self._have, s - pos)
                self._pend.append(b.part(pos, pos + take))
                self._have, pos = self._have + take, pos + take
                if self._have == self.nb:
                    out.append(self._take())
            if s < n and self._have:
                out.append(self._take())
        return out

    def flush(self) -> Rows | None:
        """The partial batch held, if any."""
        return self._take() if self._have else None

    def _take(self) -> Rows:
        r = Rows.join(self._pend)
        self._pend, self._have = [], 0
        return r


def batch_count(batch_s: float, period: float) -> int:
    """Samples in a VoltageSamples batch of ``batch_s`` [s] at ``period`` [s] (at least 1)."""
    return max(1, int(round(batch_s / period)))


def batches(blocks: Iterable[Rows], period: float, nb: int) -> Iterator[Rows]:
    """The rows of ``blocks`` in the batches of a :class:`Batcher`."""
    bt = Batcher(period, nb)
    for b in blocks:
        yield from bt.push(b)
    tail = bt.flush()
    if tail is not None:
        yield tail


def samples_msg(r: Rows, seq: int, period: float, frame: str, chan: str) -> dict:
    """The VoltageSamples of batch ``r`` (float32 samples), stamped at its first sample."""
    return {"header": {"stamp": ns_to_dict(r.stamps[0]), "frame_id": frame}, "sequence": seq, "channel": chan,
            "sample_period": period, "unit": "V", "samples": r.u.astype(np.float32).tolist()}


def batch_summary(r: Rows, period: float, frame: str, chan: str) -> tuple[int, dict]:
    """The stamp [ns] (the batch centre) and the BatteryState of the means of voltage and current of batch ``r``."""
    ns = int(r.stamps[0] + round((len(r) - 1) * period * 0.5e9))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN batch: mean NaN, as intended
        return ns, battery_msg(ns, np.nanmean(r.u), np.nanmean(r.i), frame, chan)


class LiveStream:
    """The same messages for rows that come as they are read (the logger bridge): per-sample
    BatteryState up to ``high_rate_hz``, else VoltageSamples batches of ``batch_s`` [s] (and their
    BatteryState summaries when ``current``), a batch spanning reads until :meth:`flush`. ``period``
    [s] is the source's nominal sample period (None: no fixed rate, per sample); ``sequence`` is
    the next VoltageSamples.sequence."""

    def __init__(self, period: float | None, high_rate_hz: float, batch_s: float, frame: str, chan: str,
                 current: bool, sequence: int = 0):
        self.period, self.frame, self.chan, self.current, self.sequence = period, frame, chan, current, sequence
        self.batched = bool(period) and 1.0 / period > high_rate_hz
        self._batcher = Batcher(period, batch_count(batch_s, period)) if self.batched else None
        self._t0: int | None = None

    def push(self, stamps: np.ndarray, u: np.ndarray, i: np.ndarray | None) -> Stream:
        """The messages of samples stamped ``stamps`` [ns], voltage ``u`` [V], current ``i`` [A,
        positive when discharging; None: not logged]: BatteryStates at once, the batches completed."""
        if not stamps.size:
            return
        if self._t0 is None:
            self._t0 = int(stamps[0])
        if self._batcher is None:
            ii = i.tolist() if i is not None else [math.nan] * stamps.size
            for ns, uk, ik in zip(stamps.tolist(), u.tolist(), ii):
                yield ns, 1, TOPIC_BATTERY, battery_msg(ns, uk, ik, self.frame, self.chan)
            return
        t = (stamps - self._t0).astype(np.float64) * 1e-9  # ns since 1970: difference first
        for r in self._batcher.push(Rows(t, u, i, None, stamps)):
            yield from self._batch(r)

    def flush(self) -> Stream:
        """The messages of the partial batch held (deactivate, shutdown)."""
        r = self._batcher.flush() if self._batcher is not None else None
        if r is not None:
            yield from self._batch(r)

    def _batch(self, r: Rows) -> Stream:
        yield int(r.stamps[0]), 1, TOPIC_SAMPLES, samples_msg(r, self.sequence, self.period, self.frame, self.chan)
        self.sequence += 1
        if self.current:
            ns, msg = batch_summary(r, self.period, self.frame, self.chan)
            yield ns, 2, TOPIC_BATTERY, msg


def battery_stream(plan: StreamPlan) -> Stream:
    """One BatteryState per sample: CDR bytes by :func:`battery_cdr` where it gives mcap_ros2's
    encoding of the first sample, else dicts for that encoder."""
    from mcap_ros2._dynamic import serialize_dynamic

    from racecar_sim_ros.logs.mcap_io import ros2_schema_text

    enc = serialize_dynamic(TYPE_BATTERY, ros2_schema_text(TYPE_BATTERY))[TYPE_BATTERY]
    fast = None
    frame, chan = plan.frame, plan.chan
    for b in plan.blocks():
        if not len(b):
            continue
        stamps, u = b.stamps.tolist(), b.u.tolist()
        ii = b.i.tolist() if b.i is not None else [math.nan] * len(u)
        cur = [-x if math.isfinite(x) else math.nan for x in ii]  # BatteryState: negative when discharging
        if fast is None:
            fast = enc(battery_msg(stamps[0], u[0], ii[0], frame, chan)) == battery_cdr(
                stamps[0], u[0], cur[0], frame, chan)
        for ns, uk, ik, ck in zip(stamps, u, ii, cur):
            yield ns, 1, TOPIC_BATTERY, (battery_cdr(ns, uk, ck, frame, chan) if fast
                                         else battery_msg(ns, uk, ik, frame, chan))


def _batch_rows(plan: StreamPlan) -> Iterator[Rows]:
    return batches(plan.blocks(), plan.period, batch_count(plan.batch_s, plan.period))


def samples_stream(plan: StreamPlan) -> Stream:
    """VoltageSamples batches (``sequence`` +1 per batch)."""
    for seq, r in enumerate(_batch_rows(plan)):
        yield int(r.stamps[0]), 1, TOPIC_SAMPLES, samples_msg(r, seq, plan.period, plan.frame, plan.chan)


def batch_summary_stream(plan: StreamPlan) -> Stream:
    """One BatteryState per batch: means of voltage and current, stamped at the batch centre."""
    for r in _batch_rows(plan):
        ns, msg = batch_summary(r, plan.period, plan.frame, plan.chan)
        yield ns, 2, TOPIC_BATTERY, msg


def velocity_stream(plan: StreamPlan) -> Stream:
    """TwistStamped block means of the finite speed samples, stamped at their mean time."""
    block = plan.speed_block
    for r in groups(plan.blocks(), block):
        vs, ts = r.v, r.stamps
        ok = np.isfinite(vs)
        if not ok.any():
            continue
        ns = int(ts[ok][0]) if block == 1 else int(np.round(np.mean(ts[ok] - ts[0]))) + int(ts[0])
        yield (ns, 3, TOPIC_VELOCITY,
               {"header": {"stamp": ns_to_dict(ns), "frame_id": plan.frame},
                "twist": {"linear": {"x": float(np.mean(vs[ok])), "y": 0.0, "z": 0.0},
                          "angular": {"x": 0.0, "y": 0.0, "z": 0.0}}})


def streams(plan: StreamPlan) -> tuple[list[Stream], dict[str, str]]:
    """The message streams of ``plan`` and their topic -> type."""
    out: list[Stream] = []
    types: dict[str, str] = {}
    if not plan.batched:
        types[TOPIC_BATTERY] = TYPE_BATTERY
        out.append(battery_stream(plan))
    else:
        types[TOPIC_SAMPLES] = TYPE_SAMPLES
        out.append(samples_stream(plan))
        if plan.current:
            types[TOPIC_BATTERY] = TYPE_BATTERY
            out.append(batch_summary_stream(plan))
    if plan.speed:
        types[TOPIC_VELOCITY] = TYPE_VELOCITY
        out.append(velocity_stream(plan))
    return out, types
