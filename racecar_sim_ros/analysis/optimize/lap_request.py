"""The lap tasks (lap_time, lap_energy, eco_marathon) on the one request path (request.py).

:func:`resolve_lap` checks a request's lap fields (track, laps, time_limit_s, driver and its
speeds) and turns them into a :class:`LapSpec`; :func:`solve_lap` runs the lap search of
:mod:`.laps` and answers a :class:`LapTaskResult`: the gear ratio (with eco_marathon the burn /
coast speeds too), the time and the battery energy at the optimum and at the present ratio.
Fields a lap task does not use (target, tooth ranges, another method) are refused, and so are
lap fields on a straight-line task, each in one line naming the field, the value and what is
allowed.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from racecar_sim_ros.analysis.optimize.laps import (ECO_SPEEDS_KMH, LAP_GRID, LAP_TASKS, LAP_TOL, LapAnswer,
                                                   optimize_eco, optimize_lap)
from racecar_sim_ros.analysis.optimize.results import History, OptimizationResult
from racecar_sim_ros.analysis.optimize.task import OptimizationError
from racecar_sim_ros.model.laps import Driver, simulate_laps
from racecar_sim_ros.model.params import Car, CarParams
from racecar_sim_ros.model.track import Track, load_track, shipped_tracks

#: the objective's SI unit per lap task
LAP_UNITS = {"lap_time": "s", "lap_energy": "J", "eco_marathon": "J"}
#: the request fields only a lap task uses, with their "not given" value
LAP_FIELDS = {"track": "", "laps": 0, "time_limit_s": 0.0, "driver": "", "v_lo_kmh": 0.0, "v_hi_kmh": 0.0}


@dataclass(frozen=True)
class LapSpec:
    """A resolved lap request: what :func:`solve_lap` runs."""

    task: str
    track: Track
    laps: int
    time_limit_s: float  # inf: none
    driver: Driver  # eco_marathon: the speeds are searched
    speeds_kmh: tuple[float, float]  # eco_marathon: the range of the burn / coast speeds
    bounds: tuple[float, float]
    n_grid: int
    tol: float
    seed: int


@dataclass
class LapTaskResult(OptimizationResult):
    """An OptimizationResult of a lap task; ``answer`` has the time (s), the energy (J) and the
    driver at the optimum; :meth:`summary` is its one line (what ``racecar_sim lap`` prints)."""

    answer: LapAnswer | None = None

    def summary(self) -> str:
        return self.answer.describe() if self.success and self.answer is not None else self.message


def is_lap_task(task: str) -> bool:
    return task in LAP_TASKS


def _track(name: str, task: str) -> Track:
    allowed = f"a shipped track ({', '.join(shipped_tracks())}) or a track file (.yaml)"
    if not isinstance(name, str) or not name.strip():
        raise OptimizationError(f"track = {name!r} is not allowed for {task}; allowed {allowed}")
    if "/" in name and not name.endswith((".yaml", ".yml")):
        raise OptimizationError(f"track = {name!r} is not allowed; allowed {allowed}")
    return load_track(name.strip())


def _driver(req, task: str) -> Driver:
    kind = req.driver or ("eco" if task == "eco_marathon" else "full")
    if task == "eco_marathon":
        if kind != "eco":
            raise OptimizationError(f"driver = {req.driver!r} is not allowed for eco_marathon; allowed 'eco' or '' "
                                    "(its burn / coast speeds are searched)")
        return Driver.eco(*(ECO_SPEEDS_KMH if (req.v_lo_kmh, req.v_hi_kmh) == (0, 0) else (req.v_lo_kmh, req.v_hi_kmh)))
    if kind == "full" and (req.v_lo_kmh, req.v_hi_kmh) != (0, 0):
        raise OptimizationError(f"v_lo_kmh, v_hi_kmh = {req.v_lo_kmh!r}, {req.v_hi_kmh!r} are not allowed with "
                                "driver 'full'; allowed 0, 0 (or driver 'eco')")
    return Driver.eco(req.v_lo_kmh, req.v_hi_kmh) if kind == "eco" else Driver(kind)


def check_straight(req) -> None:
    """Refuse lap fields on a straight-line task."""
    for name, unset in LAP_FIELDS.items():
        v = getattr(req, name)
        if v != unset:
            raise OptimizationError(f"{name} = {v!r} is not allowed for {req.task}; allowed only with a lap task "
                                    f"({', '.join(LAP_TASKS)})")


def resolve_lap(req, bounds: tuple[float, float]) -> LapSpec:
    """The :class:`LapSpec` of a lap request (``bounds``: the resolved ratio bounds); raises
    :class:`OptimizationError` (or the track's :class:`~racecar_sim_ros.model.track.TrackError`)."""
    task = req.task
    for name, unset in (("target", 0.0), ("z1_min", 0), ("z1_max", 0), ("z2_min", 0), ("z2_max", 0)):
        if getattr(req, name) != unset:
            raise OptimizationError(f"{name} = {getattr(req, name)!r} is not allowed for {task}; allowed {unset!r} "
                                    "(a lap task's event is the track: track, laps, time_limit_s)")
    if (req.method or "exact") != "exact":
        raise OptimizationError(f"method = {req.method!r} is not allowed for {task}; allowed 'exact' (a lap task "
                                "has its own search: a grid and golden section, or differential evolution)")
    if isinstance(req.laps, bool) or not isinstance(req.laps, int) or not 0 <= req.laps <= 1000:
        raise OptimizationError(f"laps = {req.laps!r} is not allowed; allowed a whole number in [1, 1000] (0 = 1)")
    limit = req.time_limit_s
    if not (isinstance(limit, (int, float)) and math.isfinite(limit) and limit >= 0):
        raise OptimizationError(f"time_limit_s = {limit!r} is not allowed; allowed >= 0 s (0 = none)")
    if task == "eco_marathon" and limit == 0:
        raise OptimizationError("time_limit_s = 0.0 is not allowed for eco_marathon; allowed > 0 s (the time "
                                "limit of all laps)")
    track = _track(req.track, task)
    driver = _driver(req, task)
    return LapSpec(task, track, req.laps or 1, float(limit) if limit > 0 else math.inf, driver,
                   (driver.v_lo_kmh, driver.v_hi_kmh), bounds, req.grid_points or LAP_GRID, req.tolerance or LAP_TOL,
                   int(req.seed))


def _at(params: CarParams, spec: LapSpec, driver: Driver, i12: float, dt: float) -> float:
    """The objective at gear ratio ``i12`` (nan when the laps are not finished within the limit)."""
    r = simulate_laps(params, spec.track, driver, [i12], spec.laps, dt=dt)
    t, e = float(r["time"][0]), float(r["energy"][0])
    if not math.isfinite(t) or t > spec.time_limit_s:
        return math.nan
    return t if LAP_TASKS[spec.task] == "time" else e


def solve_lap(spec: LapSpec, params: CarParams | Car, ctx) -> LapTaskResult:
    """Run the lap search (``ctx``: request.SearchContext; a measured supply is refused)."""
    t0 = time.perf_counter()
    p = params.params if isinstance(params, Car) else params
    if ctx.supply is not None:
        raise OptimizationError(f"use_measured_voltage = True is not allowed for {spec.task}; allowed false (the "
                                "lap model runs the battery model)")
    run = dict(dt=ctx.dt, progress=ctx.progress, cancel=ctx.cancel)
    if spec.task == "eco_marathon":
        ans = optimize_eco(p, spec.track, spec.laps, spec.time_limit_s, bounds=spec.bounds,
                           speeds_kmh=spec.speeds_kmh, seed=spec.seed, **run)
        method = "differential_evolution"
    else:
        ans = optimize_lap(p, spec.track, spec.task, spec.driver, spec.laps, bounds=spec.bounds, n_grid=spec.n_grid,
                           tol=spec.tol, time_limit_s=spec.time_limit_s, **run)
        method = "exact"
    best = ans.time if LAP_TASKS[spec.task] == "time" else ans.energy
    present = _at(p, spec, ans.driver, p.i12, ctx.dt)
    return LapTaskResult(
        success=True, message=ans.describe(), task=spec.task, target=0.0, method=method, optimum=ans.i12,
        objective=best, objective_unit=LAP_UNITS[spec.task], evaluations=ans.evaluations,
        simulations=ans.evaluations + 1, wall_time=time.perf_counter() - t0,
        history=History(("i12",), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), []), bounds=spec.bounds,
        tol=spec.tol, present=p.i12, objective_at_present=present, gain=present - best,
        details={"track": spec.track.name, "laps": spec.laps, "time_s": ans.time, "energy_J": ans.energy,
                 "driver": ans.driver.kind, "v_lo_kmh": ans.driver.v_lo_kmh, "v_hi_kmh": ans.driver.v_hi_kmh,
                 "time_limit_s": spec.time_limit_s},
        answer=ans)
