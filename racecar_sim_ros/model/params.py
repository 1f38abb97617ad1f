"""Car parameters: one typed, immutable object with units, loaded from YAML.

SI inside. A YAML file gives every Table 1 symbol as ``{value, uncertainty, unit}``; units are
converted to SI at load time (``mm``, ``g``, ``mH``, ``mohm`` ...) and anything unknown,
missing, non-finite or physically impossible is refused with a :class:`ParameterError` that
names the key, the value and what is allowed.

The 29 uncertain inputs of the filtering process are :data:`INPUTS`: the 30 Table 1 symbols with
``mu_s`` and ``mu_c`` merged into the single input ``mu_s_mu_c`` (they move together).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from racecar_sim_ros.model.units import UnitError, to_si as unit_to_si
from racecar_sim_ros.model.errors import RacecarError

G = 9.81  # m/s^2, gravitational acceleration used by the paper


class ParameterError(RacecarError):
    """A car parameter (or a YAML file describing one) is invalid."""


@dataclass(frozen=True)
class Spec:
    symbol: str
    unit: str  # SI unit of the stored value
    description: str
    lo: float  # allowed range (inclusive unless open)
    hi: float
    lo_open: bool = True
    hi_open: bool = False

    def check(self, value: Any, where: str = "") -> float:
        name = f"{where}{self.symbol}"
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ParameterError(f"{name}: value {value!r} is not a number (expected {self.unit})")
        v = float(value)
        if math.isnan(v) or (math.isinf(v) and not (v > 0 and math.isinf(self.hi))):
            raise ParameterError(f"{name}: value {v!r} is not finite; allowed {self.allowed()}")
        below = v <= self.lo if self.lo_open else v < self.lo
        above = v >= self.hi if self.hi_open else v > self.hi
        if below or above:
            raise ParameterError(f"{name} = {v!r} {self.unit} is outside the allowed range {self.allowed()}")
        return v

    def allowed(self) -> str:
        lb = "(" if self.lo_open else "["
        rb = ")" if self.hi_open else "]"
        return f"{lb}{self.lo:g}, {self.hi:g}{rb} {self.unit}"


INF = math.inf
#: Table 1 symbols in paper order, with SI unit and physical range.
SPECS: tuple[Spec, ...] = (
    Spec("l_f", "m", "horizontal distance of the centre of mass from the front shaft", 0.0, 10.0),
    Spec("l_b", "m", "horizontal distance of the centre of mass from the rear shaft", 0.0, 10.0),
    Spec("w", "m", "height of the centre of mass above the shaft line", 0.0, 5.0, lo_open=False),
    Spec("m0", "kg", "mass of the body including the driver", 0.0, 1e4),
    Spec("m_f", "kg", "mass of the front wheels with connected rotating parts", 0.0, 1e3, lo_open=False),
    Spec("m_b", "kg", "mass of the rear wheels with connected rotating parts", 0.0, 1e3, lo_open=False),
    Spec("J_f", "kg*m^2", "moment of inertia of the front wheels", 0.0, 1e2),
    Spec("J_b", "kg*m^2", "moment of inertia of the rear wheels", 0.0, 1e2),
    Spec("J_r", "kg*m^2", "moment of inertia of the motor rotor", 0.0, 1e2, lo_open=False),
    Spec("i12", "1", "chain drive gear ratio z2/z1", 0.0, 100.0),
    Spec("eta", "1", "chain drive efficiency", 0.0, 1.0),
    Spec("R", "m", "effective wheel radius", 0.0, 5.0),
    Spec("C", "1", "drag coefficient", 0.0, 5.0, lo_open=False),
    Spec("A", "m^2", "frontal area", 0.0, 20.0, lo_open=False),
    Spec("mu_roll_f", "1", "rolling resistance coefficient, front", 0.0, 1.0, lo_open=False),
    Spec("mu_roll_b", "1", "rolling resistance coefficient, rear", 0.0, 1.0, lo_open=False),
    Spec("mu_bearing", "1", "bearing friction coefficient of the wheel shafts", 0.0, 1.0, lo_open=False),
    Spec("d", "m", "diameter of the wheel shafts", 0.0, 1.0, lo_open=False),
    Spec("U", "V", "battery voltage (open circuit, Thevenin source)", 0.0, 1e4),
    Spec("U_brush", "V", "brush voltage", 0.0, 1e3, lo_open=False),
    Spec("R_r", "ohm", "rotor winding resistance", 0.0, 1e3, lo_open=False),
    Spec("R_s", "ohm", "stator winding resistance", 0.0, 1e3, lo_open=False),
    Spec("R_wire", "ohm", "resistance of the wires battery to motor", 0.0, 1e3, lo_open=False),
    Spec("M_res", "N*m", "bearing and brush friction torque on the rotor", 0.0, 1e4, lo_open=False),
    Spec("rho_air", "kg/m^3", "air density", 0.0, 10.0, lo_open=False),
    Spec("L_sr", "H", "mutual dynamic inductance (series motor torque constant M = L_sr*I^2)", 0.0, 10.0),
    Spec("L_s", "H", "self dynamic inductance of the stator winding", 0.0, 10.0, lo_open=False),
    Spec("L_r", "H", "self dynamic inductance of the rotor winding", 0.0, 10.0, lo_open=False),
    Spec("mu_s", "1", "static wheel friction factor", 0.0, 10.0),
    Spec("mu_c", "1", "kinetic wheel friction factor", 0.0, 10.0),
)
#: Parameters Table 1 does not give (calibrated): battery internal resistance, current limit.
CAL_SPECS: tuple[Spec, ...] = (
    Spec("R_batt", "ohm", "battery internal resistance (Thevenin source)", 0.0, 1e3, lo_open=False),
    Spec("I_max", "A", "controller current limit (inf = none)", 0.0, INF, hi_open=False),
)
#: the choices model.md leaves open, with its defaults (YAML section ``model:``)
OPTION_SPECS: tuple[Spec, ...] = (
    Spec("eta_rotor", "1", "1: the chain efficiency eta also scales the reflected rotor inertia "
         "(model.md default); 0: the rotor inertia is reflected without loss", 0.0, 1.0, lo_open=False),
    Spec("drag_at_cog", "1", "1: air drag acts at the centre of mass (model.md default); 0: at height h_air",
         0.0, 1.0, lo_open=False),
    Spec("h_air", "m", "height of the aerodynamic force above the shaft line (used when drag_at_cog = 0)",
         0.0, 10.0, lo_open=False),
)
TABLE1 = tuple(s.symbol for s in SPECS)
ALL_SPECS = {s.symbol: s for s in SPECS + CAL_SPECS + OPTION_SPECS}
PARAM_NAMES: tuple[str, ...] = TABLE1 + tuple(s.symbol for s in CAL_SPECS + OPTION_SPECS)
#: index of each parameter in the packed vector the numerical kernels use
IDX = {n: i for i, n in enumerate(PARAM_NAMES)}
NPARAM = len(PARAM_NAMES)
PAIR = "mu_s_mu_c"
#: the 29 uncertain inputs of the filtering process (mu_s and mu_c move together)
INPUTS: tuple[str, ...] = tuple(n for n in TABLE1 if n not in ("mu_s", "mu_c")) + (PAIR,)

def to_si(key: str, value: float, unit: str | None) -> float:
    """Convert ``value`` given in ``unit`` to the SI unit of parameter ``key`` (model.units)."""
    spec = ALL_SPECS[key]
    if unit is None:
        raise ParameterError(f"{key}: no unit given; expected {spec.unit} (or a conversion of it)")
    try:
        return unit_to_si(value, unit, spec.unit, where=key)
    except UnitError as e:
        raise ParameterError(str(e)) from None


@dataclass(frozen=True)
class CarParams:
    """Every model parameter in SI (see :data:`SPECS` for units and meaning). Immutable; validated."""

    l_f: float
    l_b: float
    w: float
    m0: float
    m_f: float
    m_b: float
    J_f: float
    J_b: float
    J_r: float
    i12: float
    eta: float
    R: float
    C: float
    A: float
    mu_roll_f: float
    mu_roll_b: float
    mu_bearing: float
    d: float
    U: float
    U_brush: float
    R_r: float
    R_s: float
    R_wire: float
    M_res: float
    rho_air: float
    L_sr: float
    L_s: float
    L_r: float
    mu_s: float
    mu_c: float
    R_batt: float = 0.0
    I_max: float = INF
    eta_rotor: float = 1.0
    drag_at_cog: float = 1.0
    h_air: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, ALL_SPECS[f.name].check(getattr(self, f.name)))
        if self.mu_c > self.mu_s:
            raise ParameterError(
                f"mu_c = {self.mu_c:g} exceeds mu_s = {self.mu_s:g}; kinetic friction must not exceed static")
        if self.L_s + self.L_r <= 0.0:
            raise ParameterError("L_s + L_r must be > 0 H (the motor current needs an inductance)")

    def replace(self, **changes: float) -> "CarParams":
        """A copy with some values changed (validated). ``mu_s_mu_c`` is not accepted here."""
        bad = [k for k in changes if k not in IDX]
        if bad:
            raise ParameterError(f"unknown parameter(s) {bad}; known: {', '.join(PARAM_NAMES)}")
        return dataclasses.replace(self, **changes)

    def perturbed(self, name: str, factor: float) -> "CarParams":
        """Input ``name`` (one of :data:`INPUTS` or a parameter) multiplied by ``factor``."""
        if name == PAIR:
            return self.replace(mu_s=self.mu_s * factor, mu_c=self.mu_c * factor)
        return self.replace(**{name: getattr(self, name) * factor})

    def get(self, name: str) -> float:
        """Value of a parameter or input (``mu_s_mu_c`` gives mu_s)."""
        return self.mu_s if name == PAIR else float(getattr(self, _check_name(name)))

    def as_array(self) -> np.ndarray:
        return np.array([getattr(self, n) for n in PARAM_NAMES], dtype=np.float64)

    def as_dict(self) -> dict[str, float]:
        return {n: getattr(self, n) for n in PARAM_NAMES}


def _number(value: Any, name: str, unit: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{name}: value {value!r} is not a number (expected {unit})")
    if math.isnan(value):
        raise ParameterError(f"{name}: value nan is not finite")
    return float(value)


def _check_name(name: str) -> str:
    if name not in IDX and name != PAIR:
        raise ParameterError(f"unknown parameter {name!r}; known: {', '.join(PARAM_NAMES + (PAIR,))}")
    return name


def input_vector_index(name: str) -> tuple[int, ...]:
    """Indices into the packed parameter vector that input ``name`` scales."""
    if name == PAIR:
        return (IDX["mu_s"], IDX["mu_c"])
    return (IDX[_check_name(name)],)


@dataclass(frozen=True)
class Car:
    """A car: nominal parameters plus the absolute (1-sigma-like, Table 1) uncertainty of each input."""

    params: CarParams
    uncertainty: Mapping[str, float] = field(default_factory=dict)  # input name -> absolute, SI
    name: str = "car"
    description: str = ""

    def with_params(self, **changes: float) -> "Car":
        return dataclasses.replace(self, params=self.params.replace(**changes))


def config_path(relpath: str) -> Path:
    """A file of the package's config/ folder: in the source tree, or under share/racecar_sim_ros
    of an installed package (colcon / ros2 run)."""
    import sys

    here = Path(__file__).resolve()
    candidates = [here.parents[2] / "config" / relpath,
                  Path(sys.prefix) / "share" / "racecar_sim_ros" / "config" / relpath]
    candidates += [p / "share" / "racecar_sim_ros" / "config" / relpath for p in here.parents]
    for c in candidates:
        if c.is_file():
            return c
    raise FileNotFoundError(f"config/{relpath} not found; looked in: " + ", ".join(map(str, candidates)))


def default_car_path() -> Path:
    """The default car YAML (config/default_car.yaml)."""
    return config_path("default_car.yaml")


def car_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Car:
    """Build a :class:`Car` from the YAML structure (see config/default_car.yaml)."""
    if not isinstance(data, Mapping):
        raise ParameterError(f"{source}: top level must be a mapping, got {type(data).__name__}")
    allowed_top = {"name", "description", "parameters", "calibration", "model"}
    unknown = set(data) - allowed_top
    if unknown:
        raise ParameterError(f"{source}: unknown top-level key(s) {sorted(unknown)}; allowed: {sorted(allowed_top)}")
    params = data.get("parameters")
    if not isinstance(params, Mapping):
        raise ParameterError(f"{source}: 'parameters' must be a mapping of symbol -> {{value, uncertainty, unit}}")
    unknown = set(params) - set(TABLE1)
    if unknown:
        raise ParameterError(f"{source}: unknown parameter(s) {sorted(unknown)}; known: {', '.join(TABLE1)}")
    missing = [k for k in TABLE1 if k not in params]
    if missing:
        raise ParameterError(f"{source}: missing parameter(s) {missing}")
    values: dict[str, float] = {}
    unc: dict[str, float] = {}
    for key in TABLE1:
        entry = params[key]
        if not isinstance(entry, Mapping):
            entry = {"value": entry, "unit": ALL_SPECS[key].unit}  # bare number: SI implied
        bad = set(entry) - {"value", "uncertainty", "unit"}
        if bad:
            raise ParameterError(f"{source}: {key}: unknown field(s) {sorted(bad)}; allowed: value, uncertainty, unit")
        unit = entry.get("unit")
        val = _number(entry.get("value"), f"{source}: {key}", unit)
        values[key] = ALL_SPECS[key].check(to_si(key, val, unit), where=f"{source}: ")
        if "uncertainty" in entry and entry["uncertainty"] is not None:
            u = entry["uncertainty"]
            if isinstance(u, bool) or not isinstance(u, (int, float)) or not math.isfinite(u) or u < 0:
                raise ParameterError(f"{source}: {key}: uncertainty {u!r} must be a finite number >= 0 ({unit})")
            unc[key] = to_si(key, float(u), unit)
    cal = data.get("calibration") or {}
    if not isinstance(cal, Mapping):
        raise ParameterError(f"{source}: 'calibration' must be a mapping")
    unknown = set(cal) - {s.symbol for s in CAL_SPECS}
    if unknown:
        raise ParameterError(f"{source}: unknown calibration key(s) {sorted(unknown)}; allowed: R_batt, I_max")
    for key, entry in cal.items():
        if not isinstance(entry, Mapping):
            entry = {"value": entry, "unit": ALL_SPECS[key].unit}
        v = entry.get("value")
        if v is None and key == "I_max":
            continue
        si = to_si(key, _number(v, f"{source}: {key}", entry.get("unit")), entry.get("unit"))
        values[key] = ALL_SPECS[key].check(si, where=f"{source}: ")
    model = data.get("model") or {}
    if not isinstance(model, Mapping):
        raise ParameterError(f"{source}: 'model' must be a mapping")
    unknown = set(model) - {"eta_scales_rotor_inertia", "drag_height"}
    if unknown:
        raise ParameterError(f"{source}: unknown model option(s) {sorted(unknown)}; allowed: "
                             "eta_scales_rotor_inertia (true/false), drag_height (m, null = at the centre of mass)")
    if "eta_scales_rotor_inertia" in model:
        v = model["eta_scales_rotor_inertia"]
        if not isinstance(v, bool):
            raise ParameterError(f"{source}: model.eta_scales_rotor_inertia = {v!r}: expected true or false")
        values["eta_rotor"] = 1.0 if v else 0.0
    if model.get("drag_height") is not None:
        entry = model["drag_height"]
        if not isinstance(entry, Mapping):
            entry = {"value": entry, "unit": "m"}
        si = to_si("h_air", _number(entry.get("value"), f"{source}: model.drag_height", entry.get("unit")),
                   entry.get("unit"))
        values["h_air"] = ALL_SPECS["h_air"].check(si, where=f"{source}: model.drag_height ")
        values["drag_at_cog"] = 0.0
    try:
        p = CarParams(**values)
    except ParameterError as e:
        raise ParameterError(f"{source}: {e}") from None
    # mu_s and mu_c are one input: its uncertainty is mu_s's (they scale together)
    if "mu_s" in unc:
        unc[PAIR] = unc.pop("mu_s")
        unc.pop("mu_c", None)
    return Car(params=p, uncertainty=unc, name=str(data.get("name", "car")),
               description=str(data.get("description", "")))


def load_car(path: str | Path | None = None) -> Car:
    """Load a car YAML (default: the shipped Table 1 car)."""
    import yaml

    p = Path(path) if path is not None else default_car_path()
    try:
        text = p.read_text()
    except OSError as e:
        raise ParameterError(f"cannot read car file {p}: {e.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ParameterError(f"{p}: not valid YAML: {e}") from None
    return car_from_dict(data, source=str(p))


def car_to_dict(car: Car) -> dict[str, Any]:
    """Inverse of :func:`car_from_dict` (SI units)."""
    params = {}
    for s in SPECS:
        e: dict[str, Any] = {"value": getattr(car.params, s.symbol), "unit": s.unit}
        key = PAIR if s.symbol in ("mu_s", "mu_c") else s.symbol
        if key in car.uncertainty:
            u = car.uncertainty[key]
            if s.symbol == "mu_c":  # same relative uncertainty as mu_s
                u = u / car.params.mu_s * car.params.mu_c
            e["uncertainty"] = u
        params[s.symbol] = e
    cal = {"R_batt": {"value": car.params.R_batt, "unit": "ohm"},
           "I_max": {"value": None if math.isinf(car.params.I_max) else car.params.I_max, "unit": "A"}}
    model = {"eta_scales_rotor_inertia": car.params.eta_rotor >= 0.5,
             "drag_height": None if car.params.drag_at_cog >= 0.5 else {"value": car.params.h_air, "unit": "m"}}
    return {"name": car.name, "description": car.description, "parameters": params, "calibration": cal,
            "model": model}
