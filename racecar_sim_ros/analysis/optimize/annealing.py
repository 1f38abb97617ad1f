"""The annealing method: :func:`scipy.optimize.dual_annealing` with settings like MATLAB's simulannealbnd."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from racecar_sim_ros.analysis.optimize.objective import Objective
from racecar_sim_ros.analysis.optimize.results import StopSearch
from racecar_sim_ros.analysis.optimize.task import OptimizationError


@dataclass(frozen=True)
class AnnealingOptions:
    """Settings of the annealing method (scipy.optimize.dual_annealing).

    Defaults follow the published MATLAB ``simulannealbnd`` run where scipy allows: start 3.5,
    no hybrid local search (simulannealbnd's HybridFcn is empty by default), at most 3000
    evaluations per parameter (MaxFunctionEvaluations = 3000*nvars), and a stall rule like
    simulannealbnd's (StallIterLimit = 500*nvars, FunctionTolerance = 1e-6), here on the best
    value: stop when it has improved by less than ``function_tolerance`` over the last
    ``stall_evaluations`` evaluations (per parameter). The rule is off by default (``None``):
    scipy's ``maxiter`` = 1000 (about 2000 evaluations in 1-D) is what reliably lands within
    1e-3 of the optimum on the default car; with simulannealbnd's 500 the search stopped after
    ~500-650 evaluations up to 5e-3 away (see bench/bench_optimize.py).
    """

    seed: int = 0
    x0: float | tuple[float, ...] | None = 3.5
    maxiter: int = 1000
    max_evaluations: int | None = 3000
    stall_evaluations: int | None = None
    function_tolerance: float = 1e-6
    local_search: bool = False
    initial_temp: float = 5230.0
    visit: float = 2.62
    accept: float = -5.0

    def checked(self, dim: int) -> "AnnealingOptions":
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise OptimizationError(f"seed = {self.seed!r}: allowed integer >= 0")
        for name, v, lo in (("maxiter", self.maxiter, 1), ("max_evaluations", self.max_evaluations, 1),
                            ("stall_evaluations", self.stall_evaluations, 1)):
            if v is None and name != "maxiter":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise OptimizationError(f"annealing {name} = {v!r}: allowed integer >= {lo}")
        if not (math.isfinite(self.function_tolerance) and self.function_tolerance >= 0):
            raise OptimizationError(f"annealing function_tolerance = {self.function_tolerance!r}: allowed >= 0")
        if not (0.01 < self.initial_temp <= 5e4):
            raise OptimizationError(f"annealing initial_temp = {self.initial_temp!r}: allowed (0.01, 5e4]")
        if not (1 < self.visit <= 3):
            raise OptimizationError(f"annealing visit = {self.visit!r}: allowed (1, 3]")
        if not (-1e4 < self.accept <= -5):
            raise OptimizationError(f"annealing accept = {self.accept!r}: allowed (-1e4, -5]")
        return self


def planned_annealing(opts: AnnealingOptions, dim: int) -> tuple[int | None, str]:
    """(most evaluations the options allow, which fields make them); None when open-ended (local
    search without ``max_evaluations``: then the simulation limit caps the search)."""
    if opts.max_evaluations:
        return opts.max_evaluations * dim, f"max_evaluations {opts.max_evaluations:,} x {dim} parameter(s)"
    if opts.local_search:
        return None, "local_search without max_evaluations"
    # dual_annealing without local search: 2 evaluations per parameter and iteration, plus the start
    return 2 * opts.maxiter * dim + 1, f"2 x maxiter {opts.maxiter:,} x {dim} parameter(s) + 1"


def start_within(opts: AnnealingOptions, lo: float, hi: float) -> AnnealingOptions:
    """``opts`` with a one-parameter start outside [lo, hi] moved to the midpoint (a configured or
    default start such as 3.5 against bounds 4..5)."""
    if opts.x0 is not None and not min(lo, hi) <= float(np.ravel([opts.x0])[0]) <= max(lo, hi):
        return dataclasses.replace(opts, x0=0.5 * (lo + hi))
    return opts


def run_annealing(obj: Objective, bounds: list[tuple[float, float]], opts: AnnealingOptions, x0: np.ndarray | None,
                  hard_cap: int | None = None) -> None:
    """Run dual_annealing on ``obj``; ``hard_cap`` (the request's simulation limit, in evaluations)
    ends it like ``max_evaluations`` does."""
    from scipy.optimize import dual_annealing

    obj.phase = "anneal"
    cap = opts.max_evaluations * len(bounds) if opts.max_evaluations else None
    obj.planned = cap or (2 * opts.maxiter * len(bounds))
    why = f"maximum number of evaluations ({cap}) reached"
    if hard_cap is not None and (cap is None or hard_cap < cap):
        cap = hard_cap
        why = f"the request's simulation limit ({cap} evaluations) reached"
    stall = opts.stall_evaluations * len(bounds) if opts.stall_evaluations else None
    track = {"f": math.inf, "at": 0}

    def f(x: np.ndarray) -> float:
        if cap is not None and obj.evaluations >= cap:
            raise StopSearch(why)
        v = float(obj(np.asarray(x, dtype=float)[None, :])[0])
        if obj.best_f < track["f"] - opts.function_tolerance:
            track["f"] = obj.best_f
            track["at"] = obj.evaluations
        if stall is not None and obj.evaluations - track["at"] >= stall:
            raise StopSearch(f"best value changed by less than {opts.function_tolerance:g} over the last {stall} evaluations")
        return v if math.isfinite(v) else 1e30  # dual_annealing needs finite energies

    try:
        r = dual_annealing(f, bounds=bounds, maxiter=opts.maxiter, initial_temp=opts.initial_temp,
                           visit=opts.visit, accept=opts.accept, rng=np.random.default_rng(opts.seed),
                           no_local_search=not opts.local_search, x0=x0)
        obj.stop_reason = "; ".join(r.message) if isinstance(r.message, (list, tuple)) else str(r.message)
    except StopSearch as e:
        obj.stop_reason = str(e)
