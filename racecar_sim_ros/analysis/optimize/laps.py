"""Gear ratio and driving strategy for laps (issue 28): lap time, energy per lap, and the
eco-marathon task (N laps within a time limit at the least battery energy).

:func:`optimize_lap` answers the gear ratio for a lap task with a fixed driver: a grid of laps in
one batch (model/laps.py simulate_laps), then a bounded golden-section refinement (scipy's
``minimize_scalar``) around the best grid point. :func:`optimize_eco` answers the burn/coast
speeds together with the gear ratio for the eco-marathon task: scipy's differential evolution
over (i12, v_lo, v_hi - v_lo), a population of laps per generation in one batch, a run over
the time limit counting as infeasible (its energy is not compared). Every answer reports both the
time and the energy at its optimum.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import differential_evolution, minimize_scalar

from racecar_sim_ros.analysis.optimize.limits import Cancel, cancel_check
from racecar_sim_ros.analysis.optimize.results import Progress, ProgressCallback
from racecar_sim_ros.analysis.optimize.task import OptimizationError
from racecar_sim_ros.model.laps import Driver, simulate_laps
from racecar_sim_ros.model.sim import DEFAULT_DT
from racecar_sim_ros.model.params import CarParams
from racecar_sim_ros.model.track import Track

#: lap task -> what is minimised
LAP_TASKS = {"lap_time": "time", "lap_energy": "energy", "eco_marathon": "energy"}
#: defaults of the lap searches: ratio grid, refinement tolerance on i12, the eco speeds' range (km/h)
LAP_GRID, LAP_TOL, ECO_SPEEDS_KMH = 21, 1e-3, (10.0, 60.0)
#: the narrowest burn/coast band the eco search tries (km/h)
ECO_MIN_BAND_KMH = 0.5


@dataclass(frozen=True)
class LapAnswer:
    """The optimum of a lap task: gear ratio, (eco) speeds, and its time (s) and energy (J)."""

    task: str
    track: str
    laps: int
    i12: float
    time: float
    energy: float
    driver: Driver
    evaluations: int
    time_limit_s: float = math.inf

    def describe(self) -> str:
        return (f"{self.task} on {self.track} ({self.laps} lap(s), {self.driver.describe()}): i12 = {self.i12:.4f}, "
                f"time {self.time:.2f} s, energy {self.energy / 1e3:.2f} kJ ({self.energy / self.laps / 1e3:.2f} kJ "
                f"per lap), {self.evaluations} laps simulated")


def _check(task: str, bounds: tuple[float, float], laps: int, time_limit_s: float) -> None:
    if task not in LAP_TASKS:
        raise OptimizationError(f"task = {task!r} is not allowed; allowed {', '.join(LAP_TASKS)}")
    lo, hi = bounds
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi <= 100):
        raise OptimizationError(f"bounds = ({lo!r}, {hi!r}) are not allowed; allowed 0 < lower < upper <= 100")
    if task == "eco_marathon" and not (math.isfinite(time_limit_s) and time_limit_s > 0):
        raise OptimizationError(f"time_limit_s = {time_limit_s!r} is not allowed for eco_marathon; allowed > 0 s")
    if not isinstance(laps, int) or laps < 1:
        raise OptimizationError(f"laps = {laps!r} is not allowed; allowed a whole number >= 1")


class _Reporter:
    """Progress reports and the cancel check of one lap search."""

    def __init__(self, method: str, progress: ProgressCallback | None, cancel: Cancel | None, planned: int,
                 names: tuple[str, ...] = ("i12",)):
        self.method, self.progress, self.cancelled, self.names = method, progress, cancel_check(cancel), names
        self.planned, self.t0 = max(planned, 1), time.perf_counter()
        self.best_x, self.best_f = math.nan, math.inf

    def check(self) -> None:
        if self.cancelled is not None and self.cancelled():
            raise OptimizationError(f"cancelled: the {self.method} lap search was stopped")

    def report(self, phase: str, evaluations: int, x, f: float) -> None:
        """One report; the "done" one's point is the answer (the best)."""
        done = phase == "done"
        if f < self.best_f or done:
            self.best_x, self.best_f = x, float(f)
        if self.progress is not None:
            stop = self.progress(Progress(self.method, phase, evaluations, x, float(f), self.best_x, self.best_f,
                                          1.0 if done else min(evaluations / self.planned, 0.99),
                                          time.perf_counter() - self.t0, self.names))
            if stop and not done:
                raise OptimizationError(f"cancelled: the {self.method} lap search was stopped by its progress callback")


def _cost(task: str, res: dict, time_limit_s: float) -> np.ndarray:
    c = res[LAP_TASKS[task]].copy()
    if math.isfinite(time_limit_s):
        c[res["time"] > time_limit_s] = np.inf
    return c


def optimize_lap(params: CarParams, track: Track, task: str = "lap_time", driver: Driver = Driver(), laps: int = 1,
                 bounds: tuple[float, float] = (3.0, 5.0), n_grid: int = LAP_GRID, tol: float = LAP_TOL,
                 time_limit_s: float = math.inf, *, dt: float = DEFAULT_DT, progress: ProgressCallback | None = None,
                 cancel: Cancel | None = None) -> LapAnswer:
    """The gear ratio minimising the lap task (time, or energy within ``time_limit_s``)."""
    _check(task, bounds, laps, time_limit_s if task == "eco_marathon" else 1.0)
    rep = _Reporter("exact", progress, cancel, n_grid + 12)
    rep.check()
    grid = np.linspace(bounds[0], bounds[1], n_grid)
    res = simulate_laps(params, track, driver, grid, laps, dt=dt)
    cost = _cost(task, res, time_limit_s)
    if not np.any(np.isfinite(cost)):
        raise OptimizationError(f"no gear ratio in [{bounds[0]:g}, {bounds[1]:g}] finishes {laps} lap(s) of "
                                f"{track.name}" + (f" within {time_limit_s:g} s" if math.isfinite(time_limit_s) else ""))
    k = int(np.argmin(cost))
    rep.report("grid", n_grid, float(grid[k]), float(cost[k]))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, n_grid - 1)]
    n = [n_grid]
    memo: dict[float, dict] = {}

    def f(x: float) -> float:
        rep.check()
        r = simulate_laps(params, track, driver, [x], laps, dt=dt)
        n[0] += 1
        memo[x] = r
        c = float(_cost(task, r, time_limit_s)[0])
        rep.report("refine", n[0], float(x), c)
        return c

    best_x, best_c = float(grid[k]), float(cost[k])
    best = {key: v[k:k + 1] for key, v in res.items()}
    if hi > lo:
        opt = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": tol})
        if opt.fun < best_c:
            best_x, best_c, best = float(opt.x), float(opt.fun), memo[opt.x]
    rep.report("done", n[0], best_x, best_c)
    return LapAnswer(task, track.name, laps, best_x, float(best["time"][0]), float(best["energy"][0]), driver,
                     n[0], time_limit_s)


def optimize_eco(params: CarParams, track: Track, laps: int, time_limit_s: float,
                 bounds: tuple[float, float] = (3.0, 5.0), speeds_kmh: tuple[float, float] = ECO_SPEEDS_KMH,
                 maxiter: int = 12, popsize: int = 8, seed: int = 0, *, dt: float = DEFAULT_DT,
                 progress: ProgressCallback | None = None, cancel: Cancel | None = None) -> LapAnswer:
    """The gear ratio and the eco driver's burn/coast speeds (within ``speeds_kmh``) that finish
    ``laps`` laps within ``time_limit_s`` on the least battery energy."""
    _check("eco_marathon", bounds, laps, time_limit_s)
    v_min, v_max = speeds_kmh
    if not (math.isfinite(v_min) and math.isfinite(v_max) and 0 < v_min and v_min + ECO_MIN_BAND_KMH <= v_max <= 200):
        raise OptimizationError(f"speeds_kmh = ({v_min!r}, {v_max!r}) are not allowed; allowed 0 < low, "
                                f"low + {ECO_MIN_BAND_KMH:g} <= high <= 200 km/h")
    count = [0]
    rep = _Reporter("differential_evolution", progress, cancel, (maxiter + 1) * popsize * 3,
                    ("i12", "v_lo_kmh", "v_hi_kmh"))

    def costs(X: np.ndarray) -> np.ndarray:  # X: (3, m) as scipy's vectorized form gives it
        rep.check()
        i12, lo, band = X
        hi = np.minimum(lo + band, v_max)
        res = simulate_laps(params, track, Driver.eco(v_min, v_min), i12, laps, dt=dt,
                            speeds_kmh=np.column_stack([lo, hi]))
        count[0] += X.shape[1]
        c = _cost("eco_marathon", res, time_limit_s)
        k = int(np.argmin(c))
        rep.report("generation", count[0], (float(i12[k]), float(lo[k]), float(hi[k])), float(c[k]))
        return np.where(np.isfinite(c), c, 1e12 + res["time"].clip(max=1e6))  # infeasible: worse than any finish

    # the coast speed keeps room for the narrowest band below v_max: a band clipped at v_max to a few
    # hundredths of a km/h switches every few ms (the eco loop at 0.01 km/h: 643,000 steps, 1.7 s)
    opt = differential_evolution(costs, [bounds, (v_min, v_max - ECO_MIN_BAND_KMH), (ECO_MIN_BAND_KMH, 20.0)],
                                 maxiter=maxiter, popsize=popsize,
                                 seed=seed, polish=False, vectorized=True, updating="deferred", tol=1e-4)
    i12, lo, band = opt.x
    hi = min(lo + band, v_max)
    drv = Driver.eco(round(float(lo), 3), round(float(hi), 3))
    res = simulate_laps(params, track, drv, [i12], laps, dt=dt)
    count[0] += 1
    if not (res["reached"][0] and res["time"][0] <= time_limit_s):
        raise OptimizationError(f"no strategy found that finishes {laps} lap(s) of {track.name} within "
                                f"{time_limit_s:g} s (speeds {v_min:g}..{v_max:g} km/h, i12 in {bounds})")
    rep.report("done", count[0], (float(i12), drv.v_lo_kmh, drv.v_hi_kmh), float(res["energy"][0]))
    return LapAnswer("eco_marathon", track.name, laps, float(i12), float(res["time"][0]), float(res["energy"][0]),
                     drv, count[0], time_limit_s)
