"""Model structure: the physically motivated options of the model, off or on by a ``model:`` key.

The published figures of Szántó, Ádámkó, Sziki (Appl. Sci. 2025, 15, 6889) are met by the
model.md equations in one point only (issue 15); each option here is one physical hypothesis
about the original model, chosen by a key of the car file's ``model:`` section::

    model:
      brush: linear          # constant | saturating | linear
      saturation: froelich   # none | froelich | tanh
      battery: terminal      # emf | terminal
      launch: current_ramp   # limit | current_ramp | throttle_ramp
      tyre: slip_curve       # grip_slide | slip_curve
    calibration:
      I_brush_ref: {value: 40, unit: A}   # a free parameter of a chosen option

The first choice of every option is the model.md model (a car file without the key runs it,
bit for bit). An option is a flag in the packed parameter vector (``<option>_model``, the number
of the choice), so one batch can mix structures; the choices' *free parameters* (Table 1 does not
give them: the study calibrates them, like R_batt and I_max) are ordinary entries of
:data:`params.PARAM_NAMES` and live in the ``calibration:`` section. They are not sensitivity
inputs: the 29 inputs of Table 1 stay the inputs. Table 1 values are never changed.

The equations of each choice are in the ``doc`` of its :class:`Choice` and in :mod:`.rhs`
(``brush_voltage``, ``field_flux``, ``dynamic_inductance``, ``magnetic_energy``, ``battery_emf``,
``throttle``, ``current_limit``, ``tyre_curve``, ``tyre_slip``, ``slip_rates``).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

from racecar_sim_ros.model.errors import ParameterError


@dataclass(frozen=True)
class FreeParam:
    """A parameter Table 1 does not give, fitted by the study (SI unit; the study's range)."""

    name: str  # a PARAM_NAMES entry, e.g. "I_brush"
    unit: str
    lo: float
    hi: float
    default: float
    doc: str


@dataclass(frozen=True)
class Choice:
    name: str  # YAML value, e.g. "constant", "linear"
    flag: float  # value of the option's flag parameter in the packed vector
    free: tuple[FreeParam, ...]
    doc: str


@dataclass(frozen=True)
class ModelOption:
    key: str  # YAML key under model:, e.g. "brush"
    param: str  # the flag's PARAM_NAMES entry
    choices: tuple[Choice, ...]  # choices[0] = the model.md model
    doc: str

    def choice(self, name: str) -> Choice:
        for c in self.choices:
            if c.name == name:
                return c
        raise KeyError(name)


#: the free parameters of the model.md structure (the calibration of today's model)
BASE_FREE: tuple[FreeParam, ...] = (
    FreeParam("R_batt", "ohm", 0.0, 0.2, 0.0658, "internal resistance of the battery (Thevenin source)"),
    FreeParam("I_max", "A", 100.0, 600.0, 235.1, "controller current limit (inf = none)"),
)

_I_BRUSH = FreeParam(
    "I_brush", "A", 1.0, 200.0, 10.0,
    "current scale of the saturating brush voltage: U_b(I) = U_brush*(1 - exp(-I/I_brush)) reaches "
    "63 % of U_brush at I_brush")
_I_BRUSH_REF = FreeParam(
    "I_brush_ref", "A", 10.0, 500.0, 50.0,
    "current at which the linear brush voltage U_b(I) = U_brush*I/I_brush_ref equals U_brush (Table 1's "
    "brush voltage is then the value measured at that current)")
_I_SAT = FreeParam(
    "I_sat", "A", 30.0, 3000.0, 200.0,
    "saturation current of the series motor: the field flux reaches half (Froelich) or 76 % (tanh) of "
    "its unsaturated extrapolation L*I at I = I_sat; I_sat -> inf is the model.md motor")
_I_U_REF = FreeParam(
    "I_U_ref", "A", 0.0, 300.0, 50.0,
    "battery current at which Table 1's terminal voltage U was measured: EMF = U + R_batt*I_U_ref")
_I_RAMP = FreeParam(
    "I_ramp", "A/s", 100.0, 20000.0, 1000.0,
    "rate of the controller's soft start: the current limit rises as I_ramp*t until I_max")
_T_THROTTLE = FreeParam(
    "T_throttle", "s", 0.02, 3.0, 0.5,
    "time over which the driver opens the throttle: duty D(t) = min(1, t/T_throttle)")

BRUSH = ModelOption("brush", "brush_model", (
    Choice("constant", 0.0, (), "model.md eq. 9: a constant drop U_brush whenever I > 0"),
    Choice("saturating", 1.0, (_I_BRUSH,),
           "U_b(I) = U_brush*(1 - exp(-I/I_brush)): the contact drop of carbon brushes rises with the current "
           "density and levels off at U_brush (the classic brush characteristic, e.g. Say, 'The Performance and "
           "Design of DC Machines'); U_brush = the plateau"),
    Choice("linear", 2.0, (_I_BRUSH_REF,),
           "U_b(I) = U_brush*I/I_brush_ref: an ohmic brush contact (resistance U_brush/I_brush_ref), U_brush "
           "measured at the current I_brush_ref (the paper advises measuring 'the brush voltage as a function "
           "of the intensity of the current'; Table A1 has U_brush eight times stronger per volt than U, "
           "which a drop growing with the launch current gives)"),
), "brush voltage as a function of the motor current (losses U_b(I)*I; the brushes conduct only forward)")

SATURATION = ModelOption("saturation", "saturation_model", (
    Choice("none", 0.0, (), "model.md eq. 9: linear magnetic circuit, M = L_sr*I^2, EMF = L_sr*omega_m*I"),
    Choice("froelich", 1.0, (_I_SAT,),
           "Froelich's magnetisation curve phi(I) = I/(1 + I/I_sat) (as model.md's L_sr(I) = L_sr/(1 + I/I_sat)); "
           "the series field saturates at launch currents (Hadziselimovic et al., 'Magnetically nonlinear "
           "dynamic model of a series wound DC motor', Przeglad Elektrotechniczny 87, 2011, ref. 45 of the "
           "paper)"),
    Choice("tanh", 2.0, (_I_SAT,), "a sharper knee: phi(I) = I_sat*tanh(I/I_sat)"),
), "magnetic saturation of the series motor: one flux function phi(I) (A; phi = I unsaturated) gives the "
   "torque M = L_sr*phi(I)*I and the back-EMF L_sr*phi(I)*omega_m (so M*omega_m = EMF*I), and the stator's "
   "flux linkage L_s*phi(I): dynamic inductance L_d(I) = L_s*phi'(I) + L_r (the armature's self-inductance "
   "crosses the air gap in the quadrature axis and stays unsaturated), magnetic energy W = integral of "
   "I dpsi = L_s*int_0^I i*phi'(i) di + L_r*I^2/2. Table 1's L_sr, L_s are the unsaturated (small-current) "
   "dynamic inductances.")

BATTERY = ModelOption("battery", "battery_model", (
    Choice("emf", 0.0, (), "model.md eq. 10: U is the battery EMF V_batt, U_term = U - R_batt*I"),
    Choice("terminal", 1.0, (_I_U_REF,),
           "U is the measured terminal voltage at the battery current I_U_ref (the paper's nomenclature has "
           "both V_batt, the EMF, with R_batt, and U, 'the battery terminal voltage'): V_batt = U + "
           "R_batt*I_U_ref, U_term = V_batt - R_batt*I. I_U_ref = 0 is the model.md battery."),
), "what Table 1's U means for the Thevenin battery (a measured supply replaces the battery either way)")

LAUNCH = ModelOption("launch", "launch_model", (
    Choice("limit", 0.0, (), "model.md: the controller holds the current at I_max (ideal chopper) from the start"),
    Choice("current_ramp", 1.0, (_I_RAMP,),
           "soft start of the controller: the current limit rises as I_lim(t) = min(I_max, I_ramp*t); while "
           "limited the chopper makes the current follow it (dI/dt = I_ramp), and lets go when the motor's "
           "own dI/dt falls below the limit's"),
    Choice("throttle_ramp", 2.0, (_T_THROTTLE,),
           "the driver opens the throttle over T_throttle: an ideal chopper of duty D(t) = min(1, t/T_throttle) "
           "gives the motor D*U_b and draws D*I from the battery (U_b = the battery's terminal voltage at "
           "the current D*I); the current limit I_max stays on top"),
), "how the controller and the driver launch the car")

_SLIP_STIFFNESS = FreeParam(
    "slip_stiffness", "1", 5.0, 60.0, 20.0,
    "longitudinal slip stiffness per unit normal load, dmu/dkappa at kappa = 0 (Pacejka's B*C*D; "
    "C_Fkappa/F_z ~ 15-30 for car tyres): with Table 1's mu_s, mu_c it puts the peak of the slip curve "
    "at kappa_peak = C*mu_s*tan(pi/(2C))/slip_stiffness (0.13 at the default)")

TYRE = ModelOption("tyre", "tyre_model", (
    Choice("grip_slide", 0.0, (), "model.md: an axle rolls (omega*R = v, static friction up to mu_s*F_n) or "
           "slides (F = mu_c*F_n against the slip), with switches between the two"),
    Choice("slip_curve", 1.0, (_SLIP_STIFFNESS,),
           "F = mu(kappa)*F_n on each axle, the longitudinal slip kappa = (omega*R - v)/max(|v|, v_eps) "
           "(v_eps = rhs.V_SLIP_EPS = 0.5 m/s: the usual regularisation of the slip at standstill, below it the slip speed "
           "itself is the measure), the wheel speeds are free states (the unpowered front axle rolls by the "
           "same curve). mu is the magic formula with E = 0 (Pacejka, 'Tyre and Vehicle Dynamics', 3rd ed. "
           "2012, sect. 4.3.2): mu = D*sin(C*atan(B*kappa)), peak D = mu_s, the sliding value mu_c at large "
           "slip (C = 2 - (2/pi)*asin(mu_c/mu_s), Pacejka's shape factor from the asymptote y_a), "
           "B = slip_stiffness/(C*D). The slip loss is F*(omega*R - v) >= 0. No grip/slide switches: an "
           "axle's output sliding_f/b is 1 past the curve's peak"),
), "how a tyre transmits its longitudinal force: the model.md grip/slide switch or a continuous slip curve")

#: every option with working physics, in the order the study sees them
OPTIONS: tuple[ModelOption, ...] = (BRUSH, SATURATION, BATTERY, LAUNCH, TYRE)
_BY_KEY = {o.key: o for o in OPTIONS}
#: every free parameter of every choice (a name once)
ALL_FREE: tuple[FreeParam, ...] = tuple({f.name: f for o in OPTIONS for c in o.choices for f in c.free}.values())

#: the study default of every free parameter (also CarParams' default: params.py checks)
DEFAULTS = {f.name: f.default for f in ALL_FREE}


def option(key: str) -> ModelOption:
    """The option of YAML key ``key`` (ParameterError naming the allowed keys)."""
    if key not in _BY_KEY:
        raise ParameterError(f"model option {key!r} unknown; allowed: {', '.join(_BY_KEY)}")
    return _BY_KEY[key]


def _choice_of(opt: ModelOption, flag: float) -> Choice:
    """The choice of a flag value (the nearest whole number, as the kernels read it)."""
    for c in opt.choices:
        if c.flag == math.floor(flag + 0.5):
            return c
    raise ParameterError(f"{opt.param} = {flag!r} is no choice of model option {opt.key!r}; allowed: "
                         + ", ".join(f"{c.flag:g} ({c.name})" for c in opt.choices))


def structure_of(params: "CarParams") -> dict[str, str]:
    """{option key: choice name} of ``params``."""
    return {o.key: _choice_of(o, getattr(params, o.param)).name for o in OPTIONS}


def check_choice(key: str, value: Any, where: str = "model.") -> Choice:
    """The choice ``value`` of option ``key``, or one ParameterError naming the key, the value and
    the allowed choices."""
    opt = option(key)
    names = [c.name for c in opt.choices]
    if isinstance(value, str) and value in names:
        return opt.choice(value)
    shown = {None: "null", True: "true", False: "false"}.get(value, None) if isinstance(value, (bool, type(None))) \
        else repr(value)[:40]
    raise ParameterError(f"{where}{key}: value {shown} is not allowed; allowed: {', '.join(names)} "
                         f"(omit '{key}' for {names[0]})")


def with_structure(params: "CarParams", structure: Mapping[str, str],
                   free: Mapping[str, float] | None = None) -> "CarParams":
    """``params`` with the choices ``structure`` ({option key: choice name}; options not named keep
    theirs) and free parameter values ``free`` (SI; names of :func:`free_params`, others refused)."""
    if not isinstance(structure, Mapping):
        raise ParameterError(f"structure: {structure!r} is not a mapping of option key -> choice name")
    changes: dict[str, float] = {}
    for key, name in structure.items():
        opt = option(key)
        changes[opt.param] = check_choice(key, name, where="structure.").flag
    if free:
        allowed = {f.name for f in free_params({**structure_of(params), **structure})}
        bad = [k for k in free if k not in allowed]
        if bad:
            raise ParameterError(f"free parameter(s) {sorted(bad)} not of this structure; allowed: "
                                 f"{', '.join(sorted(allowed))}")
        changes.update({k: float(v) for k, v in free.items()})
    return dataclasses.replace(params, **changes)


def free_params(structure: Mapping[str, str]) -> tuple[FreeParam, ...]:
    """BASE_FREE + the free parameters of the chosen choices (options not named: their choices[0])."""
    out = list(BASE_FREE)
    for opt in OPTIONS:
        c = check_choice(opt.key, structure.get(opt.key, opt.choices[0].name), where="structure.")
        out += [f for f in c.free if f.name not in {g.name for g in out}]
    return tuple(out)


# --- the car file (called by params.car_from_dict / car_to_dict) -------------------------------

def yaml_keys() -> str:
    """The model: keys of the options and their choices, for messages."""
    return ", ".join(f"{o.key} ({' | '.join(c.name for c in o.choices)})" for o in OPTIONS)


def flags_from_yaml(model: Mapping[str, Any], source: str) -> dict[str, float]:
    """The flag values of the option keys in a ``model:`` section (other keys are ignored here)."""
    out = {}
    for key in OPTIONS:
        if key.key in model:
            try:
                out[key.param] = check_choice(key.key, model[key.key]).flag
            except ParameterError as e:
                raise ParameterError(f"{source}: {e}") from None
    return out


def yaml_of(params: "CarParams") -> tuple[dict[str, str], dict[str, float]]:
    """(model: keys, calibration: free parameter values) that give ``params`` back: the choice of
    every option, and the free parameters of the chosen choices or different from their default."""
    structure = structure_of(params)
    active = {f.name for f in free_params(structure)}
    free = {f.name: getattr(params, f.name) for f in ALL_FREE
            if f.name in active or getattr(params, f.name) != DEFAULTS[f.name]}
    return structure, free

