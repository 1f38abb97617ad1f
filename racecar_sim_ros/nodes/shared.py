"""What several nodes share: the car as described ROS parameters, QoS profiles, voltage estimates.

``CarParameters(node)`` declares ``car_file`` and one ``car.<name>`` parameter per model
parameter (SI, with unit, meaning and range in the descriptor), validates every change through
the core (a refused change says why; the node keeps running) and gives the present CarParams.
``VoltageSeries`` collects filter_node's VoltageEstimate messages into the U_term(t) series that
replaces the battery model (``MeasuredVoltage``).
"""
from __future__ import annotations

import math
from typing import Callable

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from racecar_sim_ros.model import MeasuredVoltage, load_car
from racecar_sim_ros.measured.stream import measured_supply, primary_source
from racecar_sim_ros.model.params import ALL_SPECS, PARAM_NAMES, CarParams, ParameterError
from racecar_sim_ros.model.sim import SimulationError
from racecar_sim_ros.nodes.recording import stamp_to_ns

RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
#: measured data: a reader that falls behind slows the writer down instead of losing samples
LOSSLESS = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
VOLTAGE_TOPIC = "/racecar/voltage_estimate"


def float_range(lo: float, hi: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]


class CarParameters:
    """The car of a node as ROS parameters (``car.<name>``, SI), validated by the core."""

    def __init__(self, node, extra_check: Callable[[dict], None] | None = None):
        self.node = node
        node.declare_parameter("car_file", "", ParameterDescriptor(
            description="car YAML (default: the shipped Table 1 car); read at start-up", read_only=True))
        car = load_car(node.get_parameter("car_file").value or None)
        self.name = car.name
        self.uncertainty = dict(car.uncertainty)
        for name, value in car.params.as_dict().items():
            spec = ALL_SPECS[name]
            if name == "I_max":
                value = 0.0 if math.isinf(value) else value
                desc, rng = "controller current limit [A]; 0 = none", float_range(0.0, 1e5)
            else:
                desc = f"{spec.description} [{spec.unit}], allowed {spec.allowed()}"
                rng = float_range(spec.lo, spec.hi)
            node.declare_parameter(f"car.{name}", float(value),
                                   ParameterDescriptor(description=desc, floating_point_range=rng))
        self._extra_check = extra_check
        self.params = self.from_parameters({})
        node.add_on_set_parameters_callback(self._on_set)

    def from_parameters(self, changes: dict) -> CarParams:
        vals = {}
        for name in PARAM_NAMES:
            key = f"car.{name}"
            v = changes[key] if key in changes else self.node.get_parameter(key).value
            vals[name] = math.inf if name == "I_max" and v == 0.0 else float(v)
        return CarParams(**vals)

    def _on_set(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params}
        try:
            car = self.from_parameters(changes)
            if self._extra_check is not None:
                self._extra_check(changes)
        except (ParameterError, SimulationError, TypeError, ValueError) as e:
            self.node.get_logger().warn(f"parameter change refused: {e}")
            return SetParametersResult(successful=False, reason=str(e))
        self.params = car
        return SetParametersResult(successful=True)


class VoltageSeries:
    """filter_node's voltage estimates as U_term(t), one series per estimate source (the longest
    is used); a stamp going backwards within a source starts a new series (a new log)."""

    def __init__(self, node):
        from racecar_sim_interfaces.msg import VoltageEstimate

        self.node = node
        self.series: dict[str, list[tuple[int, float, float]]] = {}  # source -> (stamp ns, V, 1-sigma V)
        node.create_subscription(VoltageEstimate, VOLTAGE_TOPIC, self._on_msg, LOSSLESS)

    def _on_msg(self, msg) -> None:
        if not math.isfinite(msg.voltage) or msg.voltage <= 0:
            self.node.get_logger().warn(f"voltage estimate {msg.voltage!r} V ignored (not a positive number)")
            return
        ns = stamp_to_ns(msg.header.stamp)
        s = self.series.setdefault(msg.source, [])
        if s and ns <= s[-1][0]:
            self.node.get_logger().info(f"voltage estimates of {msg.source!r} went back in time: a new log, "
                                        f"the previous {len(s)} estimates are replaced")
            s.clear()
        s.append((ns, float(msg.voltage), float(msg.uncertainty)))

    @property
    def samples(self) -> list[tuple[int, float, float]]:
        """The series in use: the one covering the longest time."""
        src = primary_source({k: ((s[-1][0] - s[0][0]) if s else -1, len(s)) for k, s in self.series.items()})
        return self.series[src] if src is not None else []

    def supply(self) -> MeasuredVoltage | None:
        """The series received so far (t = 0 at the launch, as filter_node uses it), or None."""
        s = self.samples
        if not s:
            return None
        t0 = s[0][0]
        return measured_supply([(ns - t0) * 1e-9 for ns, _, _ in s], [v for _, v, _ in s], s[-1][2])
