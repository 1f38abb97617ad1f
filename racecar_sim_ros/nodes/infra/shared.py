"""What several nodes share: the car as described ROS parameters, voltage estimates, workers.

``CarParameters(node)`` declares ``car_file`` and one ``car.<name>`` parameter per model
parameter (SI, with unit, meaning and range in the descriptor), validates every change through
the core (a refused change says why; the node keeps running) and gives the present CarParams.
``VoltageEstimates`` collects filter_node's VoltageEstimate messages into the measured series
(racecar_sim_ros.measured) whose U_term(t) replaces the battery model (``MeasuredVoltage``), and
says when that series is not one stream (``problem()``: two publishers of one source) or has holes
(``missing()``: against the publisher's sequence numbers and its delivery report's count).
"""
from __future__ import annotations

import math
import threading
import time
from typing import Callable

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor

from racecar_sim_ros.logs import topics
from racecar_sim_ros.logs.stamps import stamp_to_ns
from racecar_sim_ros.model import MeasuredVoltage, load_car
from racecar_sim_ros.measured import EstimateCollector, VoltageSeriesError
from racecar_sim_ros.model.params import ALL_SPECS, PARAM_NAMES, CarParams
from racecar_sim_ros.nodes.infra.delivery import DeliveryReport, on_change
from racecar_sim_ros.nodes.infra.handoff import SequenceLedger, received_name
from racecar_sim_ros.nodes.infra.params import parameter_rules
from racecar_sim_ros.nodes.infra.qos import qos_for
from racecar_sim_ros.nodes.infra.recording import take_pending

#: filter_node's estimates, as VoltageEstimates subscribes to them
VOLTAGE_TOPIC = topics.VOLTAGE_ESTIMATE.name  # relative: the node's namespace applies
LOSSLESS = qos_for(topics.VOLTAGE_ESTIMATE)


def float_range(lo: float, hi: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]


class CarParameters:
    """The car of a node as ROS parameters (``car.<name>``, SI): validated by the core on-set
    (with ``extra_check(changes)``, the node's own checks of every change), applied post-set
    (nodes.infra.params)."""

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
        self.params = self.from_parameters({})
        rules = parameter_rules(node)
        rules.check(self.from_parameters, names=("car.",))
        if extra_check is not None:
            rules.check(extra_check)
        rules.apply(self._on_applied, names=("car.",))

    def from_parameters(self, changes: dict) -> CarParams:
        vals = {}
        for name in PARAM_NAMES:
            key = f"car.{name}"
            v = changes[key] if key in changes else self.node.get_parameter(key).value
            vals[name] = math.inf if name == "I_max" and v == 0.0 else float(v)
        return CarParams(**vals)

    def _on_applied(self, _names) -> None:
        """Post-set: the accepted car becomes the present one."""
        self.params = self.from_parameters({})


class VoltageEstimates:
    """filter_node's VoltageEstimate messages, collected by the measured layer's
    :class:`~racecar_sim_ros.measured.EstimateCollector` (one list per source, the longest used; a
    stamp going back starts a new one): :meth:`supply` is its series' U_term(t), t = 0 at the launch.

    The collector also gets each message's publication sequence number (rmw message info), so two
    publishers of one source (e.g. two filter_nodes with the same name) are told apart from a new
    log; :meth:`problem` then says so (a consumer must not answer from such a series). The same
    numbers and filter_node's delivery report on /diagnostics (how many estimates it published) say
    what never arrived: :meth:`missing` (a new log starts the count again). What was received is
    reported on /diagnostics every second (nodes.infra.handoff.received_name), so the main job can confirm
    the handoff before it asks. The writers the subscription matched go out in the node's delivery
    report (``delivery``, or one of its own) as ``<topic>.writers``, with that status and within
    0.05 s of a match: the sender's confirmation from this side (docs/handoffs.md).
    Thread-safe (the subscription and a request may run in different executor threads)."""

    def __init__(self, node, callback_group=None, delivery: DeliveryReport | None = None):
        from diagnostic_msgs.msg import DiagnosticArray
        from racecar_sim_interfaces.msg import VoltageEstimate

        self.node = node
        self.collector = EstimateCollector()
        self.ledger = SequenceLedger()
        self._lock = threading.Lock()
        self._logged_restart: set[str] = set()
        self.received = 0  # VoltageEstimate messages received (also those refused)
        self.topic = node.resolve_topic_name(VOLTAGE_TOPIC)
        self._sub = node.create_subscription(VoltageEstimate, VOLTAGE_TOPIC, self._on_batch, LOSSLESS,
                                             callback_group=callback_group)
        self.delivery = delivery if delivery is not None else DeliveryReport(node)
        self.delivery.listen(self.topic, self._sub)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, self._on_diagnostics,
                                 qos_for(topics.DIAGNOSTICS), callback_group=callback_group)
        node.create_timer(1.0, self.publish_status, callback_group=callback_group)
        # and within 0.2 s of new estimates: the main job confirms the handoff from these counts
        on_change(node, 0.2, lambda: self.received, self.publish_status, callback_group=callback_group, initial=0)
        self.delivery.publish_on_match(publish=self.publish_status)

    def _on_diagnostics(self, msg) -> None:
        from racecar_sim_ros.nodes.infra.delivery import reported_published

        for counts in reported_published(msg).values():
            if self.topic in counts:
                with self._lock:
                    self.ledger.sent(counts[self.topic])

    def missing(self) -> str | None:
        """What of the sender's series never arrived (holes, a missed start, a tail not yet here),
        or None when every estimate the publisher numbered and reported is here."""
        with self._lock:
            return self.ledger.missing(self.topic)

    def on_the_way(self) -> bool:
        """Estimates the sender reported are missing only at the end (they may still arrive)."""
        with self._lock:
            return self.ledger.on_the_way

    def describe(self) -> str:
        """``measured voltage: R of P estimates received (source 'battery', N from the launch)``."""
        with self._lock:
            led = self.ledger
            total = led.sender_published if led.sender_published is not None else "?"
            src, n = self.collector.primary, len(self.collector.samples)
        return f"measured voltage: {led.received} of {total} estimates received (source {src!r}, {n} in use)"

    def publish_status(self) -> None:
        """``<node> voltage estimates received``: received, holes, last_seq, sender_published; with the
        node's delivery report (its ``<topic>.writers``) in the same DiagnosticArray."""
        from racecar_sim_ros.nodes.infra.conversions import diagnostic_array

        with self._lock:
            values = self.ledger.as_dict()
            problem = self.ledger.missing(self.topic)
        arr = diagnostic_array(values, name=received_name(self.node.get_fully_qualified_name()),
                               hardware_id=self.topic, ok=problem is None,
                               message=problem or f"{values['received']} estimates, no hole")
        try:
            self.delivery.publish(before=arr.status)
        except Exception:  # the node is being destroyed
            pass

    def _on_batch(self, msg, info) -> None:  # two arguments: rclpy passes the message info
        """The estimate the executor handed over and every one queued behind it, in order."""
        self._on_msg(msg, info)
        for m, i in take_pending(self._sub, with_info=True):
            self._on_msg(m, i)

    def _on_msg(self, msg, info) -> None:
        seq = info.get("publication_sequence_number") if isinstance(info, dict) else None
        try:
            with self._lock:
                self.received += 1
                h = self.collector.history.get(msg.source)
                logs_before = h.restarts if h is not None else 0
                try:
                    was = self.collector.problem()
                    replaced = self.collector.add(msg.source, stamp_to_ns(msg.header.stamp), msg.voltage,
                                                  msg.uncertainty, publisher_seq=seq)
                    now = self.collector.problem()
                finally:  # a refused estimate arrived too
                    h = self.collector.history.get(msg.source)
                    self.ledger.take(seq, new_series=h is not None and h.restarts > logs_before)
        except VoltageSeriesError as e:
            self.node.get_logger().warn(str(e), throttle_duration_sec=10.0)
            return
        log = self.node.get_logger()
        if now is not None:
            if was is None:
                log.error(f"{VOLTAGE_TOPIC}: {now}")
            else:
                log.warn(f"{VOLTAGE_TOPIC}: {now}", throttle_duration_sec=10.0)
        elif was is not None:
            log.info(f"{VOLTAGE_TOPIC}: the estimates of {msg.source!r} are one stream again")
        elif replaced and msg.source not in self._logged_restart:
            self._logged_restart.add(msg.source)  # once per source: an interleaving pair would flood the log
            log.info(f"voltage estimates of {msg.source!r} went back in time: a new log, "
                     f"the previous {replaced} estimates are replaced")

    @property
    def samples(self) -> list[tuple[int, float, float]]:
        """The estimates in use (stamp ns, V, 1-sigma V): the source covering the longest time."""
        with self._lock:
            return list(self.collector.samples)

    def problem(self) -> str | None:
        """Why the series in use is not one measured stream (two publishers of its source), or None."""
        with self._lock:
            return self.collector.problem()

    def supply(self) -> MeasuredVoltage | None:
        """The series received so far (t = 0 at the launch, as filter_node uses it), or None."""
        with self._lock:
            series = self.collector.series()
        return series.supply if series is not None else None
