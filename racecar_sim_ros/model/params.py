"""Car parameters: one typed, immutable object with units, loaded from YAML.

SI inside. A YAML file gives every Table 1 symbol as ``{value, uncertainty, unit}``; units are
converted to SI at load time (``mm``, ``g``, ``mH``, ``mohm`` ...) and anything unknown,
missing, non-finite or physically impossible is refused with a :class:`ParameterError` that
starts with the file and names the key, the value and what is allowed.

Car files are read by :class:`CarLoader`: YAML 1.2 numbers (``2e-5`` is a float, ``010`` is ten,
``yes`` is text), each key once per mapping, at most :data:`MAX_DEPTH` levels, :data:`MAX_NODES`
keys and values and :data:`MAX_FILE_BYTES` bytes (checked before reading). :func:`load_car`
raises :class:`ParameterError` and nothing else for any content of the file.

The 29 uncertain inputs of the filtering process are :data:`INPUTS`: the 30 Table 1 symbols with
``mu_s`` and ``mu_c`` merged into the single input ``mu_s_mu_c`` (they move together).
"""
from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
import yaml

from racecar_sim_ros.model import structure
from racecar_sim_ros.model.errors import ParameterError  # noqa: F401 - re-exported: params.ParameterError
from racecar_sim_ros.model.units import UnitError, to_si as unit_to_si, units_of

G = 9.81  # m/s^2, gravitational acceleration used by the paper


@dataclass(frozen=True)
class Spec:
    symbol: str
    unit: str  # SI unit of the stored value
    description: str
    lo: float  # allowed range (inclusive unless open)
    hi: float
    lo_open: bool = True
    hi_open: bool = False

    def check(self, value: Any, where: str = "", name: str | None = None) -> float:
        """``value`` as a float if it is a number inside the range, else a :class:`ParameterError`
        naming ``where`` + ``name`` (default: the symbol), the value and the allowed range."""
        name = f"{where}{name or self.symbol}"
        v = _as_float(value)
        if v is None:
            raise ParameterError(f"{name}: value {_show(value)} is not a number; allowed {self.allowed()}")
        if math.isinf(v) and isinstance(value, (int, np.integer)):  # an integer beyond the float range
            raise ParameterError(f"{name} = {_show(value)} is outside the allowed range {self.allowed()}")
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
#: the model options of model/structure.py (YAML ``model: {brush: ..., ...}``): one flag per option
#: (the number of its choice, rounded to the nearest; 0 = the model.md model) and the free parameters of the choices (their
#: physical range here; their meaning, source and the study's range: model/structure.py)
STRUCTURE_SPECS: tuple[Spec, ...] = (
    Spec("brush_model", "1", "brush voltage: 0 constant, 1 saturating, 2 linear in I", 0.0, 2.0, lo_open=False),
    Spec("saturation_model", "1", "magnetic saturation: 0 none, 1 Froelich, 2 tanh", 0.0, 2.0, lo_open=False),
    Spec("battery_model", "1", "meaning of U: 0 the EMF, 1 the terminal voltage at I_U_ref", 0.0, 1.0, lo_open=False),
    Spec("launch_model", "1", "controller at launch: 0 hard limit, 1 current ramp, 2 throttle ramp", 0.0, 2.0,
         lo_open=False),
    Spec("I_brush", "A", "current scale of the saturating brush voltage", 0.0, 1e5),
    Spec("I_brush_ref", "A", "current at which the linear brush voltage equals U_brush", 0.0, 1e5),
    Spec("I_sat", "A", "saturation current of the series motor's magnetic circuit", 0.0, 1e6),
    Spec("I_U_ref", "A", "battery current at which the terminal voltage U was measured", 0.0, 1e5, lo_open=False),
    Spec("I_ramp", "A/s", "rate at which the controller's current limit rises from 0 to I_max", 0.0, 1e8),
    Spec("T_throttle", "s", "time over which the driver's throttle (duty) rises from 0 to 1", 0.0, 100.0),
    Spec("tyre_model", "1", "tyre force: 0 grip/slide, 1 slip curve mu(kappa)", 0.0, 1.0, lo_open=False),
    Spec("slip_stiffness", "1", "slip curve's slope dmu/dkappa at zero slip", 0.0, 1e4),
)
TABLE1 = tuple(s.symbol for s in SPECS)
ALL_SPECS = {s.symbol: s for s in SPECS + CAL_SPECS + OPTION_SPECS + STRUCTURE_SPECS}
PARAM_NAMES: tuple[str, ...] = TABLE1 + tuple(s.symbol for s in CAL_SPECS + OPTION_SPECS + STRUCTURE_SPECS)
#: index of each parameter in the packed vector the numerical kernels use
IDX = {n: i for i, n in enumerate(PARAM_NAMES)}
NPARAM = len(PARAM_NAMES)
PAIR = "mu_s_mu_c"
#: the 29 uncertain inputs of the filtering process (mu_s and mu_c move together)
INPUTS: tuple[str, ...] = tuple(n for n in TABLE1 if n not in ("mu_s", "mu_c")) + (PAIR,)


def to_si(key: str, value: float, unit: Any, where: str | None = None) -> float:
    """Convert ``value`` given in ``unit`` to the SI unit of parameter ``key`` (model.units);
    errors name ``where`` (default: the key)."""
    spec = ALL_SPECS[key]
    where = where or key
    if unit is None:
        raise ParameterError(f"{where}: no unit given; expected {spec.unit} (or a conversion of it)")
    if isinstance(unit, bool) or not isinstance(unit, (str, int)):
        raise ParameterError(f"{where}: unit {_show(unit)} is not a unit; allowed: {', '.join(units_of(spec.unit))}")
    try:
        return unit_to_si(value, unit, spec.unit, where=where)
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
    # model options (model/structure.py): flags (0 = the model.md model) and their free parameters
    brush_model: float = 0.0
    saturation_model: float = 0.0
    battery_model: float = 0.0
    launch_model: float = 0.0
    I_brush: float = 10.0
    I_brush_ref: float = 50.0
    I_sat: float = 200.0
    I_U_ref: float = 50.0
    I_ramp: float = 1000.0
    T_throttle: float = 0.5
    tyre_model: float = 0.0
    slip_stiffness: float = 20.0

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


def _as_float(value: Any) -> float | None:
    """``value`` as a float (+-inf for an integer beyond the float range); None if not a number."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return None
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def _show(value: Any) -> str:
    """``value`` for a message, short (never the whole of a big list or a huge integer)."""
    if isinstance(value, _Beyond):
        return value.text if len(value.text) <= 30 else f"{value.text[:12]}... ({len(value.text)} characters)"
    if value is None or isinstance(value, bool):
        return {None: "null", True: "true", False: "false"}[value]
    if isinstance(value, (Mapping, list, tuple, set)):
        if not value:
            return "{}" if isinstance(value, Mapping) else "[]"
        n = len(value)
        kind, item = ("a mapping", "key") if isinstance(value, Mapping) else ("a list", "item")
        return f"{kind} ({n} {item}{'s' * (n > 1)})"
    if isinstance(value, (int, np.integer)) and abs(int(value)) >= 10 ** 16:
        v = abs(int(value))  # (str() of an int over 4300 digits raises)
        return f"an integer of {len(str(v))} digits" if v.bit_length() < 13000 else "an integer of over 3900 digits"
    text = repr(float(value)) if isinstance(value, np.floating) else repr(value)
    return text if len(text) <= 60 else text[:50] + "..." + text[-1]


def _keys(keys: Iterable[Any]) -> str:
    """Keys for a message, sorted, as ``['a', 'b']`` (keys of any type)."""
    return "[" + ", ".join(sorted((_show(k) for k in keys), key=str)) + "]"


def _number(value: Any, where: str, allowed: str) -> float:
    """``value`` as a float, else a :class:`ParameterError` naming ``where``, the value and ``allowed``."""
    v = _as_float(value)
    if v is None or math.isnan(v):
        raise ParameterError(f"{where}: value {_show(value)} is not a number; allowed {allowed}")
    if isinstance(value, _Beyond) or (math.isinf(v) and isinstance(value, (int, np.integer))):
        raise ParameterError(f"{where}: value {_show(value)} is beyond the range of a float (about 1.8e308); "
                             f"allowed {allowed}")
    return v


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


# The car file: reading and checking the YAML text.

#: a car file is about 4 kB; a bigger file is refused by its size (stat) before it is read
MAX_FILE_BYTES = 64 * 1024
#: nesting of a car file is 3 levels (section, symbol, field); deeper is refused while parsing
MAX_DEPTH = 6
#: keys and values (YAML nodes) of a car file; the shipped one has 267
MAX_NODES = 5000

_TAG = "tag:yaml.org,2002:"
#: YAML 1.2 core schema scalars (PyYAML resolves YAML 1.1: there ``2e-5`` is text, ``010`` is 8, ``no`` false)
_BOOL_12 = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")
_INT_12 = re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$")
_FLOAT_12 = re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
                       r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$")
#: characters YAML does not allow in a stream (PyYAML's reader refuses the same)
_NOT_TEXT = re.compile("[^\x09\x0a\x0d\x20-\x7e\x85\xa0-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


class _Beyond(float):
    """+-inf read from a number written beyond the float range (``1e400``); keeps the text for messages."""

    def __new__(cls, value: float, text: str) -> "_Beyond":
        self = super().__new__(cls, value)
        self.text = text
        return self


class _Refused(yaml.MarkedYAMLError):
    """Valid YAML that is not a car file (a duplicate key, too deep, an unknown tag ...)."""

    def __init__(self, problem: str, mark: Any) -> None:
        super().__init__(problem=problem, problem_mark=mark)


class CarLoader(yaml.SafeLoader):
    """The YAML loader of car files: YAML 1.2 core scalars (null, true/false, decimal / 0o / 0x
    integers, floats such as ``2e-5``, ``.5``, ``1e300``, ``.inf``; anything else is text), the
    plain tags only (no ``!!binary``, ``!!timestamp``, ``!!set``, merge keys or aliases of
    collections), each key once per mapping, at most :data:`MAX_DEPTH` levels and
    :data:`MAX_NODES` nodes (refused while parsing, before recursion or memory can run away).
    Every refusal is a ``yaml.MarkedYAMLError`` with the line."""

    def __init__(self, stream: Any) -> None:
        super().__init__(stream)
        self._depth = 0
        self._nodes = 0
        self._path: list[str] = []  # keys (and [list index]) from the top to the node being composed
        self._paths: dict[Any, str] = {}  # node -> its key path, for the messages

    def _here(self) -> str:
        """The key path of the node being composed, e.g. ``parameters.R.value`` or ``a[3]``."""
        return "".join(k if k.startswith("[") else "." + k for k in self._path).lstrip(".")

    def _at(self, node: Any = None) -> str:
        """`` at parameters.R.value``: the path of ``node`` (default: of the node being composed)."""
        path = self._paths.get(node, "") if node is not None else self._here()
        return f" at {path}" if path else ""

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()
        self._nodes += 1
        label = (index.value[:40] if isinstance(index, yaml.ScalarNode) else f"[{index}]"
                 if isinstance(index, int) else "?" if index is not None else None)
        if label is not None:
            self._path.append(label)
        try:
            if self._nodes > MAX_NODES:
                raise _Refused(f"more than {MAX_NODES} keys and values{self._at()}; a car file has about 270",
                               event.start_mark)
            target = self.anchors.get(event.anchor) if isinstance(event, yaml.AliasEvent) else None
            if target is not None and not isinstance(target, yaml.ScalarNode):
                raise _Refused(f"alias *{event.anchor}{self._at()} repeats a whole mapping or list; "
                               "allowed: aliases of single values only", event.start_mark)
            nested = isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent))
            if nested and self._depth >= MAX_DEPTH:
                raise _Refused(f"nested deeper than {MAX_DEPTH} levels{self._at()}; a car file has 3 "
                               "(section, symbol, field)", event.start_mark)
            self._depth += int(nested)
            try:
                node = super().compose_node(parent, index)
            finally:
                self._depth -= int(nested)
            self._paths[node] = self._here()
            return node
        finally:
            if label is not None:
                self._path.pop()

    def construct_mapping(self, node: Any, deep: bool = False) -> dict:
        if isinstance(node, yaml.MappingNode):
            first: dict[Any, Any] = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    seen = first.setdefault(key, key_node)
                except TypeError:  # unhashable: the base class refuses it
                    continue
                if seen is not key_node:
                    raise _Refused(f"duplicate key {_show(key)} in {self._paths.get(node) or 'the top level'} "
                                   f"(first at line {seen.start_mark.line + 1}, again at line "
                                   f"{key_node.start_mark.line + 1}); allowed: each key once", key_node.start_mark)
        return super().construct_mapping(node, deep=deep)

    def construct_undefined(self, node: Any) -> Any:
        raise _Refused(f"tag {node.tag.replace(_TAG, '!!')!r}{self._at(node)} is not allowed in a car file; "
                       "allowed: plain values, mappings and lists", node.start_mark)

    def construct_bool_12(self, node: Any) -> bool:
        text = self.construct_scalar(node)
        if not _BOOL_12.match(text):
            raise _Refused(f"{text!r}{self._at(node)} is not a boolean; allowed: true, false", node.start_mark)
        return text.lower() == "true"

    def construct_int_12(self, node: Any) -> int:
        text = self.construct_scalar(node)
        if not _INT_12.match(text):
            raise _Refused(f"{text!r}{self._at(node)} is not an integer", node.start_mark)
        if len(text) > 400:  # beyond any float (and Python's 4300-digit limit of int())
            return _Beyond(-math.inf if text.startswith("-") else math.inf, text)
        base = {"0o": 8, "0x": 16}.get(text[:2], 10)
        return int(text[2:] if base != 10 else text, base)

    def construct_float_12(self, node: Any) -> float:
        text = self.construct_scalar(node)
        if not _FLOAT_12.match(text):
            raise _Refused(f"{text!r}{self._at(node)} is not a number", node.start_mark)
        low = text.lower()
        if low.endswith((".inf", ".nan")):
            return {".nan": math.nan, "-.inf": -math.inf}.get(low, math.inf)
        value = float(text)
        return _Beyond(value, text) if math.isinf(value) else value


CarLoader.yaml_implicit_resolvers = {
    ch: [(tag, rx) for tag, rx in resolvers if tag in (_TAG + "null", _TAG + "yaml")]
    for ch, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
CarLoader.add_implicit_resolver(_TAG + "bool", _BOOL_12, list("tTfF"))
CarLoader.add_implicit_resolver(_TAG + "int", _INT_12, list("-+0123456789"))
CarLoader.add_implicit_resolver(_TAG + "float", _FLOAT_12, list("-+0123456789."))  # after int: 5 stays int
CarLoader.yaml_constructors = {
    t: yaml.SafeLoader.yaml_constructors[t] for t in (_TAG + "null", _TAG + "str", _TAG + "seq", _TAG + "map")}
CarLoader.yaml_constructors.update({None: CarLoader.construct_undefined, _TAG + "bool": CarLoader.construct_bool_12,
                                    _TAG + "int": CarLoader.construct_int_12,
                                    _TAG + "float": CarLoader.construct_float_12})


class CarDumper(yaml.SafeDumper):
    """Writes YAML that :class:`CarLoader` reads back unchanged (1.2 scalars; floats as ``repr``,
    e.g. ``2e-05``; text that would read as a number is quoted)."""


CarDumper.yaml_implicit_resolvers = CarLoader.yaml_implicit_resolvers
#: text PyYAML may fold or drop unless double-quoted (line breaks such as U+0085, tabs, controls)
_QUOTE = re.compile("[^\x20-\x7e\xa0-\ud7ff\ue000-\ufffd]|[\u2028\u2029\ufeff]")
CarDumper.add_representer(str, lambda dumper, s: dumper.represent_scalar(
    _TAG + "str", s, style='"' if _QUOTE.search(s) else None))
CarDumper.add_representer(float, lambda dumper, v: dumper.represent_scalar(
    _TAG + "float", ".nan" if math.isnan(v) else {math.inf: ".inf", -math.inf: "-.inf"}.get(v, repr(v))))


def _unreadable(p: Path, e: Exception) -> ParameterError:
    return ParameterError(f"{p}: cannot read the car file: {getattr(e, 'strerror', None) or e}")


def _too_big(p: Path, size: str) -> ParameterError:
    return ParameterError(f"{p}: the file is {size}; a car file is at most {MAX_FILE_BYTES} bytes "
                          f"({MAX_FILE_BYTES // 1024} kB; the shipped one is about 4 kB): not read")


def _read_text(p: Path) -> str:
    """The text of car file ``p``: its size checked (stat) before reading, UTF-8, no binary data."""
    try:
        size = p.stat().st_size  # pipes and devices report 0: their reading below stops at the limit
    except (OSError, ValueError) as e:  # ValueError: a NUL byte in the path
        raise _unreadable(p, e) from None
    if size > MAX_FILE_BYTES:
        raise _too_big(p, f"{size} bytes ({size / 2 ** 20:.1f} MB)")
    try:
        with p.open("rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except (OSError, ValueError) as e:
        raise _unreadable(p, e) from None
    if len(raw) > MAX_FILE_BYTES:
        raise _too_big(p, f"over {MAX_FILE_BYTES} bytes")
    try:
        text = raw.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError as e:
        line = raw.count(b"\n", 0, e.start) + 1
        raise ParameterError(f"{p}: line {line}: byte 0x{raw[e.start]:02x} is not UTF-8 text (binary data?); "
                             "allowed: a YAML text file in UTF-8") from None
    bad = _NOT_TEXT.search(text)
    if bad:
        line = text.count("\n", 0, bad.start()) + 1
        raise ParameterError(f"{p}: line {line}: character U+{ord(bad.group()):04X} is not text (binary data?); "
                             "allowed: a YAML text file in UTF-8")
    return text


def _yaml_message(p: Path, e: yaml.YAMLError) -> str:
    """One line: the file, the line and column, and what is wrong."""
    if not isinstance(e, yaml.MarkedYAMLError):
        return f"{p}: not valid YAML: {' '.join(str(e).split())}"
    mark = e.problem_mark or e.context_mark
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
    what = " ".join(str(e.problem or e.context).split())
    if isinstance(e, _Refused):
        return f"{p}: {where}{what}"
    if e.context and e.problem:
        what += f" ({' '.join(e.context.split())}" + (f" at line {e.context_mark.line + 1})" if e.context_mark else ")")
    return f"{p}: {where}not valid YAML: {what}"


def read_config_yaml(path: str | Path, error: type[Exception], what: str) -> Any:
    """The YAML document of a config file (plain ``yaml.safe_load``); ``error`` with one line
    naming ``what`` and the file when it cannot be read or parsed."""
    p = Path(path)
    try:
        return yaml.safe_load(p.read_text())
    except OSError as e:
        raise error(f"cannot read {what} {p}: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise error(_yaml_message(p, e)) from None


def read_car_yaml(path: str | Path) -> Any:
    """The YAML data of a car file, read with :class:`CarLoader`.

    Raises
    ------
    ParameterError
        For anything that is not a readable car-file-shaped YAML document; the message starts
        with the path.
    """
    p = Path(path)
    loader = CarLoader(_read_text(p))
    try:
        return loader.get_single_data()
    except yaml.YAMLError as e:
        raise ParameterError(_yaml_message(p, e)) from None
    finally:
        loader.dispose()


def load_car(path: str | Path | None = None) -> Car:
    """Load a car YAML (default: the shipped Table 1 car).

    Raises
    ------
    ParameterError
        For every bad file (and no other exception): one line starting with the path, naming
        the key, the value and what is allowed.
    """
    p = Path(path) if path is not None else default_car_path()
    return car_from_dict(read_car_yaml(p), source=str(p))


def dump_car(car: Car) -> str:
    """The car as YAML text (:func:`car_to_dict`, SI units) that :func:`load_car` reads back unchanged."""
    return yaml.dump(car_to_dict(car), Dumper=CarDumper, sort_keys=False, allow_unicode=True,
                     default_flow_style=None)


# The car file: from its data to a Car.

_TOP = ("name", "description", "parameters", "calibration", "model")
_MODEL_OPTIONS = ("eta_scales_rotor_inertia", "drag_height")
#: what each section holds (for the messages), and what omitting it means
_SECTIONS = {
    "parameters": ("every Table 1 symbol -> {value, uncertainty, unit}", None),
    "calibration": ("R_batt, I_max (and the free parameters of the model options) -> {value, unit}",
                    "R_batt = 0 ohm, I_max = none"),
    "model": ("eta_scales_rotor_inertia (true/false), drag_height (m, null = at the centre of mass) and the "
              "model options of model/structure.py", "the model.md defaults"),
}


def _section(data: Mapping[str, Any], name: str, source: str) -> Mapping[str, Any]:
    """Section ``name`` of a car file: {} if omitted (the defaults), else a non-empty mapping;
    an empty (``calibration:``, ``[]``, ``{}``) or wrong-typed section is refused, never dropped."""
    holds, default = _SECTIONS[name]
    if name not in data and default is not None:
        return {}
    sec = data.get(name)
    if isinstance(sec, Mapping) and sec:
        return sec
    got = ("missing" if name not in data else "empty (null)" if sec is None else "empty ({})"
           if isinstance(sec, Mapping) else f"{_show(sec)}, not a mapping")
    omit = f"; omit '{name}' for {default}" if default else ""
    raise ParameterError(f"{source}: {name}: {got}; allowed: a mapping of {holds}{omit}")


def _text(data: Mapping[str, Any], key: str, default: str, source: str) -> str:
    value = data.get(key, default)
    if isinstance(value, str) or (isinstance(value, int) and not isinstance(value, bool)):
        return str(value)
    raise ParameterError(f"{source}: {key}: {_show(value)} is not text; allowed: a string "
                         f"(omit '{key}' for {default!r})")


def _quantity(entry: Any, key: str, source: str, name: str, fields: tuple[str, ...],
              null_ok: bool = False) -> tuple[float | None, float | None]:
    """(value, uncertainty) in SI of the entry ``name`` (e.g. ``parameters.R``) of parameter ``key``:
    a mapping of ``fields`` (value, [uncertainty,] unit) or a bare number in SI. A null value is
    refused unless ``null_ok`` (I_max: no limit; drag_height: at the centre of mass), then None."""
    spec = ALL_SPECS[key]
    where = f"{source}: {name}"
    shape = "{" + ", ".join(fields) + "}"
    if not isinstance(entry, Mapping):
        if _as_float(entry) is None and entry is not None:
            raise ParameterError(f"{where}: {_show(entry)} is not allowed; allowed: a mapping {shape} or a number "
                                 f"in {spec.allowed()}")
        entry = {"value": entry, "unit": spec.unit}  # bare number: SI implied
    bad = [k for k in entry if k not in fields]
    if bad:
        raise ParameterError(f"{where}: unknown field(s) {_keys(bad)}; allowed: {', '.join(fields)}")
    if "value" not in entry:
        raise ParameterError(f"{where}: no value given; allowed: {shape} with a value in {spec.allowed()}")
    unit = entry.get("unit")
    if entry["value"] is None and null_ok:
        return None, None
    si = to_si(key, _number(entry["value"], where, spec.allowed()), unit, where=where)
    value = spec.check(si, where=f"{source}: ", name=name)
    raw = entry.get("uncertainty")
    if raw is None:
        return value, None
    u = _as_float(raw)
    u = to_si(key, u, unit, where=where) if u is not None and math.isfinite(u) else math.nan
    if not (math.isfinite(u) and u >= 0.0):
        raise ParameterError(f"{where}: uncertainty {_show(raw)} must be a finite number >= 0 ({unit})")
    return value, u


def _parameters(params: Mapping[str, Any], source: str) -> tuple[dict[str, float], dict[str, float]]:
    """Values and uncertainties (SI) of the section ``parameters``."""
    unknown = [k for k in params if k not in TABLE1]
    if unknown:
        raise ParameterError(f"{source}: parameters: unknown parameter(s) {_keys(unknown)}; known: {', '.join(TABLE1)}")
    missing = [k for k in TABLE1 if k not in params]
    if missing:
        raise ParameterError(f"{source}: parameters: missing parameter(s) {missing}; every Table 1 symbol is required")
    values: dict[str, float] = {}
    unc: dict[str, float] = {}
    for key in TABLE1:
        v, u = _quantity(params[key], key, source, f"parameters.{key}", ("value", "uncertainty", "unit"))
        values[key] = v
        if u is not None:
            unc[key] = u
    return values, unc


def _calibration(cal: Mapping[str, Any], source: str) -> dict[str, float]:
    """Values (SI) of the section ``calibration`` (an omitted key keeps its default)."""
    allowed = ("R_batt", "I_max") + tuple(f.name for f in structure.ALL_FREE)
    unknown = [k for k in cal if k not in allowed]
    if unknown:
        raise ParameterError(f"{source}: calibration: unknown key(s) {_keys(unknown)}; allowed: {', '.join(allowed)}")
    values = {}
    for key, entry in cal.items():
        v, _ = _quantity(entry, key, source, f"calibration.{key}", ("value", "unit"), null_ok=key == "I_max")
        if v is not None:  # I_max: null = no current limit
            values[key] = v
    return values


def _model_options(model: Mapping[str, Any], source: str) -> dict[str, float]:
    """Values of the section ``model`` (the choices model.md leaves open)."""
    unknown = [k for k in model if k not in _MODEL_OPTIONS + tuple(o.key for o in structure.OPTIONS)]
    if unknown:
        raise ParameterError(f"{source}: model: unknown model option(s) {_keys(unknown)}; allowed: "
                             f"eta_scales_rotor_inertia (true/false), drag_height (m, null = at the centre of "
                             f"mass), {structure.yaml_keys()}")
    values = structure.flags_from_yaml(model, source)
    if "eta_scales_rotor_inertia" in model:
        v = model["eta_scales_rotor_inertia"]
        if not isinstance(v, bool):
            raise ParameterError(f"{source}: model.eta_scales_rotor_inertia: value {_show(v)} is not allowed; "
                                 "allowed: true or false")
        values["eta_rotor"] = 1.0 if v else 0.0
    h, _ = _quantity(model.get("drag_height"), "h_air", source, "model.drag_height", ("value", "unit"), null_ok=True)
    if h is not None:  # null: the drag acts at the centre of mass
        values["h_air"] = h
        values["drag_at_cog"] = 0.0
    return values


def car_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Car:
    """Build a :class:`Car` from the YAML structure (see config/default_car.yaml).

    Raises
    ------
    ParameterError
        Naming ``source``, the key, the value and what is allowed.
    """
    if not isinstance(data, Mapping):
        got = "empty" if data is None else _show(data)
        raise ParameterError(f"{source}: the top level is {got}; allowed: a mapping of {', '.join(_TOP)}")
    unknown = [k for k in data if k not in _TOP]
    if unknown:
        raise ParameterError(f"{source}: unknown top-level key(s) {_keys(unknown)}; allowed: {', '.join(_TOP)}")
    name = _text(data, "name", "car", source)
    description = _text(data, "description", "", source)
    values, unc = _parameters(_section(data, "parameters", source), source)
    values.update(_calibration(_section(data, "calibration", source), source))
    values.update(_model_options(_section(data, "model", source), source))
    try:
        p = CarParams(**values)
    except ParameterError as e:
        raise ParameterError(f"{source}: {e}") from None
    # mu_s and mu_c are one input: its uncertainty is mu_s's (they scale together)
    if "mu_s" in unc:
        unc[PAIR] = unc.pop("mu_s")
        unc.pop("mu_c", None)
    return Car(params=p, uncertainty=unc, name=name, description=description)


def car_to_dict(car: Car) -> dict[str, Any]:
    """Inverse of :func:`car_from_dict` (SI units)."""
    params = {}
    for s in SPECS:
        e: dict[str, Any] = {"value": getattr(car.params, s.symbol), "unit": s.unit}
        key = PAIR if s.symbol in ("mu_s", "mu_c") else s.symbol
        if key in car.uncertainty:
            u = car.uncertainty[key]
            if s.symbol == "mu_c":  # same relative uncertainty as mu_s
                u = u * (car.params.mu_c / car.params.mu_s)  # (mu_c / mu_s <= 1: no overflow)
            e["uncertainty"] = u
        params[s.symbol] = e
    cal = {"R_batt": {"value": car.params.R_batt, "unit": "ohm"},
           "I_max": {"value": None if math.isinf(car.params.I_max) else car.params.I_max, "unit": "A"}}
    model = {"eta_scales_rotor_inertia": car.params.eta_rotor >= 0.5,
             "drag_height": None if car.params.drag_at_cog >= 0.5 else {"value": car.params.h_air, "unit": "m"}}
    choices, free = structure.yaml_of(car.params)
    model.update(choices)
    cal.update({k: {"value": v, "unit": ALL_SPECS[k].unit} for k, v in free.items()})
    return {"name": car.name, "description": car.description, "parameters": params, "calibration": cal,
            "model": model}


# the option registry (structure.py) agrees with the packed vector and CarParams
for _f in structure.BASE_FREE + structure.ALL_FREE:
    assert _f.name in IDX and ALL_SPECS[_f.name].unit == _f.unit, _f
for _f in structure.ALL_FREE:  # CarParams' default is the study default, the study range is legal
    assert CarParams.__dataclass_fields__[_f.name].default == _f.default, _f
    assert ALL_SPECS[_f.name].check(_f.lo) == _f.lo and ALL_SPECS[_f.name].check(_f.hi) == _f.hi, _f
for _o in structure.OPTIONS:
    assert _o.choices[0].flag == 0.0 and ALL_SPECS[_o.param].hi >= max(c.flag for c in _o.choices), _o.key
