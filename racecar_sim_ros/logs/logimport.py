"""Bring your own data: a team's logger file (CSV or NI TDMS) -> a ROS 2 MCAP the replay understands.

No ROS imports: messages are CDR-encoded from their ros2msg schemas by ``mcap_ros2``'s writer
(``register_msgdef`` + ``write_message`` with plain dicts); the schema texts are the installed
.msg files (:func:`racecar_sim_ros.logs.mcap_io.ros2_schema_text`, found via AMENT_PREFIX_PATH).

Input
-----
* CSV: one header row (or none: then the columns are ``1, 2, ...`` and the default mapping is the
  order ``time, voltage[, current, speed]``); ``#`` lines are comments; delimiter ``,``, ``;`` or
  tab (detected); ``decimal=","`` for decimal commas. Empty cells and ``nan`` are NaN.
* TDMS (npTDMS): a group, a voltage channel and optional current / speed / time channels. Without
  a time channel the time comes from the voltage channel's waveform properties
  (``wf_increment`` [s], ``wf_start_offset`` [s], ``wf_start_time`` = absolute start).

:class:`LogMapping` says which column/channel holds what and in which unit. Units (SI inside,
conversions here at the edge): time ``s, ms, us, ns`` or ``datetime`` (ISO 8601 strings in a CSV,
datetime64 channels in TDMS); voltage ``V, mV``; current ``A, mA``; speed ``m/s, km/h, mph``.
A unit in the header (``voltage [mV]``, ``U (mV)``, ``u_mV``) or a TDMS ``unit_string`` property
is used when no unit is given; a given unit that contradicts it is an error. The voltage is
``voltage_scale * reading + voltage_offset_v`` (a 1:10 divider in front of an NI 9239: scale 10).
Current is read as positive when discharging (the usual logger convention; ``current_sign=-1``
for loggers that log discharge as negative).

Validation
----------
The voltage series goes through :func:`racecar_sim_ros.measured.series.validate_series` (the rules
the rest of the project uses: NaN/Inf, range ``[u_min_v, u_max_v]``, time order, duplicate
timestamps, gaps). ``bad_samples`` decides what happens with what it finds:

* ``"error"`` (default): any problem is a :class:`LogImportError` naming the column or channel,
  the index and value, and what is allowed;
* ``"drop"`` (``--repair``): the validator's counted repair; dropped rows are dropped from every
  topic, gaps stay gaps (the replay and the simulation interpolate across them);
* ``"keep"`` (``--keep-bad``): NaN and out-of-range voltage samples are written as they are and
  counted, so that a replay exercises the filter node's own rejection exactly as a live bridge
  would. Time must still be strictly increasing.

NaN cells in a current or speed column are counted; the current becomes NaN in that message (the
BatteryState convention for "not measured"), a speed sample is left out. With ``"error"`` they
are errors too.

Output topics (names fixed: the filter node subscribes to them)
----------------------------------------------------------------
* ``/racecar/battery`` ``sensor_msgs/msg/BatteryState``: header.stamp = sample time, voltage [V],
  current [A] *negative when discharging* (BatteryState convention; NaN when not logged),
  present = True, other fields NaN / unknown, location = the voltage column/channel name. One
  message per sample when the sample rate is at most ``high_rate_hz`` (default 2 kHz).
* above that rate: ``/racecar/battery_samples`` ``racecar_sim_interfaces/msg/VoltageSamples``
  batches (header.stamp = time of samples[0], sequence +1 per batch, channel, sample_period [s],
  unit "V", float32 samples; ``batch_s`` of samples, default 0.1 s; a batch never spans a gap or a
  dropped sample). If a current is logged, ``/racecar/battery`` then carries one BatteryState per
  batch with the batch means of voltage and current, stamped at the batch centre (a summary for
  plotting; the full-rate voltage is on ``/racecar/battery_samples``).
* ``/racecar/measured/velocity`` ``geometry_msgs/msg/TwistStamped`` when a speed is logged:
  twist.linear.x = v [m/s]; block means of the samples at most ``speed_rate_hz`` (default 100 Hz,
  None = every sample), stamped at the mean time of the block.
* ``/racecar/log_info`` ``std_msgs/msg/String``: one JSON message (source, mapping, counts, and
  whatever ``info`` the caller adds, e.g. ``synthetic: true``); the same as an MCAP metadata
  record named ``racecar_sim_log_info``.

Every message's MCAP log time (and publish time) is its header stamp in ns. Relative logger time
``t`` [s] becomes the stamp ``start_time + t`` (default start 0: simulated time from 0).

:func:`read_log_mcap` reads such a file back into arrays (time relative to the first voltage
sample, SI units, current positive when discharging) for the offline analysis.
"""
from __future__ import annotations

import csv
import io
import json
import logging
import math
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from racecar_sim_ros.measured.series import RepairReport, VoltageSeriesError, validate_series
from racecar_sim_ros.model.errors import RacecarError

TOPIC_BATTERY = "/racecar/battery"
TOPIC_SAMPLES = "/racecar/battery_samples"
TOPIC_VELOCITY = "/racecar/measured/velocity"
TOPIC_INFO = "/racecar/log_info"
TYPE_BATTERY = "sensor_msgs/msg/BatteryState"
TYPE_SAMPLES = "racecar_sim_interfaces/msg/VoltageSamples"
TYPE_VELOCITY = "geometry_msgs/msg/TwistStamped"
TYPE_INFO = "std_msgs/msg/String"
METADATA_NAME = "racecar_sim_log_info"
FORMATS = ("csv", "tdms")
BAD_SAMPLES = ("error", "drop", "keep")
ROLES = ("time", "voltage", "current", "speed")

# unit -> factor to SI, per quantity; keys are lower case (matching is case-insensitive except m/M)
UNITS: dict[str, dict[str, float | None]] = {
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9, "datetime": None},
    "voltage": {"V": 1.0, "mV": 1e-3},
    "current": {"A": 1.0, "mA": 1e-3},
    "speed": {"m/s": 1.0, "km/h": 1 / 3.6, "mph": 0.44704},
}
_UNIT_ALIASES = {
    "time": {"sec": "s", "secs": "s", "second": "s", "seconds": "s", "msec": "ms", "µs": "us", "μs": "us",
             "usec": "us", "iso": "datetime", "iso8601": "datetime", "timestamp": "datetime",
             "datetime64": "datetime"},
    "voltage": {"v": "V", "volt": "V", "volts": "V", "mv": "mV", "millivolt": "mV"},
    "current": {"a": "A", "amp": "A", "amps": "A", "ma": "mA"},
    "speed": {"mps": "m/s", "m/sec": "m/s", "m s-1": "m/s", "kmh": "km/h", "kph": "km/h", "km/hr": "km/h",
              "kmph": "km/h", "mi/h": "mph"},
}
# column / channel names recognised without a mapping (lower case, unit part removed)
_CANDIDATES = {
    "time": {"t", "time", "timestamp", "zeit", "time_stamp"},
    "voltage": {"u", "voltage", "u_batt", "v_batt", "ubatt", "vbatt", "vbat", "battery_voltage", "pack_voltage",
                "u_bat", "voltage_batt"},
    "current": {"i", "current", "i_batt", "ibatt", "ibat", "battery_current", "pack_current", "i_bat"},
    "speed": {"speed", "velocity", "wheel_speed", "vehicle_speed", "v_car", "wheelspeed"},
}


class LogImportError(RacecarError):
    """A logger file cannot be imported (names the file, the column or channel, the value and what is expected)."""


# ---------------------------------------------------------------------------------------------- mapping

@dataclass
class LogMapping:
    """Which column (CSV) or channel (TDMS) holds what, and in which unit.

    Names may be given with or without their unit part (``ai0`` matches ``ai0 [V]``) or, for a
    CSV, as a 1-based column number. None = recognised by name (see ``_CANDIDATES``); in a TDMS
    file a missing time channel means the waveform properties of the voltage channel.
    Units None = from the header / ``unit_string``, else SI (s, V, A, m/s).
    """

    time: str | None = None
    voltage: str | None = None
    current: str | None = None
    speed: str | None = None
    time_unit: str | None = None
    voltage_unit: str | None = None
    current_unit: str | None = None
    speed_unit: str | None = None
    voltage_scale: float = 1.0  # U = voltage_scale * reading + voltage_offset_v (divider ratio)
    voltage_offset_v: float = 0.0
    current_sign: float = 1.0  # +1: the logger logs discharge as positive; -1: as negative
    tdms_group: str | None = None
    delimiter: str | None = None  # CSV: None = detect (',', ';', tab)
    decimal: str = "."  # CSV: '.' or ','

    def __post_init__(self) -> None:
        if not (isinstance(self.voltage_scale, (int, float)) and math.isfinite(self.voltage_scale)
                and self.voltage_scale > 0):
            raise LogImportError(f"voltage_scale = {self.voltage_scale!r}: must be a finite number > 0 "
                                 "(divider ratio, e.g. 10 for 1:10)")
        if not (isinstance(self.voltage_offset_v, (int, float)) and math.isfinite(self.voltage_offset_v)):
            raise LogImportError(f"voltage_offset_v = {self.voltage_offset_v!r}: must be a finite number (V)")
        if self.current_sign not in (1, -1, 1.0, -1.0):
            raise LogImportError(f"current_sign = {self.current_sign!r}: allowed +1 (discharge logged positive) "
                                 "or -1 (discharge logged negative)")
        if self.decimal not in (".", ","):
            raise LogImportError(f"decimal = {self.decimal!r}: allowed '.' or ','")
        if self.delimiter is not None and (len(self.delimiter) != 1 or self.delimiter == self.decimal):
            raise LogImportError(f"delimiter = {self.delimiter!r}: must be one character other than the decimal "
                                 f"separator {self.decimal!r}")
        for q in ROLES:
            u = getattr(self, f"{q}_unit")
            if u is not None:
                setattr(self, f"{q}_unit", normalize_unit(q, u, f"{q}_unit"))


def normalize_unit(quantity: str, unit: str, where: str = "unit") -> str:
    """The canonical spelling of ``unit`` for ``quantity`` (time, voltage, current, speed), or an error.

    Case does not matter except that ``M`` (mega) is not ``m`` (milli): ``MV`` is refused."""
    allowed = UNITS[quantity]
    u = str(unit).strip()
    if u in allowed:
        return u
    if not (u[:1] == "M" and quantity in ("voltage", "current")):
        low = u.lower()
        for k in allowed:
            if k.lower() == low:
                return k
        if low in _UNIT_ALIASES[quantity]:
            return _UNIT_ALIASES[quantity][low]
    raise LogImportError(f"{where}: unknown {quantity} unit {unit!r}; allowed: {', '.join(allowed)}")


_UNIT_RE = re.compile(r"^(.*?)\s*[\[(]\s*([^\])]*)\s*[\])]\s*$")


def split_name_unit(name: str) -> tuple[str, str | None]:
    """``'voltage [mV]'`` / ``'voltage (mV)'`` -> (``'voltage'``, ``'mV'``); no unit part -> (name, None)."""
    m = _UNIT_RE.match(name.strip())
    if m and m.group(1):
        return m.group(1).strip(), m.group(2).strip() or None
    return name.strip(), None


def _base_key(name: str) -> str:
    return re.sub(r"[^0-9a-z]+", "_", name.lower()).strip("_")


def _declared_unit(quantity: str, name: str) -> tuple[str | None, str | None]:
    """(unit, raw text) a column name declares: a bracket part (``ai0 [V]``, ``U (mV)``) or a ``_unit``
    suffix of a recognised name (``time_ms``, ``speed_kmh``). The unit is None when the text is not
    one of ``quantity``'s units (a suffix that is no unit at all gives (None, None))."""
    base, unit = split_name_unit(name)
    if unit is not None:
        try:
            return normalize_unit(quantity, unit), unit
        except LogImportError:
            return None, unit
    m = re.match(r"^(.*?)_([A-Za-z/]+)$", base.strip())
    if m:
        try:
            return normalize_unit(quantity, m.group(2)), m.group(2)
        except LogImportError:
            pass
    return None, None


def _role_of_name(name: str) -> str | None:
    """The quantity a column/channel name suggests (without a mapping), or None."""
    base, unit = split_name_unit(name)
    key = _base_key(base)
    for q in ROLES:
        if key in _CANDIDATES[q]:
            return q
    m = re.match(r"^(.*?)_([A-Za-z/]+)$", base.strip())  # 'time_ms', 'u_mV', 'speed_kmh', 'v_kmh'
    if m:
        prefix = _base_key(m.group(1))
        for q in ROLES:
            if prefix in _CANDIDATES[q] or (prefix == "v" and q in ("voltage", "speed")):
                try:
                    normalize_unit(q, m.group(2))
                    return q
                except LogImportError:
                    continue
    if key == "v" and unit is not None:  # bare 'v' is a voltage or a speed depending on its unit
        for q in ("voltage", "speed"):
            try:
                normalize_unit(q, unit)
                return q
            except LogImportError:
                pass
    return None


def _resolve_names(names: list[str], mapping: LogMapping, what: str, where: str,
                   required: tuple[str, ...] = ("time", "voltage"), positional: bool = False) -> dict[str, int]:
    """Role -> index into ``names`` (a column list or a channel list)."""
    out: dict[str, int] = {}
    listing = ", ".join(repr(n) for n in names) or "none"
    for role in ROLES:
        want = getattr(mapping, role)
        if want is not None:
            want = str(want).strip()
            idx = _match_name(names, want, allow_number=(what == "column"))
            if idx is None:
                raise LogImportError(f"{where}: {role} {what} {want!r} not found; {what}s found: {listing}")
            out[role] = idx
    if positional:  # headerless CSV: time, voltage[, current, speed] in this order
        for k, role in enumerate(ROLES):
            if role not in out and k < len(names) and k not in out.values():
                out[role] = k
    else:
        for role in ROLES:
            if role in out:
                continue
            hits = [k for k, n in enumerate(names) if k not in out.values() and _role_of_name(n) == role]
            if len(hits) > 1:
                raise LogImportError(f"{where}: {what}s {', '.join(repr(names[k]) for k in hits)} could each be "
                                     f"the {role}; name one: LogMapping.{role} / --{role}-column / "
                                     f"--tdms-{role}-channel")
            if hits:
                out[role] = hits[0]
    for role in required:
        if role not in out:
            hint = "/".join(sorted(_CANDIDATES[role])[:6])
            raise LogImportError(f"{where}: no {role} {what}: {what}s found: {listing}; expected one named like "
                                 f"{hint} (with an optional unit, e.g. '{role} [{next(iter(UNITS[role]))}]'), or "
                                 f"name it: LogMapping.{role} / --{role}-column / --tdms-{role}-channel")
    return out


def _match_name(names: list[str], want: str, allow_number: bool) -> int | None:
    for k, n in enumerate(names):
        if n.strip() == want:
            return k
    for k, n in enumerate(names):
        if n.strip().lower() == want.lower():
            return k
    base_hits = [k for k, n in enumerate(names) if split_name_unit(n)[0].lower() == want.lower()]
    if len(base_hits) == 1:
        return base_hits[0]
    if allow_number and re.fullmatch(r"\d+", want):
        k = int(want) - 1
        if 0 <= k < len(names):
            return k
    return None


def _unit_for(quantity: str, given: str | None, declared: str | None, name: str, where: str) -> str:
    """The unit to use: the given one (checked against the declared one) or the declared one or SI."""
    if declared is not None and given is not None and declared != given:
        raise LogImportError(f"{where}: {quantity} {name!r} declares unit {declared!r} but {given!r} was given; "
                             f"drop the {quantity} unit (--{quantity}-unit) or fix the header")
    if given is not None:
        return given
    if declared is not None:
        return declared
    return next(iter(UNITS[quantity]))


# ---------------------------------------------------------------------------------------------- reading

@dataclass
class LoggerData:
    """What a logger file holds, in SI: time ``t`` [s] relative to ``t0_ns``, voltage [V], current [A,
    positive when discharging] and speed [m/s] (None when not logged). ``rows[k]`` is the file line
    (CSV, 1-based) or the sample index (TDMS) of sample k, for error messages."""

    source: str
    fmt: str
    t: np.ndarray
    u: np.ndarray
    i: np.ndarray | None = None
    v: np.ndarray | None = None
    t0_ns: int = 0
    absolute_time: bool = False
    columns: dict[str, dict] = field(default_factory=dict)  # role -> {name, unit, ...}
    rows: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def row_kind(self) -> str:
        return "line" if self.fmt == "csv" else "sample"

    def where(self, k: int) -> str:
        if self.rows is None:
            return f"sample {k}"
        return f"{self.row_kind} {int(self.rows[k])}"

    def name(self, role: str) -> str:
        c = self.columns.get(role)
        what = "column" if self.fmt == "csv" else "channel"
        if c is None:
            return f"{role} (waveform properties)" if role == "time" else role
        return f"{role} {what} {c['name']!r}"


def detect_format(path: str | Path, fmt: str | None = None) -> str:
    p = Path(path)
    if fmt is not None:
        f = str(fmt).lower().lstrip(".")
        if f not in FORMATS:
            raise LogImportError(f"format {fmt!r} unknown; allowed: {', '.join(FORMATS)}")
        return f
    ext = p.suffix.lower().lstrip(".")
    if ext in ("csv", "txt", "tsv"):
        return "csv"
    if ext in ("tdms",):
        return "tdms"
    raise LogImportError(f"{p}: cannot tell the format from the extension {p.suffix!r}; pass format csv or tdms")


def read_logger_file(path: str | Path, fmt: str | None = None, mapping: LogMapping | None = None,
                     start_time: float | str | None = None, repair: bool = False) -> LoggerData:
    """Read a CSV or TDMS logger file into SI arrays (no validation of the samples yet).

    ``start_time``: absolute time (epoch s or ISO 8601) of t = 0 of a log with relative time.
    ``repair``: accept a TDMS file whose last segment is incomplete (reading what is there, noted).
    """
    p = Path(path)
    if not p.is_file():
        raise LogImportError(f"{p}: no such file")
    mapping = mapping or LogMapping()
    f = detect_format(p, fmt)
    data = _read_csv(p, mapping) if f == "csv" else _read_tdms(p, mapping, repair)
    if start_time is not None:
        if data.absolute_time:
            raise LogImportError(f"{p}: start_time {start_time!r} given, but the time ({data.name('time')}) is "
                                 "already absolute")
        data.t0_ns = parse_start_time(start_time)
        data.absolute_time = True
    return data


def parse_start_time(value: float | str) -> int:
    """Epoch seconds (number) or an ISO 8601 date-time (UTC) -> ns since the epoch."""
    if isinstance(value, (int, float, np.floating, np.integer)):
        v = float(value)
        if not math.isfinite(v):
            raise LogImportError(f"start_time = {value!r}: must be finite (s since 1970-01-01 UTC)")
        return int(round(v * 1e9))
    s = str(value).strip()
    try:
        return int(round(float(s) * 1e9))
    except ValueError:
        pass
    try:
        return int(np.datetime64(s.rstrip("Zz"), "ns").astype(np.int64))
    except ValueError:
        raise LogImportError(f"start_time = {value!r}: expected seconds since 1970-01-01 UTC or an ISO 8601 "
                             "date-time like 2025-06-14T10:00:00") from None


def _read_text(p: Path) -> str:
    raw = p.read_bytes()
    if b"\x00" in raw[:4096]:
        raise LogImportError(f"{p}: binary data (NUL bytes), not a CSV text file; a TDMS file needs format tdms")
    for enc in ("utf-8-sig", "cp1252", "latin-1"):
        try:
            return raw.decode(enc)
        except UnicodeDecodeError:
            continue
    raise LogImportError(f"{p}: not a text file")  # pragma: no cover (latin-1 decodes everything)


def _is_number(cell: str, decimal: str) -> bool:
    c = cell.strip()
    if decimal == ",":
        c = c.replace(",", ".")
    try:
        float(c)
        return True
    except ValueError:
        return False


def _read_csv(p: Path, m: LogMapping) -> LoggerData:
    text = _read_text(p)
    lines = [(k + 1, ln) for k, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise LogImportError(f"{p}: no data (empty, or only comment lines)")
    first = lines[0][1]
    delim = m.delimiter
    if delim is None:
        counts = {d: first.count(d) for d in ((";", "\t") if m.decimal == "," else (",", ";", "\t"))}
        delim = max(counts, key=counts.get)
        if counts[delim] == 0:
            delim = ";" if m.decimal == "," else ","
    rows = list(csv.reader(io.StringIO("\n".join(ln for _, ln in lines)), delimiter=delim, skipinitialspace=True))
    line_no = np.array([k for k, _ in lines], dtype=np.int64)
    head = [c.strip() for c in rows[0]]
    header = not all(_is_number(c, m.decimal) or c == "" for c in head)
    if header and all(_looks_like_datetime(c) or _is_number(c, m.decimal) for c in head if c):
        header = False  # first row is data with a datetime time column
    if header:
        names = head
        body, body_lines = rows[1:], line_no[1:]
    else:
        names = [str(k + 1) for k in range(len(head))]
        body, body_lines = rows, line_no
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise LogImportError(f"{p}: repeated column name(s) {dup} in the header (line {line_no[0]}); "
                             f"columns found: {names}")
    where = f"{p}"
    idx = _resolve_names(names, m, "column", where, positional=not header)
    if not body:
        raise LogImportError(f"{p}: header only, no data rows (columns found: {names})")
    need = max(idx.values()) + 1
    for r, ln in zip(body, body_lines):
        if len(r) < need:
            missing = [f"{role} {names[k]!r}" for role, k in idx.items() if k >= len(r)]
            raise LogImportError(f"{p} line {ln}: {len(r)} cell(s), but the {', '.join(missing)} column(s) need "
                                 f"at least {need} (columns found: {names})")
    cols: dict[str, dict] = {}
    arrays: dict[str, np.ndarray] = {}
    t0_ns, absolute = 0, False
    for role, k in idx.items():
        name = names[k]
        declared, raw_unit = _declared_unit(role, name) if header else (None, None)
        given = getattr(m, f"{role}_unit")
        if raw_unit is not None and declared is None and given is None:
            raise LogImportError(f"{p}: {role} column {name!r} declares unit {raw_unit!r}, which is not a {role} unit; "
                                 f"allowed: {', '.join(UNITS[role])} (pass the {role} unit, and for raw readings a "
                                 "scale)")
        unit = _unit_for(role, given, declared, name, f"{p}")
        cells = [r[k].strip() for r in body]
        if role == "time" and unit == "datetime":
            ns = _parse_datetimes(cells, body_lines, p, name)
            t0_ns, absolute = int(ns[0]), True
            arrays[role] = (ns - ns[0]).astype(np.float64) * 1e-9
        else:
            x = _parse_numbers(cells, body_lines, p, name, role, unit, m.decimal)
            arrays[role] = x * UNITS[role][unit]
        cols[role] = {"name": name, "unit": unit, "index": k + 1}
    u = arrays["voltage"] * m.voltage_scale + m.voltage_offset_v
    cols["voltage"].update(scale=m.voltage_scale, offset_v=m.voltage_offset_v)
    i = arrays.get("current")
    if i is not None:
        i = i * m.current_sign
        cols["current"]["sign"] = m.current_sign
    return LoggerData(str(p), "csv", arrays["time"], u, i, arrays.get("speed"), t0_ns, absolute, cols, body_lines)


def _looks_like_datetime(c: str) -> bool:
    return bool(re.match(r"^\d{4}-\d{2}-\d{2}[T ]\d{2}:\d{2}", c.strip()))


def _parse_numbers(cells: list[str], lines: np.ndarray, p: Path, name: str, role: str, unit: str,
                   decimal: str) -> np.ndarray:
    if decimal == ",":
        cells = [c.replace(",", ".") for c in cells]
    cells = [c if c else "nan" for c in cells]
    try:
        return np.array(cells, dtype=np.float64)
    except ValueError:
        pass
    for k, c in enumerate(cells):
        try:
            float(c)
        except ValueError:
            hint = ""
            if "," in c and decimal == ".":
                hint = "; for decimal commas pass decimal ','"
            elif _looks_like_datetime(c) and role == "time":
                hint = "; for date-times pass time unit 'datetime'"
            raise LogImportError(f"{p} line {lines[k]}: {role} column {name!r} = {c!r} is not a number; "
                                 f"expected a number in {unit}{hint}") from None
    raise AssertionError("unreachable")  # pragma: no cover


def _parse_datetimes(cells: list[str], lines: np.ndarray, p: Path, name: str) -> np.ndarray:
    import warnings

    out = np.empty(len(cells), dtype=np.int64)
    for k, c in enumerate(cells):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # numpy's "no explicit representation of timezones"
                out[k] = np.datetime64(c.rstrip("Zz"), "ns").astype(np.int64)
        except ValueError:
            raise LogImportError(f"{p} line {lines[k]}: time column {name!r} = {c!r} is not an ISO 8601 date-time; "
                                 "expected e.g. 2025-06-14T10:00:00.125 (or pass a numeric time unit s/ms/us)") from None
    return out


class _CaptureWarnings(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def _read_tdms(p: Path, m: LogMapping, repair: bool) -> LoggerData:
    try:
        from nptdms import TdmsFile
    except ImportError as e:  # pragma: no cover (pinned in requirements.txt)
        raise LogImportError(f"{p}: reading TDMS needs npTDMS (pip install nptdms): {e}") from None
    cap = _CaptureWarnings()
    lg = logging.getLogger("nptdms")
    lg.addHandler(cap)
    try:
        f = TdmsFile.read(str(p))
    except Exception as e:  # npTDMS raises ValueError/KeyError/struct.error/... for damaged files
        raise LogImportError(f"{p}: not a readable TDMS file ({type(e).__name__}: {e}); expected an NI TDMS "
                             "file (segments starting with 'TDSm')") from None
    finally:
        lg.removeHandler(cap)
    notes = []
    if cap.messages:
        msg = "; ".join(dict.fromkeys(cap.messages))
        if not repair:
            raise LogImportError(f"{p}: the TDMS file is incomplete or damaged ({msg}); the logger may have been "
                                 "stopped while writing. Pass repair to import the readable part (reported)")
        notes.append(f"TDMS file incomplete, readable part imported: {msg}")
    groups = f.groups()
    gnames = [g.name for g in groups]
    if not groups:
        raise LogImportError(f"{p}: the TDMS file has no groups (empty or truncated file); expected a group with "
                             "a voltage channel")
    if m.tdms_group is not None:
        if m.tdms_group not in gnames:
            raise LogImportError(f"{p}: TDMS group {m.tdms_group!r} not found; groups present: "
                                 f"{', '.join(repr(g) for g in gnames)}")
        group = f[m.tdms_group]
    elif len(groups) == 1:
        group = groups[0]
    else:
        fits = []
        for g in groups:
            ch = [c.name for c in g.channels()]
            try:
                _resolve_names(ch, m, "channel", "", required=("voltage",))
                fits.append(g)
            except LogImportError:
                pass
        if len(fits) != 1:
            raise LogImportError(f"{p}: {len(groups)} TDMS groups ({', '.join(repr(g) for g in gnames)}) and "
                                 f"{'none' if not fits else 'more than one'} has a matching voltage channel; "
                                 "name the group: LogMapping.tdms_group / --tdms-group")
        group = fits[0]
    channels = group.channels()
    cnames = [c.name for c in channels]
    where = f"{p}: TDMS group {group.name!r}"
    if not channels:
        raise LogImportError(f"{where} has no channels; expected a voltage channel")
    idx = _resolve_names(cnames, m, "channel", where, required=())
    if "voltage" not in idx:
        rest = [k for k in range(len(cnames)) if k not in idx.values()]
        if len(rest) == 1 and m.voltage is None:
            idx["voltage"] = rest[0]  # the only channel left
        else:
            _resolve_names(cnames, m, "channel", where, required=("voltage",))  # raises, listing the channels
    idx = {role: idx[role] for role in ROLES if role in idx}
    vch = channels[idx["voltage"]]
    n = len(vch)
    cols: dict[str, dict] = {}
    arrays: dict[str, np.ndarray] = {}
    lengths = {role: len(channels[k]) for role, k in idx.items()}
    if len(set(lengths.values())) > 1:
        desc = ", ".join(f"{role} {channels[k].name!r}: {lengths[role]}" for role, k in idx.items())
        if not repair or max(lengths.values()) - min(lengths.values()) > max(2, 0.01 * max(lengths.values())):
            raise LogImportError(f"{where}: the channels have different lengths ({desc}); expected one sample per "
                                 "channel at a common rate (channels at different rates are not supported: export "
                                 "them at one rate)" + ("" if repair else "; a truncated last segment can be cut "
                                                        "with repair"))
        n = min(lengths.values())
        notes.append(f"channels of different lengths ({desc}) cut to {n} samples")
    if n == 0:
        raise LogImportError(f"{where}: voltage channel {vch.name!r} has no samples")
    t0_ns, absolute = 0, False
    for role, k in idx.items():
        ch = channels[k]
        data = ch[:n] if len(ch) != n else ch.data
        data = np.asarray(data)
        declared = None
        us = ch.properties.get("unit_string")
        if us:
            try:
                declared = normalize_unit(role, us)
            except LogImportError:
                if getattr(m, f"{role}_unit") is None and not (role == "time" and np.issubdtype(data.dtype, np.datetime64)):
                    raise LogImportError(f"{where}: {role} channel {ch.name!r} has unit_string {us!r}, not a "
                                         f"{role} unit ({', '.join(UNITS[role])}); pass the {role} unit") from None
        if role == "time" and np.issubdtype(data.dtype, np.datetime64):
            given = m.time_unit
            if given not in (None, "datetime"):
                raise LogImportError(f"{where}: time channel {ch.name!r} holds date-times, but time unit {given!r} "
                                     "was given; expected time unit datetime (or none)")
            ns = data.astype("datetime64[ns]").astype(np.int64)
            if np.any(data != data):  # NaT
                kk = int(np.flatnonzero(data != data)[0])
                raise LogImportError(f"{where}: time channel {ch.name!r} sample {kk} is NaT; expected a date-time")
            t0_ns, absolute = int(ns[0]), True
            arrays[role] = (ns - ns[0]).astype(np.float64) * 1e-9
            cols[role] = {"name": ch.name, "unit": "datetime"}
            continue
        if not (np.issubdtype(data.dtype, np.number) or data.dtype == bool):
            raise LogImportError(f"{where}: {role} channel {ch.name!r} holds {data.dtype} data; expected numbers")
        unit = _unit_for(role, getattr(m, f"{role}_unit"), declared, ch.name, where)
        if unit == "datetime":
            raise LogImportError(f"{where}: time channel {ch.name!r} holds numbers, not date-times; pass a numeric "
                                 "time unit (s, ms, us, ns)")
        arrays[role] = np.asarray(data, dtype=np.float64) * UNITS[role][unit]
        cols[role] = {"name": ch.name, "unit": unit}
    if "time" not in arrays:
        props = vch.properties
        inc = props.get("wf_increment")
        if inc is None:
            raise LogImportError(f"{where}: voltage channel {vch.name!r} has no time: no wf_increment property and no "
                                 f"time channel (properties present: {', '.join(props) or 'none'}; channels: "
                                 f"{', '.join(repr(c) for c in cnames)}); name the time channel")
        inc = float(inc)
        if not (math.isfinite(inc) and inc > 0):
            raise LogImportError(f"{where}: voltage channel {vch.name!r} wf_increment = {inc!r}; expected a sample "
                                 "period > 0 s")
        off = float(props.get("wf_start_offset", 0.0) or 0.0)
        arrays["time"] = off + inc * np.arange(n, dtype=np.float64)
        st = props.get("wf_start_time")
        if isinstance(st, np.datetime64) and not np.isnat(st):
            t0_ns = int(st.astype("datetime64[ns]").astype(np.int64))
            absolute = True
        cols["time"] = {"name": None, "source": "waveform properties", "wf_increment": inc, "wf_start_offset": off,
                        "wf_start_time": None if not absolute else str(st)}
    u = arrays["voltage"] * m.voltage_scale + m.voltage_offset_v
    cols["voltage"].update(scale=m.voltage_scale, offset_v=m.voltage_offset_v)
    i = arrays.get("current")
    if i is not None:
        i = i * m.current_sign
        cols["current"]["sign"] = m.current_sign
    cols["group"] = {"name": group.name}
    return LoggerData(str(p), "tdms", arrays["time"], u, i, arrays.get("speed"), t0_ns, absolute, cols,
                      np.arange(n, dtype=np.int64), notes)


# ---------------------------------------------------------------------------------------------- checks

@dataclass
class ImportOptions:
    """What to do with bad samples, and how to write the MCAP (see the module docstring)."""

    bad_samples: str = "error"  # "error" | "drop" (repair) | "keep"
    u_min_v: float = 0.0
    u_max_v: float = 1000.0
    max_gap_s: float | None = None
    gap_factor: float = 10.0
    max_drop_fraction: float = 0.1
    high_rate_hz: float = 2000.0
    batch_s: float = 0.1
    speed_rate_hz: float | None = 100.0
    frame_id: str = "logger"
    chunk_size: int = 1024 * 1024

    def __post_init__(self) -> None:
        if self.bad_samples not in BAD_SAMPLES:
            raise LogImportError(f"bad_samples = {self.bad_samples!r}; allowed: {', '.join(BAD_SAMPLES)}")
        for name, val, ok in (("high_rate_hz", self.high_rate_hz, self.high_rate_hz > 0),
                              ("batch_s", self.batch_s, self.batch_s > 0),
                              ("speed_rate_hz", self.speed_rate_hz, self.speed_rate_hz is None or self.speed_rate_hz > 0)):
            if not ok or (val is not None and not math.isfinite(val)):
                raise LogImportError(f"{name} = {val!r}: must be a finite number > 0")


@dataclass
class ImportSummary:
    """What an import wrote."""

    source: str
    out: str
    fmt: str
    columns: dict
    n_rows: int  # samples in the file
    n_written: int  # voltage samples written
    rate_hz: float
    duration_s: float
    t_first_s: float
    t_last_s: float
    t0_ns: int
    batched: bool
    bad_samples: str
    report: dict  # the validator's RepairReport (as_dict)
    current_nan: int = 0
    speed_nan: int = 0
    speed_block: int = 1
    topics: dict[str, dict] = field(default_factory=dict)  # topic -> {type, count}
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        r = self.report
        cols = []
        for role in ROLES:
            c = self.columns.get(role)
            if c is None:
                continue
            nm = c.get("name") or c.get("source", "?")
            s = f"{role} {nm!r} [{c.get('unit', 's')}]"
            if role == "voltage" and c.get("scale", 1.0) != 1.0:
                s += f" x {c['scale']:g}"
            if role == "voltage" and c.get("offset_v", 0.0) != 0.0:
                s += f" {'+' if c['offset_v'] >= 0 else '-'} {abs(c['offset_v']):g} V"
            if role == "current" and c.get("sign", 1.0) < 0:
                s += " (sign flipped)"
            cols.append(s)
        lines = [f"imported {self.source} ({self.fmt}) -> {self.out}",
                 "  mapping: " + ", ".join(cols),
                 f"  samples: {self.n_rows} in the file, {self.n_written} voltage samples written, "
                 f"{self.rate_hz:.6g} Hz, {self.duration_s:.4g} s (t = {self.t_first_s:.6g} .. {self.t_last_s:.6g} s"
                 + (f", start {np.datetime64(self.t0_ns, 'ns')} UTC" if self.t0_ns else "") + ")"]
        bad = []
        for label, key in (("NaN/Inf", "nan_dropped"), ("out of range", "out_of_range_dropped"),
                           ("out of order", "out_of_order_dropped"), ("duplicate time", "duplicate_dropped")):
            if r.get(key):
                bad.append(f"{r[key]} {label}")
        if r.get("gaps"):
            bad.append(f"{len(r['gaps'])} gap(s) > {r['gap_threshold_s']:.3g} s ({r['gap_bridged_s']:.4g} s)")
        verb = {"drop": "dropped (gaps left as gaps)", "keep": "kept as logged, for the filter node to reject",
                "error": ""}[self.bad_samples]
        lines.append("  bad voltage samples: " + (("; ".join(bad) + f": {verb}") if bad else "none"))
        if self.current_nan or self.speed_nan:
            lines.append(f"  NaN cells: current {self.current_nan} (written as NaN), speed {self.speed_nan} (left out)")
        for n in self.notes:
            lines.append(f"  note: {n}")
        lines.append("  topics: " + "; ".join(f"{t} {d['type']} x {d['count']}" for t, d in self.topics.items()))
        return "\n".join(lines)


def _wrap(data: LoggerData, e: Exception) -> LogImportError:
    first = data.where(0) if data.rows is not None and data.rows.size else "sample 0"
    msg = re.sub(r"np\.float(?:64|32)\(([^)]*)\)", r"\1", str(e))  # plain numbers, not numpy reprs
    msg = msg.replace("pass repair=True", "pass repair=True / --repair, or keep-bad to write them as logged")
    return LogImportError(f"{data.source}: {data.name('voltage')} with {data.name('time')}: {msg}. (Indices count "
                          f"data rows from 0; row 0 is {first} of the file.)")


def _check_time(data: LoggerData) -> None:
    t = data.t
    bad = ~np.isfinite(t)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise LogImportError(f"{data.source} {data.where(k)}: {data.name('time')} = {float(t[k])!r}; expected a number "
                             f"({int(bad.sum())} such sample(s); repair drops them, counted)")
    d = np.diff(t)
    nz = d <= 0
    if nz.any():
        k = int(np.flatnonzero(nz)[0]) + 1
        kind = "repeats" if d[k - 1] == 0 else "goes backwards"
        raise LogImportError(f"{data.source} {data.where(k)}: {data.name('time')} {kind}: t[{k}] = {float(t[k])!r} s after "
                             f"t[{k - 1}] = {float(t[k - 1])!r} s ({data.where(k - 1)}); expected strictly increasing time "
                             f"({int(nz.sum())} such step(s); repair drops the out-of-order samples, counted)")


def _kept_mask(t: np.ndarray, u: np.ndarray, u_min: float, u_max: float) -> np.ndarray:
    """The samples validate_series(repair=True) keeps (same rules; checked against its output)."""
    keep = np.isfinite(t) & np.isfinite(u)
    with np.errstate(invalid="ignore"):
        keep &= ~((u < u_min) | (u > u_max))
    idx = np.flatnonzero(keep)
    tk = t[idx]
    if tk.size:
        prev = np.concatenate(([-np.inf], np.maximum.accumulate(tk)[:-1]))
        keep[idx[tk <= prev]] = False
    return keep


def check_samples(data: LoggerData, options: ImportOptions) -> tuple[np.ndarray, RepairReport]:
    """Validate the voltage series with core.voltage.validate_series; returns the mask of the rows to
    write and the validator's report. Raises :class:`LogImportError` per ``options.bad_samples``."""
    o = options
    if o.bad_samples != "drop":
        _check_time(data)
    kw = dict(u_min_v=o.u_min_v, u_max_v=o.u_max_v, max_gap_s=o.max_gap_s, gap_factor=o.gap_factor,
              max_drop_fraction=o.max_drop_fraction)
    try:
        if o.bad_samples == "error":
            tc, uc, rep = validate_series(data.t, data.u, repair=False, **kw)
            mask = np.ones(data.t.size, dtype=bool)
        else:
            if o.bad_samples == "keep":
                kw["max_drop_fraction"] = 0.999999  # nothing is dropped: only counted
            tc, uc, rep = validate_series(data.t, data.u, repair=True, **kw)
            if o.bad_samples == "drop":
                mask = _kept_mask(data.t, data.u, o.u_min_v, o.u_max_v)
                if not (np.array_equal(data.t[mask], tc) and np.array_equal(data.u[mask], uc)):
                    raise AssertionError("logimport: kept-sample mask disagrees with validate_series")  # pragma: no cover
            else:
                mask = np.ones(data.t.size, dtype=bool)
                if rep.dropped > o.max_drop_fraction * rep.n_in:
                    raise VoltageSeriesError(f"{rep.dropped} of {rep.n_in} voltage samples are bad "
                                             f"({100 * rep.dropped / rep.n_in:.1f} %), more than max_drop_fraction = "
                                             f"{100 * o.max_drop_fraction:g} %: " + "; ".join(rep.notes))
                rep.n_out = rep.n_in
    except VoltageSeriesError as e:
        raise _wrap(data, e) from None
    if o.bad_samples == "error":
        for role, arr in (("current", data.i), ("speed", data.v)):
            if arr is not None and not np.all(np.isfinite(arr)):
                k = int(np.flatnonzero(~np.isfinite(arr))[0])
                raise LogImportError(f"{data.source} {data.where(k)}: {data.name(role)} = {float(arr[k])!r}; expected a "
                                     f"number ({int((~np.isfinite(arr)).sum())} such cell(s); repair or keep-bad "
                                     f"write the current as NaN / leave the speed sample out, counted)")
    return mask, rep


# ---------------------------------------------------------------------------------------------- writing

def _stamp(ns: int) -> dict:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nanosec": nsec}


def _battery_msg(ns: int, u: float, i: float, frame: str, location: str) -> dict:
    nan = math.nan
    return {"header": {"stamp": _stamp(ns), "frame_id": frame}, "voltage": float(u), "temperature": nan,
            "current": nan if not math.isfinite(i) else -float(i), "charge": nan, "capacity": nan,
            "design_capacity": nan, "percentage": nan, "power_supply_status": 0, "power_supply_health": 0,
            "power_supply_technology": 0, "present": True, "cell_voltage": [], "cell_temperature": [],
            "location": location, "serial_number": ""}


def _segments(t: np.ndarray, period: float, tol: float = 0.25) -> list[tuple[int, int]]:
    """[a, b) index ranges of equally spaced samples (a step off the period by > tol*period splits)."""
    if t.size == 0:
        return []
    d = np.diff(t)
    br = np.flatnonzero(np.abs(d - period) > tol * period) + 1
    edges = np.concatenate(([0], br, [t.size]))
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def write_log_mcap(data: LoggerData, out: str | Path, options: ImportOptions | None = None,
                   info: dict | None = None) -> ImportSummary:
    """Validate ``data`` (per ``options.bad_samples``) and write the MCAP ``out``; returns the summary."""
    from mcap.records import Schema  # noqa: F401  (mcap_ros2 returns Schema records)
    from mcap_ros2.writer import Writer

    from racecar_sim_ros.logs.mcap_io import McapFormatError, ros2_schema_text

    o = options or ImportOptions()
    mask, rep = check_samples(data, o)
    t, u = data.t[mask], data.u[mask]
    i = data.i[mask] if data.i is not None else None
    v = data.v[mask] if data.v is not None else None
    if t[0] + data.t0_ns * 1e-9 < 0:
        raise LogImportError(f"{data.source}: {data.name('time')} starts at {float(t[0])!r} s: a ROS stamp cannot be "
                             "negative; pass a start_time (the absolute time of t = 0)")
    fin = np.isfinite(t)
    period = float(np.median(np.diff(t[fin]))) if t.size > 1 else math.nan
    rate = 1.0 / period if period > 0 else math.nan
    batched = bool(rate > o.high_rate_hz)
    stamps = data.t0_ns + np.round(t * 1e9).astype(np.int64)
    chan = (data.columns.get("voltage") or {}).get("name") or "voltage"
    frame = o.frame_id
    current_nan = int((~np.isfinite(i)).sum()) if i is not None else 0
    speed_nan = int((~np.isfinite(v)).sum()) if v is not None else 0
    block = 1
    if v is not None and o.speed_rate_hz is not None and math.isfinite(rate):
        block = max(1, int(round(rate / o.speed_rate_hz)))

    streams: list[Iterator[tuple[int, int, str, dict]]] = []
    topics: dict[str, str] = {}
    if not batched:
        topics[TOPIC_BATTERY] = TYPE_BATTERY
        ii = i if i is not None else np.full(t.size, np.nan)
        streams.append(((int(stamps[k]), 1, TOPIC_BATTERY, _battery_msg(stamps[k], u[k], ii[k], frame, chan))
                        for k in range(t.size)))
    else:
        topics[TOPIC_SAMPLES] = TYPE_SAMPLES
        nb = max(1, int(round(o.batch_s / period)))
        batches = [(a, min(a + nb, b)) for a0, b in _segments(t, period) for a in range(a0, b, nb)]

        def samples_stream():
            for seq, (a, b) in enumerate(batches):
                yield (int(stamps[a]), 1, TOPIC_SAMPLES,
                       {"header": {"stamp": _stamp(stamps[a]), "frame_id": frame}, "sequence": seq, "channel": chan,
                        "sample_period": period, "unit": "V", "samples": u[a:b].astype(np.float32).tolist()})
        streams.append(samples_stream())
        if i is not None:
            topics[TOPIC_BATTERY] = TYPE_BATTERY

            def summary_stream():
                import warnings
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN batch: mean NaN, as intended
                    for a, b in batches:
                        ns = int(stamps[a] + round((b - 1 - a) * period * 0.5e9))
                        uu, ic = np.nanmean(u[a:b]), np.nanmean(i[a:b])
                        yield (ns, 2, TOPIC_BATTERY, _battery_msg(ns, uu, ic, frame, chan))
            streams.append(summary_stream())
    if v is not None:
        topics[TOPIC_VELOCITY] = TYPE_VELOCITY

        def velocity_stream():
            for a in range(0, t.size, block):
                sl = slice(a, min(a + block, t.size))
                vs, ts = v[sl], stamps[sl]
                ok = np.isfinite(vs)
                if not ok.any():
                    continue
                ns = int(ts[ok][0]) if block == 1 else int(np.round(np.mean(ts[ok] - ts[0]))) + int(ts[0])
                yield (ns, 3, TOPIC_VELOCITY,
                       {"header": {"stamp": _stamp(ns), "frame_id": frame},
                        "twist": {"linear": {"x": float(np.mean(vs[ok])), "y": 0.0, "z": 0.0},
                                  "angular": {"x": 0.0, "y": 0.0, "z": 0.0}}})
        streams.append(velocity_stream())
    topics[TOPIC_INFO] = TYPE_INFO

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    summary = ImportSummary(source=data.source, out=str(out), fmt=data.fmt, columns=data.columns,
                            n_rows=int(data.t.size), n_written=int(t.size), rate_hz=rate,
                            duration_s=float(t[-1] - t[0]), t_first_s=float(t[0]), t_last_s=float(t[-1]),
                            t0_ns=int(data.t0_ns), batched=batched, bad_samples=o.bad_samples, report=rep.as_dict(),
                            current_nan=current_nan, speed_nan=speed_nan, speed_block=block,
                            notes=list(data.notes))
    try:
        schemas = {typ: ros2_schema_text(typ) for typ in dict.fromkeys(topics.values())}
    except McapFormatError as e:
        raise LogImportError(f"{e}; source the ROS environment (scripts/env.sh) so that the message definitions "
                             "are found") from None
    counts = {tp: 0 for tp in topics}
    tmp = out.with_name(out.name + ".part")
    import heapq

    with open(tmp, "wb") as fh:
        w = Writer(fh, chunk_size=o.chunk_size)
        reg = {typ: w.register_msgdef(typ, txt) for typ, txt in schemas.items()}
        info_msg = {"synthetic": False, **(info or {}), "source": Path(data.source).name, "format": data.fmt,
                    "columns": data.columns, "bad_samples": o.bad_samples,
                    "voltage_validation": {k: summary.report[k] for k in ("n_in", "nan_dropped", "out_of_range_dropped",
                                                                          "out_of_order_dropped", "duplicate_dropped",
                                                                          "gaps", "gap_threshold_s")},
                    "u_range_v": [o.u_min_v, o.u_max_v], "rate_hz": rate, "batched": batched,
                    "speed_block": block, "topics": topics}
        text = json.dumps(info_msg, sort_keys=True, default=_json_default)
        w.write_message(TOPIC_INFO, reg[TYPE_INFO], {"data": text}, log_time=int(stamps[0]),
                        publish_time=int(stamps[0]), sequence=0)
        counts[TOPIC_INFO] = 1
        for ns, _, tp, msg in heapq.merge(*streams, key=lambda x: (x[0], x[1])):
            w.write_message(tp, reg[topics[tp]], msg, log_time=ns, publish_time=ns, sequence=counts[tp])
            counts[tp] += 1
        w.add_metadata(METADATA_NAME, {"json": text, "synthetic": str(bool(info_msg.get("synthetic"))).lower(),
                                       "source": info_msg["source"]})
        w.finish()
    tmp.replace(out)
    summary.topics = {tp: {"type": topics[tp], "count": counts[tp]} for tp in topics}
    return summary


def _json_default(x: Any):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def import_log(path: str | Path, out: str | Path, fmt: str | None = None, mapping: LogMapping | None = None,
               options: ImportOptions | None = None, start_time: float | str | None = None,
               info: dict | None = None) -> ImportSummary:
    """Read a logger file (:func:`read_logger_file`) and write it as a ROS 2 MCAP (:func:`write_log_mcap`)."""
    o = options or ImportOptions()
    data = read_logger_file(path, fmt, mapping, start_time=start_time, repair=o.bad_samples != "error")
    s = write_log_mcap(data, out, o, info)
    return s


# ---------------------------------------------------------------------------------------------- reading back

@dataclass
class MeasuredLog:
    """A measured log read back from an MCAP: SI arrays, time [s] relative to ``t0_ns`` (the first voltage
    sample). Voltage (``t``, ``u``) at full rate (from the batches when there are any), current
    (``t_i``, ``i`` [A], positive when discharging, NaN = not measured) and speed (``t_v``, ``v`` [m/s]);
    None where the log has none."""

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


def read_log_mcap(path: str | Path) -> MeasuredLog:
    """Read the measured-voltage topics of a ROS 2 MCAP (made by :func:`import_log`, a recording of the
    live bridge, ...) into arrays. Decoding: core.mcap_io.read_messages + mcap_ros2's CDR decoder."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    from racecar_sim_ros.logs.mcap_io import McapFormatError, read_messages

    factory = DecoderFactory()
    decoders: dict[str, Any] = {}
    want = {TOPIC_BATTERY: TYPE_BATTERY, TOPIC_SAMPLES: TYPE_SAMPLES, TOPIC_VELOCITY: TYPE_VELOCITY,
            TOPIC_INFO: TYPE_INFO}
    bat_t, bat_u, bat_i = [], [], []
    smp_t, smp_u = [], []
    vel_t, vel_v = [], []
    info: dict = {}
    seen: dict[str, str] = {}
    counts: dict[str, int] = {}
    for m in read_messages(path):
        seen.setdefault(m.topic, m.type_name)
        if m.topic not in want:
            continue
        if m.type_name != want[m.topic]:
            raise McapFormatError(f"{path}: topic {m.topic} has type {m.type_name}; expected {want[m.topic]}")
        dec = decoders.get(m.type_name)
        if dec is None:
            dec = factory.decoder_for("cdr", Schema(id=len(decoders) + 1, name=m.type_name, encoding="ros2msg", data=m.schema_text.encode()))
            if dec is None:  # pragma: no cover
                raise McapFormatError(f"{path}: no CDR decoder for {m.type_name}")
            decoders[m.type_name] = dec
        msg = dec(m.data)
        counts[m.topic] = counts.get(m.topic, 0) + 1
        if m.topic == TOPIC_INFO:
            try:
                info = json.loads(msg.data)
            except (TypeError, ValueError):
                info = {"text": str(msg.data)}
            continue
        ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        if m.topic == TOPIC_BATTERY:
            bat_t.append(ns)
            bat_u.append(msg.voltage)
            bat_i.append(msg.current)
        elif m.topic == TOPIC_SAMPLES:
            unit = str(msg.unit).strip()
            try:
                f = UNITS["voltage"][normalize_unit("voltage", unit)]
            except LogImportError:
                raise McapFormatError(f"{path}: {TOPIC_SAMPLES} message {counts[m.topic] - 1} has unit {unit!r}; "
                                      "expected V or mV") from None
            x = np.asarray(msg.samples, dtype=np.float64) * f
            period = float(msg.sample_period)
            if not (period > 0) and x.size > 1:
                raise McapFormatError(f"{path}: {TOPIC_SAMPLES} message {counts[m.topic] - 1} has sample_period "
                                      f"{period!r}; expected > 0 s")
            smp_t.append(ns + np.round(np.arange(x.size) * period * 1e9).astype(np.int64))
            smp_u.append(x)
        else:
            vel_t.append(ns)
            vel_v.append(msg.twist.linear.x)
    if not bat_t and not smp_t:
        raise McapFormatError(f"{path}: no measured voltage: neither {TOPIC_BATTERY} ({TYPE_BATTERY}) nor "
                              f"{TOPIC_SAMPLES} ({TYPE_SAMPLES}); topics present: "
                              f"{', '.join(f'{k} ({v})' for k, v in seen.items()) or 'none'}")
    if smp_t:
        tn = np.concatenate(smp_t)
        u = np.concatenate(smp_u)
        vtopic = TOPIC_SAMPLES
    else:
        tn = np.asarray(bat_t, dtype=np.int64)
        u = np.asarray(bat_u, dtype=np.float64)
        vtopic = TOPIC_BATTERY
    order = np.argsort(tn, kind="stable")
    tn, u = tn[order], u[order]
    t0 = int(tn[0])
    rel = lambda a: (np.asarray(a, dtype=np.int64) - t0).astype(np.float64) * 1e-9  # noqa: E731
    out = MeasuredLog(str(path), t0, rel(tn), u, voltage_topic=vtopic, info=info, counts=counts)
    if bat_t:
        ib = -np.asarray(bat_i, dtype=np.float64)  # BatteryState: negative when discharging
        if np.any(np.isfinite(ib)):
            out.t_i, out.i = rel(bat_t), ib
    if vel_t:
        out.t_v, out.v = rel(vel_t), np.asarray(vel_v, dtype=np.float64)
    return out
