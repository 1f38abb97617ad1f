"""Competition tasks (what is optimised), the request error and the defaults of the optimiser."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.events import KINDS, TASKS as EVENT_TASKS, Event, check_kind, task_event


class OptimizationError(RacecarError):
    """An optimisation request is invalid (names the field, the value and what is allowed)."""


#: task -> (target unit, objective unit, sense); the tasks and their events: model.events.TASKS
TASKS: dict[str, tuple[str, str, str]] = {t: (KINDS[k][1], unit, sense) for t, (k, unit, sense) in EVENT_TASKS.items()}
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
        object.__setattr__(self, "target", task_event(self.kind, self.target, self.t_max, OptimizationError).target)

    @property
    def unit(self) -> str:
        """SI unit of the objective: ``s`` or ``m/s``."""
        return TASKS[self.kind][1]

    @property
    def sense(self) -> str:
        """``min`` (times) or ``max`` (speeds)."""
        return TASKS[self.kind][2]

    def event(self) -> Event:
        return task_event(self.kind, self.target, self.t_max, OptimizationError)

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
    check_kind(task, "task", TASKS, OptimizationError)
    return Task(task, DEFAULT_TARGETS[task] if target is None else target, t_max)
