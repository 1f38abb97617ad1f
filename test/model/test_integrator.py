"""The integrator's accuracy over the declared parameter ranges (issue 12: equal accuracy, faster).

The default (exponential RK4 on the motor current, longest step 20 ms) must stay within 1e-4 s
of an independent solve_ivp implementation (bench/reference_ivp.py, rtol 1e-10) and of classical
RK4 with fine steps, for any car drawn from ranges around the published car (hypothesis), with a
Thevenin battery and with a measured supply.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

from racecar_sim_ros.model import Event, MeasuredVoltage, load_car, simulate, simulate_batch  # noqa: E402
from reference_ivp import ReferenceModel  # noqa: E402

CAR = load_car().params
GOAL_S = 1e-4  # event-time accuracy the integrator promises against the reference

#: ranges around the published car: gear ratios of the optimiser, the pack from flat to charged,
#: inductances and resistances from half to twice Table 1, with and without the current limit
cars = st.fixed_dictionaries({
    "i12": st.floats(3.0, 5.0),
    "U": st.floats(40.0, 56.0),
    "L_s": st.floats(0.5, 2.0).map(lambda f: f * CAR.L_s),
    "L_r": st.floats(0.5, 2.0).map(lambda f: f * CAR.L_r),
    "L_sr": st.floats(0.8, 1.2).map(lambda f: f * CAR.L_sr),
    "R_batt": st.floats(0.0, 0.12),
    "I_max": st.one_of(st.just(math.inf), st.floats(150.0, 400.0)),
    "m0": st.floats(150.0, 350.0),
})


@settings(max_examples=8, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(changes=cars, distance=st.sampled_from([True, False]))
def test_default_integrator_within_goal_of_solve_ivp(changes, distance):
    p = CAR.replace(**changes)
    ev, kind = (Event.distance(100), "distance") if distance else (Event.speed_kmh(40), "speed")
    t_ref, _, nsw = ReferenceModel(p).run(kind, ev.target, rtol=1e-10, atol=1e-12)
    r = simulate(p, ev)
    assert r.reached and math.isfinite(t_ref)
    assert abs(r.event_time - t_ref) < GOAL_S, (changes, r.event_time, t_ref)
    assert r.n_switches == nsw
    # the batch path integrates the same way
    assert simulate_batch(p, ev).event_time[0] == pytest.approx(r.event_time, abs=1e-12)


def test_fewer_steps_than_classical_rk4_at_the_same_accuracy():
    for ev in (Event.distance(100), Event.speed_kmh(40)):
        new = simulate(CAR, ev)
        old = simulate(CAR, ev, dt=2e-3, method="rk4")
        assert abs(new.event_time - old.event_time) < GOAL_S
        assert new.n_steps * 4 < old.n_steps  # about 10x fewer on the published car


def test_measured_supply_within_goal_of_fine_classical_rk4():
    # a sagging pack sampled at 10 Hz: steps cross the interpolated samples' kinks
    t = np.linspace(0.0, 12.0, 121)
    u = 48.0 - 4.0 * (1.0 - np.exp(-t / 2.0)) + 0.3 * np.sin(7.0 * t)
    supply = MeasuredVoltage(t, u)
    for ev in (Event.distance(100), Event.speed_kmh(40)):
        fine = simulate(CAR, ev, supply=supply, dt=5e-4, method="rk4")
        r = simulate(CAR, ev, supply=supply)
        assert abs(r.event_time - fine.event_time) < GOAL_S


def test_unknown_method_is_refused_by_name():
    with pytest.raises(ValueError, match="method 'euler' unknown; allowed: exp4, rk4"):
        simulate(CAR, Event.distance(100), method="euler")
