"""The lockstep laps (model/laplanes.py, issue 28) give what the one-lap-per-thread batch gives.

lapkernel.run_laps (one lap per thread, the scalar kernel all the way) is the reference, run in
the same build: the lanes' codes must be its codes and their event times and final states its
numbers to 1e-11 relative (most to 1e-13; the motor current, a fast state, after a switch to 8e-12), for the shipped tracks and drivers over a spread of gear ratios and
perturbed cars, batches that are not a multiple of LANES, laps that end early (the time limit,
the step budget, a car that cannot climb) and rows whose model options take the scalar kernel.

Not everywhere: with the full-throttle driver at the corner limits, the lanes' rounding (not the
scalar kernel's to the bit) takes a decision the other way somewhere in the first corner for some
gear ratios (seen: 2 of 8 on the eco loop's first corner, 25 of 37 over the eco loop, 3 of 8 on the
slalom, 2 of 37 on the hilly circuit), and from there the two laps part by the integrator's
tolerance (lap times by up to 7e-6, energies by up to 3e-4). For those the figures a user reads
are held to 1e-4 (lap time) and 1e-3 (energy).
"""
from __future__ import annotations

import numba
import numpy as np
import pytest

from racecar_sim_ros.model import kernel as K
from racecar_sim_ros.model import lapkernel as LK
from racecar_sim_ros.model import load_car
from racecar_sim_ros.model.lanes import LANES
from racecar_sim_ros.model.laplanes import run_laps_lanes
from racecar_sim_ros.model.laps import Driver, lap_batch_arguments, simulate_laps
from racecar_sim_ros.model.params import IDX
from racecar_sim_ros.model.track import load_track

CAR = load_car().params
ECO = Driver.eco(20, 30)
E_BATTERY = [K.STATE_NAMES.index("E_cons"), K.STATE_NAMES.index("E_batt")]


def perturbed(n: int, seed: int = 0) -> np.ndarray:
    """n parameter rows: gear ratios spread over 3..5, every third row with a perturbed car (mass,
    pack voltage and resistance, grip), one row with a model option the lanes leave to the kernel."""
    rng = np.random.default_rng(seed)
    P = np.repeat(CAR.as_array()[None, :], n, axis=0)
    P[:, IDX["i12"]] = np.linspace(3.0, 5.0, n)
    for r in range(0, n, 3):
        P[r, IDX["m0"]] *= rng.uniform(0.8, 1.2)
        P[r, IDX["U"]] *= rng.uniform(0.9, 1.1)
        P[r, IDX["R_batt"]] *= rng.uniform(0.5, 1.5)
        P[r, IDX["mu_s"]] *= rng.uniform(0.9, 1.1)
    P[n // 2, IDX["battery_model"]] = 1.0
    return P


def both(P, track, driver, **kw):
    """(run_laps, run_laps_lanes) of the same rows."""
    args = lap_batch_arguments(P, load_track(track) if isinstance(track, str) else track, driver, **kw)
    return LK.run_laps(*args), run_laps_lanes(*args, numba.get_num_threads())


def assert_same(ref, lanes, rtol=1e-11):
    """Codes equal; event times and final states to rtol, but the motor current to 1e-9: it is the
    stiff state (a time constant of ~1.4 ms), whose value at the event inside a step takes the
    rounding of the rest ~1000x (measured on the full-throttle oval: every other state <= 7e-13,
    the current 2.6e-10)."""
    np.testing.assert_array_equal(lanes[0], ref[0])
    np.testing.assert_allclose(lanes[1], ref[1], rtol=rtol, atol=0.0)  # (nan where not reached, in both)
    rest = [j for j in range(K.NS) if j != K.S_I]
    np.testing.assert_allclose(lanes[2][:, rest], ref[2][:, rest], rtol=rtol, atol=1e-8)
    np.testing.assert_allclose(lanes[2][:, K.S_I], ref[2][:, K.S_I], rtol=max(rtol, 1e-9), atol=1e-8)


@pytest.mark.parametrize("track, driver", [("eco_loop", ECO), ("oval", Driver())])
def test_the_lockstep_laps_give_run_laps_results(track, driver):
    ref, lanes = both(perturbed(37), track, driver)
    assert (ref[0] == K.R_REACHED).all()
    assert_same(ref, lanes)


@pytest.mark.parametrize("track, n", [("eco_loop", 37), ("slalom", 8), ("hilly", 37)])
def test_at_the_corner_limits_lap_times_and_energies_agree(track, n):
    """The full-throttle driver at the corner limits (the eco loop's corners, the slalom, the
    hilly circuit): some laps part from run_laps's by the integrator's tolerance (module doc)."""
    P = np.repeat(CAR.as_array()[None, :], n, axis=0)
    P[:, IDX["i12"]] = np.linspace(3.0, 5.0, n)
    ref, lanes = both(P, track, Driver())
    np.testing.assert_array_equal(lanes[0], ref[0])
    assert (ref[0] == K.R_REACHED).all()
    np.testing.assert_allclose(lanes[1], ref[1], rtol=1e-4)
    np.testing.assert_allclose(lanes[2][:, E_BATTERY].sum(axis=1), ref[2][:, E_BATTERY].sum(axis=1), rtol=1e-3)


@pytest.mark.parametrize("n", [1, LANES - 1, LANES + 1, 2 * LANES + 3])
def test_batches_around_the_lane_count(n):
    P = perturbed(n, seed=n)
    assert_same(*both(P, "eco_loop", ECO, t_max=60.0))


def test_laps_that_end_early_end_as_in_run_laps():
    P = perturbed(20)
    P[3, IDX["U"]] = 2.0  # a pack too weak to climb the loop's hill
    P[7, IDX["U"]] = 1.0  # ... or to start at all
    short = both(P, "eco_loop", ECO, t_max=40.0)  # the line out of reach in the time left: hopeless laps
    assert set(short[0][0]) >= {K.R_CANNOT}
    assert_same(*short)
    budget = lap_batch_arguments(P, load_track("oval"), Driver())
    budget = budget[:-1] + (700,)  # the step budget ends every lap
    ref, lanes = LK.run_laps(*budget), run_laps_lanes(*budget, numba.get_num_threads())
    assert set(ref[0]) >= {K.R_BUDGET}
    assert_same(ref, lanes)
    full = both(P, "eco_loop", ECO)
    assert len(set(full[0][0])) >= 2  # reached, and a hopeless or stuck lap
    assert_same(*full)


def test_simulate_laps_runs_in_lockstep_with_run_laps_answers():
    ratios = np.linspace(3.0, 5.0, LANES)
    res = simulate_laps(CAR, load_track("eco_loop"), ECO, ratios)
    ref = LK.run_laps(*lap_batch_arguments(CAR, load_track("eco_loop"), ECO, ratios))
    np.testing.assert_allclose(res["time"], ref[1], rtol=1e-12)
    assert res["reached"].all()


@pytest.mark.parametrize("seed", range(6))
def test_the_lane_evaluation_with_path_inputs_is_rhs_eval(seed):
    """eval_lanes with a lap's path inputs (grade, brakes, the motor on or off; lanes.eval_lanes's
    rows) gives rhs.eval_rhs's derivatives and outputs of the same parameter vector, where it
    claims the common case (both axles rolling)."""
    from racecar_sim_ros.model import lanes as LN
    from racecar_sim_ros.model.body import NPATH, X_BRAKE, X_COS, X_DUTY, X_SIN
    rng = np.random.default_rng(seed)
    IN = np.zeros(LN.NIN * LANES); E = np.zeros(LN.NEV * LANES)
    want = []
    for l in range(LANES):
        q = np.concatenate([CAR.as_array(), np.zeros(NPATH)])
        q[IDX["i12"]] = rng.uniform(3.0, 5.0)
        sin = rng.uniform(-0.08, 0.08)
        q[X_SIN], q[X_COS] = sin, np.sqrt(1.0 - sin * sin)
        q[X_BRAKE] = rng.choice([0.0, rng.uniform(0.0, 800.0)])
        q[X_DUTY] = rng.choice([0.0, 1.0])
        y = np.zeros(K.NS)
        v = rng.uniform(1.0, 15.0)
        y[K.S_V] = v; y[K.S_WF] = y[K.S_WB] = v / q[K.P_R]; y[K.S_S] = rng.uniform(0.0, 900.0)
        y[K.S_I] = rng.choice([0.0, rng.uniform(1.0, 200.0)]); y[K.S_E] = rng.uniform(0.0, 1e5)
        md = np.zeros(K.NMODE)
        K.initial_modes(q, md)
        dy = np.zeros(K.NS); aux = np.zeros(K.NAUX)
        t = rng.uniform(0.0, 100.0)
        K.eval_rhs(q, t, y, md, np.zeros(0), np.zeros(0), dy, aux)
        want.append((dy, aux))
        IN[l:LN.NQ * LANES:LANES] = q
        IN[(LN.I_Y * LANES + l)::LANES][:K.NS] = y
        IN[LN.I_T * LANES + l] = t
    LN.eval_lanes(IN, E, False)
    for l, (dy, aux) in enumerate(want):
        lane = E[l::LANES]
        if lane[LN.E_BAD] == 0.0:
            np.testing.assert_allclose(lane[:K.NS], dy, rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(lane[LN.E_AUX:LN.E_AUX + K.NAUX], aux, rtol=1e-12, atol=1e-9)


def test_a_lap_gives_the_same_numbers_whichever_thread_and_lane_runs_it():
    """The threads take rows from one shared counter (atomic.fetch_add), so which thread and lane
    runs a lap depends on the threads' speeds; a lane's arithmetic does not depend on its
    neighbours, so one block and two give the same numbers to the bit."""
    if numba.get_num_threads() < 2:
        pytest.skip("needs two of numba's threads")
    args = lap_batch_arguments(perturbed(48, seed=3), load_track("eco_loop"), ECO)
    one, two = run_laps_lanes(*args, 1), run_laps_lanes(*args, 2)
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a, b)
