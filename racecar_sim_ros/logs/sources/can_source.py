"""CAN source (no ROS): frames from python-can (socketcan or any interface python-can supports),
decoded with cantools and the team's DBC file.

One DBC message (``message``: its name or frame id) carries the pack voltage (``voltage_signal``)
and optionally the current (``current_signal``, positive when discharging; ``current_sign = -1``
for a BMS that reports discharge as negative). Its frames are the samples: the k-th frame since
the start is stamped ``start + k / rate``, ``start`` being the bus time stamp of the first frame
after activation and ``rate`` the message's rate (``rate_hz``, or 1000 / the DBC's cycle time
``GenMsgCycleTime`` [ms]); a frame with the message's id that is not a sample (undecodable, a
fault value, another multiplexer value) still takes its slot, so the stamps stay on the sender's
cycle (a multiplexed message: ``rate`` is that of its frames, all banks together).

Every received frame is accounted for, in exactly one counter:
``decoded`` (published); ``malformed``, ``value_table``, ``out_of_range``, ``invalid_mux`` and
``other_mux`` (the message's id, but not a measurement: see :mod:`.dbc`; never published, each
with a counter ``<kind>:<detail>`` beside it, e.g. ``value_table:PackVoltage=Fault``, except
``other_mux``, the frames of other banks); ``unknown`` (an id the DBC does not know: ignored),
``other`` (another message of the DBC: ignored), ``error_frames`` and ``remote_frames`` (no
data). ``frames`` is their sum.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from racecar_sim_ros.logs.sources import dbc
from racecar_sim_ros.logs.sources.base import Block, SampleClock, Source, SourceError, check, finite
from racecar_sim_ros.logs.sources.dbc import FRAME_KINDS, PackMessage
MAX_FRAMES_PER_READ = 1000


@dataclass
class CanConfig:
    """Bus, DBC and signals (parameter names of the bridge: ``can.<field>``)."""

    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 0  # [bit/s] 0 = as the interface is already configured (socketcan: ip link)
    dbc_file: str = ""
    message: str = ""  # DBC message name or frame id (decimal or 0x..)
    voltage_signal: str = ""
    current_signal: str = ""  # '' = no current
    rate_hz: float = 0.0  # [Hz] 0 = from the DBC's cycle time of the message
    voltage_scale: float = 1.0  # [1] voltage = scale * signal + offset (after the DBC's own scaling)
    voltage_offset_v: float = 0.0  # [V]
    current_sign: float = 1.0  # +1: the signal is positive when discharging; -1: negative
    mux_value: int = -1  # the multiplexer value of the voltage signal's frames; -1 = every one that carries it

    def __post_init__(self) -> None:
        import can

        self.interface = str(self.interface).strip()
        check("can.interface", self.interface, self.interface in can.VALID_INTERFACES,
              f"allowed (python-can {can.__version__}): {', '.join(sorted(can.VALID_INTERFACES))}")
        check("can.channel", self.channel, bool(str(self.channel).strip()), "must name the bus, e.g. can0")
        check("can.bitrate", self.bitrate, isinstance(self.bitrate, int) and 0 <= self.bitrate <= 10_000_000,
              "must be 0 (as configured) or a bit rate in bit/s, e.g. 500000")
        check("can.dbc_file", self.dbc_file, bool(str(self.dbc_file).strip()), "must name the team's DBC file")
        check("can.message", self.message, bool(str(self.message).strip()),
              "must name the DBC message with the pack voltage (name or frame id)")
        check("can.voltage_signal", self.voltage_signal, bool(str(self.voltage_signal).strip()),
              "must name the pack-voltage signal of can.message")
        finite("can.rate_hz", self.rate_hz, 0.0, 100_000.0)
        finite("voltage_scale", self.voltage_scale, 0.0, 1e6, lo_open=True)
        finite("voltage_offset_v", self.voltage_offset_v, -1e6, 1e6)
        check("can.mux_value", self.mux_value, isinstance(self.mux_value, int) and not isinstance(self.mux_value, bool)
              and self.mux_value >= -1, "must be -1 (every multiplexer value) or a multiplexer value >= 0")
        check("current_sign", self.current_sign, self.current_sign in (1, -1, 1.0, -1.0),
              "allowed +1 (discharge positive) or -1 (discharge negative)")


def load_dbc(cfg: CanConfig):
    """(the cantools database, the mapped message as a :class:`PackMessage`, its rate [Hz]);
    :class:`SourceError` naming the parameter for a missing file, message or signal."""
    db, msg = dbc.load_dbc(cfg.dbc_file, str(cfg.message).strip())
    names = [s.name for s in msg.signals]
    for param, sig in (("can.voltage_signal", cfg.voltage_signal), ("can.current_signal", cfg.current_signal)):
        if sig and sig not in names:
            raise SourceError(f"parameter {param} = {sig!r}: message {msg.name} has no such signal; its signals: "
                              f"{', '.join(names)}")
    pack = PackMessage(msg, [cfg.voltage_signal] + ([cfg.current_signal] if cfg.current_signal else []),
                       None if cfg.mux_value < 0 else cfg.mux_value)
    rate = cfg.rate_hz
    if rate == 0:
        if not msg.cycle_time:
            raise SourceError(f"parameter can.rate_hz = 0: message {msg.name} has no cycle time in the DBC "
                              "(GenMsgCycleTime); give its rate in Hz")
        rate = 1000.0 / msg.cycle_time
    return db, pack, float(rate)


class CanSource(Source):
    """The pack voltage (and current) of one DBC message on a python-can bus."""

    kind = "can"

    def __init__(self, cfg: CanConfig):
        super().__init__()
        self.cfg = cfg
        self.channel = f"{cfg.interface}:{cfg.channel}"
        self.bus = None
        self.db = self.msg = self.pack = None
        self.clock: SampleClock | None = None
        self._running = False
        self.clock_offset_s = math.nan  # receipt time - stamp of the last frame (the sender's drift)
        for k in FRAME_KINDS:
            self.counts.add(k, 0)

    def open(self) -> None:
        import can

        self.db, self.pack, self.rate_hz = load_dbc(self.cfg)
        self.msg = self.pack.msg
        self.clock = SampleClock(self.rate_hz)
        kw = {"bitrate": self.cfg.bitrate} if self.cfg.bitrate else {}
        try:
            self.bus = can.Bus(interface=self.cfg.interface, channel=self.cfg.channel, **kw)
        except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as e:
            raise SourceError(f"can: cannot open bus can.interface = {self.cfg.interface!r}, can.channel = "
                              f"{self.cfg.channel!r} ({type(e).__name__}: {' '.join(str(e).split())})") from None

    def start(self) -> None:
        # frames that waited in the bus's queue while the bridge was inactive are not samples of this run
        while self.bus.recv(timeout=0) is not None:
            self.counts.add("discarded_inactive")
        self.clock.restart()
        self._running = True

    def read(self, timeout_s: float) -> Block | None:
        if not self._running:
            return None
        import can

        stamps, u, i = [], [], []
        try:
            frame = self.bus.recv(timeout=timeout_s)
            n = 0
            while frame is not None:
                self._frame(frame, stamps, u, i)
                n += 1
                frame = self.bus.recv(timeout=0) if n < MAX_FRAMES_PER_READ else None
        except can.CanError as e:
            self.counts.add("bus_errors")
            raise SourceError(f"can {self.channel}: receive failed ({type(e).__name__}: {e})") from None
        if not u:
            return None
        return Block(np.array(stamps, dtype=np.int64), np.array(u, dtype=np.float64),
                     np.array(i, dtype=np.float64) if self.cfg.current_signal else None, 1.0 / self.rate_hz)

    def _frame(self, frame, stamps: list, u: list, i: list) -> None:
        """Account for one frame; a decoded voltage frame appends its sample."""
        c = self.counts
        c.add("frames")
        if frame.is_error_frame:
            c.add("error_frames")
            return
        if frame.is_remote_frame:
            c.add("remote_frames")
            return
        fid = frame.arbitration_id
        if fid != self.msg.frame_id or bool(frame.is_extended_id) != bool(self.msg.is_extended_frame):
            try:
                m = self.db.get_message_by_frame_id(fid)
                known = bool(m.is_extended_frame) == bool(frame.is_extended_id)
            except KeyError:
                known = False
            c.add("other" if known else "unknown")
            return
        stamp = int(self.clock.take(1, start_ns=int(round(frame.timestamp * 1e9)))[0])  # the frame's slot
        verdict = self.pack.judge(bytes(frame.data))
        c.add(verdict.kind)
        if verdict.kind != "decoded":
            if verdict.kind != "other_mux":
                c.add(f"{verdict.kind}:{verdict.detail}")
            return
        uv = verdict.values[0] * self.cfg.voltage_scale + self.cfg.voltage_offset_v
        iv = verdict.values[1] * self.cfg.current_sign if self.cfg.current_signal else 0.0
        self.clock_offset_s = (frame.timestamp * 1e9 - stamp) * 1e-9
        stamps.append(stamp)
        u.append(uv)
        i.append(iv)

    def stop(self) -> None:
        self._running = False

    def close(self) -> None:
        self._running = False
        if self.bus is not None:
            bus, self.bus = self.bus, None
            bus.shutdown()

    def status(self) -> dict:
        d = super().status()
        d.update(message=self.msg.name if self.msg is not None else "", dbc_file=self.cfg.dbc_file,
                 voltage_signal=self.cfg.voltage_signal, current_signal=self.cfg.current_signal,
                 clock_offset_s=self.clock_offset_s)
        return d
