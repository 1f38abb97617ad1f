"""Reading a measured log back from a ROS 2 MCAP (made by :func:`import_log`, a recording of the live
bridge, ...) into SI arrays for the offline analysis: :class:`MeasuredLog`, :func:`read_log_mcap`."""
from __future__ import annotations

import json
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from racecar_sim_ros.logs.cdr_battery import battery_fields
from racecar_sim_ros.logs.logimport.log_mcap import (PROGRESS_MESSAGES, TOPIC_BATTERY, TOPIC_INFO, TOPIC_SAMPLES,
                                                     TOPIC_VELOCITY, TYPE_BATTERY, TYPE_INFO, TYPE_SAMPLES,
                                                     TYPE_VELOCITY)
from racecar_sim_ros.logs.logimport.logfile import LogImportError, normalize_unit, unit_factor
from racecar_sim_ros.logs.mcap_io import McapFormatError, read_messages
from racecar_sim_ros.logs.stamps import stamp_to_ns


@dataclass
class MeasuredLog:
    """A multi-channel measured log read back from an MCAP (voltage, and current and speed where
    logged), in SI, time [s] relative to ``t0_ns`` (the first voltage sample). Voltage (``t``, ``u``)
    at full rate (from the batches when there are any), current (``t_i``, ``i`` [A], positive when
    discharging, NaN = not measured) and speed (``t_v``, ``v`` [m/s]); None where the log has none.
    The cleaned voltage series the model is driven with is
    :class:`racecar_sim_ros.measured.VoltageSeries`, made from ``t``, ``u``."""

    path: str
    t0_ns: int
    t: np.ndarray
    u: np.ndarray
    t_i: np.ndarray | None = None
    i: np.ndarray | None = None
    t_v: np.ndarray | None = None
    v: np.ndarray | None = None
    voltage_topic: str = TOPIC_BATTERY
    info: dict = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def has_current(self) -> bool:
        return self.i is not None and bool(np.any(np.isfinite(self.i)))

    @property
    def has_speed(self) -> bool:
        return self.v is not None and self.v.size > 0

    @property
    def synthetic(self) -> bool:
        return bool(self.info.get("synthetic"))


_WANT = {TOPIC_BATTERY: TYPE_BATTERY, TOPIC_SAMPLES: TYPE_SAMPLES, TOPIC_VELOCITY: TYPE_VELOCITY,
         TOPIC_INFO: TYPE_INFO}


class Collector:
    """The decoded messages of the measured topics, as packed arrays (stamps in ns): 8 bytes a value,
    however long the log."""

    def __init__(self, path):
        self.path = path
        self.bat_t, self.bat_u, self.bat_i = array("q"), array("d"), array("d")
        self.smp_t, self.smp_u = [], []
        self.vel_t, self.vel_v = array("q"), array("d")
        self.info: dict = {}
        self.counts: dict[str, int] = {}

    def add(self, topic: str, msg) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1
        if topic == TOPIC_INFO:
            try:
                self.info = json.loads(msg.data)
            except (TypeError, ValueError):
                self.info = {"text": str(msg.data)}
            return
        ns = stamp_to_ns(msg.header.stamp)
        if topic == TOPIC_BATTERY:
            self.add_battery(ns, msg.voltage, msg.current)
        elif topic == TOPIC_SAMPLES:
            self._add_samples(ns, msg)
        else:
            self.vel_t.append(ns)
            self.vel_v.append(msg.twist.linear.x)

    def add_battery(self, ns: int, voltage: float, current: float) -> None:
        self.bat_t.append(ns)
        self.bat_u.append(voltage)
        self.bat_i.append(current)

    def _check_samples(self, msg) -> float:
        """The factor of a VoltageSamples message's unit to V; its unit and period checked."""
        k = self.counts[TOPIC_SAMPLES] - 1
        unit = str(msg.unit).strip()
        try:
            f = unit_factor("voltage", normalize_unit("voltage", unit))
        except LogImportError:
            raise McapFormatError(f"{self.path}: {TOPIC_SAMPLES} message {k} has unit {unit!r}; "
                                  "expected V or mV") from None
        period = float(msg.sample_period)
        if not (period > 0) and len(msg.samples) > 1:
            raise McapFormatError(f"{self.path}: {TOPIC_SAMPLES} message {k} has sample_period "
                                  f"{period!r}; expected > 0 s")
        return f

    def _add_samples(self, ns: int, msg) -> None:
        f = self._check_samples(msg)
        x = np.asarray(msg.samples, dtype=np.float64) * f
        period = float(msg.sample_period)
        self.smp_t.append(ns + np.round(np.arange(x.size) * period * 1e9).astype(np.int64))
        self.smp_u.append(x)

    def log(self) -> MeasuredLog:
        sorted_ = False
        if self.smp_t:
            tn, u, vtopic = np.concatenate(self.smp_t), np.concatenate(self.smp_u), TOPIC_SAMPLES
        else:
            tn, u = np.frombuffer(self.bat_t, dtype=np.int64), np.array(self.bat_u, dtype=np.float64)
            vtopic = TOPIC_BATTERY
        self.bat_u = self.smp_t = self.smp_u = None
        if np.any(tn[1:] < tn[:-1]):
            order = np.argsort(tn, kind="stable")
            tn, u, sorted_ = tn[order], u[order], True
        t0 = int(tn[0])

        def rel(a):
            x = (np.asarray(a, dtype=np.int64) - t0).astype(np.float64)
            x *= 1e-9
            return x

        t = rel(tn)
        out = MeasuredLog(str(self.path), t0, t, u, voltage_topic=vtopic, info=self.info, counts=self.counts)
        if self.bat_t:
            ib = -np.frombuffer(self.bat_i, dtype=np.float64)  # BatteryState: negative when discharging
            if np.any(np.isfinite(ib)):
                same = vtopic == TOPIC_BATTERY and not sorted_
                out.t_i, out.i = (t if same else rel(np.frombuffer(self.bat_t, dtype=np.int64))), ib
        if self.vel_t:
            out.t_v, out.v = rel(np.frombuffer(self.vel_t, dtype=np.int64)), np.array(self.vel_v, dtype=np.float64)
        return out


class Decoders:
    """The CDR decoder of each type (mcap_ros2's), made once; BatteryState through
    :func:`battery_fields` on a channel where it gave the decoder's values for the first message."""

    def __init__(self, path):
        from mcap_ros2.decoder import DecoderFactory

        self.path, self._factory = path, DecoderFactory()
        self._decoders: dict[str, Any] = {}
        self._fast: dict[int, bool] = {}  # id(channel) -> battery_fields agrees with the decoder

    def decoder(self, m):
        from mcap.records import Schema

        dec = self._decoders.get(m.type_name)
        if dec is None:
            dec = self._factory.decoder_for("cdr", Schema(id=len(self._decoders) + 1, name=m.type_name,
                                                          encoding="ros2msg", data=m.schema_text.encode()))
            if dec is None:  # pragma: no cover
                raise McapFormatError(f"{self.path}: no CDR decoder for {m.type_name}")
            self._decoders[m.type_name] = dec
        return dec

    def battery(self, m) -> tuple[int, float, float] | None:
        """The battery fields by the fixed layout where it is known to hold, else None."""
        fast = self._fast.get(id(m.channel))
        if fast is None:
            msg, got = self.decoder(m)(m.data), battery_fields(m.data)
            want = (stamp_to_ns(msg.header.stamp), msg.voltage, msg.current)
            fast = self._fast[id(m.channel)] = got is not None and all(
                a == b or (a != a and b != b) for a, b in zip(got, want))
        return battery_fields(m.data) if fast else None


def read_log_mcap(path: str | Path, allow_truncated: bool = False, note=None, progress=None) -> MeasuredLog:
    """Read the measured-voltage topics of a ROS 2 MCAP (made by :func:`import_log`, a recording of the
    live bridge, ...) into arrays, streaming it (file order; sorted here if need be). A damaged file
    is a McapDamaged, or with ``allow_truncated`` read up to the damage (``note`` says where).
    Decoding: logs.mcap_io.read_messages + mcap_ros2's CDR decoder. ``progress(n)``: n more
    messages read (every PROGRESS_MESSAGES and at the end)."""
    got = Collector(path)
    seen = read_into(path, got, Decoders(path), allow_truncated, note, progress)
    if not got.bat_t and not got.smp_t:
        raise McapFormatError(f"{path}: no measured voltage: neither {TOPIC_BATTERY} ({TYPE_BATTERY}) nor "
                              f"{TOPIC_SAMPLES} ({TYPE_SAMPLES}); topics present: "
                              f"{', '.join(f'{k} ({v})' for k, v in seen.items()) or 'none'}")
    return got.log()


def read_into(path, got: Collector, decoders: Decoders, allow_truncated: bool, note, progress) -> dict[str, str]:
    """Every message of the measured topics of ``path`` given to ``got`` (file order); topic -> type seen."""
    n = 0
    seen: dict[str, str] = {}
    for m in read_messages(path, allow_truncated=allow_truncated, order="file", note=note):
        n += 1
        if progress is not None and n == PROGRESS_MESSAGES:
            progress(n)
            n = 0
        seen.setdefault(m.topic, m.type_name)
        if m.topic not in _WANT:
            continue
        if m.type_name != _WANT[m.topic]:
            raise McapFormatError(f"{path}: topic {m.topic} has type {m.type_name}; expected {_WANT[m.topic]}")
        if m.topic == TOPIC_BATTERY:
            fields = decoders.battery(m)
            if fields is not None:
                got.counts[m.topic] = got.counts.get(m.topic, 0) + 1
                got.add_battery(*fields)
                continue
        got.add(m.topic, decoders.decoder(m)(m.data))
    if progress is not None and n:
        progress(n)
    return seen
