"""The competition event in one vocabulary: its kinds, SI units and checks, and the map between
the ways it is spelled.

An event is a kind (``speed``, ``distance``, ``duration``) and a target in SI (m/s, m, s). It is
spelled three more ways, all mapped here:

- options and parameters name the target with its unit: ``speed_kmh``, ``distance_m``,
  ``duration_s`` (``--speed-kmh 40``; sim_node's and filter_node's ``event.speed_kmh`` ...);
- the optimiser's tasks (and the OptimizeGearRatio fields ``task``/``target``) pair an event with
  an objective: ``time_to_speed`` = the time of a speed event, ``speed_at_time`` = the speed at the
  end of a duration event, ...
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.rhs import EV_DISTANCE, EV_DURATION, EV_SPEED


class SimulationError(RacecarError):
    """A simulation request is invalid (names the field, the value and what is allowed)."""


#: kind -> (kernel code, SI unit of the target)
KINDS = {"speed": (EV_SPEED, "m/s"), "distance": (EV_DISTANCE, "m"), "duration": (EV_DURATION, "s")}
CODES = {k: code for k, (code, _) in KINDS.items()}
UNITS = {k: unit for k, (_, unit) in KINDS.items()}
T_MAX_S = 3600.0  # the longest simulated run [s]
DEFAULT_T_MAX_S = 120.0
#: kind -> (spelled name with its unit, the unit, SI per unit)
SPELLED = {"speed": ("speed_kmh", "km/h", 1 / 3.6), "distance": ("distance_m", "m", 1.0),
           "duration": ("duration_s", "s", 1.0)}
#: the optimiser's tasks: task -> (event kind, objective unit, sense)
TASKS = {"time_to_speed": ("speed", "s", "min"), "time_over_distance": ("distance", "s", "min"),
         "speed_at_distance": ("distance", "m/s", "max"), "speed_at_time": ("duration", "m/s", "max")}
#: the task an event asks for when no task is named (its time, or the speed at the end of a duration)
TASK_OF_KIND = {"speed": "time_to_speed", "distance": "time_over_distance", "duration": "speed_at_time"}


def _positive(value) -> bool:
    """A real number (not a bool), finite and > 0."""
    return not isinstance(value, bool) and isinstance(value, numbers.Real) and math.isfinite(value) and value > 0


def check_kind(kind, what: str = "event kind", allowed=KINDS, error: type[Exception] = SimulationError) -> str:
    """``kind`` if it is one of ``allowed``, else ``error`` naming it and the allowed ones."""
    if not isinstance(kind, str) or kind not in allowed:
        raise error(f"{what} {kind!r} unknown; allowed: {', '.join(allowed)}")
    return kind


def check_target(kind: str, target, what: str = "event target", error: type[Exception] = SimulationError,
                 of: str | None = None) -> float:
    """The target (SI) of an event of ``kind`` (named ``of``: the kind, or the task) as a float:
    finite, > 0, a duration at most T_MAX_S."""
    unit, of = KINDS[kind][1], of or kind
    if not _positive(target):
        raise error(f"{what} = {target!r} {unit} ({of}): allowed a finite number > 0 {unit}")
    if kind == "duration" and target > T_MAX_S:
        raise error(f"{what} = {target!r} s ({of}): allowed (0, {T_MAX_S:g}] s")
    return float(target)


def check_t_max(t_max, what: str = "event t_max", error: type[Exception] = SimulationError) -> float:
    """The give-up time t_max [s] as a float in (0, T_MAX_S]."""
    if not (_positive(t_max) and t_max <= T_MAX_S):
        raise error(f"{what} = {t_max!r} s: allowed (0, {T_MAX_S:g}] s")
    return float(t_max)


@dataclass(frozen=True)
class Event:
    """A competition event: reach a speed (m/s), cover a distance (m) or run for a duration (s)."""

    kind: str  # "speed" | "distance" | "duration"
    target: float  # m/s, m or s
    t_max: float = DEFAULT_T_MAX_S  # s; give up after this

    KINDS = CODES
    UNITS = UNITS

    def __post_init__(self) -> None:
        check_kind(self.kind)
        object.__setattr__(self, "target", check_target(self.kind, self.target))
        object.__setattr__(self, "t_max", check_t_max(self.t_max))
        if self.kind == "duration":  # a duration run lasts its target, whatever t_max says
            object.__setattr__(self, "t_max", self.target)

    @classmethod
    def speed_kmh(cls, kmh: float, t_max: float = DEFAULT_T_MAX_S) -> "Event":
        return spelled_event(speed_kmh=kmh, t_max_s=t_max)

    @classmethod
    def distance(cls, metres: float, t_max: float = DEFAULT_T_MAX_S) -> "Event":
        return spelled_event(distance_m=metres, t_max_s=t_max)

    @classmethod
    def duration(cls, seconds: float) -> "Event":
        return spelled_event(duration_s=seconds)

    @property
    def spelled(self) -> tuple[str, float]:
        """(name with unit, value in that unit): ``("speed_kmh", 40.0)``, ``("distance_m", 100.0)`` ..."""
        name, _, si = SPELLED[self.kind]
        return name, self.target / si

    def describe(self) -> str:
        if self.kind == "speed":
            return f"0 -> {self.target * 3.6:g} km/h"
        if self.kind == "distance":
            return f"{self.target:g} m"
        return f"{self.target:g} s"


def spelled_event(speed_kmh=None, distance_m=None, duration_s=None, t_max_s: float = DEFAULT_T_MAX_S,
                  prefix: str = "", error: type[Exception] = SimulationError) -> Event:
    """The Event of exactly one of speed_kmh / distance_m / duration_s (the names of the options
    and parameters; ``prefix`` is how the caller spells them, ``--`` or ``event.``)."""
    given = {k: v for k, v in (("speed", speed_kmh), ("distance", distance_m), ("duration", duration_s))
             if v is not None}
    names = [_name(prefix, k) for k in SPELLED]
    if len(given) != 1:
        raise error(f"event: {', '.join(_name(prefix, k) for k in given) or 'none'} given; allowed exactly one "
                    f"of {', '.join(names)}")
    (kind, value), = given.items()
    name, (_, unit, si) = _name(prefix, kind), SPELLED[kind]
    if not _positive(value):
        raise error(f"{name} = {value!r} {unit}: allowed a finite number > 0 {unit}")
    if kind == "duration":
        seconds = check_target(kind, value, what=name, error=error)
        return Event(kind, seconds, seconds)
    return Event(kind, float(value) * si, check_t_max(t_max_s, _name(prefix, "t_max_s"), error))


def _name(prefix: str, kind: str) -> str:
    name = SPELLED[kind][0] if kind in SPELLED else kind
    return f"--{name.replace('_', '-')}" if prefix == "--" else f"{prefix}{name}"


def task_event(task: str, target: float, t_max: float = DEFAULT_T_MAX_S,
               error: type[Exception] = SimulationError) -> Event:
    """The Event of an optimiser task and its SI target (the service's ``task``/``target``)."""
    kind = TASKS[check_kind(task, "task", TASKS, error)][0]
    check_target(kind, target, what="target", error=error, of=f"task {task}")
    check_t_max(t_max, "t_max", error)
    return Event(kind, float(target), t_max)


def event_task(event: Event, task: str | None = None, error: type[Exception] = SimulationError) -> tuple[str, float]:
    """(task, SI target) of an event: ``task`` (None: the event's own, TASK_OF_KIND) must be one
    of the tasks of the event's kind."""
    if task is None:
        return TASK_OF_KIND[event.kind], event.target
    kind = TASKS[check_kind(task, "task", TASKS, error)][0]
    if kind != event.kind:
        fits = [t for t, (k, _, _) in TASKS.items() if k == event.kind]
        raise error(f"task = {task!r}: it needs a {kind} event, the event given is a {event.kind} "
                    f"({event.describe()}); allowed with it: {', '.join(fits)}")
    return task, event.target
