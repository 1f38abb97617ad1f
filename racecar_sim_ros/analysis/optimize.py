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

Methods (all return an :class:`OptimizationResult`, never a bare number):

* ``exact`` (:func:`minimize_1d`): every ratio of a grid over the bounds in ONE batched
  simulation, then the best local minima of the grid (default 2, so a jump from grip/slide
  switching cannot hide the better basin) are refined in lock-step, all probes of one round in
  one batch: a safeguarded parabolic step with a guard point, bisection when a step does not
  halve the bracket.  It stops when the bracket around the best point is at most ``tol`` wide.
* ``annealing``: :func:`scipy.optimize.dual_annealing` with a seed, comparable to the published
  MATLAB ``simulannealbnd`` run (bounds 3..5, start 3.5, no hybrid local search, a stall rule
  like simulannealbnd's; see :class:`AnnealingOptions`).
* ``sprocket`` (:func:`optimize_sprockets`): every integer pair (z1, z2) of the tooth ranges
  (unique ratios simulated once, in batches), optionally restricted by a chain / centre-distance
  constraint (:class:`ChainConstraint`), reported with its loss against the continuous optimum.
* several parameters (:func:`optimize_parameters`): a chosen subset of :class:`CarParams` with
  bounds from ``config/optimization.yaml``; batched differential evolution (population of one
  generation = one batch) or dual annealing.

Bad requests (unknown task / method / parameter, reversed or non-positive bounds, empty tooth
ranges, a bad tolerance ...) raise :class:`OptimizationError` (a ``ValueError``) naming the field,
the value and what is allowed.  A valid request that has no answer (the car cannot reach the
target for any ratio in the bounds, no tooth pair satisfies the chain constraint, the search was
cancelled) returns a result with ``success=False`` and the reason in ``message``.
:func:`run_request` never raises for bad input: it turns the error into such a result (for the
ROS service).

Progress: ``progress(p: Progress) -> bool | None`` is called after every batch of simulations
(every single run for annealing); returning ``True`` cancels the search.
"""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import time
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from racecar_sim_ros.model import kernel as K
from racecar_sim_ros.model.params import ALL_SPECS, IDX, PAIR, PARAM_NAMES, Car, CarParams, ParameterError, to_si
from racecar_sim_ros.model.sim import DEFAULT_DT, Event, MeasuredVoltage, SimulationError, simulate_batch
from racecar_sim_ros.model.errors import RacecarError

# ----------------------------------------------------------------------------------------------
# errors, tasks
# ----------------------------------------------------------------------------------------------


class OptimizationError(RacecarError):
    """An optimisation request is invalid (names the field, the value and what is allowed)."""


TASKS: dict[str, tuple[str, str, str]] = {
    # task -> (target unit, objective unit, sense)
    "time_to_speed": ("m/s", "s", "min"),
    "time_over_distance": ("m", "s", "min"),
    "speed_at_distance": ("m", "m/s", "max"),
    "speed_at_time": ("s", "m/s", "max"),
}
#: default targets (SI) of the competition tasks (model.md): 40 km/h, the 100 m drag race
DEFAULT_TARGETS = {"time_to_speed": 40.0 / 3.6, "time_over_distance": 100.0,
                   "speed_at_distance": 100.0, "speed_at_time": 5.0}
METHODS = ("exact", "annealing", "sprocket")
MULTI_METHODS = ("differential_evolution", "annealing", "exact")
DEFAULT_BOUNDS = (3.0, 5.0)
DEFAULT_TOL = 1e-4
DEFAULT_GRID = 21
DEFAULT_CANDIDATES = 2
TEETH_RANGE = (4, 400)  # allowed tooth counts of a roller-chain sprocket


@dataclass(frozen=True)
class Task:
    """A competition task and its target (SI: m/s, m or s); see the module table."""

    kind: str
    target: float
    t_max: float = 120.0  # s: a run that has not reached the target by then counts as not reached

    def __post_init__(self) -> None:
        if self.kind not in TASKS:
            raise OptimizationError(f"task {self.kind!r} unknown; allowed: {', '.join(TASKS)}")
        t = self.target
        if isinstance(t, bool) or not isinstance(t, (int, float, np.floating, np.integer)) \
                or not math.isfinite(float(t)) or float(t) <= 0:
            raise OptimizationError(
                f"target = {t!r} {TASKS[self.kind][0]} for task {self.kind}: must be a finite number > 0")
        object.__setattr__(self, "target", float(t))
        if not (isinstance(self.t_max, (int, float)) and math.isfinite(self.t_max) and 0 < self.t_max <= 3600):
            raise OptimizationError(f"t_max = {self.t_max!r} s: allowed (0, 3600] s")
        if self.kind == "speed_at_time" and self.target > 3600:
            raise OptimizationError(f"target = {self.target!r} s for task speed_at_time: allowed (0, 3600] s")

    @property
    def target_unit(self) -> str:
        return TASKS[self.kind][0]

    @property
    def unit(self) -> str:
        """SI unit of the objective: ``s`` or ``m/s``."""
        return TASKS[self.kind][1]

    @property
    def sense(self) -> str:
        """``min`` (times) or ``max`` (speeds)."""
        return TASKS[self.kind][2]

    def event(self) -> Event:
        if self.kind == "time_to_speed":
            return Event("speed", self.target, self.t_max)
        if self.kind in ("time_over_distance", "speed_at_distance"):
            return Event("distance", self.target, self.t_max)
        return Event.duration(self.target)

    def describe(self) -> str:
        if self.kind == "time_to_speed":
            return f"time 0 -> {self.target * 3.6:g} km/h"
        if self.kind == "time_over_distance":
            return f"time over {self.target:g} m"
        if self.kind == "speed_at_distance":
            return f"speed at {self.target:g} m"
        return f"speed at {self.target:g} s"

    def natural(self, f_min: np.ndarray | float) -> np.ndarray | float:
        """Objective in its unit from the internal minimisation value (speeds are negated)."""
        return -f_min if self.sense == "max" else f_min


def make_task(task: str | Task, target: float | None = None, t_max: float = 120.0) -> Task:
    if isinstance(task, Task):
        if target is not None and float(target) != task.target:
            raise OptimizationError(f"target given twice: {target!r} and the Task's {task.target!r}")
        return task
    if not isinstance(task, str) or task not in TASKS:
        raise OptimizationError(f"task {task!r} unknown; allowed: {', '.join(TASKS)}")
    return Task(task, DEFAULT_TARGETS[task] if target is None else target, t_max)


# ----------------------------------------------------------------------------------------------
# progress, history, results
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Progress:
    """One progress report (the paper's Figure 4: current x, f, best x, best f).

    ``current_x``/``best_x`` are floats for a one-parameter search and tuples (order ``names``)
    for several; ``current_*`` is the best point of the batch just simulated. Objective values
    are in the task's unit (s or m/s). ``fraction`` is an estimate in [0, 1] (1 when done).
    """

    method: str
    phase: str  # "grid", "refine", "anneal", "sprockets", "generation", "done"
    evaluations: int
    current_x: float | tuple[float, ...]
    current_f: float
    best_x: float | tuple[float, ...]
    best_f: float
    fraction: float
    elapsed: float  # s since the search started
    names: tuple[str, ...] = ("i12",)


#: progress callback: return True to cancel the search
ProgressCallback = Callable[[Progress], "bool | None"]


@dataclass
class History:
    """Every evaluation in order: x (n,) or (n, d), objective f and the best so far (task unit)."""

    names: tuple[str, ...]
    x: np.ndarray
    f: np.ndarray
    best_x: np.ndarray
    best_f: np.ndarray
    phase: list[str]

    def __len__(self) -> int:
        return int(self.f.shape[0])

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf)
        xs = list(self.names)
        w.writerow(["evaluation", "phase"] + xs + ["f"] + [f"best_{n}" for n in xs] + ["best_f"])
        X = self.x.reshape(len(self), -1)
        B = self.best_x.reshape(len(self), -1)
        for k in range(len(self)):
            w.writerow([k + 1, self.phase[k]] + [repr(float(v)) for v in X[k]] + [repr(float(self.f[k]))]
                       + [repr(float(v)) for v in B[k]] + [repr(float(self.best_f[k]))])
        return buf.getvalue()


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) or isinstance(v, np.floating):
        v = float(v)
        return v if math.isfinite(v) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.ndarray):
        return [_jsonable(a) for a in v.tolist()]
    if isinstance(v, Mapping):
        return {str(k): _jsonable(a) for k, a in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(a) for a in v]
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _jsonable(getattr(v, f.name)) for f in dataclasses.fields(v)}
    return v


@dataclass
class OptimizationResult:
    """Result of a one-parameter search (by default the gear ratio i12).

    ``objective`` is in ``objective_unit`` (s for times, m/s for speeds) at ``optimum``;
    ``objective_at_present`` at the configured car's value ``present``; ``gain`` is the
    improvement at the optimum over the present value (positive = better, same unit).
    ``evaluations`` counts objective evaluations (points), ``simulations`` the simulated runs
    (2 per point for ``speed_at_distance``). ``success=False`` carries the reason in ``message``
    and, where any point was evaluated, the best point found.
    """

    success: bool
    message: str
    task: str
    target: float
    method: str
    optimum: float
    objective: float
    objective_unit: str
    evaluations: int
    simulations: int
    wall_time: float
    history: History
    parameter: str = "i12"
    bounds: tuple[float, float] = DEFAULT_BOUNDS
    tol: float = DEFAULT_TOL
    present: float = math.nan
    objective_at_present: float = math.nan
    gain: float = math.nan
    at_bound: str = ""  # "", "lower" or "upper": the optimum lies at a bound (within tol)
    sense: str = "min"
    details: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> str:
        if not self.success:
            return self.message
        unit = self.objective_unit
        s = (f"{self.method}: {self.parameter} = {self.optimum:.5f} -> {self.objective:.4f} {unit}"
             f" ({self.evaluations} evaluations, {self.wall_time:.2f} s)")
        if math.isfinite(self.objective_at_present):
            s += f"; present {self.present:.4g}: {self.objective_at_present:.4f} {unit}, gain {self.gain:+.4f} {unit}"
        if self.at_bound:
            s += f"; at the {self.at_bound} bound"
        return s

    def to_dict(self, with_history: bool = False) -> dict[str, Any]:
        d = {f.name: _jsonable(getattr(self, f.name)) for f in dataclasses.fields(self) if f.name != "history"}
        if with_history:
            d["history"] = _jsonable(self.history)
        return d

    def to_json(self, with_history: bool = True) -> str:
        return json.dumps(self.to_dict(with_history), indent=2)


@dataclass(frozen=True)
class SprocketPair:
    z1: int
    z2: int
    ratio: float
    objective: float  # task unit
    loss: float  # against the continuous optimum, task unit, positive = worse
    links: int | None = None  # chain links (with a chain constraint)
    centre_distance: float | None = None  # m, for that chain (with a chain constraint)


@dataclass
class SprocketResult(OptimizationResult):
    """Best integer tooth pair; ``optimum`` is its ratio z2/z1; ``loss`` against the continuous optimum."""

    z1: int = 0
    z2: int = 0
    links: int | None = None
    centre_distance: float | None = None
    continuous_optimum: float = math.nan
    continuous_objective: float = math.nan
    loss: float = math.nan
    pairs: list[SprocketPair] = field(default_factory=list)  # best first (up to ``top``)
    pairs_evaluated: int = 0  # tooth pairs considered (after the chain constraint)
    ratios_evaluated: int = 0  # unique ratios simulated for them
    chain: "ChainConstraint | None" = None

    def summary(self) -> str:
        if not self.success:
            return self.message
        unit = self.objective_unit
        s = (f"sprocket: z1 = {self.z1}, z2 = {self.z2} (i12 = {self.optimum:.5f}) -> {self.objective:.4f} {unit};"
             f" continuous optimum {self.continuous_optimum:.5f} -> {self.continuous_objective:.4f} {unit},"
             f" loss {self.loss:.4f} {unit} ({self.pairs_evaluated} pairs, {self.ratios_evaluated} ratios,"
             f" {self.evaluations} evaluations, {self.wall_time:.2f} s)")
        if self.links is not None:
            s += f"; chain {self.links} links at centre distance {self.centre_distance * 1e3:.1f} mm"
        return s

    def pairs_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["z1", "z2", "ratio", f"objective_{self.objective_unit}", f"loss_{self.objective_unit}",
                    "links", "centre_distance_m"])
        for p in self.pairs:
            w.writerow([p.z1, p.z2, repr(p.ratio), repr(p.objective), repr(p.loss),
                        "" if p.links is None else p.links,
                        "" if p.centre_distance is None else repr(p.centre_distance)])
        return buf.getvalue()


@dataclass
class MultiParamResult(OptimizationResult):
    """Result of a search over several parameters; ``optimum`` maps name -> value (SI)."""

    names: tuple[str, ...] = ()
    x: np.ndarray = field(default_factory=lambda: np.zeros(0))
    param_bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    present_values: dict[str, float] = field(default_factory=dict)
    at_bounds: dict[str, str] = field(default_factory=dict)  # name -> "lower"/"upper" where at a bound

    def summary(self) -> str:
        if not self.success:
            return self.message
        vals = ", ".join(f"{n} = {v:.5g}" + (f" ({self.at_bounds[n]} bound)" if n in self.at_bounds else "")
                         for n, v in self.optimum.items())
        s = f"{self.method}: {vals} -> {self.objective:.4f} {self.objective_unit}"
        if math.isfinite(self.objective_at_present):
            s += f"; present: {self.objective_at_present:.4f} {self.objective_unit}, gain {self.gain:+.4f}"
        return s + f" ({self.evaluations} evaluations, {self.wall_time:.2f} s)"


class _Cancelled(Exception):
    pass


class _Stop(Exception):
    """Internal: a stopping rule of ours ended an external optimiser."""


# ----------------------------------------------------------------------------------------------
# the objective: batched simulations of one task
# ----------------------------------------------------------------------------------------------


def _as_params(params: CarParams | Car) -> CarParams:
    if isinstance(params, Car):
        return params.params
    if not isinstance(params, CarParams):
        raise OptimizationError(f"params must be a CarParams or Car, got {type(params).__name__}")
    return params


def _check_names(names: Sequence[str]) -> tuple[str, ...]:
    if isinstance(names, str):
        names = (names,)
    names = tuple(names)
    if not names:
        raise OptimizationError("parameters: empty list; give at least one of " + ", ".join(PARAM_NAMES + (PAIR,)))
    bad = [n for n in names if n not in IDX and n != PAIR]
    if bad:
        raise OptimizationError(f"parameters: unknown name(s) {bad}; known: {', '.join(PARAM_NAMES + (PAIR,))}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise OptimizationError(f"parameters: {dup} given more than once")
    if PAIR in names and ("mu_s" in names or "mu_c" in names):
        raise OptimizationError(f"parameters: {PAIR} moves mu_s and mu_c together; do not also give mu_s or mu_c")
    return names


def _check_bounds(name: str, bounds: Any, field_name: str = "bounds") -> tuple[float, float]:
    try:
        lo, hi = bounds
        lo = float(lo)
        hi = float(hi)
    except (TypeError, ValueError):
        raise OptimizationError(f"{field_name} of {name}: {bounds!r} is not a pair (lower, upper) of numbers") from None
    spec = ALL_SPECS["mu_s" if name == PAIR else name]
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise OptimizationError(f"{field_name} of {name}: ({lo!r}, {hi!r}) must be finite; allowed range {spec.allowed()}")
    if name == "i12" and (lo <= 0 or hi <= 0):
        raise OptimizationError(f"{field_name} of i12: ({lo!r}, {hi!r}) must be > 0; allowed range {spec.allowed()}")
    if lo > hi:
        raise OptimizationError(f"{field_name} of {name}: lower {lo!r} > upper {hi!r} (reversed); give (lower, upper)"
                                f" with lower < upper within {spec.allowed()}")
    if lo == hi:
        raise OptimizationError(f"{field_name} of {name}: lower = upper = {lo!r}; the interval must not be empty")
    for v, which in ((lo, "lower"), (hi, "upper")):
        try:
            spec.check(v)
        except ParameterError:
            raise OptimizationError(f"{field_name} of {name}: {which} {v!r} {spec.unit} outside the allowed range"
                                    f" {spec.allowed()}") from None
    return lo, hi


def _check_tol(tol: Any, lo: float, hi: float) -> float:
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not math.isfinite(tol) or tol <= 0:
        raise OptimizationError(f"tolerance = {tol!r}: must be a finite number > 0 (and below the bound width {hi - lo:g})")
    if tol >= hi - lo:
        raise OptimizationError(f"tolerance = {tol!r}: must be below the bound width {hi - lo:g}")
    return float(tol)


def _run_rows(P: np.ndarray, event: Event, supply: MeasuredVoltage | None, dt: float,
              sample_t: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """(codes, event times, final speeds, sampled speeds or None) of the rows of P
    (:func:`simulate_batch`, which runs small batches on one thread)."""
    b = simulate_batch(P, event, supply, dt, sample_t=sample_t)
    return b.codes, b.event_time, b.final_value("v"), (b.sample("v") if sample_t is not None else None)


class Objective:
    """Batched objective of one task: rows of parameter values -> the value to MINIMISE.

    Call with an (n,) array (one parameter) or an (n, d) array (``names``); returns (n,) with
    times (s) or negated speeds (-m/s); ``inf`` where the event is not reached. Counts
    evaluations and simulations, records the history, caches repeated points, reports progress
    and raises the internal cancel exception when the callback returns True.
    """

    def __init__(self, params: CarParams | Car, task: Task, names: Sequence[str] = ("i12",),
                 supply: MeasuredVoltage | None = None, dt: float = DEFAULT_DT,
                 progress: ProgressCallback | None = None, method: str = "exact") -> None:
        self.params = _as_params(params)
        self.task = task
        self.names = _check_names(names)
        if supply is not None and not isinstance(supply, MeasuredVoltage):
            raise OptimizationError(f"supply must be None (Thevenin battery) or MeasuredVoltage, got {type(supply).__name__}")
        self.supply = supply
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and 1e-6 <= dt <= 1e-2):
            raise OptimizationError(f"dt = {dt!r} s outside the allowed range [1e-6, 1e-2] s")
        self.dt = float(dt)
        self.progress = progress
        self.method = method
        self.phase = "grid"
        self.planned: int | None = None  # expected evaluations (for the progress fraction)
        self.evaluations = 0
        self.simulations = 0
        self.t0 = time.perf_counter()
        self._hx: list[np.ndarray] = []
        self._hf: list[float] = []
        self._hbx: list[np.ndarray] = []
        self._hbf: list[float] = []
        self._hph: list[str] = []
        self._cache: dict[tuple[float, ...], float] = {}
        self.best_x: np.ndarray | None = None
        self.best_f = math.inf  # internal (minimisation) value
        self.last_codes: dict[int, int] = {}  # result code -> count over all runs
        self.max_final_speed = 0.0  # m/s, highest final speed of runs that did not reach the target
        base = self.params.as_array()
        self._base = base
        self._cols = [IDX["mu_s"] if n == PAIR else IDX[n] for n in self.names]
        self._pair_ratio = base[IDX["mu_c"]] / base[IDX["mu_s"]]

    @property
    def dim(self) -> int:
        return len(self.names)

    def present(self) -> np.ndarray:
        return np.array([self.params.get(n) for n in self.names])

    def matrix(self, X: np.ndarray) -> np.ndarray:
        P = np.repeat(self._base[None, :], X.shape[0], axis=0)
        for j, (n, c) in enumerate(zip(self.names, self._cols)):
            P[:, c] = X[:, j]
            if n == PAIR:
                P[:, IDX["mu_c"]] = X[:, j] * self._pair_ratio
        return P

    def _simulate(self, X: np.ndarray) -> np.ndarray:
        """Internal objective (minimise) of each row of X (n, d), no caching."""
        P = self.matrix(X)
        f = np.full(X.shape[0], np.inf)
        ok = np.ones(X.shape[0], bool)
        ok &= P[:, IDX["mu_c"]] <= P[:, IDX["mu_s"]]  # kinetic friction must not exceed static
        ok &= (P[:, IDX["L_s"]] + P[:, IDX["L_r"]]) > 0
        if not np.any(ok):
            return f
        Pk = np.ascontiguousarray(P[ok])
        ev = self.task.event()
        codes, times, vfin, _ = _run_rows(Pk, ev, self.supply, self.dt)
        reached = codes == K.R_REACHED
        self.simulations += Pk.shape[0]
        for c, n in zip(*np.unique(codes, return_counts=True)):
            self.last_codes[int(c)] = self.last_codes.get(int(c), 0) + int(n)
        if np.any(~reached):
            self.max_final_speed = max(self.max_final_speed, float(np.max(vfin[~reached])))
        kind = self.task.kind
        if kind in ("time_to_speed", "time_over_distance"):
            val = np.where(reached, times, np.inf)
        elif kind == "speed_at_time":
            val = -vfin  # the run ends exactly at the target time (the last step is shortened)
        else:  # speed_at_distance: the batch gives the state at the end of the step, not at the event
            val = np.full(Pk.shape[0], np.inf)
            r = reached
            if np.any(r):
                te = times[r]
                # second pass sampled at each row's event time (cubic Hermite in the kernel)
                order = np.argsort(te)
                st = te[order]
                _, _, _, v = _run_rows(np.ascontiguousarray(Pk[r]), Event.duration(float(st[-1]) + 2 * self.dt),
                                       self.supply, self.dt, sample_t=st)
                self.simulations += int(np.sum(r))
                inv = np.empty_like(order)
                inv[order] = np.arange(order.size)
                val[r] = -v[np.arange(order.size), inv]
        f[ok] = val
        f[np.isnan(f)] = np.inf
        return f

    def __call__(self, X: np.ndarray | Sequence[float]) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim == 1:
            X = X[:, None] if self.dim == 1 else X[None, :]
        if X.ndim != 2 or X.shape[1] != self.dim:
            raise OptimizationError(f"objective: points must have {self.dim} column(s) ({', '.join(self.names)}), got shape {X.shape}")
        keys = [tuple(float(v) for v in row) for row in X]
        todo = [i for i, k in enumerate(keys) if k not in self._cache]
        # unique new rows only
        seen: dict[tuple[float, ...], int] = {}
        uniq = []
        for i in todo:
            if keys[i] not in seen:
                seen[keys[i]] = len(uniq)
                uniq.append(i)
        if uniq:
            fu = self._simulate(X[uniq])
            for i, fv in zip(uniq, fu):
                self._cache[keys[i]] = float(fv)
                self._record(X[i], float(fv))
            self._report(X[uniq], fu)
        return np.array([self._cache[k] for k in keys])

    def _record(self, x: np.ndarray, f: float) -> None:
        self.evaluations += 1
        if f < self.best_f or self.best_x is None:
            self.best_f = f
            self.best_x = x.copy()
        nat = self.task.natural
        self._hx.append(x.copy())
        self._hf.append(nat(f))
        self._hbx.append(self.best_x.copy())
        self._hbf.append(nat(self.best_f))
        self._hph.append(self.phase)

    def _xval(self, x: np.ndarray) -> float | tuple[float, ...]:
        return float(x[0]) if self.dim == 1 else tuple(float(v) for v in x)

    def fraction(self) -> float:
        if not self.planned:
            return 0.0
        return min(0.99, self.evaluations / self.planned)

    def _report(self, X: np.ndarray, f: np.ndarray, phase: str | None = None, fraction: float | None = None) -> None:
        if self.progress is None:
            return
        k = int(np.argmin(f)) if f.size else 0
        nat = self.task.natural
        p = Progress(self.method, phase or self.phase, self.evaluations,
                     self._xval(X[k]) if f.size else math.nan, float(nat(f[k])) if f.size else math.nan,
                     self._xval(self.best_x) if self.best_x is not None else math.nan, float(nat(self.best_f)),
                     self.fraction() if fraction is None else fraction, time.perf_counter() - self.t0, self.names)
        if self.progress(p):
            raise _Cancelled()

    def done(self) -> None:
        """Final progress report (fraction 1)."""
        if self.progress is not None and self.best_x is not None:
            try:
                self._report(self.best_x[None, :], np.array([self.best_f]), phase="done", fraction=1.0)
            except _Cancelled:
                pass

    def history(self) -> History:
        n = len(self._hf)
        d = self.dim
        x = np.array(self._hx).reshape(n, d) if n else np.zeros((0, d))
        bx = np.array(self._hbx).reshape(n, d) if n else np.zeros((0, d))
        if d == 1:
            x = x[:, 0]
            bx = bx[:, 0]
        return History(self.names, x, np.array(self._hf, dtype=float), bx, np.array(self._hbf, dtype=float),
                       list(self._hph))

    def failure_reason(self, lo: float | None = None, hi: float | None = None) -> str:
        """Why no point reached the target (from the result codes of every run)."""
        from racecar_sim_ros.model import kernel as K
        names = {K.R_TMAX: f"not reached within t_max = {self.task.t_max:g} s",
                 K.R_CANNOT: "the car settles below the target",
                 K.R_STUCK: "the car does not move (drive torque below the static resistance)"}
        parts = [f"{names[c]} ({n} run(s))" for c, n in sorted(self.last_codes.items()) if c in names]
        where = f" for any {self.names[0]} in [{lo:g}, {hi:g}]" if lo is not None else " at any evaluated point"
        s = f"{self.task.describe()}: the target cannot be reached{where}"
        if parts:
            s += ": " + "; ".join(parts)
        if self.max_final_speed > 0:
            s += f"; highest final speed {self.max_final_speed * 3.6:.1f} km/h"
        return s


# ----------------------------------------------------------------------------------------------
# the exact bounded 1-D search (generic: any batched function)
# ----------------------------------------------------------------------------------------------


@dataclass
class ScalarSearch:
    """Outcome of :func:`minimize_1d`: best x, f there, counts and the refined candidates."""

    x: float
    f: float
    evaluations: int
    rounds: int
    converged: bool
    bracket: tuple[float, float]
    candidates: list[tuple[float, float]]  # (x, f) of each refined local minimum, best first
    points: dict[float, float]  # every evaluated point


def _grid_minima(X: np.ndarray, F: np.ndarray) -> list[int]:
    """Indices of local minima of a sampled function (plateaus once), best first; inf ignored."""
    n = X.size
    idx = []
    for i in range(n):
        if not math.isfinite(F[i]):
            continue
        left = F[i - 1] if i > 0 else math.inf
        right = F[i + 1] if i < n - 1 else math.inf
        if F[i] <= left and F[i] <= right:
            if idx and idx[-1] == i - 1 and F[i] == F[i - 1]:
                continue  # same plateau
            idx.append(i)
    idx.sort(key=lambda i: (F[i], i))
    return idx


def _vertex(a: float, b: float, c: float, fa: float, fb: float, fc: float) -> float:
    """Abscissa of the vertex of the parabola through three points (nan if degenerate)."""
    p = (b - a) * (fb - fc)
    q = (b - c) * (fb - fa)
    den = 2.0 * (p - q)
    if den == 0.0 or not math.isfinite(den):
        return math.nan
    return b - ((b - a) * p - (b - c) * q) / den


class _Cand:
    """One bracket being refined: [lo, hi] holds its best point."""

    def __init__(self, lo: float, hi: float) -> None:
        self.lo = lo
        self.hi = hi
        self.done = False
        self.prev_width = math.inf
        self.last = "bisect"

    def bracket(self, pts: dict[float, float]) -> tuple[float, float, float, float, float, float]:
        xs = sorted(x for x in pts if self.lo <= x <= self.hi)
        fs = [pts[x] for x in xs]
        k = int(np.argmin(fs))
        a = xs[k - 1] if k > 0 else xs[k]
        c = xs[k + 1] if k < len(xs) - 1 else xs[k]
        return a, xs[k], c, pts[a], fs[k], pts[c]

    def propose(self, pts: dict[float, float], tol: float, lower: float, upper: float) -> list[float]:
        a, b, c, fa, fb, fc = self.bracket(pts)
        self.lo, self.hi = a, c
        w = c - a
        if w <= tol * (1 + 1e-9):
            self.done = True
            return []
        # a parabolic round that did not halve the bracket is followed by bisection
        bisect = self.last == "parabolic" and w > 0.5 * self.prev_width
        self.prev_width = w
        probes: list[float] = []
        if a == b or b == c:
            # best point at an end of the bracket (a bound, or next to an inf region): a probe just
            # inside (closes the bracket at once if the function rises there) and the midpoint
            s = 1.0 if a == b else -1.0
            far = c if a == b else a
            near = b + s * tol
            if (far - near) * s > 0:
                probes.append(near)
            probes.append(0.5 * (b + far))
            self.last = "bisect"
        else:
            u = _vertex(a, b, c, fa, fb, fc) if all(map(math.isfinite, (fa, fb, fc))) else math.nan
            if bisect or not (a < u < c):
                probes = [0.5 * (a + b), 0.5 * (b + c)]
                self.last = "bisect"
            else:
                d = u - b
                if abs(d) < 0.5 * tol:
                    # the vertex is (nearly) the best point: probe tol/2 either side to close the bracket
                    probes = [max(b - 0.5 * tol, 0.5 * (a + b)), min(b + 0.5 * tol, 0.5 * (b + c))]
                else:
                    g = u + d  # guard: mirror image of b across u, so that u ends up bracketed tightly
                    end = c if d > 0 else a
                    if not (a < g < c) or abs(g - u) > 0.5 * abs(end - u):
                        g = 0.5 * (u + end)
                    probes = [u, g]
                self.last = "parabolic"
        probes = [min(max(x, lower), upper) for x in probes]
        return [x for x in probes if x not in pts]


def minimize_1d(fun: Callable[[np.ndarray], np.ndarray], lower: float, upper: float, *, tol: float = DEFAULT_TOL,
                n_grid: int = DEFAULT_GRID, candidates: int = DEFAULT_CANDIDATES,
                extra: Iterable[float] = (), known: Mapping[float, float] | None = None,
                max_rounds: int = 200) -> ScalarSearch:
    """Exact bounded minimisation of a batched function ``fun(xs: (n,)) -> (n,)`` on [lower, upper].

    1. ``n_grid`` equally spaced points (plus ``extra`` points, e.g. the present value) in one
       call of ``fun``; grid points within half a spacing of a ``known`` point are skipped.
    2. The ``candidates`` best local minima of the sampled function are refined together: each
       round asks ``fun`` once for all probes of all candidates (a parabolic vertex and a guard
       point, or two bisection points; one-sided brackets at a bound probe ``tol`` inside first).
    3. A candidate stops when the points next to its best one are at most ``tol`` apart, so its
       local minimum (or the edge of a jump or plateau) lies within ``tol`` of the reported x.

    Robust to kinks, jumps, plateaus and ``inf`` regions (no derivative is used; a step that does
    not halve the bracket is followed by bisection). A minimum narrower than the grid spacing can
    be missed; raise ``n_grid`` for such functions.
    """
    lower = float(lower)
    upper = float(upper)
    if not (math.isfinite(lower) and math.isfinite(upper)) or lower >= upper:
        raise OptimizationError(f"bounds ({lower!r}, {upper!r}): need finite lower < upper")
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and 0 < tol < upper - lower):
        raise OptimizationError(f"tolerance = {tol!r}: allowed (0, {upper - lower:g})")
    if isinstance(n_grid, bool) or not isinstance(n_grid, (int, np.integer)) or not 3 <= n_grid <= 100000:
        raise OptimizationError(f"grid points = {n_grid!r}: allowed integer in [3, 100000]")
    if isinstance(candidates, bool) or not isinstance(candidates, (int, np.integer)) or not 1 <= candidates <= 100:
        raise OptimizationError(f"candidates = {candidates!r}: allowed integer in [1, 100]")
    extra = [float(x) for x in extra]
    pts: dict[float, float] = {}
    if known:
        pts.update({float(x): (float(v) if math.isfinite(float(v)) else math.inf) for x, v in known.items()})
    calls = [0]

    def evaluate(xs: Iterable[float]) -> None:
        new = [x for x in dict.fromkeys(float(x) for x in xs) if x not in pts]
        if not new:
            return
        f = np.asarray(fun(np.array(new)), dtype=np.float64).reshape(-1)
        if f.shape[0] != len(new):
            raise OptimizationError(f"objective returned {f.shape[0]} values for {len(new)} points")
        f = np.where(np.isnan(f), np.inf, f)
        pts.update(zip(new, (float(v) for v in f)))
        calls[0] += len(new)

    grid = np.linspace(lower, upper, int(n_grid))
    h = (upper - lower) / (n_grid - 1)
    if pts:
        kx = np.array(sorted(pts))
        j = np.clip(np.searchsorted(kx, grid), 1, kx.size - 1) if kx.size > 1 else np.zeros(grid.size, int)
        near = np.minimum(np.abs(kx[j] - grid), np.abs(kx[np.maximum(j - 1, 0)] - grid))
        grid = grid[near > 0.5 * h]
    # planned evaluations (progress estimate): grid + ~4 rounds of 2 probes per candidate
    if hasattr(fun, "planned"):
        fun.planned = len(grid) + len(extra) + 8 * candidates
    if hasattr(fun, "phase"):
        fun.phase = "grid"
    evaluate(list(grid) + extra)
    inside = sorted(x for x in pts if lower <= x <= upper)
    X = np.array(inside)
    F = np.array([pts[x] for x in inside])
    if not np.any(np.isfinite(F)):
        return ScalarSearch(math.nan, math.inf, calls[0], 0, False, (lower, upper), [], pts)
    mins = _grid_minima(X, F)[:candidates]
    cands = [_Cand(float(X[max(i - 1, 0)]), float(X[min(i + 1, X.size - 1)])) for i in mins]
    if hasattr(fun, "phase"):
        fun.phase = "refine"
    rounds = 0
    while rounds < max_rounds:
        probes: list[float] = []
        for c in cands:
            if not c.done:
                probes += c.propose(pts, tol, lower, upper)
        if not probes:
            break
        rounds += 1
        evaluate(probes)
    results = []
    for c in cands:
        a, b, cc, fa, fb, fc = c.bracket(pts)
        results.append((b, fb, a, cc, c.done))
    results.sort(key=lambda r: (r[1], r[0]))
    b, fb, a, cc, done = results[0]
    return ScalarSearch(b, fb, calls[0], rounds, all(r[4] for r in results), (a, cc),
                        [(r[0], r[1]) for r in results], pts)


# ----------------------------------------------------------------------------------------------
# annealing
# ----------------------------------------------------------------------------------------------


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


def _anneal(obj: Objective, bounds: list[tuple[float, float]], opts: AnnealingOptions, x0: np.ndarray | None) -> None:
    from scipy.optimize import dual_annealing

    obj.phase = "anneal"
    cap = opts.max_evaluations * len(bounds) if opts.max_evaluations else None
    stall = opts.stall_evaluations * len(bounds) if opts.stall_evaluations else None
    obj.planned = cap or (2 * opts.maxiter * len(bounds))
    track = {"f": math.inf, "at": 0}

    def f(x: np.ndarray) -> float:
        if cap is not None and obj.evaluations >= cap:
            raise _Stop(f"maximum number of evaluations ({cap}) reached")
        v = float(obj(np.asarray(x, dtype=float)[None, :])[0])
        if obj.best_f < track["f"] - opts.function_tolerance:
            track["f"] = obj.best_f
            track["at"] = obj.evaluations
        if stall is not None and obj.evaluations - track["at"] >= stall:
            raise _Stop(f"best value changed by less than {opts.function_tolerance:g} over the last {stall} evaluations")
        return v if math.isfinite(v) else 1e30  # dual_annealing needs finite energies

    try:
        r = dual_annealing(f, bounds=bounds, maxiter=opts.maxiter, initial_temp=opts.initial_temp,
                           visit=opts.visit, accept=opts.accept, rng=np.random.default_rng(opts.seed),
                           no_local_search=not opts.local_search, x0=x0)
        obj.stop_reason = "; ".join(r.message) if isinstance(r.message, (list, tuple)) else str(r.message)
    except _Stop as e:
        obj.stop_reason = str(e)


# ----------------------------------------------------------------------------------------------
# gear ratio: exact / annealing / sprocket
# ----------------------------------------------------------------------------------------------


def _at_bound(x: float, lo: float, hi: float, tol: float) -> str:
    if x - lo <= tol:
        return "lower"
    if hi - x <= tol:
        return "upper"
    return ""


def optimize_gear_ratio(params: CarParams | Car, task: str | Task = "time_to_speed", target: float | None = None,
                        bounds: tuple[float, float] = DEFAULT_BOUNDS, method: str = "exact", *,
                        tol: float = DEFAULT_TOL, supply: MeasuredVoltage | None = None, dt: float = DEFAULT_DT,
                        progress: ProgressCallback | None = None, parameter: str = "i12",
                        n_grid: int = DEFAULT_GRID, candidates: int = DEFAULT_CANDIDATES,
                        annealing: AnnealingOptions | None = None,
                        z1_range: tuple[int, int] | None = None, z2_range: tuple[int, int] | None = None,
                        chain: "ChainConstraint | None" = None) -> OptimizationResult:
    """Optimise the gear ratio (or any one ``parameter``) of a car for a task.

    ``target`` is SI (m/s, m or s; default 40 km/h, 100 m, 100 m, 5 s). ``bounds`` (lower, upper)
    of the parameter. ``method``: ``exact`` | ``annealing`` | ``sprocket`` (then ``z1_range``,
    ``z2_range`` and optionally ``chain``, see :func:`optimize_sprockets`).
    Raises :class:`OptimizationError` for an invalid request; an unreachable target gives
    ``success=False``.
    """
    if method not in METHODS:
        raise OptimizationError(f"method {method!r} unknown; allowed: {', '.join(METHODS)}")
    tk = make_task(task, target)
    p = _as_params(params)
    if method == "sprocket":
        if parameter != "i12":
            raise OptimizationError(f"parameter {parameter!r}: the sprocket method optimises i12 only")
        if z1_range is None or z2_range is None:
            raise OptimizationError("sprocket method: z1_range and z2_range (tooth count ranges) are required")
        return optimize_sprockets(p, tk, z1_range=z1_range, z2_range=z2_range, bounds=bounds, chain=chain, tol=tol,
                                  supply=supply, dt=dt, progress=progress, n_grid=n_grid, candidates=candidates)
    names = _check_names((parameter,))
    lo, hi = _check_bounds(parameter, bounds)
    tol = _check_tol(tol, lo, hi)
    obj = Objective(p, tk, names, supply, dt, progress, method)
    present = float(obj.present()[0])
    info: dict[str, Any] = {}
    cancelled = False
    try:
        if method == "exact":
            s = minimize_1d(obj, lo, hi, tol=tol, n_grid=n_grid, candidates=candidates, extra=[present])
            info = {"rounds": s.rounds, "converged": s.converged, "bracket": list(s.bracket),
                    "candidates": [[c[0], float(tk.natural(c[1]))] for c in s.candidates], "n_grid": n_grid}
        else:
            opts = (annealing or AnnealingOptions()).checked(1)
            if annealing is None and opts.x0 is not None and not lo <= float(opts.x0) <= hi:
                opts = dataclasses.replace(opts, x0=0.5 * (lo + hi))  # the default start 3.5 is outside
            x0 = None if opts.x0 is None else np.array([float(np.ravel([opts.x0])[0])])
            if x0 is not None and not lo <= x0[0] <= hi:
                raise OptimizationError(f"annealing x0 = {x0[0]!r} outside the bounds [{lo:g}, {hi:g}]")
            obj([present])  # the response reports the objective at the present value
            _anneal(obj, [(lo, hi)], opts, x0)
            info = {"stop_reason": getattr(obj, "stop_reason", ""), "seed": opts.seed,
                    "x0": None if x0 is None else float(x0[0]), "local_search": opts.local_search}
    except _Cancelled:
        cancelled = True
    return _finish_1d(obj, tk, method, parameter, lo, hi, tol, present, info, cancelled)


def _in_bounds_best(obj: Objective, lo: float, hi: float) -> tuple[float, float]:
    best_x, best_f = math.nan, math.inf
    for k, fv in obj._cache.items():
        if lo <= k[0] <= hi and fv < best_f:
            best_x, best_f = k[0], fv
    return best_x, best_f


def _finish_1d(obj: Objective, tk: Task, method: str, parameter: str, lo: float, hi: float, tol: float,
               present: float, info: dict[str, Any], cancelled: bool, cls: type = OptimizationResult,
               **extra: Any) -> OptimizationResult:
    x, f = _in_bounds_best(obj, lo, hi)
    fp = obj._cache.get((present,), math.nan)
    nat = tk.natural
    obj_at = float(nat(f)) if math.isfinite(f) else math.nan
    present_f = float(nat(fp)) if math.isfinite(fp) else math.nan
    gain = (fp - f) if (math.isfinite(fp) and math.isfinite(f)) else math.nan
    wall = time.perf_counter() - obj.t0
    if cancelled:
        success = False
        msg = f"cancelled by the progress callback after {obj.evaluations} evaluations"
        if math.isfinite(f):
            msg += f" (best so far {parameter} = {x:.5f}: {obj_at:.4f} {tk.unit})"
    elif not math.isfinite(f):
        success = False
        msg = obj.failure_reason(lo, hi)
    else:
        success = True
        msg = ""
    ab = _at_bound(x, lo, hi, tol) if math.isfinite(x) else ""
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
    r = cls(success=success, message=msg, task=tk.kind, target=tk.target, method=method, optimum=x,
            objective=obj_at, objective_unit=tk.unit, evaluations=obj.evaluations, simulations=obj.simulations,
            wall_time=wall, history=obj.history(), parameter=parameter, bounds=(lo, hi), tol=tol, present=present,
            objective_at_present=present_f, gain=float(gain) if math.isfinite(gain) else math.nan,
            at_bound=ab, sense=tk.sense, details=info, **extra)
    if success:
        r.message = r.summary() + ("; " + "; ".join(info["notes"]) if info.get("notes") else "")
    obj.done()
    return r


# --- sprockets -----------------------------------------------------------------------------------


def chain_links(z1: int, z2: int, pitch: float, centre_distance: float) -> float:
    """Chain length in pitches (links, not rounded) for sprockets z1, z2 at a centre distance.

    Standard formula: L = 2C/p + (z1 + z2)/2 + p (z2 - z1)^2 / (4 pi^2 C).
    """
    C = float(centre_distance)
    p = float(pitch)
    return 2.0 * C / p + 0.5 * (z1 + z2) + p * (z2 - z1) ** 2 / (4.0 * math.pi ** 2 * C)


def centre_distance(z1: int, z2: int, pitch: float, links: float) -> float:
    """Centre distance (m) at which a chain of ``links`` pitches fits z1, z2 (inverse of :func:`chain_links`).

    C = p/4 [ L - (z1+z2)/2 + sqrt( (L - (z1+z2)/2)^2 - 8 ((z2-z1)/(2 pi))^2 ) ]; nan if too short.
    """
    k = links - 0.5 * (z1 + z2)
    disc = k * k - 8.0 * ((z2 - z1) / (2.0 * math.pi)) ** 2
    if k <= 0 or disc < 0:
        return math.nan
    return 0.25 * pitch * (k + math.sqrt(disc))


def pitch_diameter(z: int, pitch: float) -> float:
    """Pitch circle diameter of a roller-chain sprocket (m): p / sin(pi/z)."""
    return pitch / math.sin(math.pi / z)


@dataclass(frozen=True)
class ChainConstraint:
    """Chain / centre-distance constraint of the sprocket search (SI: metres).

    A pair (z1, z2) is feasible if a chain of an allowed whole number of links (``links`` if
    given, e.g. the chain the team owns; otherwise any, even only if ``even_links`` since an odd
    count needs an offset link) fits at a centre distance within [``centre_min``, ``centre_max``]
    (the motor mount's adjustment range), and the sprockets' pitch circles keep ``clearance``
    apart. Feasible pairs are reported with the link count (the shortest that fits) and the
    centre distance.
    """

    pitch: float
    centre_min: float
    centre_max: float
    links: int | None = None
    even_links: bool = True
    clearance: float = 0.0

    def __post_init__(self) -> None:
        for name in ("pitch", "centre_min", "centre_max"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 < v <= 10:
                raise OptimizationError(f"chain {name} = {v!r} m: allowed (0, 10] m")
        if self.centre_min > self.centre_max:
            raise OptimizationError(f"chain centre distance range [{self.centre_min!r}, {self.centre_max!r}] m is reversed")
        if self.links is not None and (isinstance(self.links, bool) or not isinstance(self.links, (int, np.integer))
                                       or not 4 <= self.links <= 10000):
            raise OptimizationError(f"chain links = {self.links!r}: allowed integer in [4, 10000] (or None = any)")
        if not (isinstance(self.clearance, (int, float)) and math.isfinite(self.clearance) and self.clearance >= 0):
            raise OptimizationError(f"chain clearance = {self.clearance!r} m: allowed >= 0")

    def fit(self, z1: int, z2: int) -> tuple[int, float] | None:
        """(links, centre distance) of the shortest allowed chain that fits, or None."""
        cmin = max(self.centre_min, 0.5 * (pitch_diameter(z1, self.pitch) + pitch_diameter(z2, self.pitch))
                   + self.clearance)
        if cmin > self.centre_max:
            return None
        if self.links is not None:
            cand = [self.links]
        else:
            lo = math.ceil(chain_links(z1, z2, self.pitch, cmin) - 1e-9)
            hi = math.floor(chain_links(z1, z2, self.pitch, self.centre_max) + 1e-9)
            cand = [n for n in range(lo, hi + 1) if not (self.even_links and n % 2)]
        for n in cand:
            c = centre_distance(z1, z2, self.pitch, n)
            if math.isfinite(c) and cmin - 1e-12 <= c <= self.centre_max + 1e-12:
                return n, c
        return None


def _check_teeth(name: str, rng: Any) -> tuple[int, int]:
    try:
        a, b = rng
    except (TypeError, ValueError):
        raise OptimizationError(f"{name} range {rng!r}: give (min, max) tooth counts") from None
    for v, w in ((a, "min"), (b, "max")):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) and not (isinstance(v, float) and v.is_integer()):
            raise OptimizationError(f"{name}_{w} = {v!r}: tooth counts are integers in [{TEETH_RANGE[0]}, {TEETH_RANGE[1]}]")
        if not TEETH_RANGE[0] <= int(v) <= TEETH_RANGE[1]:
            raise OptimizationError(f"{name}_{w} = {v!r}: allowed [{TEETH_RANGE[0]}, {TEETH_RANGE[1]}] teeth")
    a, b = int(a), int(b)
    if a > b:
        raise OptimizationError(f"{name} range [{a}, {b}] is empty ({name}_min > {name}_max)")
    return a, b


def optimize_sprockets(params: CarParams | Car, task: str | Task = "time_to_speed", target: float | None = None, *,
                       z1_range: tuple[int, int], z2_range: tuple[int, int],
                       bounds: tuple[float, float] | None = None, chain: ChainConstraint | None = None,
                       tol: float = DEFAULT_TOL, supply: MeasuredVoltage | None = None, dt: float = DEFAULT_DT,
                       progress: ProgressCallback | None = None, n_grid: int = DEFAULT_GRID,
                       candidates: int = DEFAULT_CANDIDATES, top: int = 10, chunk: int = 64) -> SprocketResult:
    """Best integer tooth pair: every (z1, z2) in the ranges, each unique ratio z2/z1 simulated once.

    ``bounds`` optionally restricts the ratio; ``chain`` adds the chain / centre-distance
    constraint. The continuous optimum over the same ratio range (exact search, reusing the
    sprocket evaluations) gives each pair's loss. Ties (same objective) go to the smaller z1.
    """
    tk = make_task(task, target)
    p = _as_params(params)
    z1a, z1b = _check_teeth("z1", z1_range)
    z2a, z2b = _check_teeth("z2", z2_range)
    if chain is not None and not isinstance(chain, ChainConstraint):
        raise OptimizationError(f"chain must be a ChainConstraint or None, got {type(chain).__name__}")
    if isinstance(top, bool) or not isinstance(top, int) or top < 1:
        raise OptimizationError(f"top = {top!r}: allowed integer >= 1")
    pairs_all = [(z1, z2) for z1 in range(z1a, z1b + 1) for z2 in range(z2a, z2b + 1)]
    rmin = min(z2 / z1 for z1, z2 in pairs_all)
    rmax = max(z2 / z1 for z1, z2 in pairs_all)
    if bounds is not None:
        lo, hi = _check_bounds("i12", bounds)
    else:
        lo, hi = rmin, rmax
    if hi > lo:
        tol = _check_tol(tol, lo, hi)
    elif not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise OptimizationError(f"tolerance = {tol!r}: must be a finite number > 0")
    obj = Objective(p, tk, ("i12",), supply, dt, progress, "sprocket")
    present = float(p.i12)
    t0 = obj.t0
    pairs = [(z1, z2) for z1, z2 in pairs_all if lo - 1e-12 <= z2 / z1 <= hi + 1e-12]
    if not pairs:
        raise OptimizationError(f"no tooth pair of z1 in [{z1a}, {z1b}], z2 in [{z2a}, {z2b}] has a ratio within the"
                                f" bounds [{lo:g}, {hi:g}] (pair ratios span [{rmin:.4g}, {rmax:.4g}])")
    fits: dict[tuple[int, int], tuple[int, float] | None] = {}
    if chain is not None:
        for pr in pairs:
            fits[pr] = chain.fit(*pr)
        feasible = [pr for pr in pairs if fits[pr] is not None]
    else:
        feasible = pairs
    base = dict(task=tk.kind, target=tk.target, method="sprocket", objective_unit=tk.unit, parameter="i12",
                bounds=(lo, hi), tol=tol, present=present, sense=tk.sense, chain=chain)
    if not feasible:
        return SprocketResult(success=False, message=(
            f"no tooth pair of z1 in [{z1a}, {z1b}], z2 in [{z2a}, {z2b}] fits the chain constraint (pitch"
            f" {chain.pitch * 1e3:g} mm, centre distance [{chain.centre_min * 1e3:g}, {chain.centre_max * 1e3:g}] mm"
            + (f", {chain.links} links" if chain.links else "") + f"); {len(pairs)} pair(s) checked"),
            optimum=math.nan, objective=math.nan, evaluations=0, simulations=0, wall_time=time.perf_counter() - t0,
            history=obj.history(), pairs_evaluated=len(pairs), **base)
    ratio_of: dict[Fraction, float] = {}
    for z1, z2 in feasible:
        ratio_of.setdefault(Fraction(z2, z1), z2 / z1)
    ratios = np.array(sorted(ratio_of.values()))
    cancelled = False
    cont = None
    try:
        obj.phase = "sprockets"
        obj.planned = ratios.size + n_grid + 8 * candidates
        for k in range(0, ratios.size, chunk):
            obj(ratios[k:k + chunk])
        obj([present])
        if hi - lo > tol:
            known = {k[0]: v for k, v in obj._cache.items()}
            cont = minimize_1d(obj, lo, hi, tol=tol, n_grid=n_grid, candidates=candidates, known=known)
    except _Cancelled:
        cancelled = True
    fvals = {fr: obj._cache.get((x,), math.inf) for fr, x in ratio_of.items()}
    nat = tk.natural
    if cont is not None and math.isfinite(cont.f):
        cx, cf = cont.x, cont.f
    else:
        cx, cf = _in_bounds_best(obj, lo, hi)
    rows = []
    for z1, z2 in feasible:
        fv = fvals.get(Fraction(z2, z1), math.inf)
        if not math.isfinite(fv) and not cancelled:
            continue
        if not math.isfinite(fv):
            continue
        fit = fits.get((z1, z2)) if chain is not None else None
        rows.append((fv, z1, z2, fit))
    rows.sort(key=lambda r: (r[0], r[1], r[2]))
    wall = time.perf_counter() - t0
    out = [SprocketPair(z1, z2, z2 / z1, float(nat(fv)), float(fv - cf) if math.isfinite(cf) else math.nan,
                        None if fit is None else fit[0], None if fit is None else fit[1])
           for fv, z1, z2, fit in rows[:top]]
    fp = obj._cache.get((present,), math.nan)
    common = dict(evaluations=obj.evaluations, simulations=obj.simulations, wall_time=wall, history=obj.history(),
                  objective_at_present=float(nat(fp)) if math.isfinite(fp) else math.nan,
                  pairs_evaluated=len(feasible), ratios_evaluated=len(ratio_of), pairs=out,
                  continuous_optimum=cx, continuous_objective=float(nat(cf)) if math.isfinite(cf) else math.nan,
                  details={"pair_ratio_span": [rmin, rmax], "pairs_in_bounds": len(pairs),
                           "continuous_rounds": cont.rounds if cont else 0})
    if cancelled or not rows:
        msg = (f"cancelled by the progress callback after {obj.evaluations} evaluations" if cancelled else
               obj.failure_reason(lo, hi).replace(f"for any i12 in [{lo:g}, {hi:g}]",
                                                  f"for any of the {len(feasible)} tooth pairs"))
        best = out[0] if out else None
        r = SprocketResult(success=False, message=msg, optimum=best.ratio if best else math.nan,
                           objective=best.objective if best else math.nan, z1=best.z1 if best else 0,
                           z2=best.z2 if best else 0, **common, **base)
        obj.done()
        return r
    fv, z1, z2, fit = rows[0]
    gain = fp - fv if math.isfinite(fp) else math.nan
    r = SprocketResult(success=True, message="", optimum=z2 / z1, objective=float(nat(fv)), z1=z1, z2=z2,
                       links=None if fit is None else fit[0], centre_distance=None if fit is None else fit[1],
                       loss=float(fv - cf) if math.isfinite(cf) else math.nan, gain=float(gain),
                       at_bound=_at_bound(z2 / z1, lo, hi, tol), **common, **base)
    r.message = r.summary()
    obj.done()
    return r


# ----------------------------------------------------------------------------------------------
# several parameters
# ----------------------------------------------------------------------------------------------


def optimize_parameters(params: CarParams | Car, names: Sequence[str] | str | None = None,
                        task: str | Task = "time_to_speed", target: float | None = None,
                        bounds: Mapping[str, tuple[float, float]] | None = None,
                        method: str = "differential_evolution", *, config: "OptimizationConfig | None" = None,
                        seed: int = 0, maxiter: int = 60, popsize: int = 10, de_tol: float = 1e-3,
                        polish: bool = True, polish_rtol: float = 5e-5, annealing: AnnealingOptions | None = None,
                        tol: float = DEFAULT_TOL, supply: MeasuredVoltage | None = None, dt: float = DEFAULT_DT,
                        progress: ProgressCallback | None = None) -> MultiParamResult:
    """Search several parameters at once (e.g. the kept set of the filtering process).

    ``names``: parameter names (``mu_s_mu_c`` moves the friction pair), or the name of a set in
    the configuration (``parameter_sets``; default ``kept_40kmh``). ``bounds``: name -> (lower,
    upper) in SI; missing ones come from ``config`` (default ``config/optimization.yaml``).
    ``method``: ``differential_evolution`` (scipy, ``vectorized``: one generation = one batch of
    simulations), ``annealing`` (dual_annealing, one run at a time) or ``exact`` (one name only).
    """
    if method not in MULTI_METHODS:
        raise OptimizationError(f"method {method!r} unknown for several parameters; allowed: {', '.join(MULTI_METHODS)}")
    cfg = config if config is not None else load_optimization_config()
    if names is None:
        names = "kept_40kmh"
    if isinstance(names, str) and names in cfg.parameter_sets:
        names = cfg.parameter_sets[names]
    names = _check_names(names)
    tk = make_task(task, target)
    p = _as_params(params)
    given = dict(bounds or {})
    bad = [k for k in given if k not in names]
    if bad:
        raise OptimizationError(f"bounds given for {bad}, which are not among the searched parameters {list(names)}")
    bnds: dict[str, tuple[float, float]] = {}
    for n in names:
        if n in given:
            bnds[n] = _check_bounds(n, given[n])
        elif n in cfg.bounds:
            bnds[n] = cfg.bounds[n]
        else:
            raise OptimizationError(f"bounds of {n}: none given and none in {cfg.source} (parameters: ...); give"
                                    f" bounds={{'{n}': (lower, upper)}} in SI ({ALL_SPECS['mu_s' if n == PAIR else n].unit})")
    if method == "exact":
        if len(names) != 1:
            raise OptimizationError(f"method exact searches one parameter; got {len(names)}: {list(names)}"
                                    " (use differential_evolution or annealing)")
        r1 = optimize_gear_ratio(p, tk, bounds=bnds[names[0]], method="exact", tol=tol, supply=supply, dt=dt,
                                 progress=progress, parameter=names[0])
        return MultiParamResult(**{f.name: getattr(r1, f.name) for f in dataclasses.fields(OptimizationResult)
                                   if f.name != "optimum"},
                                optimum={names[0]: r1.optimum}, names=names, x=np.array([r1.optimum]),
                                param_bounds=bnds, present_values={names[0]: r1.present},
                                at_bounds={names[0]: r1.at_bound} if r1.at_bound else {})
    for nm, v, lo_ in (("maxiter", maxiter, 1), ("popsize", popsize, 2)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo_:
            raise OptimizationError(f"{nm} = {v!r}: allowed integer >= {lo_}")
    obj = Objective(p, tk, names, supply, dt, progress, method)
    lows = np.array([bnds[n][0] for n in names])
    highs = np.array([bnds[n][1] for n in names])
    x_present = obj.present()
    info: dict[str, Any] = {}
    cancelled = False
    try:
        obj.phase = "present"
        obj(x_present[None, :])
        if method == "differential_evolution":
            from scipy.optimize import differential_evolution

            obj.phase = "generation"
            d = len(names)
            obj.planned = popsize * d * (maxiter + 1)

            def fvec(x: np.ndarray) -> np.ndarray:
                x = np.asarray(x, dtype=float)
                if x.ndim == 1:
                    return obj(x[None, :])
                return obj(x.T)

            def fbig(x: np.ndarray) -> np.ndarray:
                v = fvec(x)
                return np.where(np.isfinite(v), v, 1e30)

            r = differential_evolution(fbig, list(zip(lows, highs)), maxiter=maxiter, popsize=popsize, tol=de_tol,
                                       rng=np.random.default_rng(seed), polish=False, vectorized=True,
                                       updating="deferred")
            info = {"message": str(r.message), "generations": int(r.nit), "seed": seed, "popsize": popsize}
            if polish and math.isfinite(obj.best_f):
                # coordinate-wise exact 1-D refinement from the best point (batched, robust to kinks)
                obj.phase = "polish"
                xb = obj.best_x.copy()
                for j, n in enumerate(names):
                    def f1(xs: np.ndarray, j: int = j) -> np.ndarray:
                        X = np.repeat(xb[None, :], xs.size, axis=0)
                        X[:, j] = xs
                        return obj(X)
                    tj = polish_rtol * (highs[j] - lows[j])
                    s = minimize_1d(f1, lows[j], highs[j], tol=tj, n_grid=9, candidates=1)
                    if s.f <= obj.best_f:
                        xb[j] = s.x
                info["polish"] = "coordinate-wise exact search"
        else:
            opts = (annealing or AnnealingOptions(x0=None)).checked(len(names))
            x0 = None
            if opts.x0 is not None:
                x0 = np.ravel(np.asarray(opts.x0, dtype=float))
                if x0.size != len(names) or np.any(x0 < lows) or np.any(x0 > highs):
                    raise OptimizationError(f"annealing x0 = {opts.x0!r}: needs {len(names)} values within the bounds")
            _anneal(obj, list(zip(lows, highs)), opts, x0)
            info = {"stop_reason": getattr(obj, "stop_reason", ""), "seed": opts.seed}
    except _Cancelled:
        cancelled = True
    nat = tk.natural
    f = obj.best_f
    xb = obj.best_x if obj.best_x is not None else np.full(len(names), np.nan)
    fp = obj._cache.get(tuple(float(v) for v in x_present), math.nan)
    wall = time.perf_counter() - obj.t0
    inb = bool(np.all(xb >= lows) and np.all(xb <= highs))
    if not inb:  # only the present point was better and it lies outside the bounds
        inside = [(v, k) for k, v in obj._cache.items() if np.all(np.array(k) >= lows) and np.all(np.array(k) <= highs)]
        if inside:
            f, k = min(inside)
            xb = np.array(k)
        else:
            f = math.inf
    if cancelled:
        success, msg = False, f"cancelled by the progress callback after {obj.evaluations} evaluations"
    elif not math.isfinite(f):
        success, msg = False, obj.failure_reason()
    else:
        success, msg = True, ""
    at_b = {}
    for j, n in enumerate(names):
        w = highs[j] - lows[j]
        if math.isfinite(xb[j]):
            if xb[j] - lows[j] <= 1e-6 * w:
                at_b[n] = "lower"
            elif highs[j] - xb[j] <= 1e-6 * w:
                at_b[n] = "upper"
    r = MultiParamResult(success=success, message=msg, task=tk.kind, target=tk.target, method=method,
                         optimum={n: float(v) for n, v in zip(names, xb)},
                         objective=float(nat(f)) if math.isfinite(f) else math.nan, objective_unit=tk.unit,
                         evaluations=obj.evaluations, simulations=obj.simulations, wall_time=wall,
                         history=obj.history(), parameter=",".join(names), bounds=(math.nan, math.nan), tol=tol,
                         present=math.nan,
                         objective_at_present=float(nat(fp)) if math.isfinite(fp) else math.nan,
                         gain=float(fp - f) if math.isfinite(fp) and math.isfinite(f) else math.nan,
                         sense=tk.sense, details=info, names=names, x=np.array(xb, dtype=float), param_bounds=bnds,
                         present_values={n: float(v) for n, v in zip(names, x_present)}, at_bounds=at_b)
    if success:
        r.message = r.summary()
    obj.done()
    return r


# ----------------------------------------------------------------------------------------------
# configuration (config/optimization.yaml)
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OptimizationConfig:
    """Defaults of the optimiser (from ``config/optimization.yaml``); SI units."""

    bounds_i12: tuple[float, float] = DEFAULT_BOUNDS
    tolerance: float = DEFAULT_TOL
    grid_points: int = DEFAULT_GRID
    candidates: int = DEFAULT_CANDIDATES
    annealing: AnnealingOptions = AnnealingOptions()
    z1_range: tuple[int, int] = (10, 16)
    z2_range: tuple[int, int] = (36, 72)
    chain: ChainConstraint | None = None
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    parameter_sets: dict[str, tuple[str, ...]] = field(default_factory=dict)
    source: str = "<defaults>"


def default_config_path() -> Path:
    """config/optimization.yaml (source tree or installed share/)."""
    from racecar_sim_ros.model.params import config_path

    return config_path("optimization.yaml")


def _cfg_num(src: str, key: str, v: Any, lo: float, hi: float, integer: bool = False) -> Any:
    ok = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi
    if integer:
        ok = ok and float(v).is_integer()
    if not ok:
        kind = "integer" if integer else "number"
        raise OptimizationError(f"{src}: {key} = {v!r}: allowed {kind} in [{lo:g}, {hi:g}]")
    return int(v) if integer else float(v)


def config_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> OptimizationConfig:
    """Build an :class:`OptimizationConfig` from the YAML structure (see config/optimization.yaml)."""
    if not isinstance(data, Mapping):
        raise OptimizationError(f"{source}: top level must be a mapping")
    top = {"gear_ratio", "annealing", "sprocket", "parameters", "parameter_sets"}
    unknown = set(data) - top
    if unknown:
        raise OptimizationError(f"{source}: unknown key(s) {sorted(unknown)}; allowed: {sorted(top)}")

    def section(name: str, allowed: set[str]) -> Mapping[str, Any]:
        s = data.get(name) or {}
        if not isinstance(s, Mapping):
            raise OptimizationError(f"{source}: {name} must be a mapping")
        bad = set(s) - allowed
        if bad:
            raise OptimizationError(f"{source}: {name}: unknown key(s) {sorted(bad)}; allowed: {sorted(allowed)}")
        return s

    g = section("gear_ratio", {"bounds", "tolerance", "grid_points", "candidates"})
    kw: dict[str, Any] = {"source": source}
    if "bounds" in g:
        kw["bounds_i12"] = _check_bounds("i12", g["bounds"], f"{source}: gear_ratio.bounds")
    if "tolerance" in g:
        kw["tolerance"] = _cfg_num(source, "gear_ratio.tolerance", g["tolerance"], 1e-12, 1.0)
    if "grid_points" in g:
        kw["grid_points"] = _cfg_num(source, "gear_ratio.grid_points", g["grid_points"], 3, 100000, True)
    if "candidates" in g:
        kw["candidates"] = _cfg_num(source, "gear_ratio.candidates", g["candidates"], 1, 100, True)
    a = section("annealing", {f.name for f in dataclasses.fields(AnnealingOptions)})
    try:
        ann = AnnealingOptions(**dict(a)).checked(1)
    except TypeError as e:
        raise OptimizationError(f"{source}: annealing: {e}") from None
    except OptimizationError as e:
        raise OptimizationError(f"{source}: {e}") from None
    kw["annealing"] = ann
    s = section("sprocket", {"z1", "z2", "chain"})
    if "z1" in s:
        kw["z1_range"] = _check_teeth("z1", s["z1"])
    if "z2" in s:
        kw["z2_range"] = _check_teeth("z2", s["z2"])
    ch = s.get("chain")
    if ch is not None:
        if not isinstance(ch, Mapping):
            raise OptimizationError(f"{source}: sprocket.chain must be a mapping or null")
        allowed = {"pitch", "centre_distance", "links", "even_links", "clearance"}
        bad = set(ch) - allowed
        if bad:
            raise OptimizationError(f"{source}: sprocket.chain: unknown key(s) {sorted(bad)}; allowed: {sorted(allowed)}")
        try:
            cd = ch["centre_distance"]
            cmin, cmax = (cd, cd) if isinstance(cd, (int, float)) else cd
            kw["chain"] = ChainConstraint(pitch=ch["pitch"], centre_min=cmin, centre_max=cmax,
                                          links=ch.get("links"), even_links=bool(ch.get("even_links", True)),
                                          clearance=ch.get("clearance", 0.0))
        except KeyError as e:
            raise OptimizationError(f"{source}: sprocket.chain: missing {e.args[0]!r} (metres)") from None
        except (TypeError, ValueError) as e:
            raise OptimizationError(f"{source}: sprocket.chain: {e}") from None
    pb = data.get("parameters") or {}
    if not isinstance(pb, Mapping):
        raise OptimizationError(f"{source}: parameters must be a mapping name -> {{lower, upper, unit}}")
    bounds: dict[str, tuple[float, float]] = {}
    for name, e in pb.items():
        _check_names((name,))
        if not isinstance(e, Mapping) or not {"lower", "upper"} <= set(e) or set(e) - {"lower", "upper", "unit"}:
            raise OptimizationError(f"{source}: parameters.{name}: give {{lower, upper, unit}}, got {e!r}")
        key = "mu_s" if name == PAIR else name
        unit = e.get("unit", ALL_SPECS[key].unit)
        try:
            lo = to_si(key, float(e["lower"]), unit)
            hi = to_si(key, float(e["upper"]), unit)
        except ParameterError as err:
            raise OptimizationError(f"{source}: parameters.{name}: {err}") from None
        except (TypeError, ValueError):
            raise OptimizationError(f"{source}: parameters.{name}: lower/upper must be numbers, got {e!r}") from None
        bounds[name] = _check_bounds(name, (lo, hi), f"{source}: parameters.{name}")
    kw["bounds"] = bounds
    sets = data.get("parameter_sets") or {}
    if not isinstance(sets, Mapping):
        raise OptimizationError(f"{source}: parameter_sets must be a mapping name -> [parameter, ...]")
    ps = {}
    for k, v in sets.items():
        if not isinstance(v, (list, tuple)):
            raise OptimizationError(f"{source}: parameter_sets.{k} must be a list of parameter names")
        ps[str(k)] = _check_names(tuple(v))
    kw["parameter_sets"] = ps
    return OptimizationConfig(**kw)


def load_optimization_config(path: str | Path | None = None) -> OptimizationConfig:
    """Load the optimiser configuration (default: the shipped config/optimization.yaml)."""
    import yaml

    p = Path(path) if path is not None else default_config_path()
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as e:
        raise OptimizationError(f"cannot read optimisation config {p}: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise OptimizationError(f"{p}: not valid YAML: {e}") from None
    return config_from_dict(data or {}, source=str(p))


# ----------------------------------------------------------------------------------------------
# one request (what the ROS service asks), never raising for bad input
# ----------------------------------------------------------------------------------------------


@dataclass
class OptimizeRequest:
    """A gear-ratio query (the fields of racecar_sim_interfaces/srv/OptimizeGearRatio, SI).

    Zero / empty fields take the configuration's defaults: ``target`` 0 -> the task default,
    ``lower``/``upper`` 0 -> ``gear_ratio.bounds``, ``tolerance`` 0 -> the method default,
    tooth ranges 0 -> ``sprocket.z1``/``z2``.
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


def run_request(req: OptimizeRequest, params: CarParams | Car, *, supply: MeasuredVoltage | None = None,
                progress: ProgressCallback | None = None, config: OptimizationConfig | None = None,
                dt: float = DEFAULT_DT) -> OptimizationResult | SprocketResult:
    """Answer one request; invalid input becomes ``success=False`` with the reason (never raises
    :class:`OptimizationError`, :class:`ParameterError` or :class:`SimulationError`)."""
    t0 = time.perf_counter()
    try:
        cfg = config if config is not None else load_optimization_config()
        method = req.method or "exact"
        target = None if not req.target else req.target
        if (req.lower == 0) != (req.upper == 0):
            raise OptimizationError(f"bounds ({req.lower!r}, {req.upper!r}): give both (0, 0 = default"
                                    f" {cfg.bounds_i12[0]:g}..{cfg.bounds_i12[1]:g}) or neither")
        bounds = cfg.bounds_i12 if req.lower == 0 and req.upper == 0 else (req.lower, req.upper)
        tol = cfg.tolerance if not req.tolerance else req.tolerance
        if method == "sprocket":
            z1 = cfg.z1_range if (req.z1_min, req.z1_max) == (0, 0) else (req.z1_min, req.z1_max)
            z2 = cfg.z2_range if (req.z2_min, req.z2_max) == (0, 0) else (req.z2_min, req.z2_max)
            given = not (req.lower == 0 and req.upper == 0)
            return optimize_sprockets(params, req.task, target, z1_range=z1, z2_range=z2,
                                      bounds=bounds if given else None,
                                      chain=req.chain if req.chain is not None else cfg.chain, tol=tol,
                                      supply=supply, dt=dt, progress=progress, n_grid=cfg.grid_points,
                                      candidates=cfg.candidates)
        ann = dataclasses.replace(cfg.annealing, seed=req.seed)
        if ann.x0 is not None and not min(bounds) <= float(ann.x0) <= max(bounds):
            ann = dataclasses.replace(ann, x0=0.5 * (bounds[0] + bounds[1]))  # configured start outside the bounds
        return optimize_gear_ratio(params, req.task, target, bounds, method, tol=tol, supply=supply, dt=dt,
                                   progress=progress, n_grid=cfg.grid_points, candidates=cfg.candidates,
                                   annealing=ann)
    except (OptimizationError, ParameterError, SimulationError) as e:
        unit = TASKS.get(req.task, ("", "", ""))[1]
        present = params.params.i12 if isinstance(params, Car) else getattr(params, "i12", math.nan)
        return OptimizationResult(success=False, message=str(e), task=str(req.task), target=float(req.target),
                                  present=float(present),
                                  method=str(req.method), optimum=math.nan, objective=math.nan, objective_unit=unit,
                                  evaluations=0, simulations=0, wall_time=time.perf_counter() - t0,
                                  history=History(("i12",), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), []))


# ----------------------------------------------------------------------------------------------
# comparison with the published results
# ----------------------------------------------------------------------------------------------

PUBLISHED = {"i12_40kmh": 4.03, "t_40kmh": 4.64, "i12_100m": 3.871, "dt_100m_3_and_5": 0.3}


def compare_published(params: CarParams | Car | None = None, *, annealing: bool = True, seed: int = 0,
                      dt: float = DEFAULT_DT, progress: ProgressCallback | None = None) -> dict[str, Any]:
    """Optimum on a car (default: the calibrated default car) against the published figures.

    0 -> 40 km/h and 100 m, bounds 3..5 (exact; annealing from 3.5 with ``seed`` as the
    published simulannealbnd run), plus the 100 m times at 3.0 and 5.0. Returns the rows.
    """
    from racecar_sim_ros.model.params import load_car

    p = _as_params(params) if params is not None else load_car().params
    r40 = optimize_gear_ratio(p, "time_to_speed", 40 / 3.6, (3.0, 5.0), "exact", dt=dt, progress=progress)
    r100 = optimize_gear_ratio(p, "time_over_distance", 100.0, (3.0, 5.0), "exact", dt=dt, progress=progress)
    obj = Objective(p, make_task("time_over_distance", 100.0), dt=dt)
    t3, t5 = obj([3.0, 5.0])
    rows = [
        ("optimal i12, 0 -> 40 km/h (exact)", PUBLISHED["i12_40kmh"], r40.optimum, "-"),
        ("minimum time 0 -> 40 km/h", PUBLISHED["t_40kmh"], r40.objective, "s"),
        ("optimal i12, 100 m (exact)", PUBLISHED["i12_100m"], r100.optimum, "-"),
        ("100 m time at the optimum", math.nan, r100.objective, "s"),
        ("100 m: t(3.0) - t(optimum)", PUBLISHED["dt_100m_3_and_5"], t3 - r100.objective, "s"),
        ("100 m: t(5.0) - t(optimum)", PUBLISHED["dt_100m_3_and_5"], t5 - r100.objective, "s"),
    ]
    res = {"r40": r40, "r100": r100, "t100_3": float(t3), "t100_5": float(t5)}
    if annealing:
        ra = optimize_gear_ratio(p, "time_to_speed", 40 / 3.6, (3.0, 5.0), "annealing", dt=dt, progress=progress,
                                 annealing=AnnealingOptions(seed=seed, x0=3.5))
        rows.insert(2, ("optimal i12, 0 -> 40 km/h (annealing, x0 3.5)", PUBLISHED["i12_40kmh"], ra.optimum, "-"))
        res["r40_annealing"] = ra
    res["rows"] = rows
    res["params"] = p
    return res


def format_comparison(res: Mapping[str, Any]) -> str:
    p = res["params"]
    lines = [f"car: R_batt = {p.R_batt:g} ohm, I_max = {p.I_max:g} A (from the car file), bounds 3..5",
             f"{'quantity':<48} {'published':>10} {'ours':>10} {'residual':>10}"]
    for name, pub, ours, unit in res["rows"]:
        resid = ours - pub if math.isfinite(pub) else math.nan
        pubs = f"{pub:10.3f}" if math.isfinite(pub) else f"{'-':>10}"
        rs = f"{resid:+10.3f}" if math.isfinite(resid) else f"{'-':>10}"
        lines.append(f"{name + ' [' + unit + ']':<48} {pubs} {ours:10.4f} {rs}")
    for key in ("r40", "r100", "r40_annealing"):
        if key in res:
            lines.append(f"  {res[key].summary()}")
    return "\n".join(lines)

