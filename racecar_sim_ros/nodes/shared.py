"""What several nodes share: the car as described ROS parameters, voltage estimates.

``CarParameters(node)`` declares ``car_file`` and one ``car.<name>`` parameter per model
parameter (SI, with unit, meaning and range in the descriptor), validates every change through
the core (a refused change says why; the node keeps running) and gives the present CarParams.
``VoltageEstimates`` collects filter_node's VoltageEstimate messages into the measured series
(racecar_sim_ros.measured) whose U_term(t) replaces the battery model (``MeasuredVoltage``).
"""
from __future__ import annotations

import math
from typing import Callable

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult

from racecar_sim_ros.logs import topics
from racecar_sim_ros.logs.stamps import stamp_to_ns
from racecar_sim_ros.model import MeasuredVoltage, load_car
from racecar_sim_ros.measured import EstimateCollector, VoltageSeriesError
from racecar_sim_ros.model.params import ALL_SPECS, PARAM_NAMES, CarParams, ParameterError
from racecar_sim_ros.model.sim import SimulationError
from racecar_sim_ros.nodes.qos import qos_for

#: filter_node's estimates, as VoltageEstimates subscribes to them
VOLTAGE_TOPIC = topics.full(topics.VOLTAGE_ESTIMATE.name)
LOSSLESS = qos_for(topics.VOLTAGE_ESTIMATE)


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


class VoltageEstimates:
    """filter_node's VoltageEstimate messages, collected by the measured layer's
    :class:`~racecar_sim_ros.measured.EstimateCollector` (one list per source, the longest used; a
    stamp going back starts a new one): :meth:`supply` is its series' U_term(t), t = 0 at the launch."""

    def __init__(self, node):
        from racecar_sim_interfaces.msg import VoltageEstimate

        self.node = node
        self.collector = EstimateCollector()
        node.create_subscription(VoltageEstimate, VOLTAGE_TOPIC, self._on_msg, LOSSLESS)

    def _on_msg(self, msg) -> None:
        try:
            replaced = self.collector.add(msg.source, stamp_to_ns(msg.header.stamp), msg.voltage, msg.uncertainty)
        except VoltageSeriesError as e:
            self.node.get_logger().warn(str(e))
            return
        if replaced:
            self.node.get_logger().info(f"voltage estimates of {msg.source!r} went back in time: a new log, "
                                        f"the previous {replaced} estimates are replaced")

    @property
    def samples(self) -> list[tuple[int, float, float]]:
        """The estimates in use (stamp ns, V, 1-sigma V): the source covering the longest time."""
        return self.collector.samples

    def supply(self) -> MeasuredVoltage | None:
        """The series received so far (t = 0 at the launch, as filter_node uses it), or None."""
        series = self.collector.series()
        return series.supply if series is not None else None
