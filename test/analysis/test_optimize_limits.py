"""Bounded, cancellable work per optimisation request (issue 16): no ROS, real simulations.

Requests over a limit are refused before any simulation (counted through the progress callback
and the result); a cancel stops a search within one sub-batch. The tests wait for events
(progress reports, cancel checks), never for wall time.
"""
import threading

import pytest

from racecar_sim_ros.analysis.optimize import (MAX_SIMULATIONS, MAX_SPROCKET_PAIRS, AnnealingOptions, OptimizationError,
                                               OptimizeRequest, WorkLimits, config_from_dict, load_optimization_config,
                                               optimize_gear_ratio, optimize_parameters, optimize_sprockets,
                                               run_request)
from racecar_sim_ros.model import load_car

WAIT_S = 120.0  # guard of every event wait: a wait that times out fails the test, it never passes one


@pytest.fixture(scope="module")
def p():
    return load_car().params


class Reports:
    """A progress callback that keeps every report."""

    def __init__(self):
        self.seen = []

    def __call__(self, pr):
        self.seen.append(pr)


# ------------------------------------------------------------------------------------------------
# limits: refused before any simulation, the numbers in the message
# ------------------------------------------------------------------------------------------------


def test_sprocket_request_over_z_4_to_400_is_refused_at_once(p):
    seen = Reports()
    r = run_request(OptimizeRequest(method="sprocket", z1_min=4, z1_max=400, z2_min=4, z2_max=400), p, progress=seen)
    assert not r.success
    assert r.evaluations == 0 and r.simulations == 0 and seen.seen == []
    assert "z1 4..400 x z2 4..400 = 157,609 pairs" in r.message
    assert f"limit of {MAX_SPROCKET_PAIRS:,} pairs" in r.message and "limits.sprocket_pairs" in r.message
    assert "narrow z1_min..z1_max or z2_min..z2_max" in r.message
    with pytest.raises(OptimizationError, match="157,609 pairs"):
        optimize_sprockets(p, z1_range=(4, 400), z2_range=(4, 400), progress=seen)
    assert seen.seen == []


def test_sprocket_limit_counts_pairs_after_the_bounds(p):
    # z1 10..11 x z2 36..44 = 18 pairs; ratio within [3.9, 4.1]: 39, 40, 41 / 10 and 43, 44 / 11 = 5 pairs
    kw = dict(z1_range=(10, 11), z2_range=(36, 44), bounds=(3.9, 4.1), tol=1e-3)
    seen = Reports()
    with pytest.raises(OptimizationError) as e:
        optimize_sprockets(p, limits=WorkLimits(sprocket_pairs=4), progress=seen, **kw)
    msg = str(e.value)
    assert "z1 10..11 x z2 36..44 = 18 pairs, 5 with a ratio within the bounds [3.9, 4.1]" in msg
    assert "limit of 4 pairs" in msg and seen.seen == []
    r = optimize_sprockets(p, limits=WorkLimits(sprocket_pairs=5), **kw)  # just under (at) the limit: runs
    assert r.success, r.message
    assert r.pairs_evaluated == 5 and {(pr.z1, pr.z2) for pr in r.pairs} <= {(10, 39), (10, 40), (10, 41), (11, 43), (11, 44)}


def test_sprocket_limit_from_the_configuration(p):
    cfg = config_from_dict({"limits": {"sprocket_pairs": 20}, "sprocket": {"z1": [10, 11], "z2": [36, 45]}}, "t.yaml")
    assert cfg.limits == WorkLimits(sprocket_pairs=20, simulations=MAX_SIMULATIONS)
    under = run_request(OptimizeRequest(method="sprocket", tolerance=1e-3), p, config=cfg)  # 2 x 10 = 20 pairs
    assert under.success and under.pairs_evaluated == 20, under.message
    seen = Reports()
    over = run_request(OptimizeRequest(method="sprocket", z1_min=10, z1_max=11, z2_min=36, z2_max=46), p,
                       config=cfg, progress=seen)
    assert not over.success and over.evaluations == 0 and seen.seen == []
    assert "z1 10..11 x z2 36..46 = 22 pairs" in over.message and "limit of 20 pairs" in over.message


def test_shipped_configuration_has_the_default_limits():
    cfg = load_optimization_config()
    assert cfg.limits == WorkLimits() == WorkLimits(MAX_SPROCKET_PAIRS, MAX_SIMULATIONS)
    # the default tooth ranges are far below the limit
    assert (cfg.z1_range[1] - cfg.z1_range[0] + 1) * (cfg.z2_range[1] - cfg.z2_range[0] + 1) < MAX_SPROCKET_PAIRS


@pytest.mark.parametrize("data, field", [
    ({"limits": {"sprocket_pairs": 0}}, "limits.sprocket_pairs"),
    ({"limits": {"simulations": 2.5}}, "limits.simulations"),
    ({"limits": {"simulations": True}}, "limits.simulations"),
    ({"limits": {"evaluations": 10}}, "unknown key"),
    ({"limits": [1, 2]}, "limits must be a mapping"),
])
def test_bad_limits_in_the_configuration(data, field):
    with pytest.raises(OptimizationError, match=field):
        config_from_dict(data, "t.yaml")


def test_bad_limits_in_code():
    with pytest.raises(OptimizationError, match="limits.simulations = -1: allowed integer >= 1"):
        WorkLimits(simulations=-1)
    with pytest.raises(OptimizationError, match="limits.sprocket_pairs = 1.5"):
        WorkLimits(sprocket_pairs=1.5)


def test_annealing_over_the_simulation_limit_is_refused(p):
    cfg = config_from_dict({"limits": {"simulations": 100}}, "t.yaml")
    seen = Reports()
    r = run_request(OptimizeRequest(method="annealing"), p, config=cfg, progress=seen)  # 3000 + 1 evaluations
    assert not r.success and r.evaluations == 0 and seen.seen == []
    assert "max_evaluations 3,000 x 1 parameter(s) + 1 (present value) = 3,001 evaluations" in r.message
    assert "limit of 100 simulations" in r.message and "limits.simulations" in r.message
    # speed_at_distance: two runs per evaluation; 20 + 1 evaluations = 42 simulations
    o = AnnealingOptions(seed=1, max_evaluations=20)
    with pytest.raises(OptimizationError, match=r"21 evaluations x 2 runs \(speed_at_distance\) = 42 simulations"):
        optimize_gear_ratio(p, "speed_at_distance", method="annealing", annealing=o, limits=WorkLimits(simulations=41),
                            progress=seen)
    assert seen.seen == []
    ok = optimize_gear_ratio(p, "speed_at_distance", method="annealing", annealing=o, limits=WorkLimits(simulations=42))
    assert ok.success and ok.evaluations <= 21 and ok.simulations <= 42, ok.message


def test_open_ended_annealing_is_capped_by_the_limit(p):
    o = AnnealingOptions(seed=2, max_evaluations=None, local_search=True, maxiter=1000)
    r = optimize_gear_ratio(p, "time_to_speed", method="annealing", annealing=o, limits=WorkLimits(simulations=30))
    assert r.evaluations == 30 and "simulation limit" in r.details["stop_reason"]


def test_multi_parameter_searches_over_the_limit_are_refused(p):
    b = {"U": (44.0, 52.0), "m0": (235.0, 260.0)}
    seen = Reports()
    with pytest.raises(OptimizationError) as e:
        optimize_parameters(p, ["U", "m0"], "time_to_speed", bounds=b, maxiter=100, popsize=10, polish=False,
                            limits=WorkLimits(simulations=2000), progress=seen)
    assert "differential_evolution: 1 + popsize 10 x 2 parameters x (maxiter 100 + 1) = 2,021 evaluations" in str(e.value)
    assert "limit of 2,000 simulations" in str(e.value) and "maxiter or popsize" in str(e.value)
    with pytest.raises(OptimizationError, match="max_evaluations 3,000 x 2 parameter"):
        optimize_parameters(p, ["U", "m0"], bounds=b, method="annealing", limits=WorkLimits(simulations=5000),
                            progress=seen)
    # the configuration's limits apply when none are given
    cfg = config_from_dict({"limits": {"simulations": 50}}, "t.yaml")
    with pytest.raises(OptimizationError, match="limit of 50 simulations"):
        optimize_parameters(p, ["U", "m0"], bounds=b, config=cfg, maxiter=8, popsize=5, progress=seen)
    assert seen.seen == []
    # just under: 1 + max(5, 2 x 2) x (3 + 1) = 21 evaluations without the polish
    r = optimize_parameters(p, ["U", "m0"], bounds=b, maxiter=3, popsize=2, polish=False, limits=WorkLimits(simulations=21))
    assert r.success and r.evaluations <= 21, r.message


def test_exact_plan_over_the_limit_is_refused(p):
    with pytest.raises(OptimizationError, match="grid_points 500 .* = 1,301 evaluations.*limit of 1,000 simulations"):
        optimize_gear_ratio(p, n_grid=500, limits=WorkLimits(simulations=1000))


# ------------------------------------------------------------------------------------------------
# cancel: between sub-batches, from another thread, through run_request
# ------------------------------------------------------------------------------------------------


def test_cancel_set_from_another_thread_after_the_first_report(p):
    """The service's case: a watcher thread sets the cancel when it learns the client has gone."""
    cancel = threading.Event()
    first = threading.Event()
    cancel_set = threading.Event()
    reports = []

    def progress(pr):
        reports.append(pr.evaluations)
        if len(reports) == 1:
            first.set()
            assert cancel_set.wait(WAIT_S)  # the search goes on only once the other thread has set the cancel

    def watcher():
        if first.wait(WAIT_S):
            cancel.set()
            cancel_set.set()

    th = threading.Thread(target=watcher)
    th.start()
    r = run_request(OptimizeRequest(method="sprocket"), p, progress=progress, cancel=cancel)
    th.join(WAIT_S)
    assert not th.is_alive()
    assert not r.success and r.message.startswith("cancelled"), r.message
    assert "by the caller" in r.message
    # no simulation after the cancel: the check comes before every sub-batch
    assert r.evaluations == reports[0]
    assert r.evaluations < 259  # the default ranges: 259 pairs, far fewer evaluated
    assert len(r.history) == r.evaluations


def test_cancel_stops_within_one_sub_batch(p):
    """A cancel that becomes true at its 3rd check stops the first grid (21 points) after two
    sub-batches; sub-batches start at 1 row and at most double."""
    checks = [0]

    def cancel():
        checks[0] += 1
        return checks[0] >= 3

    seen = Reports()
    r = optimize_gear_ratio(p, "time_to_speed", progress=seen, cancel=cancel)
    assert not r.success and r.message.startswith("cancelled by the caller after"), r.message
    assert checks[0] == 3 and 2 <= r.evaluations <= 3
    assert [s.phase for s in seen.seen] == ["done"]  # cancelled inside the first batch: only the final report


def test_cancel_already_set_runs_nothing(p):
    ev = threading.Event()
    ev.set()
    seen = Reports()
    for r in (optimize_gear_ratio(p, cancel=ev, progress=seen),
              optimize_sprockets(p, z1_range=(10, 12), z2_range=(36, 40), cancel=ev, progress=seen),
              optimize_parameters(p, ["U", "m0"], bounds={"U": (44.0, 52.0), "m0": (235.0, 260.0)}, maxiter=3,
                                  popsize=2, cancel=ev, progress=seen),
              run_request(OptimizeRequest(method="annealing"), p, cancel=ev, progress=seen)):
        assert not r.success and r.message.startswith("cancelled") and r.evaluations == 0, r.message
    assert seen.seen == []


@pytest.mark.parametrize("method", ["differential_evolution", "annealing"])
def test_cancel_multi_parameter_search(p, method):
    ev = threading.Event()
    reports = []

    def progress(pr):
        reports.append(pr.evaluations)
        if len(reports) == 3:
            ev.set()

    r = optimize_parameters(p, ["i12", "R"], "time_to_speed", bounds={"i12": (3.0, 5.0), "R": (0.20, 0.25)},
                            method=method, maxiter=40, popsize=5, progress=progress, cancel=ev,
                            annealing=AnnealingOptions(seed=0, x0=None, maxiter=200))
    assert not r.success and r.message.startswith("cancelled by the caller"), r.message
    assert r.evaluations == reports[2]


def test_progress_callback_cancel_keeps_its_message(p):
    r = optimize_gear_ratio(p, progress=lambda pr: True)
    assert not r.success and r.message.startswith("cancelled by the progress callback after")


def test_bad_cancel_is_refused(p):
    with pytest.raises(OptimizationError, match="cancel = 3: allowed None, a threading.Event or a callable"):
        optimize_gear_ratio(p, cancel=3)
    r = run_request(OptimizeRequest(), p, cancel="stop")
    assert not r.success and "cancel = 'stop'" in r.message and r.evaluations == 0
