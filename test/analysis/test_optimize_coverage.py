"""Whether a measured voltage series covers a gear-ratio request (analysis.optimize.coverage): no ROS."""
import math

import numpy as np

from racecar_sim_ros.analysis.optimize import (OptimizeRequest, coverage_after, coverage_problem, make_task,
                                              nominal_event_time, request_refusal, run_request)
from racecar_sim_ros.model import load_car, simulate
from racecar_sim_ros.model.sim import MeasuredVoltage


def _series(seconds: float, volts: float = 24.0) -> MeasuredVoltage:
    t = np.linspace(0.0, seconds, 50)
    return MeasuredVoltage(t, np.full_like(t, volts), 0.1)


def test_the_nominal_event_time_is_the_simulated_event_of_the_present_car():
    params = load_car().params
    req = OptimizeRequest(task="time_to_speed", target=10.0)
    expected = simulate(params, make_task("time_to_speed", 10.0).event()).event_time
    assert nominal_event_time(req, params) == expected and 0 < expected < 60
    assert nominal_event_time(OptimizeRequest(task="speed_at_time", target=7.5), params) == 7.5
    assert math.isnan(nominal_event_time(OptimizeRequest(task="no_such_task"), params))


def test_a_series_shorter_than_the_nominal_event_is_refused_before_the_search_naming_both_lengths():
    params = load_car().params
    req = OptimizeRequest(task="time_to_speed", target=10.0)
    need = nominal_event_time(req, params)
    why = coverage_problem(req, params, _series(need / 2))
    assert why.startswith("use_measured_voltage: the measured voltage series covers")
    assert f"{need / 2:.2f} s" in why and f"{need:.2f} s" in why and "time_to_speed" in why
    assert coverage_problem(req, params, _series(need + 0.01)) == ""
    assert coverage_problem(OptimizeRequest(task="no_such_task"), params, _series(0.1)) == ""  # the search says why


def test_after_the_search_a_time_task_needs_the_series_to_cover_the_optimum_and_the_present_ratio():
    params = load_car().params
    req = OptimizeRequest(task="time_to_speed", target=10.0, lower=3.0, upper=5.0)
    res = run_request(req, params)
    assert res.success and res.objective_unit == "s", res.message
    longest = max(res.objective, res.objective_at_present)
    why = coverage_after(res, _series(longest - 0.05))
    assert f"at least {longest:.2f} s long" in why and f"{res.objective:.2f} s at the optimum" in why
    assert coverage_after(res, _series(longest + 0.01)) == ""
    speed = run_request(OptimizeRequest(task="speed_at_time", target=1.0, lower=3.0, upper=5.0), params)
    assert speed.success and speed.objective_unit == "m/s"
    assert coverage_after(speed, _series(0.01)) == ""  # a speed is no event time: nothing to cover after


def test_before_any_work_a_request_is_refused_for_two_publishers_holes_or_no_series_in_that_order():
    topic = "/racecar/voltage_estimate"
    short = _series(1.0)
    assert request_refusal("two publishers", "holes", short, topic) == "use_measured_voltage: two publishers"
    assert request_refusal(None, "1 missing", short, topic) == \
        "use_measured_voltage: not answered from a series with holes: 1 missing"
    none = request_refusal(None, None, None, topic)
    assert none.startswith(f"use_measured_voltage: no voltage estimate received on {topic} yet")
    assert request_refusal(None, None, short, topic) == ""  # its length is coverage_problem's
