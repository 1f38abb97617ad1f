"""Tests of the optimisation module (racecar_sim_ros.analysis.optimize): no ROS, real simulations.

The car tests use the default car as loaded (whatever its calibration of R_batt / I_max is at
the time): they compare the optimisers with brute force on the same car, never with numbers.
"""
import dataclasses
import json
import math
from fractions import Fraction

import numpy as np
import pytest

from racecar_sim_ros.model import DEFAULT_DT, Event, event_times, load_car, simulate, simulate_batch
from racecar_sim_ros.analysis import optimize as O
from racecar_sim_ros.analysis.optimize import (AnnealingOptions, ChainConstraint, OptimizationError, OptimizeRequest,
                                           minimize_1d, optimize_gear_ratio, optimize_parameters,
                                           optimize_sprockets, run_request)


@pytest.fixture(scope="module")
def car():
    return load_car()


@pytest.fixture(scope="module")
def p(car):
    return car.params


# ------------------------------------------------------------------------------------------------
# the exact search on functions with known optima (kinks, jumps, plateaus, inf regions)
# ------------------------------------------------------------------------------------------------

CASES = {
    # name: (f, optimum (a number or an (a, b) set of optima), side of a jump the optimum must be on)
    "smooth": (lambda x: (x - 4.03) ** 2, 4.03),
    "flat_quartic": (lambda x: (x - 3.871) ** 4, 3.871),
    "kink": (lambda x: np.abs(x - 3.7) + 0.3 * np.abs(x - 4.2), 3.7),
    "asymmetric_kink": (lambda x: np.where(x < 4.123, 2 * (4.123 - x), 0.1 * (x - 4.123)), 4.123),
    "jump_right_of_min": (lambda x: np.where(x <= 4.1, (x - 4.3) ** 2, (x - 4.3) ** 2 + 0.5), 4.1),
    # grip -> slide: time falls with the ratio, then jumps up where the launch starts to slide
    "slide_onset_jump": (lambda x: np.where(x < 4.6, 1 - 0.5 * (x - 3), 2.0), 4.6),
    "plateau": (lambda x: np.maximum(0, np.abs(x - 4) - 0.2), (3.8, 4.2)),
    "plateau_at_bound": (lambda x: np.maximum(0.0, x - 3.5), (3.0, 3.5)),
    "unreachable_below": (lambda x: np.where(x < 3.4321, np.inf, (x - 3.2) ** 2), 3.4321),
    "nan_is_unreachable": (lambda x: np.where(x > 4.7, np.nan, (x - 4.9) ** 2), 4.7),
    "lower_bound": (lambda x: x, 3.0),
    "upper_bound": (lambda x: -x, 5.0),
    "two_basins": (lambda x: np.minimum((x - 3.3) ** 2 + 0.01, 20 * (x - 4.55) ** 2), 4.55),
}


def _dist(x, opt):
    if isinstance(opt, tuple):
        return 0.0 if opt[0] <= x <= opt[1] else min(abs(x - opt[0]), abs(x - opt[1]))
    return abs(x - opt)


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("tol", [1e-4, 1e-6])
def test_exact_finds_known_optimum(name, tol):
    f, opt = CASES[name]
    s = minimize_1d(f, 3.0, 5.0, tol=tol)
    assert s.converged
    assert _dist(s.x, opt) <= tol, (s.x, opt)
    xs = np.linspace(3.0, 5.0, 200001)
    fb = np.nan_to_num(f(xs), nan=np.inf)
    # no point of a 1e-5 brute-force grid is better by more than the tolerance allows
    assert s.f <= np.min(fb) + 2.5 * tol * 2.0 + 1e-12
    assert s.evaluations < 120


def test_exact_jump_side():
    """At a jump the reported point lies on the low side, within tol of the edge."""
    f, opt = CASES["slide_onset_jump"]
    s = minimize_1d(f, 3.0, 5.0, tol=1e-4)
    assert s.x < opt and opt - s.x <= 1e-4
    assert s.f == pytest.approx(float(f(np.array([s.x]))[0]))


def test_second_candidate_finds_the_better_basin():
    """The grid's best point lies in the shallow basin; the second candidate finds the deeper one."""
    f, _ = CASES["two_basins"]
    one = minimize_1d(f, 3.0, 5.0, candidates=1)
    two = minimize_1d(f, 3.0, 5.0, candidates=2)
    assert abs(one.x - 3.3) <= 1e-4 and one.f == pytest.approx(0.01)
    assert abs(two.x - 4.55) <= 1e-4 and two.f < 1e-8
    assert len(two.candidates) == 2


def test_exact_is_batched():
    """The grid goes in ONE call; every later call is one refinement round (<= 2 probes per candidate)."""
    calls = []

    def f(xs):
        calls.append(len(xs))
        return (xs - 3.9) ** 2 + 0.05 * np.abs(xs - 3.95)

    s = minimize_1d(f, 3.0, 5.0, n_grid=21, candidates=2, extra=[4.0, 7.0])
    assert calls[0] == 22  # 21 grid points + the extra point 7.0 (4.0 is a grid point)
    assert all(n <= 4 for n in calls[1:])
    assert len(calls) == s.rounds + 1
    assert sum(calls) == s.evaluations


def test_exact_bad_arguments():
    f = CASES["smooth"][0]
    for kw in ({"tol": 0}, {"tol": -1e-4}, {"tol": 5.0}, {"n_grid": 2}, {"candidates": 0}):
        with pytest.raises(OptimizationError):
            minimize_1d(f, 3.0, 5.0, **kw)
    with pytest.raises(OptimizationError):
        minimize_1d(f, 5.0, 3.0)
    s = minimize_1d(lambda x: np.full(x.shape, np.inf), 3.0, 5.0)
    assert not math.isfinite(s.f) and math.isnan(s.x)


# ------------------------------------------------------------------------------------------------
# the real car
# ------------------------------------------------------------------------------------------------


def test_single_row_path_equals_batch(p):
    """The serial single-row work-around gives exactly what simulate_batch gives."""
    P = np.stack([p.replace(i12=3.7).as_array()])
    for ev in (Event.speed_kmh(40), Event.distance(100), Event.duration(3.0)):
        c1, t1, v1, _ = O.run_rows(P, ev, None, DEFAULT_DT)
        b = simulate_batch(np.repeat(P, 2, axis=0), ev, dt=DEFAULT_DT)
        assert c1[0] == b.codes[0]
        assert (math.isnan(t1[0]) and math.isnan(b.event_time[0])) or t1[0] == b.event_time[0]
        assert v1[0] == b.final_value("v")[0]
    st = np.array([1.0, 2.5])
    _, _, _, vs = O.run_rows(P, Event.duration(3.0), None, DEFAULT_DT, sample_t=st)
    b = simulate_batch(np.repeat(P, 2, axis=0), Event.duration(3.0), dt=DEFAULT_DT, sample_t=st)
    assert np.array_equal(vs[0], b.sample("v")[0])
    # and so the objective of one point is the same alone and inside a batch
    obj = O.Objective(p, O.make_task("speed_at_distance", 100.0))
    assert obj([3.7])[0] == O.Objective(p, O.make_task("speed_at_distance", 100.0))([3.6, 3.7])[1]


@pytest.mark.parametrize("task", ["time_to_speed", "time_over_distance"])
def test_exact_on_default_car_against_brute_force(p, task):
    r = optimize_gear_ratio(p, task, bounds=(3.0, 5.0))
    assert r.success, r.message
    ev = make_event(task)
    xs = np.linspace(3.0, 5.0, 81)
    t = event_times(p, ev, xs)
    assert r.objective <= np.min(t) + 1e-9
    # the optimum is a local minimum to the tolerance (or at a bound)
    nb = [x for x in (r.optimum - 1e-4, r.optimum + 1e-4, r.optimum - 1e-3, r.optimum + 1e-3) if 3.0 <= x <= 5.0]
    assert r.objective <= np.min(event_times(p, ev, nb)) + 1e-12
    assert r.objective == pytest.approx(event_times(p, ev, [r.optimum])[0], abs=1e-12)
    # present ratio and gain
    assert r.present == p.i12
    assert r.objective_at_present == pytest.approx(event_times(p, ev, [p.i12])[0], abs=1e-12)
    assert r.gain == pytest.approx(r.objective_at_present - r.objective) and r.gain >= 0
    assert r.evaluations == len(r.history) <= 60
    assert r.simulations == r.evaluations
    assert r.objective_unit == "s" and r.sense == "min"


def make_event(task, target=None):
    return O.make_task(task, target).event()


def test_exact_on_low_grip_car_with_slide_jump(p):
    """Less grip (mu_s, mu_c x 0.7) moves the launch-slide onset into 3..5: t(i12) jumps there."""
    q = p.replace(mu_s=p.mu_s * 0.7, mu_c=p.mu_c * 0.7)
    ev = Event.speed_kmh(40)
    xs = np.linspace(3.0, 5.0, 401)
    t = event_times(q, ev, xs)
    r = optimize_gear_ratio(q, "time_to_speed", bounds=(3.0, 5.0))
    assert r.success
    assert r.objective <= np.min(t) + 1e-9
    k = int(np.argmin(t))
    assert abs(r.optimum - xs[k]) <= xs[1] - xs[0]


def test_speed_tasks_match_direct_simulation(p):
    rd = optimize_gear_ratio(p, "speed_at_distance", 100.0, bounds=(3.0, 5.0))
    assert rd.success and rd.objective_unit == "m/s" and rd.sense == "max"
    assert rd.simulations == 2 * rd.evaluations  # event time pass + sampled pass
    run = simulate(p.replace(i12=rd.optimum), Event.distance(100.0), record_dt=5e-4)
    assert rd.objective == pytest.approx(run.at("v", run.event_time), abs=2e-4)
    rt = optimize_gear_ratio(p, "speed_at_time", 4.0, bounds=(3.0, 5.0))
    assert rt.success
    run = simulate(p.replace(i12=rt.optimum), Event.duration(4.0))
    assert rt.objective == pytest.approx(run.final_state["v"], abs=1e-12)
    # maximisation: no grid ratio is faster
    obj = O.Objective(p, O.make_task("speed_at_time", 4.0))
    assert rt.objective >= np.max(-obj(np.linspace(3, 5, 41))) - 1e-12
    assert rt.gain >= 0


def test_unreachable_target_is_a_failed_result(p):
    r = optimize_gear_ratio(p, "time_to_speed", 300 / 3.6, bounds=(3.0, 5.0))
    assert not r.success
    assert "cannot be reached" in r.message and "i12 in [3, 5]" in r.message
    assert "km/h" in r.message  # the highest speed reached is reported
    assert r.evaluations > 0 and math.isnan(r.optimum)


def test_partly_unreachable_target_is_noted(p):
    """A target only low ratios reach: the optimum is found among the reachable ones."""
    xs = np.linspace(3.0, 5.0, 21)
    ev = Event.speed_kmh(40)
    vmax = simulate_batch(O.Objective(p, O.make_task("speed_at_time", 60.0)).matrix(xs[:, None]),
                          Event.duration(60.0)).final_value("v")
    target = float(0.5 * (vmax.min() + vmax.max()))  # between the top speeds of 5.0 and 3.0
    r = optimize_gear_ratio(p, "time_to_speed", target, bounds=(3.0, 5.0))
    assert r.success, r.message
    assert "not reached at" in r.message
    assert math.isfinite(r.objective)
    del ev


@pytest.mark.parametrize("bounds, words", [((5.0, 3.0), "reversed"), ((0.0, 5.0), "> 0"), ((-3.0, 5.0), "> 0"),
                                           ((3.0, 3.0), "empty"), ((float("nan"), 5.0), "finite"),
                                           ((3.0, 200.0), "allowed range"), (("a", 5), "pair")])
def test_bad_bounds(p, bounds, words):
    with pytest.raises(OptimizationError) as e:
        optimize_gear_ratio(p, "time_to_speed", bounds=bounds)
    assert words in str(e.value) and "i12" in str(e.value)
    assert isinstance(e.value, ValueError)


def test_bad_requests(p):
    with pytest.raises(OptimizationError, match="task 'fastest' unknown"):
        optimize_gear_ratio(p, "fastest")
    with pytest.raises(OptimizationError, match="method 'newton' unknown"):
        optimize_gear_ratio(p, method="newton")
    with pytest.raises(OptimizationError, match="target = -5"):
        optimize_gear_ratio(p, "time_over_distance", -5.0)
    with pytest.raises(OptimizationError, match="tolerance"):
        optimize_gear_ratio(p, tol=0.0)
    with pytest.raises(OptimizationError, match="unknown name"):
        optimize_gear_ratio(p, parameter="gear")
    with pytest.raises(OptimizationError, match="x0"):
        optimize_gear_ratio(p, method="annealing", annealing=AnnealingOptions(x0=6.0))
    with pytest.raises(OptimizationError, match="seed"):
        optimize_gear_ratio(p, method="annealing", annealing=AnnealingOptions(seed=-1))


def test_run_request_never_raises(p):
    bad = run_request(OptimizeRequest(task="time_to_speed", lower=5.0, upper=3.0), p)
    assert not bad.success and "reversed" in bad.message
    bad = run_request(OptimizeRequest(task="warp"), p)
    assert not bad.success and "unknown" in bad.message
    bad = run_request(OptimizeRequest(method="sprocket", z1_min=15, z1_max=11, z2_min=40, z2_max=50), p)
    assert not bad.success and "empty" in bad.message
    bad = run_request(OptimizeRequest(lower=3.0), p)
    assert not bad.success and "both" in bad.message
    ok = run_request(OptimizeRequest(task="time_to_speed"), p)  # zeros: configuration defaults
    assert ok.success and ok.bounds == (3.0, 5.0) and ok.target == pytest.approx(40 / 3.6)
    far = run_request(OptimizeRequest(task="time_to_speed", target=300 / 3.6), p)
    assert not far.success and "cannot be reached" in far.message



def test_resolve_request_fills_the_configured_defaults_once():
    cfg = O.config_from_dict({"gear_ratio": {"bounds": [3.2, 4.8], "tolerance": 1e-3, "grid_points": 11},
                              "annealing": {"x0": 3.5, "maxiter": 50}, "sprocket": {"z1": [11, 13], "z2": [40, 50]}})
    r = O.resolve_request(OptimizeRequest(), cfg)
    assert (r.bounds, r.bounds_given, r.tol, r.n_grid, r.target, r.method) == ((3.2, 4.8), False, 1e-3, 11, None, "exact")
    assert (r.z1_range, r.z2_range, r.annealing.x0, r.annealing.maxiter) == ((11, 13), (40, 50), 3.5, 50)
    r = O.resolve_request(OptimizeRequest(method="annealing", lower=4.0, upper=5.0, seed=2, maxiter=7, grid_points=5,
                                          z1_min=10, z1_max=12), cfg)
    assert (r.bounds, r.bounds_given, r.n_grid, r.z1_range) == ((4.0, 5.0), True, 5, (10, 12))
    assert (r.annealing.x0, r.annealing.seed, r.annealing.maxiter) == (4.5, 2, 7)  # the configured start moved in
    given = O.resolve_request(OptimizeRequest(method="annealing", lower=4.0, upper=5.0, x0=3.0), cfg)
    assert given.annealing.x0 == 3.0  # a start the request gives is kept, and refused by the search
    with pytest.raises(OptimizationError, match=r"annealing x0 = 3\.0 outside the bounds \[4, 5\]"):
        O.solve(given, load_car().params)
    with pytest.raises(OptimizationError, match="give both"):
        O.resolve_request(OptimizeRequest(upper=5.0), cfg)


def test_cli_annealing_start_follows_the_bounds(capsys):
    from racecar_sim_ros.cli import main as cli

    rc = cli.main(["optimize", "--method", "annealing", "--bounds", "4", "5", "--maxiter", "20", "--json",
                   "--no-progress"])
    out = capsys.readouterr().out
    d = json.loads(out[out.index("\n{") + 1:])
    assert rc == 0 and d["details"]["x0"] == 4.5 and 4.0 <= d["optimum"] <= 5.0
    rc = cli.main(["optimize", "--method", "annealing", "--bounds", "4", "5", "--x0", "3", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "annealing x0 = 3.0 outside the bounds [4, 5]" in err

def test_progress_callback_and_cancel(p):
    seen = []
    r = optimize_gear_ratio(p, "time_to_speed", progress=seen.append)
    assert r.success
    assert len(seen) >= 3
    ev = [s.evaluations for s in seen]
    assert ev == sorted(ev) and ev[-1] == r.evaluations
    assert all(0.0 <= s.fraction <= 1.0 for s in seen) and seen[-1].fraction == 1.0 and seen[-1].phase == "done"
    best = [s.best_f for s in seen]
    assert all(b2 <= b1 for b1, b2 in zip(best, best[1:]))
    assert seen[-1].best_x == pytest.approx(r.optimum) and seen[-1].best_f == pytest.approx(r.objective)
    assert {s.phase for s in seen} >= {"grid", "refine", "done"}
    assert all(isinstance(s.current_x, float) for s in seen)

    n = [0]

    def cancel(pr):
        n[0] += 1
        return n[0] >= 2

    c = optimize_gear_ratio(p, "time_to_speed", progress=cancel)
    assert not c.success and "cancelled" in c.message
    assert c.evaluations < r.evaluations


# ------------------------------------------------------------------------------------------------
# annealing
# ------------------------------------------------------------------------------------------------


def test_annealing_seeded_and_bounded(p):
    o = AnnealingOptions(seed=3, x0=3.5, maxiter=40)
    a = optimize_gear_ratio(p, "time_to_speed", method="annealing", annealing=o)
    b = optimize_gear_ratio(p, "time_to_speed", method="annealing", annealing=o)
    c = optimize_gear_ratio(p, "time_to_speed", method="annealing", annealing=AnnealingOptions(seed=4, maxiter=40))
    assert a.success and a.optimum == b.optimum and a.evaluations == b.evaluations
    assert not np.array_equal(a.history.x, c.history.x)
    assert np.all((a.history.x >= 3.0) & (a.history.x <= 5.0) | (a.history.x == p.i12))
    assert a.history.x[1] == 3.5  # after the present value, the start point
    capped = optimize_gear_ratio(p, "time_to_speed", method="annealing",
                                 annealing=AnnealingOptions(seed=3, max_evaluations=25))
    assert capped.evaluations == 25 and "maximum number of evaluations" in capped.details["stop_reason"]
    # the default start 3.5 outside the bounds: the midpoint instead (an explicit x0 outside is an error)
    req = run_request(OptimizeRequest(method="annealing", lower=4.0, upper=6.0, seed=1), p,
                      config=dataclasses.replace(O.load_optimization_config(),
                                                   annealing=AnnealingOptions(maxiter=5)))
    assert req.success and req.history.x[1] == 5.0
    stalled = optimize_gear_ratio(p, "time_to_speed", method="annealing",
                                  annealing=AnnealingOptions(seed=3, stall_evaluations=30, function_tolerance=1.0))
    assert stalled.evaluations <= 32 and "over the last 30" in stalled.details["stop_reason"]


def test_annealing_reaches_the_exact_optimum(p):
    """The published set-up (bounds 3..5, start 3.5, seed): within 1e-3 of the exact optimum."""
    e = optimize_gear_ratio(p, "time_to_speed")
    a = optimize_gear_ratio(p, "time_to_speed", method="annealing", annealing=AnnealingOptions(seed=0, x0=3.5))
    assert a.success
    assert abs(a.optimum - e.optimum) <= 1e-3
    assert a.objective >= e.objective - 1e-9  # the exact search is at least as good
    assert a.evaluations >= 20 * e.evaluations


# ------------------------------------------------------------------------------------------------
# sprockets
# ------------------------------------------------------------------------------------------------


def test_sprocket_search_is_exhaustive(p):
    """Against brute force: one plain simulate() per tooth pair."""
    z1r, z2r = (11, 13), (42, 50)
    r = optimize_sprockets(p, "time_over_distance", 100.0, z1_range=z1r, z2_range=z2r, top=1000)
    assert r.success, r.message
    brute = {}
    for z1 in range(z1r[0], z1r[1] + 1):
        for z2 in range(z2r[0], z2r[1] + 1):
            run = simulate(p.replace(i12=z2 / z1), Event.distance(100.0), record_dt=None)
            brute[(z1, z2)] = run.event_time
    assert r.pairs_evaluated == len(brute) == len(r.pairs)
    assert r.ratios_evaluated == len({Fraction(z2, z1) for z1, z2 in brute})
    for pr in r.pairs:
        assert pr.objective == pytest.approx(brute[(pr.z1, pr.z2)], abs=1e-12)
    best = min(brute.items(), key=lambda kv: (kv[1], kv[0][0]))
    assert (r.z1, r.z2) == best[0]
    assert r.objective == pytest.approx(best[1], abs=1e-12)
    assert r.optimum == r.z2 / r.z1
    # against the continuous optimum over the same ratio range
    c = optimize_gear_ratio(p, "time_over_distance", 100.0, bounds=(42 / 13, 50 / 11))
    assert r.continuous_optimum == pytest.approx(c.optimum, abs=2e-4)
    assert r.continuous_objective <= r.objective + 1e-12
    assert r.loss == pytest.approx(r.objective - r.continuous_objective) and r.loss >= 0
    assert [q.objective for q in r.pairs] == sorted(q.objective for q in r.pairs)


def test_chain_formulas():
    pch = 0.0127
    for z1, z2, L in ((11, 44, 92), (14, 57, 100), (15, 15, 80)):
        c = O.centre_distance(z1, z2, pch, L)
        assert O.chain_links(z1, z2, pch, c) == pytest.approx(L, abs=1e-9)
    # against the exact open-belt length around the two pitch circles
    z1, z2, C = 12, 48, 0.42
    d1, d2 = O.pitch_diameter(z1, pch), O.pitch_diameter(z2, pch)
    phi = math.asin((d2 - d1) / (2 * C))
    exact = 2 * C * math.cos(phi) + math.pi * (d1 + d2) / 2 + phi * (d2 - d1)
    assert O.chain_links(z1, z2, pch, C) == pytest.approx(exact / pch, abs=0.3)
    assert math.isnan(O.centre_distance(11, 44, pch, 20))  # chain far too short


def test_chain_constraint_against_brute_force(p):
    ch = ChainConstraint(pitch=0.0127, centre_min=0.400, centre_max=0.410)
    z1r, z2r = (10, 14), (38, 56)

    def fits(z1, z2):
        dmin = 0.5 * (O.pitch_diameter(z1, 0.0127) + O.pitch_diameter(z2, 0.0127))
        for L in range(10, 400, 2):
            c = O.centre_distance(z1, z2, 0.0127, L)
            if math.isfinite(c) and max(0.400, dmin) <= c <= 0.410:
                return L, c
        return None

    want = {(z1, z2): fits(z1, z2) for z1 in range(10, 15) for z2 in range(38, 57)}
    ok = {k for k, v in want.items() if v}
    assert 0 < len(ok) < len(want)
    r = optimize_sprockets(p, "time_to_speed", z1_range=z1r, z2_range=z2r, chain=ch, top=10000)
    assert r.success
    assert {(q.z1, q.z2) for q in r.pairs} == ok
    for q in r.pairs:
        assert q.links % 2 == 0 and (q.links, pytest.approx(q.centre_distance)) == want[(q.z1, q.z2)]
    assert r.links == r.pairs[0].links and r.centre_distance == r.pairs[0].centre_distance
    # a fixed chain
    fixed = optimize_sprockets(p, "time_to_speed", z1_range=z1r, z2_range=z2r,
                               chain=ChainConstraint(0.0127, 0.38, 0.43, links=96), top=10000)
    assert fixed.success and all(q.links == 96 for q in fixed.pairs)


def test_sprocket_bad_input(p):
    with pytest.raises(OptimizationError, match="empty"):
        optimize_sprockets(p, z1_range=(14, 11), z2_range=(40, 50))
    with pytest.raises(OptimizationError, match="z2_min"):
        optimize_sprockets(p, z1_range=(11, 14), z2_range=(0, 50))
    with pytest.raises(OptimizationError, match="integers"):
        optimize_sprockets(p, z1_range=(11.5, 14), z2_range=(40, 50))
    with pytest.raises(OptimizationError, match="no tooth pair"):
        optimize_sprockets(p, z1_range=(11, 12), z2_range=(40, 41), bounds=(4.5, 5.0))
    with pytest.raises(OptimizationError, match="reversed"):
        ChainConstraint(0.0127, 0.5, 0.4)
    with pytest.raises(OptimizationError, match="required"):
        optimize_gear_ratio(p, method="sprocket")
    r = optimize_sprockets(p, z1_range=(11, 12), z2_range=(40, 44), chain=ChainConstraint(0.0127, 0.05, 0.06))
    assert not r.success and "no tooth pair" in r.message and "chain" in r.message


# ------------------------------------------------------------------------------------------------
# several parameters, configuration
# ------------------------------------------------------------------------------------------------


def test_default_config_loads():
    cfg = O.load_optimization_config()
    assert cfg.bounds_i12 == (3.0, 5.0) and cfg.tolerance == 1e-4
    assert cfg.annealing.x0 == 3.5
    assert cfg.bounds["R_r"] == pytest.approx((0.008, 0.012))  # mohm converted to SI
    assert set(cfg.parameter_sets["kept_40kmh"]) >= {"U", "m0", "eta", "i12", "R", "U_brush"}


@pytest.mark.parametrize("data, words", [
    ({"gear_ratio": {"bounds": [5, 3]}}, "reversed"),
    ({"gear_ratio": {"tolerence": 1e-4}}, "unknown key"),
    ({"parameters": {"mass": {"lower": 1, "upper": 2}}}, "unknown name"),
    ({"parameters": {"m0": {"lower": 1, "upper": 2, "unit": "V"}}}, "unit"),
    ({"parameters": {"m0": {"lower": 260, "upper": 240, "unit": "kg"}}}, "reversed"),
    ({"sprocket": {"z1": [16, 10]}}, "empty"),
    ({"annealing": {"seed": -2}}, "seed"),
    ({"parameter_sets": {"x": ["U", "nope"]}}, "unknown name"),
])
def test_bad_config(data, words):
    with pytest.raises(OptimizationError, match=words):
        O.config_from_dict(data, "test.yaml")


def test_multi_parameter_search_physics(p):
    """More voltage and less mass are faster: the optimum sits at those bounds."""
    b = {"U": (44.0, 52.0), "m0": (235.0, 260.0)}
    r = optimize_parameters(p, ["U", "m0"], "time_to_speed", bounds=b, maxiter=8, popsize=5, seed=1)
    assert r.success, r.message
    assert r.optimum["U"] == pytest.approx(52.0, rel=1e-4) and r.optimum["m0"] == pytest.approx(235.0, rel=1e-4)
    assert r.at_bounds == {"U": "upper", "m0": "lower"}
    corner = O.Objective(p, O.make_task("time_to_speed"), ("U", "m0"))([[52.0, 235.0]])[0]
    assert r.objective <= corner + 1e-6
    assert r.objective < r.objective_at_present and r.gain > 0
    assert r.history.x.shape == (r.evaluations, 2)
    r1 = optimize_parameters(p, ["U"], bounds={"U": (44.0, 52.0)}, method="exact")
    assert r1.success and r1.optimum["U"] == pytest.approx(52.0, abs=1e-4) and r1.at_bounds == {"U": "upper"}


def test_multi_parameter_search_vs_one_dimensional(p):
    """i12 with R: no worse than the exact 1-D i12 optimum at the nominal radius (a feasible point)."""
    e = optimize_gear_ratio(p, "time_to_speed", bounds=(3.0, 5.0))
    r = optimize_parameters(p, ["i12", "R"], "time_to_speed", bounds={"i12": (3.0, 5.0), "R": (0.20, 0.25)},
                            maxiter=15, popsize=6, seed=2)
    assert r.success
    assert r.objective <= e.objective + 1e-6
    a = optimize_parameters(p, ["i12", "R"], "time_to_speed", bounds={"i12": (3.0, 5.0), "R": (0.20, 0.25)},
                            method="annealing", annealing=AnnealingOptions(seed=0, x0=None, maxiter=30))
    assert a.success and a.evaluations > 0


def test_multi_parameter_bad_input(p):
    with pytest.raises(OptimizationError, match="unknown name"):
        optimize_parameters(p, ["i12", "gearbox"])
    with pytest.raises(OptimizationError, match="bounds of J_r"):
        optimize_parameters(p, ["J_r"])
    with pytest.raises(OptimizationError, match="reversed"):
        optimize_parameters(p, ["U"], bounds={"U": (52.0, 44.0)})
    with pytest.raises(OptimizationError, match="not among"):
        optimize_parameters(p, ["U"], bounds={"m0": (240.0, 250.0)})
    with pytest.raises(OptimizationError, match="more than once"):
        optimize_parameters(p, ["U", "U"])
    with pytest.raises(OptimizationError, match="one parameter"):
        optimize_parameters(p, ["U", "m0"], method="exact")
    with pytest.raises(OptimizationError, match="unknown for several"):
        optimize_parameters(p, ["U"], method="simplex")


# ------------------------------------------------------------------------------------------------
# outputs: pictures, files, command line, published comparison
# ------------------------------------------------------------------------------------------------


def test_plots_and_files(p, tmp_path):
    from racecar_sim_ros.plots.optimize import save_outputs

    r = optimize_gear_ratio(p, "time_over_distance", 100.0)
    files = save_outputs(r, p, tmp_path, n_curve=41)
    names = {f.name for f in files}
    assert {"optimize.json", "optimize_history.csv", "optimize_curve.png", "optimize_history.png",
            "optimize_distance_time.png"} <= names
    for f in files:
        if f.suffix == ".png":
            assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 10000
    d = json.loads((tmp_path / "optimize.json").read_text())
    assert d["success"] and d["optimum"] == pytest.approx(r.optimum) and len(d["history"]["f"]) == r.evaluations
    rows = (tmp_path / "optimize_history.csv").read_text().strip().splitlines()
    assert len(rows) == r.evaluations + 1 and rows[0].startswith("evaluation,phase,i12,f")
    s = optimize_sprockets(p, z1_range=(11, 12), z2_range=(44, 46))
    files = save_outputs(s, p, tmp_path / "spr", n_curve=21)
    assert (tmp_path / "spr" / "optimize_pairs.csv").read_text().startswith("z1,z2,ratio")


def test_distance_time_curves(p):
    from racecar_sim_ros.plots.optimize import distance_time_curves

    curves = distance_time_curves(p, [4.0, 3.0, 5.0])
    for r, t, s, te in curves:
        assert s[-1] == pytest.approx(100.0, abs=1e-6) and te == pytest.approx(event_times(p, Event.distance(100), [r])[0], abs=1e-12)


def test_cli_optimize(tmp_path, capsys):
    from racecar_sim_ros.cli import main as cli

    rc = cli.main(["optimize", "--task", "time_to_speed", "--target", "40km/h", "--bounds", "3", "5",
                   "--no-progress", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "exact: i12 =" in out and (tmp_path / "optimize_curve.png").is_file()
    rc = cli.main(["optimize", "--bounds", "5", "3", "--no-progress"])
    assert rc == 2 and "reversed" in capsys.readouterr().err
    rc = cli.main(["optimize", "--target", "100m", "--no-progress"])
    assert rc == 2 and "needs a speed" in capsys.readouterr().err
    rc = cli.main(["optimize", "--target", "300km/h", "--no-progress"])
    assert rc == 1 and "cannot be reached" in capsys.readouterr().out
    rc = cli.main(["optimize", "--method", "sprocket", "--z1", "11", "12", "--z2", "44", "46", "--pitch", "12.7",
                   "--centre", "380", "440", "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0 and "links" in out
    csv = tmp_path / "u.csv"
    t = np.linspace(0.0, 20.0, 201)
    np.savetxt(csv, np.c_[t, 44.0 + 0 * t], delimiter=",", header="t_s,U_V", comments="")
    rc = cli.main(["optimize", "--voltage-csv", str(csv), "--json", "--no-progress"])
    out = capsys.readouterr().out
    d = json.loads(out[out.index("{"):])
    from racecar_sim_ros.measured import VoltageSeries  # the one measured series (issue 10)

    r = optimize_gear_ratio(load_car().params, "time_to_speed", supply=VoltageSeries.from_csv(csv).supply)
    assert rc == 0 and d["optimum"] == pytest.approx(r.optimum, abs=1e-12)
    # and the same voltage given raw: the same optimum to the integrator's accuracy
    raw = optimize_gear_ratio(load_car().params, "time_to_speed", supply=O.MeasuredVoltage(t, 44.0 + 0 * t))
    assert raw.optimum == pytest.approx(r.optimum, abs=1e-3)


def test_parse_target():
    from racecar_sim_ros.cli.optimize import parse_target

    assert parse_target("40km/h", "time_to_speed") == pytest.approx(40 / 3.6)
    assert parse_target("100m", "time_over_distance") == 100.0
    assert parse_target("0.1 km", "speed_at_distance") == pytest.approx(100.0)
    assert parse_target("5", "speed_at_time") == 5.0
    with pytest.raises(ValueError, match="unit 'mph'"):
        parse_target("30mph", "time_to_speed")


def test_published_comparison(p):
    res = O.compare_published(p, annealing=False)
    text = O.format_comparison(res)
    assert "4.030" in text and "4.640" in text and "3.871" in text
    assert res["r40"].success and res["r100"].success
    assert res["t100_3"] >= res["r100"].objective and res["t100_5"] >= res["r100"].objective
