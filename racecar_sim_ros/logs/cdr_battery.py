"""sensor_msgs/BatteryState in CDR at its fixed layout, both ways, for the import and the reading back
of long logs (one message per sample: mcap_ros2's generic encoder and decoder cost ~100 us each).
The callers check each against mcap_ros2's on the first message of a file and fall back to it
when they differ. No ROS imports."""
from __future__ import annotations

import math
import struct

_LE_HEAD = b"\x00\x01\x00\x00"  # CDR little endian, no options
_NAN7_U8X4 = struct.Struct("<fffffffBBB?")
_NAN = math.nan


def _string(s: str, pos: int) -> tuple[bytes, int]:
    """A CDR string at ``pos`` (bytes after the encapsulation): the padding to 4, length, bytes, NUL."""
    raw = s.encode() + b"\x00"
    pad = (-pos) % 4
    return b"\x00" * pad + struct.pack("<I", len(raw)) + raw, pos + pad + 4 + len(raw)


def battery_cdr(ns: int, voltage: float, current: float, frame_id: str, location: str) -> bytes:
    """A BatteryState as written by the import (little-endian CDR): stamp ``ns``, voltage and current,
    the other measurements NaN / unknown, present, no cells, ``location``, no serial number."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    out = [_LE_HEAD, struct.pack("<iI", sec, nsec)]
    frame, pos = _string(frame_id, 8)
    out.append(frame)
    pad = (-pos) % 4
    out.append(b"\x00" * pad + _NAN7_U8X4.pack(voltage, _NAN, current, _NAN, _NAN, _NAN, _NAN, 0, 0, 0, True))
    pos += pad + 32
    out.append(b"\x00" * ((-pos) % 4) + b"\x00" * 8)  # cell_voltage, cell_temperature: empty
    pos += (-pos) % 4 + 8
    loc, pos = _string(location, pos)
    serial, pos = _string("", pos)
    out += [loc, serial]
    return b"".join(out)


def battery_fields(data: bytes) -> tuple[int, float, float] | None:
    """(stamp [ns], voltage, current) of a CDR-encoded BatteryState read at its fixed layout (header
    stamp, frame_id, then the float32 voltage, temperature, current); None when the bytes are too
    short for it."""
    if len(data) < 16:
        return None
    e = "<" if data[1] & 1 else ">"  # encapsulation CDR_LE / CDR_BE
    sec, nsec, n = struct.unpack_from(e + "iII", data, 4)
    pos = 4 + ((12 + n + 3) & ~3)  # after frame_id (length, bytes, NUL), aligned to 4 from the CDR origin
    if pos + 12 > len(data):
        return None
    voltage, _, current = struct.unpack_from(e + "fff", data, pos)
    return sec * 1_000_000_000 + nsec, voltage, current
