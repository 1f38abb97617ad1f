"""Several parameters at once: batched differential evolution or dual annealing (:func:`optimize_parameters`)."""
from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Mapping, Sequence

import numpy as np

from racecar_sim_ros.analysis.optimize.annealing import AnnealingOptions, run_annealing, planned_annealing
from racecar_sim_ros.analysis.optimize.checks import as_params, check_bounds, check_names
from racecar_sim_ros.analysis.optimize.config import OptimizationConfig, load_optimization_config
from racecar_sim_ros.analysis.optimize.gear_ratio import optimize_gear_ratio
from racecar_sim_ros.analysis.optimize.limits import Cancel, WorkLimits
from racecar_sim_ros.analysis.optimize.objective import Objective
from racecar_sim_ros.analysis.optimize.results import MultiParamResult, OptimizationResult, ProgressCallback, SearchCancelled
from racecar_sim_ros.analysis.optimize.search import minimize_1d, planned_1d
from racecar_sim_ros.analysis.optimize.task import DEFAULT_TOL, MULTI_METHODS, OptimizationError, Task, make_task
from racecar_sim_ros.model.params import ALL_SPECS, PAIR, Car, CarParams
from racecar_sim_ros.model.sim import DEFAULT_DT, MeasuredVoltage


def _param_bounds(names: tuple[str, ...], bounds: Mapping[str, tuple[float, float]] | None,
                  cfg: OptimizationConfig) -> dict[str, tuple[float, float]]:
    """name -> (lower, upper) in SI: the given ones (checked), the others from the configuration."""
    given = dict(bounds or {})
    bad = [k for k in given if k not in names]
    if bad:
        raise OptimizationError(f"bounds given for {bad}, which are not among the searched parameters {list(names)}")
    out: dict[str, tuple[float, float]] = {}
    for n in names:
        if n in given:
            out[n] = check_bounds(n, given[n])
        elif n in cfg.bounds:
            out[n] = cfg.bounds[n]
        else:
            raise OptimizationError(f"bounds of {n}: none given and none in {cfg.source} (parameters: ...); give"
                                    f" bounds={{'{n}': (lower, upper)}} in SI ({ALL_SPECS['mu_s' if n == PAIR else n].unit})")
    return out


def _exact_one(p: CarParams, tk: Task, names: tuple[str, ...], bnds: dict[str, tuple[float, float]], tol: float,
               supply: MeasuredVoltage | None, dt: float, progress: ProgressCallback | None, cancel: Cancel | None,
               limits: WorkLimits) -> MultiParamResult:
    """Method ``exact``: the one-parameter search of :func:`optimize_gear_ratio`, as a multi result."""
    if len(names) != 1:
        raise OptimizationError(f"method exact searches one parameter; got {len(names)}: {list(names)}"
                                " (use differential_evolution or annealing)")
    n = names[0]
    r1 = optimize_gear_ratio(p, tk, bounds=bnds[n], method="exact", tol=tol, supply=supply, dt=dt,
                             progress=progress, parameter=n, cancel=cancel, limits=limits)
    return MultiParamResult(**{f.name: getattr(r1, f.name) for f in dataclasses.fields(OptimizationResult)
                               if f.name != "optimum"},
                            optimum={n: r1.optimum}, names=names, x=np.array([r1.optimum]), param_bounds=bnds,
                            present_values={n: r1.present}, at_bounds={n: r1.at_bound} if r1.at_bound else {})


POLISH_GRID = 9  # grid points of each coordinate's exact refinement


def _polish(obj: Objective, lows: np.ndarray, highs: np.ndarray, rtol: float) -> None:
    """Coordinate-wise exact 1-D refinement from the best point (batched, robust to kinks)."""
    obj.phase = "polish"
    xb = obj.best_x.copy()
    for j in range(obj.dim):
        def f1(xs: np.ndarray, j: int = j) -> np.ndarray:
            X = np.repeat(xb[None, :], xs.size, axis=0)
            X[:, j] = xs
            return obj(X)
        s = minimize_1d(f1, lows[j], highs[j], tol=rtol * (highs[j] - lows[j]), n_grid=POLISH_GRID, candidates=1)
        if s.f <= obj.best_f:
            xb[j] = s.x


def _differential_evolution(obj: Objective, lows: np.ndarray, highs: np.ndarray, seed: int, maxiter: int,
                            popsize: int, de_tol: float, polish: bool, polish_rtol: float, info: dict[str, Any]) -> None:
    """scipy's differential evolution, one generation per batch of simulations, then the polish;
    fills ``info`` as it goes (a search cancelled while polishing keeps what DE reported)."""
    from scipy.optimize import differential_evolution

    obj.phase = "generation"
    obj.planned = popsize * obj.dim * (maxiter + 1)

    def fbig(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        v = obj(x[None, :]) if x.ndim == 1 else obj(x.T)
        return np.where(np.isfinite(v), v, 1e30)

    r = differential_evolution(fbig, list(zip(lows, highs)), maxiter=maxiter, popsize=popsize, tol=de_tol,
                               rng=np.random.default_rng(seed), polish=False, vectorized=True, updating="deferred")
    info.update({"message": str(r.message), "generations": int(r.nit), "seed": seed, "popsize": popsize})
    if polish and math.isfinite(obj.best_f):
        _polish(obj, lows, highs, polish_rtol)
        info["polish"] = "coordinate-wise exact search"


def _planned_de(dim: int, maxiter: int, popsize: int, polish: bool) -> tuple[int, str]:
    """(most evaluations of differential evolution + polish + the present point, the fields that make them)."""
    pop = max(5, popsize * dim)  # scipy's population size
    n = 1 + pop * (maxiter + 1) + (dim * planned_1d(POLISH_GRID, 1) if polish else 0)
    what = f"1 + popsize {popsize} x {dim} parameters x (maxiter {maxiter} + 1)"
    return n, what + (f" + polish {dim} x {planned_1d(POLISH_GRID, 1)}" if polish else "")


def _annealing_opts(obj: Objective, lows: np.ndarray, highs: np.ndarray, annealing: AnnealingOptions | None,
                    lim: WorkLimits) -> tuple[AnnealingOptions, np.ndarray | None]:
    """The checked options and start of the annealing method (its plan checked against the limits)."""
    opts = (annealing or AnnealingOptions(x0=None)).checked(obj.dim)
    x0 = None
    if opts.x0 is not None:
        x0 = np.ravel(np.asarray(opts.x0, dtype=float))
        if x0.size != obj.dim or np.any(x0 < lows) or np.any(x0 > highs):
            raise OptimizationError(f"annealing x0 = {opts.x0!r}: needs {obj.dim} values within the bounds")
    planned, what = planned_annealing(opts, obj.dim)
    if planned is not None:
        lim.check_simulations("annealing", planned + 1, obj.task, f"{what} + 1 (present value)",
                              "lower annealing max_evaluations or maxiter, or search fewer parameters")
    return opts, x0


def _annealing(obj: Objective, lows: np.ndarray, highs: np.ndarray, opts: AnnealingOptions, x0: np.ndarray | None,
               lim: WorkLimits) -> dict[str, Any]:
    """dual_annealing over the bounds (start ``x0`` of the options, default none)."""
    run_annealing(obj, list(zip(lows, highs)), opts, x0, lim.evaluations(obj.task))
    return {"stop_reason": getattr(obj, "stop_reason", ""), "seed": opts.seed}


def _best_within(obj: Objective, lows: np.ndarray, highs: np.ndarray) -> tuple[np.ndarray, float]:
    """(x, internal f) of the best evaluated point within the bounds (the present point may lie outside)."""
    xb = obj.best_x if obj.best_x is not None else np.full(obj.dim, np.nan)
    if np.all(xb >= lows) and np.all(xb <= highs):
        return xb, obj.best_f
    inside = [(v, k) for k, v in obj._cache.items() if np.all(np.array(k) >= lows) and np.all(np.array(k) <= highs)]
    if not inside:
        return xb, math.inf
    f, k = min(inside)
    return np.array(k), f


def _at_bounds(names: tuple[str, ...], x: np.ndarray, lows: np.ndarray, highs: np.ndarray) -> dict[str, str]:
    """name -> "lower"/"upper" where x lies within 1e-6 of the bound width of a bound."""
    out = {}
    for j, n in enumerate(names):
        w = highs[j] - lows[j]
        if math.isfinite(x[j]):
            if x[j] - lows[j] <= 1e-6 * w:
                out[n] = "lower"
            elif highs[j] - x[j] <= 1e-6 * w:
                out[n] = "upper"
    return out


def _multi_result(obj: Objective, tk: Task, method: str, bnds: dict[str, tuple[float, float]], x_present: np.ndarray,
                  tol: float, info: dict[str, Any], cancelled: bool) -> MultiParamResult:
    names = obj.names
    lows = np.array([bnds[n][0] for n in names])
    highs = np.array([bnds[n][1] for n in names])
    nat = tk.natural
    fp = obj._cache.get(tuple(float(v) for v in x_present), math.nan)
    wall = time.perf_counter() - obj.t0
    xb, f = _best_within(obj, lows, highs)
    if cancelled:
        success, msg = False, obj.cancel_message()
    elif not math.isfinite(f):
        success, msg = False, obj.failure_reason()
    else:
        success, msg = True, ""
    r = MultiParamResult(success=success, message=msg, task=tk.kind, target=tk.target, method=method,
                         optimum={n: float(v) for n, v in zip(names, xb)},
                         objective=float(nat(f)) if math.isfinite(f) else math.nan, objective_unit=tk.unit,
                         evaluations=obj.evaluations, simulations=obj.simulations, wall_time=wall,
                         history=obj.history(), parameter=",".join(names), bounds=(math.nan, math.nan), tol=tol,
                         present=math.nan,
                         objective_at_present=float(nat(fp)) if math.isfinite(fp) else math.nan,
                         gain=float(fp - f) if math.isfinite(fp) and math.isfinite(f) else math.nan,
                         sense=tk.sense, details=info, names=names, x=np.array(xb, dtype=float), param_bounds=bnds,
                         present_values={n: float(v) for n, v in zip(names, x_present)},
                         at_bounds=_at_bounds(names, xb, lows, highs))
    if success:
        r.message = r.summary()
    return r


def optimize_parameters(params: CarParams | Car, names: Sequence[str] | str | None = None,
                        task: str | Task = "time_to_speed", target: float | None = None,
                        bounds: Mapping[str, tuple[float, float]] | None = None,
                        method: str = "differential_evolution", *, config: OptimizationConfig | None = None,
                        seed: int = 0, maxiter: int = 60, popsize: int = 10, de_tol: float = 1e-3,
                        polish: bool = True, polish_rtol: float = 5e-5, annealing: AnnealingOptions | None = None,
                        tol: float = DEFAULT_TOL, supply: MeasuredVoltage | None = None, dt: float = DEFAULT_DT,
                        progress: ProgressCallback | None = None, cancel: Cancel | None = None,
                        limits: WorkLimits | None = None) -> MultiParamResult:
    """Search several parameters at once (e.g. the kept set of the filtering process).

    ``names``: parameter names (``mu_s_mu_c`` moves the friction pair), or the name of a set in
    the configuration (``parameter_sets``; default ``kept_40kmh``). ``bounds``: name -> (lower,
    upper) in SI; missing ones come from ``config`` (default ``config/optimization.yaml``).
    ``method``: ``differential_evolution`` (scipy, ``vectorized``: one generation = one batch of
    simulations), ``annealing`` (dual_annealing, one run at a time) or ``exact`` (one name only).
    ``cancel`` (callable or threading.Event) stops the search within one sub-batch; ``limits``
    (default: the configuration's) bounds the simulations it may plan.
    Raises :class:`OptimizationError` for an invalid request (also one over the limits, before
    any simulation); no point reaching the target, or a cancelled search, gives ``success=False``.
    """
    if method not in MULTI_METHODS:
        raise OptimizationError(f"method {method!r} unknown for several parameters; allowed: {', '.join(MULTI_METHODS)}")
    cfg = config if config is not None else load_optimization_config()
    if names is None:
        names = "kept_40kmh"
    if isinstance(names, str) and names in cfg.parameter_sets:
        names = cfg.parameter_sets[names]
    names = check_names(names)
    tk = make_task(task, target)
    p = as_params(params)
    bnds = _param_bounds(names, bounds, cfg)
    lim = limits if limits is not None else cfg.limits
    if method == "exact":
        return _exact_one(p, tk, names, bnds, tol, supply, dt, progress, cancel, lim)
    for nm, v, lo_ in (("maxiter", maxiter, 1), ("popsize", popsize, 2)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo_:
            raise OptimizationError(f"{nm} = {v!r}: allowed integer >= {lo_}")
    obj = Objective(p, tk, names, supply, dt, progress, method, cancel)
    lows = np.array([bnds[n][0] for n in names])
    highs = np.array([bnds[n][1] for n in names])
    if method == "differential_evolution":
        planned, what = _planned_de(len(names), maxiter, popsize, polish)
        lim.check_simulations(method, planned, tk, what, "lower maxiter or popsize, or search fewer parameters")
    else:
        opts, x0 = _annealing_opts(obj, lows, highs, annealing, lim)
    x_present = obj.present()
    info: dict[str, Any] = {}
    cancelled = False
    try:
        obj.phase = "present"
        obj(x_present[None, :])
        if method == "differential_evolution":
            _differential_evolution(obj, lows, highs, seed, maxiter, popsize, de_tol, polish, polish_rtol, info)
        else:
            info = _annealing(obj, lows, highs, opts, x0, lim)
    except SearchCancelled:
        cancelled = True
    r = _multi_result(obj, tk, method, bnds, x_present, tol, info, cancelled)
    obj.done()
    return r
