"""Competition tasks (what is optimised), the request error and the defaults of the optimiser."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.sim import Event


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
    """A competition task and its target (SI: m/s, m or s); see the table of the package docstring."""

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
