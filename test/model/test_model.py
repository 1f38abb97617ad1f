"""The vehicle model: energy balance, convergence, an analytic case, standstill, slip, events."""
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from racecar_sim_ros.model import (Event, MeasuredVoltage, SimulationError, energy_balance, event_times,
                                  load_car, simulate, simulate_batch)
from racecar_sim_ros.model import kernel as K

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from reference_ivp import ReferenceModel  # noqa: E402

CAR = load_car().params
E40, E100 = Event.speed_kmh(40), Event.distance(100)


@pytest.mark.parametrize("changes, event", [
    ({}, E40), ({}, E100),
    ({"R_batt": 0.0, "I_max": math.inf}, E100),  # violent launch: long slip phase
    ({"I_max": 150.0}, E100),  # current-limited the whole way
    ({"R_batt": 0.05, "I_max": math.inf, "mu_s": 0.5, "mu_c": 0.3}, Event.duration(6.0)),
    ({"eta_rotor": 0.0, "drag_at_cog": 0.0, "h_air": 0.5}, E100),  # the model.md choices switched
])
def test_energy_balance(changes, event):
    p = CAR.replace(**changes)
    r = simulate(p, event)
    b = energy_balance(r, p)
    print({k: round(v, 1) for k, v in b.items()})
    assert b["supply"] > 1e3
    assert abs(b["relative_error"]) < 0.005
    # every loss is there and positive where it must be
    for k in ("E_ohmic", "E_brush", "E_res", "E_chain", "E_roll", "E_bear", "E_air"):
        assert b[k] > 0, k
    assert b["E_slip"] >= -1e-9


def test_energy_balance_with_measured_voltage():
    t = np.linspace(0, 12, 121)
    u = 48.0 - 4.0 * (1 - np.exp(-t / 2.0))  # a sagging pack
    r = simulate(CAR, E100, supply=MeasuredVoltage(t, u))
    assert r.reached
    assert abs(energy_balance(r, CAR)["relative_error"]) < 0.005
    assert np.allclose(r["U_term"][r["current_limited"] == 0], np.interp(r.t, t, u)[r["current_limited"] == 0])


def test_step_size_convergence():
    # the event times settle as the step shrinks, for both integrators, to the same time; the
    # default (exponential RK4, 20 ms) is within 3e-5 s of it (the accuracy goal: 1e-4 s)
    dts = [4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4]
    for ev in (E40, E100):
        ts = np.array([simulate(CAR, ev, dt=dt).event_time for dt in dts])
        diffs = np.abs(np.diff(ts))
        print(ev.describe(), ts, diffs)
        assert np.all(diffs < 2e-6)
        assert abs(simulate(CAR, ev).event_time - ts[-1]) < 3e-5
        assert abs(simulate(CAR, ev, dt=1e-3, method="rk4").event_time - ts[-1]) < 2e-6
    # and so do the signals along the run
    a, b = simulate(CAR, E100, dt=4e-3), simulate(CAR, E100, dt=2.5e-4)
    assert np.max(np.abs(np.interp(b.t, a.t, a["v"]) - b["v"])) < 1e-3


@pytest.mark.parametrize("changes", [{}, {"R_batt": 0.02, "I_max": math.inf}, {"R_batt": 0.1, "I_max": math.inf}])
def test_agrees_with_independent_solve_ivp_implementation(changes):
    p = CAR.replace(**changes)
    ref = ReferenceModel(p)
    for ev, kind in ((E40, "speed"), (E100, "distance")):
        t_ref, _, nsw = ref.run(kind, ev.target)
        r = simulate(p, ev)
        print(changes, kind, t_ref, r.event_time, nsw, r.n_switches)
        assert r.event_time == pytest.approx(t_ref, abs=2e-5)
        assert r.n_switches == nsw


def test_analytic_constant_force():
    # no drag, no rolling/bearing/rotor friction; the controller holds I_max from the first
    # microseconds (tiny inductance, high voltage), so the drive force is constant
    p = CAR.replace(C=0.0, mu_roll_f=0.0, mu_roll_b=0.0, mu_bearing=0.0, M_res=0.0, U=5000.0,
                    L_s=1e-9, L_r=1e-9, I_max=150.0, R_batt=0.0)
    F = p.eta * p.i12 * p.L_sr * p.I_max ** 2 / p.R
    m_eff = p.m0 + p.m_f + p.m_b + p.J_f / p.R ** 2 + (p.J_b + p.eta * p.i12 ** 2 * p.J_r) / p.R ** 2
    a = F / m_eff
    r40 = simulate(p, E40)
    r100 = simulate(p, E100)
    assert r40.event_time == pytest.approx(E40.target / a, rel=1e-6)
    assert r100.event_time == pytest.approx(math.sqrt(2 * 100 / a), rel=1e-6)
    assert r100.signals["sliding_b"].max() == 0


def test_no_backwards_motion_at_standstill():
    # brush voltage eats almost all the supply: the motor torque stays below M_res
    p = CAR.replace(U=1.25, R_batt=0.0)
    r = simulate(p, Event.speed_kmh(10, t_max=30))
    assert not r.reached and r.code == K.R_STUCK and "does not move" in r.reason
    assert np.all(r["v"] == 0) and np.all(r["omega_b"] == 0) and np.all(r["s"] == 0)
    # power cut after 0.5 s: the car coasts to rest and stays there, never rolling back
    t = np.array([0.0, 0.5, 0.5001, 40.0])
    u = np.array([48.0, 48.0, 0.0, 0.0])
    r = simulate(CAR, Event.duration(30.0), supply=MeasuredVoltage(t, u))
    assert r["v"].min() >= 0 and r["omega_b"].min() >= 0 and r["omega_f"].min() >= 0
    assert r["v"][-1] == 0 and np.all(np.diff(r["s"]) >= -1e-12)  # (interpolated rows: roundoff)
    assert r["v"][np.searchsorted(r.t, 0.6)] > 1  # it did move


def test_slip_only_when_needed_force_exceeds_static_friction():
    # ideal source, no limit: launch current ~1.5 kA, tyre force needed several times mu_s*F_n
    hard = simulate(CAR.replace(R_batt=0.0, I_max=math.inf), E40, record_dt=5e-4)
    assert hard["sliding_b"].max() == 1 and hard.n_switches >= 2
    k = int(np.argmax(hard["sliding_b"] > 0))  # first sliding record: the switch instant
    assert abs(hard["F_tb"][k]) == pytest.approx(hard.signals["F_nb"][k] * CAR.mu_c, rel=1e-9)
    grip = hard["sliding_b"] == 0
    assert np.all(np.abs(hard["F_tb"][grip]) <= CAR.mu_s * hard["F_nb"][grip] * (1 + 1e-9))
    assert hard["slip_b"][hard["sliding_b"] == 1].max() > 0.1  # the wheel really spins
    assert hard["sliding_f"].max() == 0  # the free-rolling front axle never slides
    gentle = simulate(CAR.replace(I_max=120.0), E40, record_dt=5e-4)
    assert gentle["sliding_b"].max() == 0 and gentle.n_switches >= 1  # only the current limiter
    assert np.all(np.abs(gentle["F_tb"]) < CAR.mu_s * gentle["F_nb"])
    assert np.allclose(gentle["slip_b"], 0, atol=1e-9)


def test_unreachable_targets_end_cleanly():
    weak = CAR.replace(U=20.0, I_max=math.inf)
    r = simulate(weak, Event.speed_kmh(80))
    assert not r.reached and r.code == K.R_CANNOT and math.isnan(r.event_time)
    assert r.t[-1] < 120.0  # ended early, not at t_max
    r = simulate(CAR, Event.distance(5000, t_max=5.0))
    assert not r.reached and r.code == K.R_TMAX and r.t[-1] == pytest.approx(5.0)
    t = event_times(weak, Event.speed_kmh(80), [3.0, 4.0])
    assert np.all(np.isinf(t))


def test_model_choices_are_options():
    base = simulate(CAR, E100)
    # eta scaling the reflected rotor inertia (default) makes the rotor look lighter
    unscaled = simulate(CAR.replace(eta_rotor=0.0), E100)
    assert unscaled.event_time > base.event_time
    # drag acting higher than the centre of mass moves more load to the rear axle
    high = simulate(CAR.replace(drag_at_cog=0.0, h_air=1.0), E100)
    k = -1
    assert high["N_b"][k] > base["N_b"][k] and high["N_f"][k] < base["N_f"][k]
    assert simulate(CAR.replace(drag_at_cog=0.0, h_air=CAR.w), E100).event_time == pytest.approx(base.event_time,
                                                                                                 abs=1e-12)


def test_event_time_is_interpolated_not_rounded():
    r = simulate(CAR, E40, dt=1e-3)
    assert abs(r.event_time / 1e-3 - round(r.event_time / 1e-3)) > 1e-6
    assert r.at("v", r.event_time) == pytest.approx(E40.target, rel=1e-4)


def test_all_outputs_are_present():
    r = simulate(CAR, E100)
    for name in ("a", "v", "s", "omega_f", "omega_b", "alpha_f", "alpha_b", "F_tf", "F_tb", "F_nf", "F_nb",
                 "T_f", "T_b", "N_f", "N_b", "M_roll_f", "M_roll_b", "slip_f", "slip_b", "F_air", "I", "M_motor",
                 "omega_motor", "E_cons", "U_term"):
        assert np.all(np.isfinite(r[name])), name
    # weight transfer: accelerating moves load to the rear axle
    k = np.argmax(r["a"])
    p = CAR
    assert r["N_b"][k] > p.m0 * 9.81 * p.l_f / (p.l_f + p.l_b)
    assert r["F_nf"][k] + r["F_nb"][k] == pytest.approx((p.m0 + p.m_f + p.m_b) * 9.81, rel=1e-9)
    assert np.allclose(r["omega_motor"], p.i12 * r["omega_b"])
    assert np.allclose(r["M_motor"], p.L_sr * r["I"] ** 2)


def test_batch_equals_single_runs():
    ratios = [3.0, 3.5, 4.0, 4.5, 5.0]
    t_batch = event_times(CAR, E100, ratios)
    t_single = [simulate(CAR.replace(i12=x), E100).event_time for x in ratios]
    assert np.allclose(t_batch, t_single, rtol=0, atol=1e-12)
    st = np.linspace(0, 3, 7)
    b = simulate_batch([CAR, CAR.replace(m0=260.0)], E40, sample_t=st)
    r = simulate(CAR, E40, record_dt=5e-4)
    assert np.allclose(b.sample("v")[0], np.interp(st, r.t, r["v"]), atol=1e-4)
    assert b.sample("v")[1, -1] < b.sample("v")[0, -1]  # heavier car is slower


def test_bad_requests():
    with pytest.raises(SimulationError, match="event kind"):
        Event("lap", 1.0)
    with pytest.raises(SimulationError, match="target"):
        Event("speed", -3.0)
    with pytest.raises(SimulationError, match="dt"):
        simulate(CAR, E40, dt=0.5)
    with pytest.raises(SimulationError, match="not strictly increasing"):
        MeasuredVoltage([0.0, 2.0, 1.0], [48.0, 47.0, 46.0])
    with pytest.raises(SimulationError, match="NaN"):
        MeasuredVoltage([0.0, 1.0], [48.0, float("nan")])
