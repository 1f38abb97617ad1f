"""Issue 24: the model never reports a broken run as reached, over every declared range and option.

The three cases of the issue (a stiff slip-curve tyre reached with a broken balance, tanh
saturation with a large I_sat that never moved the car, a tiny inductance whose output current
overshot I_max) and a property test: cars with every parameter drawn from its whole declared range
(params.ALL_SPECS; log-uniform across the decades of ranges that span them) under every combination
of the model options (model/structure.py), each run ending with a reason or reaching its target;
reached runs close their energy balance to 1e-3 with no loss below zero; no reported current above
I_max. RACECAR_RANGE_CARS sets the number of cars (default 540: 5 per combination; the issue's
long run: 20000).
"""
from __future__ import annotations

import itertools
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event as note, given, settings, strategies as st

from racecar_sim_ros.model import Event, energy_balance, load_car, simulate
from racecar_sim_ros.model import kernel as K
from racecar_sim_ros.model.params import ALL_SPECS, PARAM_NAMES, CarParams, ParameterError
from racecar_sim_ros.model.sim import LOSSES, REASONS, step_budget
from racecar_sim_ros.model.structure import OPTIONS, with_structure

CAR = load_car().params
#: the stiff slip-curve car of the issue (every value inside its declared range)
STIFF_SLIP = dict(l_f=2.1014, l_b=1.90633, w=4.10529, m0=2523.14, m_f=600.563, m_b=731.936, J_f=13.9917,
                  J_r=26.1847, eta=0.150682, R=0.291867, mu_bearing=0.620752, d=0.245746, R_r=188.572,
                  M_res=6332.52, L_sr=1.90585, L_s=8.36661, mu_s=4.65614, mu_c=2.84439, R_batt=19.4874,
                  eta_rotor=0.223869, battery_model=1.0, I_U_ref=65239.8, tyre_model=1.0, slip_stiffness=6515.58)
#: reported current above I_max allowed for: the limiter's switch is located to 1e-12 s
I_TOL_REL = 1e-6


def balance_closes(r, p) -> dict:
    """The energy balance of run r: closes to 1e-3 of the supply, no loss below zero (rounding)."""
    b = energy_balance(r, p)
    assert all(math.isfinite(v) for v in b.values()), b
    for k in LOSSES:
        assert b[k] >= -1e-12 * abs(b["supply"]), (k, b)
    assert abs(b["sum"] - b["supply"]) <= 1e-3 * abs(b["supply"]) + 1e-9, b
    return b


def current_within_limit(r, p) -> float:
    peak = float(np.max(r.signals["I"]))
    if math.isfinite(p.I_max):
        assert peak <= p.I_max * (1.0 + I_TOL_REL), (peak, p.I_max)
    return peak


# ------------------------------------------------------------------------------ the three cases

def test_stiff_slip_curve_is_never_reached_with_a_broken_balance():
    # before: reached=True at t = 0.00088 s, v = 267.8 m/s, supply 75,244 J against a kinetic
    # energy of 138,267,259 J (relative error 86,484), with negative E_roll and E_slip
    p = CAR.replace(**STIFF_SLIP)
    r = simulate(p, Event("distance", 0.00917, 75.56))
    assert r.code in REASONS and r.reason
    # now: the car (centre of mass 4.1 m above the axles, M_res 6.3 kN*m) tips over at t = 1.05 ms,
    # v 1.3 mm/s, supply 105 kJ, the balance closed to 8e-6: the unresolved steps that invented the
    # speed are shortened, not taken
    assert not r.reached and r.code == K.R_TIPPED, r.reason
    b = balance_closes(r, p)
    assert b["kinetic"] < 1.0 and r.final_state["v"] < 0.01 and r.t[-1] < 0.002, (b, r.final_state)


@pytest.mark.parametrize("extra", [{}, {"brush": "linear", "battery": "terminal", "tyre": "slip_curve"}],
                         ids=["tanh_ramp", "tanh_ramp_linear_terminal_slip"])
def test_tanh_saturation_tends_to_the_base_motor(extra):
    # before: I_sat = 1e6 A ended "step budget exhausted ... s 0.00 m" after 160,000 steps (the
    # magnetic energy lost its digits); with the extra options I_sat = 1e5 A was a numerical failure
    structure = {"saturation": "tanh", "launch": "current_ramp", **extra}
    base = simulate(with_structure(CAR, {**structure, "saturation": "none"}), Event.distance(100))
    assert base.reached
    times = {}
    for I_sat in (1e5, 1e6):
        p = with_structure(CAR, structure, {"I_sat": I_sat})
        r = simulate(p, Event.distance(100))
        assert r.reached, (I_sat, r.reason)
        balance_closes(r, p)
        times[I_sat] = r.event_time
    # I_sat -> inf is the base motor: the tanh knee at 1e5 A is already far above any current here
    assert abs(times[1e6] - base.event_time) < 1e-4, (times, base.event_time)
    assert abs(times[1e5] - base.event_time) < 1e-3, (times, base.event_time)
    if not extra:
        assert times[1e5] == pytest.approx(9.8803, abs=5e-4)  # the figure


@pytest.mark.parametrize("L_s", [3e-6, 1e-7, 1e-9, 1e-300])
def test_tiny_inductance_reports_no_current_above_the_limit(L_s):
    # before: peak I 10112.8 A at L_s = 1e-9 H against I_max 235.1 A (1 % over at 3 uH, 42 % at
    # 0.1 uH, 9.9e297 A at 1e-300 H): the output grid's Hermite cubic invented it
    p = CAR.replace(L_s=L_s, L_r=0.0)
    r = simulate(p, Event.distance(100))
    assert r.reached, r.reason
    balance_closes(r, p)
    peak = current_within_limit(r, p)
    assert peak == pytest.approx(p.I_max, rel=1e-6)
    assert f"peak I {p.I_max:.1f} A" in r.summary()
    every_step = simulate(p, Event.distance(100), record_dt=None)
    assert float(np.max(every_step.signals["I"])) == pytest.approx(peak, rel=1e-6)


# ------------------------------------------------------------------ property: every declared range

#: every combination of the model options' choices, as {option key: choice name}
COMBINATIONS = [dict(zip([o.key for o in OPTIONS], names))
                for names in itertools.product(*[[c.name for c in o.choices] for o in OPTIONS])]
N_CARS = int(os.environ.get("RACECAR_RANGE_CARS", "540"))
PER_COMBINATION = max(1, math.ceil(N_CARS / len(COMBINATIONS)))
#: the option flags (set by the combination), and mu_c (drawn as a fraction of mu_s)
_NOT_DRAWN = {o.param for o in OPTIONS} | {"mu_c"}


def _declared(name: str):
    """Floats of parameter ``name``'s whole declared range: uniform over it, log-uniform over its
    decades (down to 1e-12 of its top where it starts at 0) and its closed ends."""
    s = ALL_SPECS[name]
    hi = s.hi if math.isfinite(s.hi) else 1e6
    uniform = st.floats(s.lo, hi, exclude_min=s.lo_open, exclude_max=s.hi_open and hi == s.hi)
    floor = s.lo if s.lo > 0 else hi * 1e-12
    parts = [uniform]
    if hi / floor > 100.0:
        parts.append(st.floats(math.log10(floor), math.log10(hi)).map(lambda x: min(max(10.0 ** x, floor), hi)))
    parts += [st.just(e) for e, open_ in ((s.lo, s.lo_open), (s.hi, s.hi_open)) if not open_]
    return st.one_of(parts)


@st.composite
def cars(draw, structure):
    """A legal car of ``structure``: every other parameter from its whole declared range, or half
    of the time one to eight of them and the rest the published car's (a car far from it in every
    direction at once rarely moves: it tips, or draws no current); mu_c a fraction of mu_s, L_s + L_r
    > 0 (params.py's rules)."""
    names = [n for n in PARAM_NAMES if n not in _NOT_DRAWN]
    drawn = set(names) if draw(st.booleans()) else set(
        draw(st.lists(st.sampled_from(names), min_size=1, max_size=8, unique=True)))
    values = {n: draw(_declared(n)) if n in drawn else getattr(CAR, n) for n in names}
    values["mu_c"] = values["mu_s"] * draw(st.sampled_from([CAR.mu_c / CAR.mu_s, 1.0]) | st.floats(0.0, 1.0))
    if not values["mu_c"] > 0.0:
        values["mu_c"] = values["mu_s"]
    assume(values["L_s"] + values["L_r"] > 0.0)
    try:
        return with_structure(CarParams(**values), structure)
    except ParameterError:
        assume(False)


events = st.one_of(
    st.builds(lambda d, t: Event.distance(d, t_max=t), st.floats(-3.0, 2.5).map(lambda x: 10.0 ** x),
              st.floats(0.5, 20.0)),
    st.builds(lambda v, t: Event("speed", v, t_max=t), st.floats(-2.0, 1.7).map(lambda x: 10.0 ** x),
              st.floats(0.5, 20.0)))


def check_run(p: CarParams, event: Event):
    """One run of the property: a known end with its reason; a reached run closes its balance
    with no loss below zero; no reported current above I_max."""
    r = simulate(p, event)
    assert r.code in REASONS and r.reached == (r.code == K.R_REACHED), r.code
    assert r.reason and (r.reached or r.reason != REASONS[K.R_REACHED])
    assert r.n_steps <= step_budget(event, r.dt)[0]
    assert r.t[-1] <= event.t_max + 1e-9
    assert all(math.isfinite(v) for v in r.final_state.values()), r.final_state
    if r.reached:
        balance_closes(r, p)
    current_within_limit(r, p)
    note(f"{event.kind}: {r.reason.split(':')[0]}")  # --hypothesis-show-statistics
    return r


@pytest.mark.timeout(1800)
@pytest.mark.parametrize("structure", COMBINATIONS, ids=["-".join(c.values()) for c in COMBINATIONS])
def test_every_declared_car_ends_well(structure):
    @settings(max_examples=PER_COMBINATION, derandomize=True, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    @given(p=cars(structure), event=events)
    def run(p, event):
        check_run(p, event)

    run()
