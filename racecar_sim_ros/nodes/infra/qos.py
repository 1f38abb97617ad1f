"""rclpy QoS from the topic contract: the one place that turns ``logs.topics.Delivery`` into a
``QoSProfile``. Nodes, the recorder, the replay and the main job take their QoS from here;
nothing else builds a ``QoSProfile``. An input whose reliability the user chooses takes
:func:`input_qos`; :class:`IncompatibleQosMonitor` turns a publisher that cannot match into an
ERROR (log and DiagnosticStatus) instead of silence.
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSCompatibility, QoSPolicyKind, QoSProfile,
                       ReliabilityPolicy, qos_check_compatible)

from racecar_sim_ros.logs.topics import Delivery, Topic


def qos(delivery: Delivery) -> QoSProfile:
    """The QoSProfile of a delivery: depth, KEEP_ALL or KEEP_LAST, reliable or best effort,
    TRANSIENT_LOCAL (latched) or VOLATILE."""
    return QoSProfile(depth=delivery.depth,
                      history=HistoryPolicy.KEEP_ALL if delivery.keep_all else HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE if delivery.reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if delivery.latched else DurabilityPolicy.VOLATILE)


def qos_for(topic: Topic) -> QoSProfile:
    """The QoSProfile of a topic of the contract (its delivery)."""
    return qos(topic.delivery)


# --- compatibility against the graph: the endpoints that can never match -----------------------
def endpoint_node(info) -> str:
    """The node (fully qualified) of a graph endpoint (rclpy TopicEndpointInfo)."""
    return f"{info.node_namespace.rstrip('/')}/{info.node_name}"


def never_match(publisher_qos: QoSProfile, subscription_qos: QoSProfile) -> bool:
    """True when rclpy's qos_check_compatible says the two can never match (ERROR); a pair the
    check cannot judge counts as able to match."""
    try:
        return qos_check_compatible(publisher_qos, subscription_qos)[0] == QoSCompatibility.ERROR
    except Exception:  # an endpoint the check cannot judge
        return False


def graph_readers(node, topic: str) -> list[str]:
    """The nodes (fully qualified; one entry per reader) the graph of ``node``'s participant shows
    subscribed to ``topic`` with a QoS that ``node``'s writer of it can match, judged on the two
    profiles as the graph reports them (rclpy's local profile says "default" where the graph says
    "infinite", and a default deadline checked against an infinite one reads as a mismatch): a
    reader asking for transient-local data or a deadline never matches a volatile writer without
    one, so it is not waited for; before the graph shows the writer, every reader counts. The graph
    and a local writer's matches come from the same discovery data, but either can come first: a
    writer whose matched count covers these readers, and whose readers confirmed their side, has
    them all (``replay --confirmed-by``). The subscribing side's twin is
    :meth:`IncompatibleQosMonitor.incompatible_publishers`."""
    ours = [i.qos_profile for i in node.get_publishers_info_by_topic(topic)
            if i.node_name == node.get_name() and i.node_namespace == node.get_namespace()]
    return [endpoint_node(info) for info in node.get_subscriptions_info_by_topic(topic)
            if not (ours and never_match(ours[0], info.qos_profile))]


# --- input QoS chosen by the user, and incompatible publishers reported (never silence) ---------

#: the choices of an input's reliability (e.g. filter_node's ``input_reliability`` parameter)
RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}


def input_qos(topic: Topic, reliability: str) -> QoSProfile:
    """The contract's QoS of an input topic with the reliability the user chose: ``"reliable"``
    (the contract: nothing lost in transport; a best-effort publisher does not match) or
    ``"best_effort"`` (matches reliable and best-effort publishers, e.g. a sensor bridge with the
    sensor-data QoS; what the transport loses is not retransmitted)."""
    if reliability not in RELIABILITY:
        raise ValueError(f"reliability = {reliability!r}: allowed {' | '.join(RELIABILITY)}")
    profile = qos_for(topic)
    profile.reliability = RELIABILITY[reliability]
    return profile


def policy_name(profile: QoSProfile) -> str:
    """``reliable`` / ``best_effort`` (and ``transient_local`` when latched) of a profile."""
    rel = "reliable" if profile.reliability == ReliabilityPolicy.RELIABLE else "best_effort"
    return rel + (", transient_local" if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL else "")


class IncompatibleQosMonitor:
    """The node's subscriptions that met a publisher with an incompatible QoS.

    Pass ``monitor.event_callbacks(topic, profile)`` as ``event_callbacks=`` of
    ``create_subscription``: rclpy's incompatible-QoS event (``QoSRequestedIncompatibleQoSInfo``,
    its ``last_policy_kind``) is logged as an error at once and calls ``on_change``; :meth:`status`
    is one DiagnosticStatus: ERROR while a publisher that cannot match is on the graph (or an event
    came within ``hold_s``), naming the topic, the publisher, the policy and the fix; OK otherwise.
    ``fix(topic, policy)`` says how to fix it (e.g. which parameter to set)."""

    def __init__(self, node, fix, on_change=None, hold_s: float = 10.0):
        self.node = node
        self.fix = fix
        self.on_change = on_change
        self.hold_s = hold_s
        self.subscriptions: dict[str, QoSProfile] = {}  # absolute topic -> requested profile
        self.events: dict[str, dict] = {}  # absolute topic -> {"count", "policy", "monotonic"}

    def event_callbacks(self, topic: str, profile: QoSProfile):
        name = self.node.resolve_topic_name(topic)
        self.subscriptions[name] = profile
        return SubscriptionEventCallbacks(incompatible_qos=lambda info: self._on_incompatible(name, info))

    def _on_incompatible(self, topic: str, info) -> None:
        try:
            policy = QoSPolicyKind(info.last_policy_kind).name
        except ValueError:
            policy = f"policy {info.last_policy_kind}"
        self.events[topic] = {"count": int(info.total_count), "policy": policy, "monotonic": time.monotonic()}
        self.node.get_logger().error(self.describe(topic))
        if self.on_change is not None:
            self.on_change()

    def incompatible_publishers(self, topic: str) -> list[str]:
        """The publishers on ``topic`` now whose QoS cannot match this node's subscription:
        "<node> (<their policy>)"."""
        ours = self.subscriptions[topic]
        out = []
        for info in self.node.get_publishers_info_by_topic(topic):
            if never_match(info.qos_profile, ours):
                out.append(f"{endpoint_node(info)} ({policy_name(info.qos_profile)})")
        return out

    def describe(self, topic: str, publishers: list[str] | None = None) -> str:
        ev = self.events.get(topic, {})
        policy = ev.get("policy", "RELIABILITY")
        who = f" ({', '.join(publishers)})" if publishers else ""
        return (f"{topic}: a publisher{who} offers a QoS incompatible with this subscription "
                f"({policy_name(self.subscriptions[topic])}; incompatible policy {policy}): none of its messages "
                f"are received. Fix: {self.fix(topic, policy)}")

    def problems(self) -> dict[str, str]:
        """Topic -> the error text, for every topic with an incompatible publisher now."""
        out = {}
        for topic in self.subscriptions:
            try:
                pubs = self.incompatible_publishers(topic)
            except Exception:  # the node is being destroyed
                pubs = []
            recent = topic in self.events and time.monotonic() - self.events[topic]["monotonic"] < self.hold_s
            if pubs or recent:
                out[topic] = self.describe(topic, pubs)
        return out

    def status(self, name: str, hardware_id: str):
        """One DiagnosticStatus: ERROR naming every affected topic, or OK with the input QoS."""
        problems = self.problems()
        ds = DiagnosticStatus(name=name, hardware_id=hardware_id)
        ds.level = DiagnosticStatus.ERROR if problems else DiagnosticStatus.OK
        ds.message = " | ".join(problems.values()) if problems else \
            "every publisher matches: " + ", ".join(f"{t} {policy_name(p)}" for t, p in self.subscriptions.items())
        ds.values = [KeyValue(key=f"{t}.qos", value=policy_name(p)) for t, p in self.subscriptions.items()]
        ds.values += [KeyValue(key=f"{t}.incompatible_publishers_seen", value=f"{e['count']}")
                      for t, e in self.events.items()]
        ds.values += [KeyValue(key=f"{t}.error", value=msg) for t, msg in problems.items()]
        return ds
