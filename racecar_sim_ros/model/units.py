"""The one unit table of the package: every unit a user may write, with its SI unit and factor.

Used wherever a unit comes in from outside (car YAML, logger files and their column headers,
command-line targets such as ``40km/h``, message fields): SI inside, conversions at the edges.
``datetime`` (time stamps as dates) has no factor: it is a time *format*, handled by the reader.
"""
from __future__ import annotations

from racecar_sim_ros.model.errors import RacecarError


class UnitError(RacecarError):
    """A unit that is not known, or not a unit of the quantity asked for."""


#: unit as written -> (SI unit, factor to SI). Case matters (m vs M, mV vs MV).
UNITS: dict[str, tuple[str, float | None]] = {
    # length, mass, inertia, area, density
    "m": ("m", 1.0), "mm": ("m", 1e-3), "cm": ("m", 1e-2), "km": ("m", 1e3),
    "kg": ("kg", 1.0), "g": ("kg", 1e-3),
    "kg*m^2": ("kg*m^2", 1.0), "kg m^2": ("kg*m^2", 1.0), "kgm^2": ("kg*m^2", 1.0),
    "kg*m2": ("kg*m^2", 1.0), "g*cm^2": ("kg*m^2", 1e-7),
    "m^2": ("m^2", 1.0), "m2": ("m^2", 1.0), "cm^2": ("m^2", 1e-4),
    "kg/m^3": ("kg/m^3", 1.0), "kg/m3": ("kg/m^3", 1.0),
    # dimensionless
    "1": ("1", 1.0), "-": ("1", 1.0), "": ("1", 1.0), "%": ("1", 1e-2),
    # electrical
    "V": ("V", 1.0), "mV": ("V", 1e-3),
    "A": ("A", 1.0), "mA": ("A", 1e-3), "A/s": ("A/s", 1.0), "kA/s": ("A/s", 1e3),
    "ohm": ("ohm", 1.0), "Ohm": ("ohm", 1.0), "Ω": ("ohm", 1.0), "mohm": ("ohm", 1e-3),
    "mOhm": ("ohm", 1e-3), "mΩ": ("ohm", 1e-3),
    "H": ("H", 1.0), "mH": ("H", 1e-3), "uH": ("H", 1e-6), "µH": ("H", 1e-6),
    # mechanical
    "N*m": ("N*m", 1.0), "Nm": ("N*m", 1.0), "N m": ("N*m", 1.0),
    # time
    "s": ("s", 1.0), "ms": ("s", 1e-3), "us": ("s", 1e-6), "ns": ("s", 1e-9), "datetime": ("s", None),
    # speed
    "m/s": ("m/s", 1.0), "km/h": ("m/s", 1 / 3.6), "mph": ("m/s", 0.44704),
}

#: other spellings (matched lower case) -> the unit in :data:`UNITS`
ALIASES: dict[str, str] = {
    "sec": "s", "secs": "s", "second": "s", "seconds": "s", "msec": "ms", "µs": "us", "μs": "us",
    "usec": "us", "iso": "datetime", "iso8601": "datetime", "timestamp": "datetime", "datetime64": "datetime",
    "v": "V", "volt": "V", "volts": "V", "mv": "mV", "millivolt": "mV",
    "a": "A", "amp": "A", "amps": "A", "ma": "mA",
    "mps": "m/s", "m/sec": "m/s", "m s-1": "m/s", "kmh": "km/h", "kph": "km/h", "km/hr": "km/h",
    "kmph": "km/h", "mi/h": "mph",
    "ohms": "ohm", "mohms": "mohm", "milliohm": "mohm",
}


def units_of(si: str) -> list[str]:
    """Every unit (as in :data:`UNITS`) of the SI unit ``si``, SI first."""
    return sorted((u for u, (s, _) in UNITS.items() if s == si and u), key=lambda u: (u != si, u))


def normalize(unit: str, si: str, where: str = "unit") -> str:
    """The spelling of ``unit`` in :data:`UNITS` if it is a unit of ``si``; else :class:`UnitError`
    naming ``where``, the unit and the allowed ones."""
    u = str(unit).strip()
    if u not in UNITS:
        u = ALIASES.get(u.lower(), u)
    if u not in UNITS:
        low = u.lower()
        hits = [k for k in UNITS if k.lower() == low and UNITS[k][0] == si]
        if len(hits) == 1:
            u = hits[0]
    if u not in UNITS or UNITS[u][0] != si:
        raise UnitError(f"{where}: unit {unit!r} is not a unit of {si}; allowed: {', '.join(units_of(si))}")
    return u


def factor(unit: str, si: str, where: str = "unit") -> float | None:
    """Factor from ``unit`` to ``si`` (None for ``datetime``)."""
    return UNITS[normalize(unit, si, where)][1]


def to_si(value: float, unit: str, si: str, where: str = "unit") -> float:
    """``value`` given in ``unit`` as a value in ``si``."""
    f = factor(unit, si, where)
    if f is None:
        raise UnitError(f"{where}: {unit!r} is a time format, not a unit with a factor")
    return value * f
