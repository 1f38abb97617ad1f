"""The lockstep batch (model/lanes.py, issue 12) gives what the one-run-per-thread batch gives.

Its common step is rhs.eval_rhs's equations written branch-free over lanes: the lane evaluation must
equal rhs.eval_rhs wherever it claims the common case, and say so where it does not. The whole
lockstep batch must give the scalar batch's codes and switch counts exactly and its event times,
final states and samples to rounding, for cars drawn around the published one (sliding tyres,
no current limit, a limiter, options that take the scalar path, the classical integrator, a
measured supply), for every event kind, and for batches smaller and larger than LANES (lanes
that end take the next row).
"""
from __future__ import annotations

import math
import platform
import re

import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from racecar_sim_ros.model import Event, MeasuredVoltage, load_car, simulate_batch
from racecar_sim_ros.model import kernel as K
from racecar_sim_ros.model import lanes as LN
from racecar_sim_ros.model.params import IDX
from racecar_sim_ros.model.sim import LANES_MIN_ROWS, batch_arguments

CAR = load_car().params

#: per-row changes around the published car (SI): gear ratio, pack, limiter, grip (low mu_s: the
#: rear axle slides at the launch), mass, battery resistance (0: an ideal pack)
rows = st.fixed_dictionaries({
    "i12": st.floats(3.0, 5.0),
    "U": st.floats(40.0, 56.0),
    "I_max": st.one_of(st.just(math.inf), st.floats(150.0, 400.0)),
    "mu_s": st.floats(0.35, 1.1),
    "m0": st.floats(150.0, 350.0),
    "R_batt": st.one_of(st.just(0.0), st.floats(0.0, 0.12)),
    # model options: 0 = model.md (common steps), others take the scalar kernel's path
    "option": st.sampled_from([None, None, None, ("brush_model", 1.0), ("saturation_model", 2.0),
                               ("launch_model", 1.0), ("launch_model", 2.0), ("battery_model", 1.0)]),
})


def matrix(changes: list[dict]) -> np.ndarray:
    P = np.repeat(CAR.as_array()[None, :], len(changes), axis=0)
    for r, ch in enumerate(changes):
        for k, v in ch.items():
            if k == "option":
                if v is not None:
                    P[r, IDX[v[0]]] = v[1]
            else:
                P[r, IDX[k]] = v
        P[r, IDX["mu_c"]] = min(P[r, IDX["mu_c"]], 0.9 * P[r, IDX["mu_s"]])
    return P


def both(P, event: Event, sample_t=(), supply=None, method="exp4"):
    """(scalar batch, lockstep batch) of the same rows."""
    args = batch_arguments(P, event, supply, sample_t=np.asarray(sample_t, dtype=np.float64), method=method)
    return K.integrate_batch(*args), LN.integrate_batch_lanes(*args, numba.get_num_threads())


def assert_same(a, b):
    codes_a, times_a, finals_a, samples_a, sw_a = a
    codes_b, times_b, finals_b, samples_b, sw_b = b
    np.testing.assert_array_equal(codes_a, codes_b)
    np.testing.assert_array_equal(sw_a, sw_b)
    np.testing.assert_allclose(times_b, times_a, rtol=1e-10, atol=1e-10)  # nan where not reached, in both
    np.testing.assert_allclose(finals_b, finals_a, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(samples_b, samples_a, rtol=1e-9, atol=1e-9)


EVENTS = {"distance": Event.distance(100.0), "speed": Event.speed_kmh(40.0), "duration": Event.duration(6.0)}


@settings(max_examples=6, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(changes=st.lists(rows, min_size=1, max_size=40), event=st.sampled_from(sorted(EVENTS)))
def test_the_lockstep_batch_gives_the_scalar_batchs_results(changes, event):
    assert_same(*both(matrix(changes), EVENTS[event], sample_t=[0.0, 0.5, 2.0, 4.0, 30.0]))


def test_many_rows_with_every_kind_of_lane_and_the_classical_integrator():
    rng = np.random.default_rng(3)
    changes = [{"i12": rng.uniform(3, 5), "mu_s": rng.choice([0.4, 0.9]),
                "option": [None, ("launch_model", 2.0), ("saturation_model", 1.0)][k % 3]} for k in range(100)]
    P = matrix(changes)
    assert_same(*both(P, EVENTS["distance"]))
    assert_same(*both(P[:20], EVENTS["speed"], method="rk4"))


def test_a_measured_supply_takes_the_scalar_path_with_the_same_results():
    t = np.linspace(0.0, 20.0, 2001)
    supply = MeasuredVoltage(t, 48.0 - 0.5 * np.sin(t))
    P = matrix([{"i12": r} for r in np.linspace(3.0, 5.0, 20)])
    assert_same(*both(P, EVENTS["speed"], supply=supply, sample_t=[1.0, 2.0]))


def test_simulate_batch_runs_large_batches_in_lockstep_with_the_same_answers():
    P = matrix([{"i12": r} for r in np.linspace(3.0, 5.0, LANES_MIN_ROWS)])
    b = simulate_batch(P, EVENTS["distance"])
    a = both(P, EVENTS["distance"])[0]
    np.testing.assert_allclose(b.event_time, a[1], rtol=1e-10)
    assert b.reached.all()


# --- the lane evaluation against rhs.eval_rhs ---------------------------------------------------

states = st.fixed_dictionaries({
    "v": st.floats(0.01, 20.0), "I": st.floats(1.0, 400.0), "i12": st.floats(3.0, 5.0),
    "limited": st.booleans(), "t": st.floats(0.0, 10.0), "E": st.floats(0.0, 1e5),
})


@settings(max_examples=40, deadline=None, derandomize=True)
@given(s=states)
def test_the_lane_evaluation_is_rhs_eval_in_the_common_case(s):
    p = CAR.as_array().copy()
    p[IDX["i12"]] = s["i12"]
    y = np.zeros(K.NS)
    y[K.S_V] = s["v"]; y[K.S_WF] = y[K.S_WB] = s["v"] / p[K.P_R]; y[K.S_I] = s["I"]; y[K.S_E] = s["E"]
    md = np.zeros(K.NMODE)
    K.initial_modes(p, md)
    md[4] = K.LIMITED if s["limited"] else K.FREE
    if s["limited"]:
        y[K.S_I] = p[K.P_IMAX]
    dy = np.zeros(K.NS); aux = np.zeros(K.NAUX)
    K.eval_rhs(p, s["t"], y, md, np.zeros(0), np.zeros(0), dy, aux)
    IN = np.zeros(LN.NIN * LN.LANES); E = np.zeros(LN.NEV * LN.LANES)
    for l in range(LN.LANES):
        IN[l::LN.LANES][:LN.NPAR] = p
        IN[(LN.I_Y * LN.LANES + l)::LN.LANES][:K.NS] = y
        IN[LN.I_T * LN.LANES + l] = s["t"]
        IN[LN.I_LIM * LN.LANES + l] = 1.0 if s["limited"] else 0.0
    LN.eval_lanes(IN, E, True)
    lane = E[3::LN.LANES]  # any lane: all hold the same numbers
    backwards = p[K.P_ETA] < 1.0 and aux[26] - p[K.P_MRES] - p[K.P_ETAJ] * p[K.P_JR] * p[K.P_I12] * dy[K.S_WB] < 0.0
    assert lane[LN.E_BAD] == 0.0
    assert lane[LN.E_BACK] == (1.0 if backwards else 0.0)  # (then evaluated with the chain's 1/eta, as eval_rhs)
    if lane[LN.E_BAD] == 0.0:
        np.testing.assert_allclose(lane[:K.NS], dy, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(lane[LN.E_AUX:LN.E_AUX + K.NAUX], aux, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("level", [True, False])
@pytest.mark.parametrize("current_a", [0.0, 2.0, 20.0])
def test_the_lane_evaluation_is_rhs_eval_for_a_car_held_at_standstill(current_a, level):
    """The launch: at standstill with too little current the resistances hold the car (rhs's
    static friction, 'stuck'), a straight batch's lanes and a lap's (the level road in its path
    rows) alike; with the rotor's torque below its resistance the chain's power would flow back
    (E_BACK: evaluated with 1/eta, as rhs)."""
    p = CAR.as_array().copy()
    y = np.zeros(K.NS)
    y[K.S_I] = current_a
    md = np.zeros(K.NMODE)
    K.initial_modes(p, md)
    dy = np.zeros(K.NS); aux = np.zeros(K.NAUX)
    K.eval_rhs(p, 1e-4, y, md, np.zeros(0), np.zeros(0), dy, aux)
    assert aux[31] == 1.0 and dy[K.S_V] == 0.0  # held (the case this test is about)
    IN = np.zeros(LN.NIN * LN.LANES); E = np.zeros(LN.NEV * LN.LANES)
    for l in range(LN.LANES):
        IN[l::LN.LANES][:LN.NPAR] = p
        LN.put_level(IN, l)
        IN[(LN.I_Y * LN.LANES + l)::LN.LANES][:K.NS] = y
        IN[LN.I_T * LN.LANES + l] = 1e-4
    LN.eval_lanes(IN, E, level)
    lane = E[5::LN.LANES]
    assert lane[LN.E_BAD] == 0.0
    np.testing.assert_allclose(lane[:K.NS], dy, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(lane[LN.E_AUX:LN.E_AUX + K.NAUX], aux, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("n", [1, LN.LANES - 1, LN.LANES + 1])
def test_batches_around_the_lane_count(n):
    P = matrix([{"i12": r} for r in np.linspace(3.0, 5.0, n)])
    assert_same(*both(P, EVENTS["distance"]))


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="counts x86 packed instructions")
def test_the_lane_evaluation_loop_vectorises():
    """eval_lanes compiled as the package compiles it holds packed double arithmetic (SSE2 or
    AVX2): a writer of body.py that stops LLVM vectorising the lane loop (a min or max inside it or
    among its arguments: measured 0 packed operations) fails here."""
    f = numba.njit(fastmath=True, error_model="numpy")(LN.eval_lanes.py_func)
    for level in (True, False):  # a straight batch's level road, a lap's path inputs
        f(np.zeros(LN.NIN * LN.LANES), np.zeros(LN.NEV * LN.LANES), level)
    for sig, asm in f.inspect_asm().items():
        packed = re.findall(r"\b(?:v?(?:add|sub|mul|div|sqrt)pd|vf\w*(?:add|sub)\d*pd)\s", asm)
        assert len(packed) >= 100, f"{len(packed)} packed double operations in eval_lanes{sig}: not vectorised"
