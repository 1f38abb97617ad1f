"""The team's DBC file and what its signals mean (no ROS): loading, checking the mapped message, and
judging each frame of it.

A BMS vendor's DBC is loaded as cantools' non-strict mode loads it (overlapping signals in some
other message do not refuse the file); only the mapped message is checked strictly, and a problem
there is one line naming the message. Two messages of the DBC on the mapped frame id are told apart
by the message's name (``can.message``); given as a frame id, that is refused.

A frame of the mapped message is a measurement only if the DBC says it is one
(:meth:`PackMessage.judge`): its length is the message's (a CAN FD frame of 64 bytes on an 8-byte
message's id is ``malformed``); its multiplexer value is one the DBC declares (else
``invalid_mux``) and one that carries the mapped signals (else ``other_mux``: a valid frame of
another bank, not an error); the raw values of the mapped signals are not entries of their value
tables (``value_table``: "Fault", "SNA", "Init" ...) and their physical values lie within the
signals' declared [min, max] (else ``out_of_range``).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from racecar_sim_ros.logs.sources.base import SourceError

#: the kinds a frame is counted under; their sum is the number of frames received
FRAME_KINDS = ("decoded", "malformed", "value_table", "out_of_range", "invalid_mux", "other_mux", "unknown",
               "other", "error_frames", "remote_frames")
#: kinds that mean samples of the mapped message were not measurements (the bridge's status: WARN)
BAD_KINDS = ("malformed", "value_table", "out_of_range", "invalid_mux")


@dataclass(frozen=True)
class Verdict:
    """What one frame of the mapped message is: ``kind`` (one of :data:`FRAME_KINDS`), ``detail``
    (``PackVoltage=Fault``, ``PackVoltage>max``, ``Bank`` ...; '' for ``decoded``: a bounded set, the
    key of a counter) and the physical values of the mapped signals (``decoded`` only)."""

    kind: str
    detail: str = ""
    values: tuple = ()


class PackMessage:
    """The mapped message and its signals (voltage first, then the current if mapped); ``mux_value``
    (None: any multiplexer value that carries the signals) restricts the samples to one bank."""

    def __init__(self, msg, signals: list[str], mux_value: int | None = None):
        self.msg = msg
        self.signals = [msg.get_signal_by_name(s) for s in signals]
        self.choices = [value_table(s) for s in self.signals]
        self.mux = self._mux_conditions(mux_value)

    def _mux_conditions(self, mux_value: int | None) -> dict[str, set[int]]:
        """multiplexer signal name -> the raw values under which every mapped signal is present."""
        cond: dict[str, set[int]] = {}
        for sig in self.signals:
            s = sig
            while s.multiplexer_signal:
                ids = set(s.multiplexer_ids or ())
                cond[s.multiplexer_signal] = cond.get(s.multiplexer_signal, ids) & ids
                s = self.msg.get_signal_by_name(s.multiplexer_signal)
        names = ", ".join(s.name for s in self.signals)
        for m, ids in cond.items():
            if not ids:
                raise SourceError(f"parameter can.message = {self.msg.name!r}: signals {names} are never in one "
                                  f"frame (multiplexer {m}): map signals of one multiplexer value")
        if mux_value is None:
            return cond
        direct = self.signals[0].multiplexer_signal
        if not direct:
            raise SourceError(f"parameter can.mux_value = {mux_value}: signal {self.signals[0].name} of "
                              f"{self.msg.name} is not multiplexed; allowed: -1 (none)")
        if mux_value not in cond[direct]:
            raise SourceError(f"parameter can.mux_value = {mux_value}: {names} of {self.msg.name} are sent under "
                              f"multiplexer {direct} = {', '.join(map(str, sorted(cond[direct])))} only")
        cond[direct] = {mux_value}
        return cond

    def judge(self, data: bytes) -> Verdict:
        """The verdict on one frame's data (see the module doc)."""
        if len(data) != self.msg.length:
            return Verdict("malformed", f"length={len(data)}")
        try:
            raw = self.msg.decode(data, decode_choices=False, scaling=False, allow_excess=False)
        except Exception:  # cantools DecodeError: with the right length, an undeclared multiplexer value
            if self.msg.is_multiplexed():
                return Verdict("invalid_mux", ",".join(s.name for s in self.msg.signals if s.is_multiplexer))
            return Verdict("malformed", "undecodable")
        for m, ids in self.mux.items():
            if raw.get(m) not in ids:
                return Verdict("other_mux", f"{m}={raw.get(m)}")
        values = []
        for sig, choices in zip(self.signals, self.choices):
            r = raw[sig.name]
            if r in choices:
                return Verdict("value_table", f"{sig.name}={choices[r]}")
            if sig.raw_invalid is not None and r == sig.raw_invalid:
                return Verdict("value_table", f"{sig.name}=invalid")
            v = float(sig.conversion.raw_to_scaled(r, decode_choices=False))
            tol = min(0.5 * abs(float(sig.conversion.scale)), 1e-9 * max(abs(v), 1.0))  # float rounding only
            if sig.minimum is not None and v < sig.minimum - tol:
                return Verdict("out_of_range", f"{sig.name}<min")
            if sig.maximum is not None and v > sig.maximum + tol:
                return Verdict("out_of_range", f"{sig.name}>max")
            values.append(v)
        return Verdict("decoded", values=tuple(values))


def value_table(sig) -> dict:
    """Raw value -> name of the signal's value table; a negative entry of an unsigned signal (a
    vendor's -1 = "Faulty_FFFF") is the raw value with all its bits set, as the sender sends it."""
    return {(int(k) + (1 << sig.length) if k < 0 and not sig.is_signed else k): str(v)
            for k, v in (sig.choices or {}).items()}


def load_dbc(dbc_file: str, message: str):
    """(the cantools database, the mapped message); :class:`SourceError` naming the parameter for a
    missing or unreadable file, an unknown message, a frame id two messages share, or a mapped
    message that does not pass cantools' strict checks."""
    import cantools

    p = Path(dbc_file).expanduser()
    if not p.is_file():
        raise SourceError(f"parameter can.dbc_file = {dbc_file!r}: no such file")
    try:
        db = cantools.database.load_file(str(p), database_format="dbc", strict=False)
    except Exception as e:  # cantools raises its ParseError, UnsupportedDatabaseFormatError, ...
        raise SourceError(f"parameter can.dbc_file = {dbc_file!r}: not a readable DBC file "
                          f"({type(e).__name__}: {' '.join(str(e).split())})") from None
    msg, by_name = _find_message(db, message)
    check_message(db, msg, message, by_name, p.name)
    return db, msg


def check_message(db, msg, message: str, by_name: bool, file_name: str) -> None:
    """:class:`SourceError` if the mapped ``msg`` shares its id with another message and was not
    named by name, or fails cantools' strict checks."""
    twins = [m.name for m in db.messages if m is not msg and m.frame_id == msg.frame_id
             and bool(m.is_extended_frame) == bool(msg.is_extended_frame)]
    if twins and not by_name:
        raise SourceError(f"parameter can.message = {message!r}: messages {', '.join([msg.name, *twins])} of the "
                          f"DBC share frame id 0x{msg.frame_id:X}: name the one the BMS sends")
    try:
        msg.refresh(strict=True)
    except Exception as e:  # cantools Error: overlapping signals, a signal beyond the message's length ...
        raise SourceError(f"parameter can.message = {message!r}: message {msg.name} of {file_name} is not usable: "
                          f"{' '.join(str(e).split())}") from None


def _find_message(db, want: str):
    """(the message, whether ``want`` named it by name)."""
    try:
        return db.get_message_by_name(want), True
    except KeyError:
        pass
    try:
        fid = int(want, 0)
        return next(m for m in db.messages if m.frame_id == fid), False
    except (StopIteration, ValueError):
        listing = ", ".join(f"{m.name} (0x{m.frame_id:X})" for m in db.messages) or "none"
        raise SourceError(f"parameter can.message = {want!r}: not a message of the DBC; its messages: "
                          f"{listing}") from None


def frame_summary(counts: dict) -> str:
    """The frame counters as the bridge's status message says them (kinds with no frame left out,
    except unknown and malformed)."""
    parts = [f"{int(counts.get(k, 0))} {k.replace('_', ' ')}" for k in FRAME_KINDS[1:6]
             if k == "malformed" or counts.get(k)]
    return f"{int(counts.get('unknown', 0))} unknown and " + ", ".join(parts) + " frames"
