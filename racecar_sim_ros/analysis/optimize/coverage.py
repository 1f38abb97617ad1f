"""Does a measured voltage series cover a gear-ratio request? (no ROS)

A search run on a measured U_term(t) is only an answer where the series covers the simulated
event: before the search, the event of the present car with Table 1 U (:func:`coverage_problem`);
after it, for time tasks, the event at the optimum and at the present ratio
(:func:`coverage_after`). Past its end a series holds its last value, so a shorter series would
give a confident answer from a voltage nobody measured. Each returns why not (one line naming
the lengths in s and what to do), or ''. :func:`request_refusal` is the refusal before any work
(the series is not one stream, has holes, or there is none yet).
"""
from __future__ import annotations

import math

from racecar_sim_ros.analysis.optimize.request import OptimizeRequest
from racecar_sim_ros.analysis.optimize.task import make_task
from racecar_sim_ros.measured.supply_rules import series_refusal
from racecar_sim_ros.model.params import CarParams
from racecar_sim_ros.model.sim import MeasuredVoltage, event_times


def request_refusal(problem: str | None, missing: str | None, supply: MeasuredVoltage | None, topic: str) -> str:
    """Why a use_measured_voltage request is refused before any work, or '': the series is not one
    stream (``problem``), has holes (``missing``, :func:`~racecar_sim_ros.measured.supply_rules.series_refusal`)
    or none arrived yet on ``topic`` (``supply`` None)."""
    why = series_refusal(problem, missing, "answered from")
    if why or supply is not None:
        return why
    return (f"use_measured_voltage: no voltage estimate received on {topic} yet (start filter_node and a logger "
            "bridge or replay)")


def nominal_event_time(request: OptimizeRequest, params: CarParams) -> float:
    """The event time [s] of the request's task for the present car with Table 1 U; nan if the
    task is invalid or the event is not reached (the search then answers why)."""
    try:
        task = make_task(request.task, request.target or None)
    except Exception:
        return math.nan
    if task.kind == "speed_at_time":
        return task.target
    try:
        t = float(event_times(params, task.event(), [params.i12])[0])
    except Exception:
        return math.nan
    return t if math.isfinite(t) else math.nan


def series_span_s(supply: MeasuredVoltage) -> float:
    """How long the series covers from the launch [s]."""
    return float(supply.t[-1])


def coverage_problem(request: OptimizeRequest, params: CarParams, supply: MeasuredVoltage) -> str:
    """Why the measured series is too short for the request (checked before the search), or ''."""
    need = nominal_event_time(request, params)
    have = series_span_s(supply)
    if not math.isfinite(need) or have >= need:
        return ""
    return (f"use_measured_voltage: the measured voltage series covers {have:.2f} s from the launch, but the "
            f"{request.task} event of the present car (i12 = {params.i12:g}, Table 1 U) takes {need:.2f} s: a "
            f"series at least {need:.2f} s long is needed (record or replay the whole run)")


def coverage_after(res, supply: MeasuredVoltage) -> str:
    """Why the series does not cover the event at the optimum or at the present ratio of the
    result ``res`` (an OptimizationResult; time tasks only), or ''."""
    if res.objective_unit != "s":
        return ""
    times = [t for t in (res.objective, res.objective_at_present) if t is not None and math.isfinite(t)]
    have = series_span_s(supply)
    if not times or have >= max(times):
        return ""
    return (f"use_measured_voltage: the measured voltage series covers {have:.2f} s from the launch, but the event "
            f"takes {res.objective:.2f} s at the optimum and {res.objective_at_present:.2f} s at the present ratio: "
            f"a series at least {max(times):.2f} s long is needed (record or replay the whole run)")
