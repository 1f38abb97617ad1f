"""What a search reports: progress while it runs, the history of evaluations and the result types."""
from __future__ import annotations

import csv
import dataclasses
import io
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from racecar_sim_ros.analysis.optimize.chain import ChainConstraint
from racecar_sim_ros.analysis.optimize.task import DEFAULT_BOUNDS, DEFAULT_TOL
from racecar_sim_ros.model.encoding import dumps, jsonable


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


#: progress callback: return True to cancel the search (see also the ``cancel`` argument, limits.py)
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
        """The fields as JSON values (model.encoding: NaN -> null, inf -> "inf"); history on request."""
        d = {f.name: jsonable(getattr(self, f.name)) for f in dataclasses.fields(self) if f.name != "history"}
        if with_history:
            d["history"] = jsonable(self.history)
        return d

    def to_json(self, with_history: bool = True) -> str:
        """:meth:`to_dict` as strict JSON text (model.encoding)."""
        return dumps(self.to_dict(with_history), indent=2)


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
    chain: ChainConstraint | None = None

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


class SearchCancelled(Exception):
    """Internal: the caller's cancel or the progress callback stopped the search (Objective.cancelled)."""


class StopSearch(Exception):
    """Internal: a stopping rule of ours ended an external optimiser."""
