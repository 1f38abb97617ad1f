"""Recording what a node publishes to MCAP, and the conversions every node shares.

Every node has the ROS parameter ``record_path`` (string, '' = off). When set, each message the
node publishes through :meth:`Recorder.publisher` is also written (serialized CDR, log time =
publish time) to that MCAP file; :meth:`Recorder.close` finishes the file (summary + index) and
is called from the node's ``close()`` on shutdown (SIGINT/SIGTERM).
"""
from __future__ import annotations

import time

from rclpy.serialization import serialize_message

from racecar_sim_ros.core.mcap_io import McapRecorder


def type_name(msg_type) -> str:
    """'pkg/msg/Type' of a generated message class."""
    mod = msg_type.__module__.split(".")  # e.g. sensor_msgs.msg._battery_state
    return f"{mod[0]}/msg/{msg_type.__name__}"


def stamp_to_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int, stamp) -> None:
    stamp.sec = int(ns // 1_000_000_000)
    stamp.nanosec = int(ns % 1_000_000_000)


def seconds_to_stamp(t: float, stamp) -> None:
    ns_to_stamp(int(round(t * 1e9)), stamp)


class RecordingPublisher:
    """A publisher whose messages are also written to the recorder (if any)."""

    def __init__(self, publisher, topic: str, recorder: "Recorder"):
        self._pub = publisher
        self.topic = topic
        self._rec = recorder

    def publish(self, msg) -> None:
        self._pub.publish(msg)
        self._rec.write(self.topic, msg)

    def get_subscription_count(self) -> int:
        return self._pub.get_subscription_count()

    @property
    def handle(self):
        return self._pub


class Recorder:
    """Optional MCAP recording of a node's publications."""

    def __init__(self, node, path: str):
        self.node = node
        self.path = path
        self._mcap = McapRecorder(path) if path else None
        if self._mcap is not None:
            node.get_logger().info(f"recording publications to {path}")

    @property
    def active(self) -> bool:
        return self._mcap is not None and not self._mcap.closed

    def publisher(self, msg_type, topic: str, qos) -> RecordingPublisher:
        pub = self.node.create_publisher(msg_type, topic, qos)
        full = pub.topic_name  # resolved (namespace, ~)
        if self._mcap is not None:
            self._mcap.add_topic(full, type_name(msg_type))
        return RecordingPublisher(pub, full, self)

    def add_topic(self, topic: str, msg_type) -> None:
        if self._mcap is not None:
            self._mcap.add_topic(topic, type_name(msg_type))

    def write(self, topic: str, msg, log_time_ns: int | None = None) -> None:
        if self.active:
            self._mcap.write(topic, serialize_message(msg), log_time_ns if log_time_ns is not None else time.time_ns())

    def write_raw(self, topic: str, data: bytes, log_time_ns: int | None = None) -> None:
        if self.active:
            self._mcap.write(topic, data, log_time_ns if log_time_ns is not None else time.time_ns())

    @property
    def counts(self) -> dict[str, int]:
        return dict(self._mcap.counts) if self._mcap is not None else {}

    def close(self) -> None:
        if self._mcap is not None and not self._mcap.closed:
            self._mcap.close()
            self.node.get_logger().info(f"recording finished: {self.path} ({sum(self._mcap.counts.values())} messages)")
