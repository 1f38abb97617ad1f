"""A lap's steps (issue 28's one-lap speed): the exponential step's rate along a path, the lap's
step control (model/balance.py step_control) and its restart at the eco driver's switches.

The eco loop's lap took 7925 steps and 1354 failed tries: its burns' steps ran a saw tooth under
the lap's energy tolerance, every switch's first try failed ~10 times down from the last phase's
step, and the coasts' current fall was integrated with the battery's resistance in the rate while
the throttle was off.
"""
from __future__ import annotations

import numpy as np
import pytest

from racecar_sim_ros.model import kernel as K
from racecar_sim_ros.model import load_car
from racecar_sim_ros.model.balance import (ENERGY_TOL, LAP_HOLD_STEPS, LAP_RETRY, hold_after_failure, lap_tolerance,
                                           step_control)
from racecar_sim_ros.model.body import NPATH, X_COS, X_DUTY, X_ETOL
from racecar_sim_ros.model.laps import Driver, simulate_lap
from racecar_sim_ros.model.rhs import electrical_rate, electrical_rate_at, eval_rhs
from racecar_sim_ros.model.switching import initial_modes
from racecar_sim_ros.model.track import load_track

CAR = load_car().params


def lap_vector(duty: float) -> np.ndarray:
    p = CAR.as_array()
    q = np.zeros(p.shape[0] + NPATH)
    q[:p.shape[0]] = p
    q[X_COS] = 1.0; q[X_DUTY] = duty; q[X_ETOL] = 1e-7
    return q


@pytest.mark.parametrize("duty", [0.0, 0.3, 1.0])
def test_the_rate_along_a_path_is_the_current_equations_own(duty):
    """rhs.electrical_rate_at is -d(dI/dt)/dI of the right-hand side at the lap driver's duty: the
    chopper puts D^2*R_batt of the battery in the loop (with the throttle off, none). Before, a
    lap's coast had the whole R_batt in it."""
    q = lap_vector(duty)
    v = 6.0
    y = np.zeros(K.NS); y[K.S_V] = v; y[K.S_WF] = v / CAR.R; y[K.S_WB] = v / CAR.R
    md = np.zeros(K.NMODE); initial_modes(q, md)
    e = np.zeros(0)

    def dI(I):
        yy = y.copy(); yy[K.S_I] = I
        dy = np.zeros(K.NS); aux = np.zeros(K.NAUX)
        eval_rhs(q, 1.0, yy, md, e, e, dy, aux)
        return dy[K.S_I]
    y[K.S_I] = 120.0
    numeric = -(dI(121.0) - dI(119.0)) / 2.0
    assert electrical_rate_at(q, 1.0, y, True) == pytest.approx(numeric, rel=1e-9)
    if duty < 1.0:
        assert electrical_rate_at(q, 1.0, y, True) < electrical_rate(q, y, True)


def test_the_lap_step_control_holds_after_a_failed_try_and_the_straight_one_does_not_change():
    """A straight run's control: a kept first try grows by 1.25, a kept retry keeps its length, a
    failed try halves. A lap's: a failed first try is tried again at LAP_RETRY of its length, and a
    held kept step does not grow."""
    assert step_control(True, True, 0.01, 0.01) == 0.0125
    assert step_control(True, False, 0.004, 0.01) == 0.004
    assert step_control(False, True, 0.01, 0.01) == 0.005
    assert step_control(False, True, 0.01, 0.01, False, True) == LAP_RETRY * 0.01
    assert step_control(False, False, 0.008, 0.01, False, True) == 0.004
    assert step_control(True, True, 0.008, 0.008, True, True) == 0.008
    assert step_control(True, True, 0.008, 0.008, False, True) == 0.01
    assert LAP_HOLD_STEPS >= 1


def test_only_a_laps_failed_first_try_under_throttle_holds_its_steps():
    """The hold rule the kernel and the lockstep laps share (balance.hold_after_failure): a lap's
    failed first try while the motor is driven holds the next LAP_HOLD_STEPS steps; a retry, a
    coast or a straight run's step leave the hold as it was. A lap is a step tolerance below the
    straight runs' (balance.lap_tolerance)."""
    assert lap_tolerance(1e-7) and not lap_tolerance(ENERGY_TOL)
    assert hold_after_failure(True, True, True, 12, 3.0) == 12 + LAP_HOLD_STEPS
    for first, lap, driven in ((False, True, True), (True, False, True), (True, True, False)):
        assert hold_after_failure(first, lap, driven, 12, 3.0) == 3.0


def test_the_eco_loop_lap_takes_fewer_steps_and_still_balances():
    """The eco loop's lap: 7925 steps before (4200 in the burns, their mean 5.1 ms), now fewer and
    longer burn steps, and the step after each eco switch starts on the motor current's time
    constant (kernel.PATH_RESTART), not on the last phase's step (up to 80 ms in a coast)."""
    lap = simulate_lap(CAR, load_track("eco_loop"), Driver.eco(20, 30))
    assert lap.reached
    assert abs(lap.balance["relative_error"]) < 1e-6
    r = lap.rows
    h = np.diff(r["t"])
    burn = r["duty"][:-1] > 0.5
    assert len(h) < 7200, len(h)
    assert h[burn].mean() > 6e-3, h[burn].mean()
    switches = np.nonzero(np.diff(r["duty"]) != 0.0)[0] + 1  # the first step under the new throttle
    assert len(switches) > 20
    for k in switches:
        y = np.zeros(K.NS); y[K.S_V] = r["v"][k]; y[K.S_WF] = y[K.S_WB] = r["v"][k] / CAR.R; y[K.S_I] = r["I"][k]
        assert h[k] <= 1.0001 * K.PATH_RESTART / electrical_rate(lap_vector(1.0), y, True)
