"""The topic and type contract of the suite: every topic and service name, its message type and
how it is delivered, in one place. Nodes, the main job, the log import, replay and the recorder
all take names from here; nothing else spells a topic.

Names are given relative to the suite's namespace (:data:`NAMESPACE`, ``/racecar`` by default)
with :func:`full` giving the absolute name. Global names (``/clock``, ``/diagnostics``) are
absolute. Delivery is plain data (:class:`Delivery`); ``nodes.infra.qos`` turns it into rclpy QoS, so
this module needs no ROS.
"""
from __future__ import annotations

from dataclasses import dataclass

NAMESPACE = "/racecar"


@dataclass(frozen=True)
class Delivery:
    """How a topic is delivered (becomes an rclpy QoSProfile in nodes.infra.qos)."""

    reliable: bool = True
    keep_all: bool = False  # KEEP_ALL history: a slow reader slows the writer instead of losing data
    depth: int = 10
    latched: bool = False  # TRANSIENT_LOCAL: a late subscriber gets the last message


#: measured data and simulation output: nothing may be lost
LOSSLESS = Delivery(reliable=True, keep_all=True, depth=10000)
#: requests / progress: reliable, a deep history
RELIABLE = Delivery(reliable=True, keep_all=False, depth=1000)
#: the last result for late joiners
LATCHED = Delivery(reliable=True, depth=1, latched=True)
#: status and clock: small history
STATUS = Delivery(reliable=True, depth=10)
CLOCK_DELIVERY = Delivery(reliable=True, keep_all=True, depth=10000)  # lossless: a recorder gets every tick


@dataclass(frozen=True)
class Topic:
    """A topic of the suite: name, ROS 2 type and delivery."""

    name: str  # relative to the suite's namespace, or absolute (starts with /)
    type: str  # ROS 2 type name pkg/msg/Type
    delivery: Delivery = STATUS


def full(name: str, namespace: str = NAMESPACE) -> str:
    """The absolute name of a suite topic or service."""
    return name if name.startswith("/") else f"{namespace.rstrip('/')}/{name}"


def suite_names() -> set[str]:
    """The relative names of every suite topic of this contract (what a namespace moves)."""
    return {v.name for v in globals().values() if isinstance(v, Topic) and not v.name.startswith("/")}


def relative(name: str) -> str | None:
    """The suite-relative part of an absolute topic name (``/car1/filter/status`` ->
    ``filter/status``; the longest match wins), or None for a global or foreign topic."""
    hits = [r for r in suite_names() if name == "/" + r or name.endswith("/" + r)]
    return max(hits, key=len) if hits else None


def relocate(name: str, namespace: str | None) -> str:
    """A recorded absolute topic name moved to ``namespace`` (replay into another car's namespace):
    a suite topic (``<any namespace>/<relative name>``) becomes ``<namespace>/<relative name>``;
    global and foreign topics (``/clock``, ``/diagnostics``, ``/tf``) stay. ``namespace`` None,
    '' or '/' (a node's default namespace) keeps every name as recorded."""
    rel = relative(name)
    if rel is None or namespace in (None, "", "/"):
        return name
    return full(rel, "/" + namespace.strip("/"))


# a measured log (logger bridge / replay -> filter_node; written by logs.logimport)
BATTERY = Topic("battery", "sensor_msgs/msg/BatteryState", LOSSLESS)
BATTERY_SAMPLES = Topic("battery_samples", "racecar_sim_interfaces/msg/VoltageSamples", LOSSLESS)
MEASURED_VELOCITY = Topic("measured/velocity", "geometry_msgs/msg/TwistStamped", LOSSLESS)
LOG_INFO = Topic("log_info", "std_msgs/msg/String", LOSSLESS)  # replayed like the rest of the log
# filter_node
VOLTAGE_ESTIMATE = Topic("voltage_estimate", "racecar_sim_interfaces/msg/VoltageEstimate", LOSSLESS)
FILTER_STATUS = Topic("filter/status", "diagnostic_msgs/msg/DiagnosticArray", STATUS)
BRIDGE_STATUS = Topic("logger_bridge/status", "diagnostic_msgs/msg/DiagnosticArray", STATUS)  # logger_bridge
SENSITIVITY_REPORT = Topic("sensitivity_report", "racecar_sim_interfaces/msg/SensitivityReport", LATCHED)
# sim_node
VELOCITY = Topic("velocity", "geometry_msgs/msg/TwistStamped", LOSSLESS)
ACCELERATION = Topic("acceleration", "geometry_msgs/msg/AccelStamped", LOSSLESS)
ODOM = Topic("odom", "nav_msgs/msg/Odometry", LOSSLESS)
MOTOR_CURRENT = Topic("motor_current", "sensor_msgs/msg/BatteryState", LOSSLESS)
STATE = Topic("state", "racecar_sim_interfaces/msg/VehicleState", LOSSLESS)
RUN_RESULT = Topic("run_result", "std_msgs/msg/String", LATCHED)
TRACK = Topic("track", "nav_msgs/msg/Path", LATCHED)  # a lap's centre line (the car's pose is on odom)
# optimizer_node
OPTIMIZER_PROGRESS = Topic("optimizer/progress", "racecar_sim_interfaces/msg/OptimizerProgress", RELIABLE)
# global
CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", CLOCK_DELIVERY)
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", STATUS)

# services
RUN_FILTER = "run_filter"  # racecar_sim_interfaces/srv/RunFilter
OPTIMIZE_GEAR_RATIO = "optimize_gear_ratio"  # racecar_sim_interfaces/srv/OptimizeGearRatio
SIM_START = "~/start"  # std_srvs/srv/Trigger, private to sim_node

#: what the main job records: every suite topic and the global ones
RECORDED = (full("*"), CLOCK.name, DIAGNOSTICS.name)
NOT_RECORDED = ("/rosout", "/parameter_events")  # ROS's own log and parameter events: the recorder skips them
RUN_FILTER_ACTION = RUN_FILTER  # racecar_sim_interfaces/action/RunFilter, beside the service (goal = its request)
OPTIMIZE_GEAR_RATIO_ACTION = OPTIMIZE_GEAR_RATIO  # racecar_sim_interfaces/action/OptimizeGearRatio, beside the service (same name)
