"""What a logger file is made of: the column/channel mapping, the units of each role, how names are
recognised, and the SI arrays a reader returns (:class:`LoggerData`). No file access here.

Units come from the one unit table, :mod:`racecar_sim_ros.model.units`; a role (time, voltage,
current, speed) is a quantity with an SI unit (:data:`ROLE_SI`). Case does not matter except that
``M`` (mega) is not ``m`` (milli): ``MV`` is refused.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from racecar_sim_ros.model import units
from racecar_sim_ros.model.errors import RacecarError

FORMATS = ("csv", "tdms", "mdf")
ROLES = ("time", "voltage", "current", "speed")
#: the SI unit of each role (the unit a value is converted to)
ROLE_SI = {"time": "s", "voltage": "V", "current": "A", "speed": "m/s"}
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



def role_units(role: str) -> list[str]:
    """The units a role may be given in (as spelled in the unit table, SI first)."""
    si = ROLE_SI[role]
    return [u for u, (s, _) in units.UNITS.items() if s == si and u]


def normalize_unit(role: str, unit: str, where: str = "unit") -> str:
    """The unit table's spelling of ``unit`` for ``role`` (time, voltage, current, speed), or a
    :class:`LogImportError` naming ``where``, the unit and the allowed ones."""
    allowed = role_units(role)
    u = str(unit).strip()
    if u in allowed:
        return u
    if not (u[:1] == "M" and role in ("voltage", "current")):  # mega is not milli
        try:
            return units.normalize(u, ROLE_SI[role], where)
        except units.UnitError:
            pass
    raise LogImportError(f"{where}: unknown {role} unit {unit!r}; allowed: {', '.join(allowed)}")


def unit_factor(role: str, unit: str) -> float:
    """Factor from ``unit`` (a normalised numeric unit of ``role``) to SI."""
    f = units.factor(unit, ROLE_SI[role])
    if f is None:  # pragma: no cover (callers handle datetime first)
        raise LogImportError(f"{role} unit {unit!r} is a time format, not a unit with a factor")
    return f


def _is_unit(role: str, unit: str) -> bool:
    try:
        normalize_unit(role, unit)
        return True
    except LogImportError:
        return False


_UNIT_RE = re.compile(r"^(.*?)\s*[\[(]\s*([^\])]*)\s*[\])]\s*$")
_SUFFIX_RE = re.compile(r"^(.*?)_([A-Za-z/]+)$")  # 'time_ms', 'u_mV', 'speed_kmh', 'v_kmh'


def split_name_unit(name: str) -> tuple[str, str | None]:
    """``'voltage [mV]'`` / ``'voltage (mV)'`` -> (``'voltage'``, ``'mV'``); no unit part -> (name, None)."""
    m = _UNIT_RE.match(name.strip())
    if m and m.group(1):
        return m.group(1).strip(), m.group(2).strip() or None
    return name.strip(), None


def _base_key(name: str) -> str:
    return re.sub(r"[^0-9a-z]+", "_", name.lower()).strip("_")


def declared_unit(role: str, name: str) -> tuple[str | None, str | None]:
    """(unit, raw text) a column name declares: a bracket part (``ai0 [V]``, ``U (mV)``) or a ``_unit``
    suffix of a recognised name (``time_ms``, ``speed_kmh``). The unit is None when the text is not
    one of ``role``'s units (a suffix that is no unit at all gives (None, None))."""
    base, unit = split_name_unit(name)
    if unit is not None:
        return (normalize_unit(role, unit) if _is_unit(role, unit) else None), unit
    m = _SUFFIX_RE.match(base.strip())
    if m and _is_unit(role, m.group(2)):
        return normalize_unit(role, m.group(2)), m.group(2)
    return None, None


def _role_of_name(name: str) -> str | None:
    """The role a column/channel name suggests (without a mapping), or None."""
    base, unit = split_name_unit(name)
    key = _base_key(base)
    for q in ROLES:
        if key in _CANDIDATES[q]:
            return q
    m = _SUFFIX_RE.match(base.strip())
    if m:
        prefix = _base_key(m.group(1))
        for q in ROLES:
            if (prefix in _CANDIDATES[q] or (prefix == "v" and q in ("voltage", "speed"))) and _is_unit(q, m.group(2)):
                return q
    if key == "v" and unit is not None:  # bare 'v' is a voltage or a speed depending on its unit
        for q in ("voltage", "speed"):
            if _is_unit(q, unit):
                return q
    return None


def unit_for(role: str, given: str | None, declared: str | None, name: str, where: str) -> str:
    """The unit to use: the given one (checked against the declared one) or the declared one or SI."""
    if declared is not None and given is not None and declared != given:
        raise LogImportError(f"{where}: {role} {name!r} declares unit {declared!r} but {given!r} was given; "
                             f"drop the {role} unit (--{role}-unit) or fix the header")
    if given is not None:
        return given
    if declared is not None:
        return declared
    return ROLE_SI[role]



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


def resolve_names(names: list[str], mapping: LogMapping, what: str, where: str,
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
                                 f"{hint} (with an optional unit, e.g. '{role} [{ROLE_SI[role]}]'), or "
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
    truncated: dict[str, int] = field(default_factory=dict)  # channel -> samples cut to the common length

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


def logger_data(source: str, fmt: str, arrays: dict[str, np.ndarray], cols: dict[str, dict], m: LogMapping,
                t0_ns: int, absolute: bool, rows: np.ndarray, notes: list[str] | None = None,
                truncated: dict[str, int] | None = None) -> LoggerData:
    """The :class:`LoggerData` of SI ``arrays`` (role -> array) read from a file: the voltage divider /
    offset and the current sign of ``m`` applied and noted in ``cols``."""
    note_mapping(cols, m, arrays.get("current") is not None)
    a = apply_mapping(arrays, m)
    return LoggerData(source, fmt, a["time"], a["voltage"], a.get("current"), a.get("speed"), t0_ns, absolute, cols,
                      rows, list(notes or []), dict(truncated or {}))


def apply_mapping(arrays: dict[str, np.ndarray], m: LogMapping) -> dict[str, np.ndarray]:
    """``arrays`` (role -> SI array, whole or a block) with the voltage divider / offset and the current
    sign of ``m`` applied (new arrays for those two)."""
    out = dict(arrays)
    out["voltage"] = arrays["voltage"] * m.voltage_scale + m.voltage_offset_v
    if arrays.get("current") is not None:
        out["current"] = arrays["current"] * m.current_sign
    return out


def note_mapping(cols: dict[str, dict], m: LogMapping, current: bool) -> None:
    """The divider / offset and (with a ``current``) the current sign of ``m`` noted in ``cols``."""
    cols["voltage"].update(scale=m.voltage_scale, voltage_offset_v=m.voltage_offset_v)
    if current:
        cols["current"]["sign"] = m.current_sign
