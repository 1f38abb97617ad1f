"""Issue 16: every legal car finishes (the model under faults).

The cases found (w = 5.0 / 3.0 m hung, w = 2.0 m gave a negative slip energy, U_brush = 900 V
divided by zero), the step budget, Ctrl-C, and a property test over the declared parameter ranges
of params.py: each run ends (target or a reason) within its step budget, the energy balance
closes and no loss is negative.
"""
import math
import os
import signal
import subprocess
import sys
import threading
import _thread

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event as note, given, settings, strategies as st

from conftest import wait_until
from racecar_sim_ros.model import Event, energy_balance, load_car, simulate, simulate_batch
from racecar_sim_ros.model import kernel as K
from racecar_sim_ros.model.params import ALL_SPECS, PARAM_NAMES, CarParams, ParameterError
from racecar_sim_ros.model.sim import REASONS, step_budget

CAR = load_car().params
LOSSES = ("E_ohmic", "E_brush", "E_res", "E_chain", "E_roll", "E_bear", "E_air", "E_slip")
E40, E100 = Event.speed_kmh(40), Event.distance(100)


def check_run(p: CarParams, event: Event):
    """One run that must end well: a known code with its reason, inside the budget, physical
    energy terms. Returns the result and its energy balance."""
    r = simulate(p, event)
    assert r.code in REASONS and r.reached == (r.code == K.R_REACHED)
    assert r.reason and (r.reached or r.reason != REASONS[K.R_REACHED])
    assert r.n_steps <= step_budget(event, r.dt)[0]
    assert r.t[-1] <= event.t_max + 1e-9
    b = energy_balance(r, p)
    assert all(math.isfinite(v) for v in b.values()), b
    scale = max(abs(b["supply"]), 1e-30)
    for k in LOSSES:  # dissipation is never negative (rounding aside)
        assert b[k] >= -1e-9 * scale, (k, b[k], b)
    if r.final_state["s"] > 0:  # the car moved: the balance closes to 1e-3
        assert abs(b["relative_error"]) < 1e-3, b
    else:  # a car at rest heats its winding: closes to 1e-3 of that, or 1 mJ
        assert abs(b["sum"] - b["supply"]) <= 1e-3 * max(b["supply"], 1.0), b
    return r, b


# ------------------------------------------------------------------------------ the found cases

@pytest.mark.timeout(120)
@pytest.mark.parametrize("w", [5.0, 3.0, 2.0])
@pytest.mark.parametrize("event", [E100, E40], ids=["100m", "40kmh"])
def test_high_centre_of_mass_tips_over(w, event):
    # before: w = 5 and 3 never returned (grip/slide chattering at 1e-12 s: the front axle
    # unloaded until the slide had no stable solution); w = 2 pushed the car with a negative
    # front normal force and ended 0.8 s faster with E_slip = -2.82 kJ
    r, b = check_run(CAR.replace(w=w), event)  # (a hang ends in the timeout mark)
    assert r.code == K.R_TIPPED and not r.reached and math.isnan(r.event_time)
    assert "tips over" in r.reason and "front wheels lift off" in r.reason
    assert r.t[-1] < 0.1  # at the launch: a_tip = g*l_b/w is below the launch acceleration
    assert np.all(r["F_nf"] >= -1e-6) and r["F_nf"][-1] < 0.02 * CAR.m0 * 9.81
    assert b["E_slip"] >= 0.0


def test_weight_transfer_below_the_tipping_point_still_finishes():
    # w = 1.5 m: the front axle stays loaded at the launch (N_f ~ 200 N), the run reaches 100 m
    r, _ = check_run(CAR.replace(w=1.5), E100)
    assert r.reached and r["F_nf"].min() > 0
    assert r.event_time == pytest.approx(simulate(CAR, E100).event_time, abs=0.05)


def test_brush_voltage_above_the_supply_does_not_move_and_has_a_balance():
    # before: ZeroDivisionError in energy_balance (no current, no supplied energy)
    for event in (E100, E40):
        r, b = check_run(CAR.replace(U_brush=900.0), event)
        assert r.code == K.R_NO_CURRENT and "no current" in r.reason
        assert r.final_state["s"] == 0.0 and b["supply"] == 0.0 and b["relative_error"] == 0.0
        assert r.t[-1] < 1.0  # a settled current of a steady battery ends the run at once


def test_slide_dissipation_is_never_negative():
    # violent launch (ideal source, low friction, heavy weight transfer): long slides on both modes
    p = CAR.replace(R_batt=0.0, I_max=math.inf, mu_s=0.4, mu_c=0.4, w=1.0)
    r, b = check_run(p, E100)
    assert r.reached and r.n_switches >= 2 and b["E_slip"] > 1e3
    sliding = r["sliding_b"] == 1
    assert np.all(r["F_tb"][sliding] * r["slip_b"][sliding] >= 0)


def test_chain_loss_is_never_negative_when_the_wheel_drives_the_rotor():
    # power cut at 0.5 s: the coasting car drives the motor (M_res) through the chain, efficiency
    # 1/eta that way; before, the chain loss fell while coasting (16.9 J at the cut, 14.2 J at rest)
    from racecar_sim_ros.model import MeasuredVoltage

    u = MeasuredVoltage(np.array([0.0, 0.5, 0.5001, 40.0]), np.array([48.0, 48.0, 0.0, 0.0]))
    chain = []
    for t_end in (0.5, 2.0, 30.0):
        r = simulate(CAR, Event.duration(t_end), supply=u)
        b = energy_balance(r, CAR)
        assert abs(b["relative_error"]) < 1e-3
        chain.append(b["E_chain"])
    assert r["v"][-1] == 0 and chain[0] < chain[1] < chain[2]


# ----------------------------------------------------------------------------- budget and Ctrl-C

def test_step_budget_ends_a_stiff_run_with_a_reason():
    # a tiny inductance: the electrical time constant L/R (~2e-9 s). Classical RK4 needs steps of
    # nanoseconds (its stability limit): the run ends at its budget, saying so. The exponential
    # integrator (the default) takes the current's relaxation exactly: ordinary steps, a balance.
    p = CAR.replace(L_s=0.0, L_r=1e-9, R_batt=0.5, I_max=math.inf)
    event = Event.distance(100, t_max=2.0)
    r = simulate(p, event, method="rk4")
    assert r.code == K.R_BUDGET and r.n_steps == step_budget(event, r.dt)[0]
    assert "budget" in r.reason and "time constant" in r.reason
    r, b = check_run(p, event)
    assert r.code == K.R_TMAX and r.n_steps < 1000
    assert abs(b["relative_error"]) < 1e-3


def test_slices_resume_exactly(monkeypatch):
    # simulate() integrates in slices (Python regains control between them): any slice length
    # gives the same run as one call
    whole = simulate(CAR, E100)
    monkeypatch.setattr(K, "SLICE_EVALS", 997)
    sliced = simulate(CAR, E100)
    assert sliced.event_time == whole.event_time and sliced.n_switches == whole.n_switches
    assert all(np.array_equal(whole[k], sliced[k]) for k in ("t", "v", "I", "F_tb"))
    assert sliced.final_state == whole.final_state
    assert simulate_batch(CAR, E100).event_time[0] == whole.event_time


LONG = dict(L_s=0.0, L_r=1e-9)  # a legal car whose run (dt = 1e-6 s, t_max = 3600 s) takes hours


@pytest.mark.timeout(120)
def test_ctrl_c_interrupts_a_long_run():
    simulate(CAR.replace(**LONG), Event.distance(1.0, t_max=0.01), dt=1e-6)  # compiled / cache loaded
    timer = threading.Timer(0.5, _thread.interrupt_main)
    timer.start()
    with pytest.raises(KeyboardInterrupt):  # the run takes hours: the timeout mark bounds the test
        simulate(CAR.replace(**LONG), Event.distance(100, t_max=3600), dt=1e-6, record_dt=1.0)
    timer.cancel()


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (Linux /proc), s."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.timeout(180)
def test_sigint_ends_racecar_sim_simulate():
    simulate(CAR, E100)  # the disk cache is warm for the child
    sets = [a for k, v in LONG.items() for a in ("--set", f"{k}={v}")]
    cmd = [sys.executable, "-c", "import sys; from racecar_sim_ros.cli.main import main; sys.exit(main())",
           "simulate", "--distance-m", "100", "--t-max-s", "3600", "--dt-s", "1e-6", "--record-dt-s", "1"] + sets
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # the event: the child has spent 2 s of CPU (imports and the cached kernel load take well
        # under that), so it is inside the hours-long run when the signal comes
        wait_until(lambda: child.poll() is not None or _cpu_seconds(child.pid) >= 2.0, 600, 0.05)
        assert child.poll() is None, child.communicate()
        child.send_signal(signal.SIGINT)
        _, err = child.communicate(timeout=60)  # the run would take hours: stopping at all is the point
        assert child.returncode == 130 and "racecar_sim simulate: interrupted" in err, err
        assert "Traceback" not in err
    finally:
        if child.poll() is None:
            child.kill()
            child.communicate()


# ------------------------------------------------------------------- property: the declared ranges

def _range(name: str):
    """Floats of the declared range of parameter ``name`` (params.ALL_SPECS): the whole range
    (hypothesis favours its ends and odd values) and its decades (log-uniform magnitudes)."""
    s = ALL_SPECS[name]
    hi = s.hi if math.isfinite(s.hi) else 1e6
    whole = st.floats(min_value=s.lo, max_value=s.hi, exclude_min=s.lo_open, exclude_max=s.hi_open,
                      allow_nan=False, allow_infinity=math.isinf(s.hi))
    floor = max(s.lo, hi * 1e-9)
    decades = st.floats(math.log10(floor), math.log10(hi)).map(lambda x: min(max(10.0 ** x, floor), hi))
    return st.one_of(whole, decades)


@st.composite
def cars(draw):
    """A legal car: every parameter drawn from its declared range (or, half of the time, one to six
    of them, the rest Table 1), mu_c <= mu_s and L_s + L_r > 0 as params.py requires."""
    names = [n for n in PARAM_NAMES if n != "mu_c"]
    drawn = set(names) if draw(st.booleans()) else set(
        draw(st.lists(st.sampled_from(names), min_size=1, max_size=6, unique=True)))
    values = {n: draw(_range(n)) if n in drawn else getattr(CAR, n) for n in names}
    values["mu_c"] = values["mu_s"] * draw(st.sampled_from([CAR.mu_c / CAR.mu_s, 1.0]) | st.floats(0.0, 1.0))
    if not values["mu_c"] > 0.0:
        values["mu_c"] = values["mu_s"]
    assume(values["L_s"] + values["L_r"] > 0.0)
    try:
        return CarParams(**values)
    except ParameterError:
        assume(False)


@settings(max_examples=200, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(p=cars())
def test_every_legal_car_finishes(p):
    for event in (Event.distance(100, t_max=20.0), Event.speed_kmh(40, t_max=20.0)):
        r, _ = check_run(p, event)
        note(f"{event.kind}: {REASONS[r.code].split(':')[0]}")  # --hypothesis-show-statistics
