"""The event as node parameters, named alike in sim_node and filter_node (model.events):

``event.kind`` (speed | distance | duration) picks which of ``event.speed_kmh`` [km/h],
``event.distance_m`` [m] or ``event.duration_s`` [s] is the target; ``event.t_max_s`` [s] is the
give-up time. The retired names (``event.target`` in SI, filter_node's ``event_speed_kmh``) are
refused at start-up naming the new ones.
"""
from __future__ import annotations

from rcl_interfaces.msg import ParameterDescriptor

from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.events import DEFAULT_T_MAX_S, KINDS, SPELLED, T_MAX_S, Event, check_kind, spelled_event
from racecar_sim_ros.nodes.infra.params import parameter_rules
from racecar_sim_ros.nodes.infra.shared import float_range

#: event.<name>: (default, description with its unit, allowed range)
EVENT_PARAMETERS = {
    "speed_kmh": (40.0, "target speed of event.kind = speed [km/h]", (0.1, 300.0)),
    "distance_m": (100.0, "distance of event.kind = distance [m]", (0.1, 1e5)),
    "duration_s": (60.0, "run time of event.kind = duration [s]", (0.1, T_MAX_S)),
    "t_max_s": (DEFAULT_T_MAX_S, "give up after this simulated time [s]", (0.1, T_MAX_S)),
}
RETIRED = {"event.target": "event.kind with event.speed_kmh / event.distance_m / event.duration_s",
           "event_speed_kmh": "event.speed_kmh (with event.kind = speed)"}
NAMES = ("event.kind", *(f"event.{n}" for n in EVENT_PARAMETERS))


def declare_event_parameters(node, kind: str = "speed") -> None:
    """Declare event.* on ``node``, refuse retired names given at start-up, and check every
    change of event.* on-set (one line naming the parameter, the value and what is allowed)."""
    node.declare_parameter("event.kind", kind, ParameterDescriptor(
        description=f"the event: {' | '.join(KINDS)}; its target is event.speed_kmh, event.distance_m or "
                    "event.duration_s"))
    for name, (default, text, rng) in EVENT_PARAMETERS.items():
        node.declare_parameter(f"event.{name}", default, ParameterDescriptor(
            description=text, floating_point_range=float_range(*rng)))
    retired = [n for n in getattr(node, "_parameter_overrides", {}) if n in RETIRED]
    if retired:
        raise RacecarError(f"parameter {retired[0]} is retired: use {RETIRED[retired[0]]} (docs/ros.md)")
    parameter_rules(node).check(lambda changes: event_from_parameters(node, changes), names=("event.",))
    event_from_parameters(node, {})


def event_from_parameters(node, changes: dict) -> Event:
    """The Event of the node's event.* parameters once ``changes`` are made; raises for a bad one."""
    get = lambda n: parameter_rules(node).value(n, changes)  # noqa: E731
    kind = check_kind(get("event.kind"), "parameter event.kind", error=RacecarError)
    name = SPELLED[kind][0]
    return spelled_event(**{name: get(f"event.{name}")}, t_max_s=get("event.t_max_s"), prefix="event.",
                         error=RacecarError)
