"""Gear-ratio optimisation: exact bounded search, annealing, sprocket pairs, several parameters.

The objective is the simulated event of one competition task (model.md, "Events") for the car
with the chosen parameter value(s):

=====================  ===========================================  ======  =========
task                   objective                                    unit    sense
=====================  ===========================================  ======  =========
``time_to_speed``      time from standstill to ``target`` m/s       s       minimise
``time_over_distance`` time to cover ``target`` m                   s       minimise
``speed_at_distance``  speed when ``target`` m are covered          m/s     maximise
``speed_at_time``      speed ``target`` s after the start           m/s     maximise
=====================  ===========================================  ======  =========

Methods (all return an :class:`OptimizationResult`, never a bare number), one module each:

* ``exact`` (:mod:`.search`, :func:`minimize_1d`): every ratio of a grid over the bounds in ONE
  batched simulation, then the best local minima of the grid (default 2, so a jump from
  grip/slide switching cannot hide the better basin) are refined in lock-step, all probes of one
  round in one batch: a safeguarded parabolic step with a guard point, bisection when a step does
  not halve the bracket.  It stops when the bracket around the best point is at most ``tol`` wide.
* ``annealing`` (:mod:`.annealing`): :func:`scipy.optimize.dual_annealing` with a seed, comparable
  to the published MATLAB ``simulannealbnd`` run (bounds 3..5, start 3.5, no hybrid local search,
  a stall rule like simulannealbnd's; see :class:`AnnealingOptions`).
* ``sprocket`` (:mod:`.sprockets`, :func:`optimize_sprockets`): every integer pair (z1, z2) of the
  tooth ranges (unique ratios simulated once, in batches), optionally restricted by a chain /
  centre-distance constraint (:class:`ChainConstraint`, :mod:`.chain`), reported with its loss
  against the continuous optimum.
* several parameters (:mod:`.multiparam`, :func:`optimize_parameters`): a chosen subset of
  :class:`CarParams` with bounds from ``config/optimization.yaml``; batched differential evolution
  (population of one generation = one batch) or dual annealing.

The one-parameter entry is :func:`optimize_gear_ratio` (:mod:`.gear_ratio`); the objective is
:class:`Objective` (:mod:`.objective`), the tasks :mod:`.task`, the result types :mod:`.results`,
the configuration :mod:`.config`, the checks of the request fields :mod:`.checks`, whether a measured voltage series covers a
request :mod:`.coverage` and the comparison with the published figures :mod:`.compare`.

One request path (:mod:`.request`) for the command line and the ROS service: both build an
:class:`OptimizeRequest`; :func:`resolve_request` fixes its defaults, bounds and annealing start
from the configuration (a configured start outside the bounds becomes their midpoint);
:func:`solve` dispatches the method with a :class:`SearchContext` (supply, step, progress,
cancel, limits).

Bad requests (unknown task / method / parameter, reversed or non-positive bounds, empty tooth
ranges, a bad tolerance ...) raise :class:`OptimizationError` (a ``ValueError``) naming the field,
the value and what is allowed.  A valid request that has no answer (the car cannot reach the
target for any ratio in the bounds, no tooth pair satisfies the chain constraint, the search was
cancelled) returns a result with ``success=False`` and the reason in ``message``.
:func:`run_request` never raises for bad input: it turns the error into such a result (for the
ROS service).

Work per request (:mod:`.limits`): a request asking for more tooth pairs (after the bounds and the
chain constraint) or more planned simulations than :class:`WorkLimits` allows (module constants,
``limits:`` in the configuration) is refused before any simulation, the refusal naming the fields,
the count and the limit.

Progress and cancel: ``progress(p: Progress) -> bool | None`` is called after every batch of
simulations (every single run for annealing); returning ``True`` cancels the search. ``cancel``
(a callable returning True, or a ``threading.Event``) is checked before every sub-batch of about
:data:`CHECK_SECONDS` of simulation; either way the result is ``success=False`` with a message
starting with "cancelled".
"""
from racecar_sim_ros.analysis.optimize.annealing import AnnealingOptions
from racecar_sim_ros.analysis.optimize.chain import ChainConstraint, centre_distance, chain_links, pitch_diameter
from racecar_sim_ros.analysis.optimize.compare import compare_published, format_comparison
from racecar_sim_ros.analysis.optimize.config import (OptimizationConfig, config_from_dict, default_config_path,
                                                      load_optimization_config)
from racecar_sim_ros.analysis.optimize.coverage import (coverage_after, coverage_problem, nominal_event_time,
                                                       request_refusal)
from racecar_sim_ros.analysis.optimize.gear_ratio import optimize_gear_ratio
from racecar_sim_ros.analysis.optimize.limits import (CHECK_SECONDS, MAX_SIMULATIONS, MAX_SPROCKET_PAIRS, Cancel,
                                                      WorkLimits)
from racecar_sim_ros.analysis.optimize.multiparam import optimize_parameters
from racecar_sim_ros.analysis.optimize.objective import Objective, run_rows
from racecar_sim_ros.analysis.optimize.request import (OptimizeRequest, ResolvedRequest, SearchContext,
                                                     annealing_options, resolve_request, run_request, solve)
from racecar_sim_ros.analysis.optimize.results import (History, MultiParamResult, OptimizationResult, Progress,
                                                       ProgressCallback, SprocketPair, SprocketResult)
from racecar_sim_ros.analysis.optimize.search import ScalarSearch, minimize_1d
from racecar_sim_ros.analysis.optimize.sprockets import optimize_sprockets
from racecar_sim_ros.analysis.optimize.task import (DEFAULT_BOUNDS, DEFAULT_CANDIDATES, DEFAULT_GRID, DEFAULT_TARGETS,
                                                    DEFAULT_TOL, METHODS, MULTI_METHODS, TASKS, TEETH_RANGE,
                                                    OptimizationError, Task, make_task)
from racecar_sim_ros.model.sim import DEFAULT_DT, MeasuredVoltage

__all__ = [
    "AnnealingOptions", "CHECK_SECONDS", "Cancel", "ChainConstraint", "DEFAULT_BOUNDS", "DEFAULT_CANDIDATES",
    "DEFAULT_DT", "DEFAULT_GRID", "DEFAULT_TARGETS", "DEFAULT_TOL", "History", "MAX_SIMULATIONS", "MAX_SPROCKET_PAIRS",
    "METHODS", "MULTI_METHODS", "MeasuredVoltage", "MultiParamResult", "Objective", "OptimizationConfig",
    "OptimizationError", "OptimizationResult", "OptimizeRequest", "Progress", "ProgressCallback", "ResolvedRequest",
    "ScalarSearch", "SearchContext", "SprocketPair", "SprocketResult", "TASKS", "TEETH_RANGE", "Task", "WorkLimits",
    "annealing_options", "centre_distance", "chain_links", "compare_published", "config_from_dict", "coverage_after",
    "coverage_problem", "nominal_event_time",
    "default_config_path", "format_comparison", "load_optimization_config", "make_task", "minimize_1d",
    "optimize_gear_ratio", "optimize_parameters", "optimize_sprockets", "pitch_diameter", "request_refusal", "resolve_request",
    "run_request", "solve"
]
