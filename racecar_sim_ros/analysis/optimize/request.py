"""The one request path of a one-parameter search (the CLI and the ROS service both use it).

:class:`OptimizeRequest` is what is asked (zeros / ``None`` = the configuration's defaults),
:func:`resolve_request` turns it and the configuration into a :class:`ResolvedRequest` (defaults,
bounds, tooth ranges, chain and the annealing start, all fixed), :func:`solve` dispatches it to the
method with a :class:`SearchContext` (supply, step, progress, cancel, limits), and
:func:`run_request` does both without raising (for the service).
The lap tasks (lap_time, lap_energy, eco_marathon: :mod:`.lap_request`) take the same path: their
fields (track, laps, time_limit_s, driver, v_lo_kmh, v_hi_kmh) resolve to the ``lap`` spec that
:func:`solve` runs.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from racecar_sim_ros.analysis.optimize.annealing import AnnealingOptions, start_within
from racecar_sim_ros.analysis.optimize.chain import ChainConstraint
from racecar_sim_ros.analysis.optimize.config import OptimizationConfig, load_optimization_config
from racecar_sim_ros.analysis.optimize.gear_ratio import optimize_gear_ratio
from racecar_sim_ros.analysis.optimize.lap_request import LapSpec, check_straight, is_lap_task, resolve_lap, solve_lap
from racecar_sim_ros.analysis.optimize.limits import Cancel, WorkLimits
from racecar_sim_ros.analysis.optimize.results import History, OptimizationResult, ProgressCallback, SprocketResult
from racecar_sim_ros.analysis.optimize.sprockets import optimize_sprockets
from racecar_sim_ros.analysis.optimize.task import TASKS, OptimizationError
from racecar_sim_ros.model.params import Car, CarParams, ParameterError
from racecar_sim_ros.model.sim import DEFAULT_DT, MeasuredVoltage, SimulationError


@dataclass
class OptimizeRequest:
    """A gear-ratio query (the fields of racecar_sim_interfaces/srv/OptimizeGearRatio, SI, and the
    command line's extra annealing / grid settings).

    Zero / empty fields take the configuration's defaults: ``target`` 0 -> the task default,
    ``lower``/``upper`` 0 -> ``gear_ratio.bounds``, ``tolerance`` 0 -> the method default,
    ``grid_points`` 0 -> ``gear_ratio.grid_points``, tooth ranges 0 -> ``sprocket.z1``/``z2``,
    ``chain`` None -> ``sprocket.chain``; ``x0``, ``maxiter``, ``stall_evaluations`` None -> the
    configured annealing settings. ``track``, ``laps``, ``time_limit_s``, ``driver``, ``v_lo_kmh``
    and ``v_hi_kmh`` are the lap tasks' fields (:mod:`.lap_request`; empty / 0 on the other tasks).
    """

    task: str = "time_to_speed"
    target: float = 0.0
    lower: float = 0.0
    upper: float = 0.0
    method: str = "exact"
    z1_min: int = 0
    z1_max: int = 0
    z2_min: int = 0
    z2_max: int = 0
    seed: int = 0
    tolerance: float = 0.0
    chain: ChainConstraint | None = None
    grid_points: int = 0
    x0: float | None = None
    maxiter: int | None = None
    stall_evaluations: int | None = None
    track: str = ""
    laps: int = 0
    time_limit_s: float = 0.0
    driver: str = ""
    v_lo_kmh: float = 0.0
    v_hi_kmh: float = 0.0


@dataclass(frozen=True)
class ResolvedRequest:
    """A request with every default taken from the configuration (what the search runs)."""

    task: str
    target: float | None
    method: str
    bounds: tuple[float, float]
    bounds_given: bool
    tol: float
    n_grid: int
    candidates: int
    annealing: AnnealingOptions
    z1_range: tuple[int, int]
    z2_range: tuple[int, int]
    chain: ChainConstraint | None
    lap: LapSpec | None = None


@dataclass(frozen=True)
class SearchContext:
    """What a search runs with besides the request: measured ``supply`` (None: Table 1 U), the
    step ``dt`` [s], the ``progress`` callback, ``cancel`` and the work ``limits``."""

    supply: MeasuredVoltage | None = None
    dt: float = DEFAULT_DT
    progress: ProgressCallback | None = None
    cancel: Cancel | None = None
    limits: WorkLimits = WorkLimits()


def annealing_options(req: OptimizeRequest, cfg: OptimizationConfig,
                      bounds: tuple[float, float] | None = None) -> AnnealingOptions:
    """The configured annealing settings with the request's seed, x0, maxiter and stall changes.

    With ``bounds``, a configured start (no ``req.x0``) outside them becomes their midpoint; a
    start the request gives is kept (and refused by the search when outside)."""
    changes = {"seed": req.seed}
    for name in ("x0", "maxiter", "stall_evaluations"):
        if getattr(req, name) is not None:
            changes[name] = getattr(req, name)
    ann = dataclasses.replace(cfg.annealing, **changes)
    return start_within(ann, *bounds) if bounds is not None and req.x0 is None else ann


def resolve_request(req: OptimizeRequest, cfg: OptimizationConfig) -> ResolvedRequest:
    """``req`` with the defaults of ``cfg``; raises :class:`OptimizationError` for half-given bounds
    (the other fields are checked by the method)."""
    if (req.lower == 0) != (req.upper == 0):
        raise OptimizationError(f"bounds ({req.lower!r}, {req.upper!r}): give both (0, 0 = default"
                                f" {cfg.bounds_i12[0]:g}..{cfg.bounds_i12[1]:g}) or neither")
    given = not (req.lower == 0 and req.upper == 0)
    bounds = (req.lower, req.upper) if given else cfg.bounds_i12
    if is_lap_task(req.task):
        spec = resolve_lap(req, bounds)
        return ResolvedRequest(task=req.task, target=None, method="exact", bounds=bounds, bounds_given=given,
                               tol=spec.tol, n_grid=spec.n_grid, candidates=cfg.candidates,
                               annealing=cfg.annealing, z1_range=cfg.z1_range, z2_range=cfg.z2_range, chain=None,
                               lap=spec)
    check_straight(req)
    return ResolvedRequest(
        task=req.task, target=req.target or None, method=req.method or "exact", bounds=bounds, bounds_given=given,
        tol=req.tolerance or cfg.tolerance, n_grid=req.grid_points or cfg.grid_points, candidates=cfg.candidates,
        annealing=annealing_options(req, cfg, bounds),
        z1_range=cfg.z1_range if (req.z1_min, req.z1_max) == (0, 0) else (req.z1_min, req.z1_max),
        z2_range=cfg.z2_range if (req.z2_min, req.z2_max) == (0, 0) else (req.z2_min, req.z2_max),
        chain=req.chain if req.chain is not None else cfg.chain)


def solve(r: ResolvedRequest, params: CarParams | Car,
          ctx: SearchContext = SearchContext()) -> OptimizationResult | SprocketResult:
    """Run the resolved request's method (the one dispatch); raises :class:`OptimizationError` for
    an invalid request. The sprocket search is bounded by the ratio bounds only when they were given."""
    if r.lap is not None:
        return solve_lap(r.lap, params, ctx)
    common = dict(tol=r.tol, supply=ctx.supply, dt=ctx.dt, progress=ctx.progress, n_grid=r.n_grid,
                  candidates=r.candidates, cancel=ctx.cancel, limits=ctx.limits)
    if r.method == "sprocket":
        return optimize_sprockets(params, r.task, r.target, z1_range=r.z1_range, z2_range=r.z2_range,
                                  bounds=r.bounds if r.bounds_given else None, chain=r.chain, **common)
    return optimize_gear_ratio(params, r.task, r.target, r.bounds, r.method, annealing=r.annealing, **common)


def run_request(req: OptimizeRequest, params: CarParams | Car, *, supply: MeasuredVoltage | None = None,
                progress: ProgressCallback | None = None, config: OptimizationConfig | None = None,
                dt: float = DEFAULT_DT, cancel: Cancel | None = None) -> OptimizationResult | SprocketResult:
    """Answer one request; invalid input (also a request over the configuration's ``limits``)
    becomes ``success=False`` with the reason (never raises :class:`OptimizationError`,
    :class:`ParameterError` or :class:`SimulationError`). ``cancel`` (a callable returning True,
    or a threading.Event: e.g. set when the client has gone) stops the search within one
    sub-batch of simulations: ``success=False``, message starting with "cancelled"."""
    t0 = time.perf_counter()
    try:
        cfg = config if config is not None else load_optimization_config()
        ctx = SearchContext(supply=supply, dt=dt, progress=progress, cancel=cancel, limits=cfg.limits)
        return solve(resolve_request(req, cfg), params, ctx)
    except (OptimizationError, ParameterError, SimulationError) as e:
        unit = TASKS.get(req.task, ("", "", ""))[1]
        present = params.params.i12 if isinstance(params, Car) else getattr(params, "i12", math.nan)
        return OptimizationResult(success=False, message=str(e), task=str(req.task), target=float(req.target),
                                  present=float(present),
                                  method=str(req.method), optimum=math.nan, objective=math.nan, objective_unit=unit,
                                  evaluations=0, simulations=0, wall_time=time.perf_counter() - t0,
                                  history=History(("i12",), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), []))
