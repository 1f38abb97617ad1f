"""What every logger source of the bridge has in common (no ROS): the block of samples a read
returns, the sample clock that stamps it, the errors, the parameter checks and the read interface.

A source is opened (``open``: the bridge's configure), started (``start``: activate), read block
by block from the bridge's reader thread (``read``), stopped (``stop``: deactivate) and closed
(``close``: cleanup). ``read`` never blocks longer than its timeout, so the thread sees a stop
request quickly. Every sample carries the time of the source's own clock (a hardware sample
clock, the cycle of a CAN message, a logger file's time column), never the time it was received.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from racecar_sim_ros.model.errors import RacecarError


class SourceError(RacecarError):
    """A source cannot be opened or read: one line naming the parameter (or device, bus, file), the
    value and what is allowed or how to fix it."""


@dataclass
class Block:
    """Samples of one read, oldest first: ``stamps_ns`` [ns since the epoch] from the source's
    sample clock, ``voltage_v`` [V] (the divider scale and offset applied), ``current_a`` [A,
    positive when discharging] or None when the source has no current. ``period_s`` is the
    nominal sample period [s] (None: the source has no fixed rate)."""

    stamps_ns: np.ndarray
    voltage_v: np.ndarray
    current_a: np.ndarray | None = None
    period_s: float | None = None

    def __len__(self) -> int:
        return int(self.stamps_ns.size)


class SampleClock:
    """Stamps ``start_ns + round(k * 1e9 / rate_hz)`` for the k-th sample since the start."""

    def __init__(self, rate_hz: float, start_ns: int | None = None):
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise SourceError(f"sample rate {rate_hz!r} Hz: must be a finite number > 0")
        self.rate_hz = float(rate_hz)
        self.start_ns = start_ns
        self.k = 0  # samples stamped so far

    def restart(self, start_ns: int | None = None) -> None:
        """A new acquisition: sample 0 at ``start_ns`` (None: set by the first :meth:`take`)."""
        self.start_ns = start_ns
        self.k = 0

    def take(self, n: int, start_ns: int | None = None) -> np.ndarray:
        """The stamps of the next ``n`` samples (``start_ns`` starts the clock if it is not running)."""
        if self.start_ns is None:
            self.start_ns = int(start_ns if start_ns is not None else time.time_ns())
        k = self.k + np.arange(n, dtype=np.float64)
        self.k += n
        return self.start_ns + np.round(k * (1e9 / self.rate_hz)).astype(np.int64)


def check(name: str, value, ok: bool, allowed: str):
    """``value`` if ``ok``, else a :class:`SourceError` naming the parameter, the value and what is allowed."""
    if not ok:
        raise SourceError(f"parameter {name} = {value!r}: {allowed}")
    return value


def finite(name: str, value, lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False) -> float:
    """A finite number in [lo, hi] (or (lo, hi] with ``lo_open``) as float, else :class:`SourceError`."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) \
        and (value > lo if lo_open else value >= lo) and value <= hi
    rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
    return float(check(name, value, ok, f"must be a finite number in {rng}"))


@dataclass
class Counts:
    """Counters of a source (name -> count); ``as_dict`` for the status."""

    values: dict[str, int] = field(default_factory=dict)

    def add(self, key: str, n: int = 1) -> None:
        self.values[key] = self.values.get(key, 0) + int(n)

    def __getitem__(self, key: str) -> int:
        return self.values.get(key, 0)

    def as_dict(self) -> dict[str, int]:
        return dict(self.values)


class Source:
    """The read interface of every source (see the module doc). Subclasses set ``kind``,
    ``channel`` (the name published as VoltageSamples.channel / BatteryState.location) and
    ``rate_hz`` (nominal samples per second, None when the source has no fixed rate)."""

    kind = "source"

    def __init__(self) -> None:
        self.counts = Counts()
        self.channel = self.kind
        self.rate_hz: float | None = None
        self.last_error = ""

    def open(self) -> None:
        """Open the device / bus / file (the bridge's configure); raises :class:`SourceError`."""

    def start(self) -> None:
        """Start acquiring (the bridge's activate)."""

    def read(self, timeout_s: float) -> Block | None:
        """The next block, or None when nothing came within ``timeout_s``; raises :class:`SourceError`
        for a read that failed (counted by the caller, the source stays usable)."""
        raise NotImplementedError

    def stop(self) -> None:
        """Stop acquiring (deactivate); the source stays open."""

    def close(self) -> None:
        """Release the device / bus / file (cleanup). Safe to call twice."""

    def status(self) -> dict:
        """Source details and counters for the bridge's status."""
        return {"source": self.kind, "channel": self.channel,
                "rate_hz": self.rate_hz if self.rate_hz is not None else math.nan, **self.counts.as_dict()}
