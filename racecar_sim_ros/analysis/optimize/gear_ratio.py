"""The one-parameter entry :func:`optimize_gear_ratio` (exact | annealing | sprocket) and its result."""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from racecar_sim_ros.analysis.optimize.annealing import AnnealingOptions, planned_annealing, run_annealing, start_within
from racecar_sim_ros.analysis.optimize.chain import ChainConstraint
from racecar_sim_ros.analysis.optimize.checks import as_params, bound_side, check_bounds, check_names, check_tol
from racecar_sim_ros.analysis.optimize.limits import Cancel, WorkLimits
from racecar_sim_ros.analysis.optimize.objective import Objective, best_in_bounds
from racecar_sim_ros.analysis.optimize.results import OptimizationResult, ProgressCallback, SearchCancelled
from racecar_sim_ros.analysis.optimize.search import MAX_ROUNDS, minimize_1d, planned_1d
from racecar_sim_ros.analysis.optimize.sprockets import optimize_sprockets
from racecar_sim_ros.analysis.optimize.task import (DEFAULT_BOUNDS, DEFAULT_CANDIDATES, DEFAULT_GRID, DEFAULT_TOL,
                                                    METHODS, OptimizationError, Task, make_task)
from racecar_sim_ros.model.params import Car, CarParams
from racecar_sim_ros.model.sim import DEFAULT_DT, MeasuredVoltage


def optimize_gear_ratio(params: CarParams | Car, task: str | Task = "time_to_speed", target: float | None = None,
                        bounds: tuple[float, float] = DEFAULT_BOUNDS, method: str = "exact", *,
                        tol: float = DEFAULT_TOL, supply: MeasuredVoltage | None = None, dt: float = DEFAULT_DT,
                        progress: ProgressCallback | None = None, parameter: str = "i12",
                        n_grid: int = DEFAULT_GRID, candidates: int = DEFAULT_CANDIDATES,
                        annealing: AnnealingOptions | None = None,
                        z1_range: tuple[int, int] | None = None, z2_range: tuple[int, int] | None = None,
                        chain: ChainConstraint | None = None, cancel: Cancel | None = None,
                        limits: WorkLimits | None = None) -> OptimizationResult:
    """Optimise the gear ratio (or any one ``parameter``) of a car for a task.

    ``target`` is SI (m/s, m or s; default 40 km/h, 100 m, 100 m, 5 s). ``bounds`` (lower, upper)
    of the parameter. ``method``: ``exact`` | ``annealing`` | ``sprocket`` (then ``z1_range``,
    ``z2_range`` and optionally ``chain``, see :func:`optimize_sprockets`).
    ``cancel`` (callable or threading.Event) stops the search within one sub-batch; ``limits``
    (default :class:`WorkLimits`) bounds the simulations it may plan.
    Raises :class:`OptimizationError` for an invalid request (also one over the limits, before
    any simulation); an unreachable target or a cancelled search gives ``success=False``.
    """
    if method not in METHODS:
        raise OptimizationError(f"method {method!r} unknown; allowed: {', '.join(METHODS)}")
    tk = make_task(task, target)
    p = as_params(params)
    if method == "sprocket":
        if parameter != "i12":
            raise OptimizationError(f"parameter {parameter!r}: the sprocket method optimises i12 only")
        if z1_range is None or z2_range is None:
            raise OptimizationError("sprocket method: z1_range and z2_range (tooth count ranges) are required")
        return optimize_sprockets(p, tk, z1_range=z1_range, z2_range=z2_range, bounds=bounds, chain=chain, tol=tol,
                                  supply=supply, dt=dt, progress=progress, n_grid=n_grid, candidates=candidates,
                                  cancel=cancel, limits=limits)
    names = check_names((parameter,))
    lo, hi = check_bounds(parameter, bounds)
    tol = check_tol(tol, lo, hi)
    lim = limits if limits is not None else WorkLimits()
    obj = Objective(p, tk, names, supply, dt, progress, method, cancel)
    present = float(obj.present()[0])
    info: dict[str, Any] = {}
    cancelled = False
    try:
        if method == "exact":
            info = _exact(obj, lo, hi, tol, n_grid, candidates, present, lim)
        else:
            info = _annealing_1d(obj, lo, hi, present, annealing, lim)
    except SearchCancelled:
        cancelled = True
    return _finish_1d(obj, tk, method, parameter, lo, hi, tol, present, info, cancelled)


def _exact(obj: Objective, lo: float, hi: float, tol: float, n_grid: int, candidates: int, present: float,
           lim: WorkLimits) -> dict[str, Any]:
    """Method ``exact`` (the plan checked against the limits first); returns the result details."""
    what = f"grid_points {n_grid} + 1 (present value) + 2 x candidates {candidates} x {MAX_ROUNDS} rounds"
    lim.check_simulations("exact", planned_1d(n_grid, candidates, 1), obj.task, what, "lower grid_points or candidates")
    s = minimize_1d(obj, lo, hi, tol=tol, n_grid=n_grid, candidates=candidates, extra=[present])
    return {"rounds": s.rounds, "converged": s.converged, "bracket": list(s.bracket),
            "candidates": [[c[0], float(obj.task.natural(c[1]))] for c in s.candidates], "n_grid": n_grid}


def _annealing_1d(obj: Objective, lo: float, hi: float, present: float, annealing: AnnealingOptions | None,
                  lim: WorkLimits) -> dict[str, Any]:
    """Method ``annealing`` (the plan checked against the limits first); returns the result details."""
    opts = (annealing or AnnealingOptions()).checked(1)
    if annealing is None:
        opts = start_within(opts, lo, hi)  # the default start 3.5 may be outside
    x0 = None if opts.x0 is None else np.array([float(np.ravel([opts.x0])[0])])
    if x0 is not None and not lo <= x0[0] <= hi:
        raise OptimizationError(f"annealing x0 = {float(x0[0])!r} outside the bounds [{lo:g}, {hi:g}]")
    planned, what = planned_annealing(opts, 1)
    if planned is not None:
        lim.check_simulations("annealing", planned + 1, obj.task, f"{what} + 1 (present value)",
                              "lower annealing max_evaluations or maxiter")
    obj([present])  # the response reports the objective at the present value
    run_annealing(obj, [(lo, hi)], opts, x0, lim.evaluations(obj.task))
    return {"stop_reason": getattr(obj, "stop_reason", ""), "seed": opts.seed,
            "x0": None if x0 is None else float(x0[0]), "local_search": opts.local_search}


def _finish_1d(obj: Objective, tk: Task, method: str, parameter: str, lo: float, hi: float, tol: float,
               present: float, info: dict[str, Any], cancelled: bool) -> OptimizationResult:
    """The result from the points evaluated within [lo, hi] (success, or the reason it failed)."""
    x, f = best_in_bounds(obj, lo, hi)
    fp = obj._cache.get((present,), math.nan)
    nat = tk.natural
    obj_at = float(nat(f)) if math.isfinite(f) else math.nan
    present_f = float(nat(fp)) if math.isfinite(fp) else math.nan
    gain = (fp - f) if (math.isfinite(fp) and math.isfinite(f)) else math.nan
    wall = time.perf_counter() - obj.t0
    if cancelled:
        success = False
        msg = obj.cancel_message()
        if math.isfinite(f):
            msg += f" (best so far {parameter} = {x:.5f}: {obj_at:.4f} {tk.unit})"
    elif not math.isfinite(f):
        success = False
        msg = obj.failure_reason(lo, hi)
    else:
        success = True
        msg = ""
    ab = bound_side(x, lo, hi, tol) if math.isfinite(x) else ""
    if success:
        unr = sum(1 for k, v in obj._cache.items() if not math.isfinite(v))
        notes = []
        if ab:
            notes.append(f"optimum at the {ab} bound: widen the bounds to see whether a better value lies beyond")
        if unr:
            notes.append(f"target not reached at {unr} of {obj.evaluations} evaluated points")
        if method == "exact" and not info.get("converged", True):
            notes.append("refinement stopped at the round limit before reaching the tolerance")
        info["notes"] = notes
    r = OptimizationResult(success=success, message=msg, task=tk.kind, target=tk.target, method=method, optimum=x,
                           objective=obj_at, objective_unit=tk.unit, evaluations=obj.evaluations,
                           simulations=obj.simulations, wall_time=wall, history=obj.history(), parameter=parameter,
                           bounds=(lo, hi), tol=tol, present=present, objective_at_present=present_f,
                           gain=float(gain) if math.isfinite(gain) else math.nan, at_bound=ab, sense=tk.sense,
                           details=info)
    if success:
        r.message = r.summary() + ("; " + "; ".join(info["notes"]) if info.get("notes") else "")
    obj.done()
    return r
