"""Why an input weighs what it weighs in Table A1: the model term that carries its influence, that
term's size in the nominal run, and the size the published A1 would require (docs/table_a1.md).

For a term small against the forces (or voltages) it joins, the output change it causes is
proportional to its size, so the published A1 requires the term ``published / ours`` times its size
in our run. The two outputs of the screen are tied at the event by dv/v = (a t*/v) * dt/t
(:func:`output_factor`). No ROS imports.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from racecar_sim_ros.analysis.sensitivity.screen import screen
from racecar_sim_ros.analysis.sensitivity.settings import SensitivityError
from racecar_sim_ros.model.params import Car, CarParams
from racecar_sim_ros.model.published import published_a1_a2
from racecar_sim_ros.model.sim import DEFAULT_DT, Event, SimResult, simulate

G = 9.81  # m/s^2, as model.md
#: the inputs whose published A1 is more than 3x off ours (issue 29), in the issue's order
TERM_INPUTS = ("L_r", "L_s", "d", "mu_bearing", "w", "l_b", "l_f", "U_brush", "J_f", "eta")
#: screened beside them for the ratios of the table (U: the supply per volt; m0: the mass)
CONTEXT_INPUTS = ("U", "m0")


@dataclass(frozen=True)
class Term:
    """The term of model.md that carries an input's influence, and what its size is measured against."""

    what: str
    reference: str
    unit: str
    size: Callable[[CarParams, SimResult], tuple[float, float]]  # (size in unit, reference in unit)


def _mean(r: SimResult, x: np.ndarray) -> float:
    """Time mean of ``x`` over the run (trapezoid over the recorded times)."""
    t = r.t
    return float(np.trapezoid(x, t) / (t[-1] - t[0]))


def _inductive(name: str) -> Callable[[CarParams, SimResult], tuple[float, float]]:
    return lambda p, r: (_mean(r, np.abs(getattr(p, name) * r["dI_dt"])), p.U)


def _bearing(p: CarParams, r: SimResult) -> tuple[float, float]:
    return _mean(r, (r["M_bear_f"] + r["M_bear_b"]) / p.R), _mean(r, r["F_tb"])


def _transfer(p: CarParams, r: SimResult) -> tuple[float, float]:
    dn = p.w * (p.m0 * r["a"] + r["F_air"]) / (p.l_f + p.l_b)
    return _mean(r, np.abs(dn) * abs(p.mu_roll_b - p.mu_roll_f)), _mean(r, r["F_tb"])


def _split(p: CarParams, r: SimResult) -> tuple[float, float]:
    n_b = p.m0 * G * p.l_f / (p.l_f + p.l_b)
    return n_b * abs(p.mu_roll_b - p.mu_roll_f), _mean(r, r["F_tb"])


def equivalent_mass(p: CarParams) -> float:
    """kg: the car's mass with its rotating parts reflected to the road (model.md eqs. 3-6)."""
    return (p.m0 + p.m_f + p.m_b + (p.J_f + p.J_b) / p.R ** 2
            + (p.eta if p.eta_rotor else 1.0) * p.i12 ** 2 * p.J_r / p.R ** 2)


def _limited(p: CarParams, r: SimResult) -> tuple[float, float]:
    return 100.0 * _mean(r, r["current_limited"]), 100.0


TERMS = {
    "L_r": Term("L_r*dI/dt in eq. 9 (rotor's inductive voltage)", "U", "V", _inductive("L_r")),
    "L_s": Term("L_s*dI/dt in eq. 9 (stator's inductive voltage)", "U", "V", _inductive("L_s")),
    "d": Term("bearing torques mu_bearing*(d/2)*|load| / R (eq. 8)", "tractive force F_tb", "N", _bearing),
    "mu_bearing": Term("bearing torques mu_bearing*(d/2)*|load| / R (eq. 8)", "tractive force F_tb", "N", _bearing),
    "w": Term("weight transfer w*(m0*a+F_air)/l x (mu_roll_b-mu_roll_f) (eqs. 4, 7)", "tractive force F_tb", "N",
              _transfer),
    "l_b": Term("static load split N_b x (mu_roll_b-mu_roll_f) (eqs. 4, 7)", "tractive force F_tb", "N", _split),
    "l_f": Term("static load split N_b x (mu_roll_b-mu_roll_f) (eqs. 4, 7)", "tractive force F_tb", "N", _split),
    "U_brush": Term("brush drop U_brush in eq. 9", "U", "V", lambda p, r: (p.U_brush, p.U)),
    "J_f": Term("front-wheel inertia J_f/R^2 in the equivalent mass (eq. 5)", "equivalent mass", "kg",
                lambda p, r: (p.J_f / p.R ** 2, equivalent_mass(p))),
    "eta": Term("eta in the wheel torque eta*i12*M_motor: the run's share at the current limit, where the "
                "drive force scales 1:1 with eta", "run time", "%", _limited),
}


@dataclass
class TermRow:
    name: str
    term: str
    reference: str
    unit: str
    size: float  # the term's time mean over the nominal run (unit)
    size_rel_pct: float  # against the reference, %
    a1_time_pct: float  # our A1 with output event_time
    a1_speed_pct: float  # our A1 with output speed_at_t_star
    a1_published_pct: float
    ratio: float  # published / ours (event_time)
    required_rel_pct: float  # size_rel_pct x ratio: the term the published A1 requires (first order)


@dataclass
class A1Terms:
    rows: list[TermRow]
    context: dict[str, tuple[float, float, float]]  # U, m0: (A1 time, A1 speed, A1 published)
    t_star: float  # s
    v_star: float  # m/s
    a_star: float  # m/s^2, at the event
    factor: float  # a t*/v at the event: predicted A1(speed) / A1(time)
    measured_factor: float  # median of A1(speed) / A1(time) over the screened inputs above 1e-3 %

    def text(self) -> str:
        lines = [f"event at t* = {self.t_star:.4f} s, v = {self.v_star * 3.6:.2f} km/h, a = {self.a_star:.4g} m/s^2: "
                 f"a t*/v = {self.factor:.3f} (dv/v = a t*/v x dt/t); measured A1(speed)/A1(time), median: "
                 f"{self.measured_factor:.3f}",
                 f"{'input':<10} {'A1 time':>8} {'A1 speed':>8} {'A1 publ':>8} {'publ/ours':>9} "
                 f"{'term size':>11} {'% of ref':>9} {'required %':>10}  term (reference)"]
        for r in self.rows:
            lines.append(f"{r.name:<10} {r.a1_time_pct:>8.4g} {r.a1_speed_pct:>8.4g} {r.a1_published_pct:>8.4g} "
                         f"{r.ratio:>9.3g} {r.size:>9.4g} {r.unit:<1} {r.size_rel_pct:>9.3g} {r.required_rel_pct:>10.3g}"
                         f"  {r.term} ({r.reference})")
        for n, (t, s, p) in self.context.items():
            lines.append(f"{n:<10} {t:>8.4g} {s:>8.4g} {p:>8.4g} {p / t if t else math.nan:>9.3g}  (context)")
        return "\n".join(lines)


def output_factor(r: SimResult) -> tuple[float, float, float, float]:
    """(t*, v, a, a t*/v) at the event of the nominal run ``r``: a +x % change of the event time
    goes with a -x * a t*/v % change of the speed at the nominal t* (first order)."""
    t, v, a = float(r.event_time), float(r["v"][-1]), float(r["a"][-1])
    return t, v, a, a * t / v


def explain_a1(car: Car, event: Event | None = None, dt: float = DEFAULT_DT) -> A1Terms:
    """The table of docs/table_a1.md for ``car`` (default event: 0 -> 40 km/h)."""
    event = Event.speed_kmh(40.0) if event is None else event
    names = list(TERM_INPUTS + CONTEXT_INPUTS)
    a1 = {out: {x.name: x.a1_pct for x in screen(car, event=event, output=out, inputs=names, dt=dt).rows}
          for out in ("event_time", "speed_at_t_star")}
    nominal = simulate(car.params, event, dt=dt, record_dt=1e-3)
    if not nominal.reached:
        raise SensitivityError(f"the nominal run does not complete {event.describe()}: {nominal.reason}")
    t, v, a, factor = output_factor(nominal)
    pub = {n: a1p for n, a1p, _ in published_a1_a2()}
    rows = []
    for n in TERM_INPUTS:
        term = TERMS[n]
        size, ref = term.size(car.params, nominal)
        rel = 100.0 * size / ref
        ratio = pub[n] / a1["event_time"][n] if a1["event_time"][n] > 0 else math.inf
        rows.append(TermRow(n, term.what, term.reference, term.unit, size, rel, a1["event_time"][n],
                            a1["speed_at_t_star"][n], pub[n], ratio, rel * ratio))
    ratios = [a1["speed_at_t_star"][n] / a1["event_time"][n] for n in names if a1["event_time"][n] > 1e-3]
    context = {n: (a1["event_time"][n], a1["speed_at_t_star"][n], pub[n]) for n in CONTEXT_INPUTS}
    return A1Terms(rows, context, t, v, a, factor, float(np.median(ratios)))
