"""rclpy QoS from the topic contract: the one place that turns ``logs.topics.Delivery`` into a
``QoSProfile``. Nodes, the recorder, the replay and the main job take their QoS from here;
nothing else builds a ``QoSProfile``.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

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
