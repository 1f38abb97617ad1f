"""Recording what a node publishes to MCAP.

Every node has the ROS parameter ``record_path`` (string, '' = off). When set, each message the
node publishes through :meth:`Recorder.publisher` is also written (serialized CDR, log time =
publish time) to that MCAP file; :meth:`Recorder.close` finishes the file (summary + index) and
is called from the node's ``close()`` on shutdown (SIGINT/SIGTERM).
"""
from __future__ import annotations

import time

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.serialization import serialize_message

from racecar_sim_ros.logs import topics
from racecar_sim_ros.logs.mcap_io import McapRecorder
from racecar_sim_ros.logs.topics import Topic
from racecar_sim_ros.nodes.conversions import type_name
from racecar_sim_ros.nodes.qos import qos_for


class RecordingPublisher:
    """A publisher whose messages are also written to the recorder (if any)."""

    RETRY_S = 5.0

    def __init__(self, publisher, topic: str, recorder: "Recorder"):
        self._pub = publisher
        self.topic = topic
        self._rec = recorder
        self.failed = 0  # messages given up after RETRY_S (counted, logged)

    def publish(self, msg) -> None:
        """Publish (and record). On a lossless (KEEP_ALL) topic a reader that fell behind makes rcl
        refuse the publish after blocking: retry for up to ``RETRY_S`` (or until the recorder's
        ``publish_deadline``, set while a node shuts down), then count the message as not published
        and log it, instead of letting the exception take the node down."""
        self._rec.write(self.topic, msg)
        if self._rec.publish_deadline is not None and time.monotonic() > self._rec.publish_deadline:
            self.failed += 1  # shutting down and the subscribers did not keep up: recorded, not sent
            return
        deadline = None
        while True:
            try:
                self._pub.publish(msg)
                return
            except Exception as e:  # rclpy RCLError "cannot publish data"
                now = time.monotonic()
                if deadline is None:
                    deadline = now + self.RETRY_S
                    if self._rec.publish_deadline is not None:
                        deadline = min(deadline, self._rec.publish_deadline)
                if now > deadline:
                    self.failed += 1
                    self._rec.node.get_logger().error(
                        f"{self.topic}: a subscriber took nothing for {self.RETRY_S} s; message not published "
                        f"({self.failed} so far; it is in the recording if one is active): {e}",
                        throttle_duration_sec=10.0)
                    return
                time.sleep(0.002)

    def wait_for_all_acked(self, timeout_s: float) -> bool:
        from rclpy.duration import Duration

        return self._pub.wait_for_all_acked(Duration(seconds=timeout_s))

    def get_subscription_count(self) -> int:
        return self._pub.get_subscription_count()


class Recorder:
    """Optional MCAP recording of a node's publications."""

    def __init__(self, node, path: str):
        self.node = node
        self.path = path
        self._mcap = McapRecorder(path) if path else None
        self.publishers: list[RecordingPublisher] = []
        self.publish_deadline: float | None = None  # monotonic time after which publishes do not wait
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
        rp = RecordingPublisher(pub, full, self)
        self.publishers.append(rp)
        return rp

    def publisher_for(self, msg_type, topic: Topic) -> RecordingPublisher:
        """A recording publisher on a topic of the contract (its absolute name and delivery)."""
        return self.publisher(msg_type, topics.full(topic.name), qos_for(topic))

    def add_topic(self, topic: str, msg_type) -> None:
        if self._mcap is not None:
            self._mcap.add_topic(topic, type_name(msg_type))

    def write(self, topic: str, msg, log_time_ns: int | None = None) -> None:
        if self.active:
            self._mcap.write(topic, serialize_message(msg), log_time_ns if log_time_ns is not None else time.time_ns())

    @property
    def counts(self) -> dict[str, int]:
        return dict(self._mcap.counts) if self._mcap is not None else {}

    def close(self) -> None:
        failed = {p.topic: p.failed for p in self.publishers if p.failed}
        if failed:
            self.node.get_logger().warn(f"not published (subscribers did not keep up): {failed}"
                                        + (f"; all are in {self.path}" if self._mcap is not None else ""))
        if self._mcap is not None and not self._mcap.closed:
            self._mcap.close()
            self.node.get_logger().info(f"recording finished: {self.path} ({sum(self._mcap.counts.values())} messages)")


class RecordingNode(Node):
    """A node with the ``record_path`` parameter and its :class:`Recorder` (``self.rec``);
    :meth:`close` (called by runner.run_node on shutdown) finishes the recording."""

    RECORD_DESCRIPTION = "MCAP file recording everything this node publishes ('' = off)"

    def __init__(self, name: str, **kwargs):
        super().__init__(name, **kwargs)
        self.declare_parameter("record_path", "", ParameterDescriptor(description=self.RECORD_DESCRIPTION,
                                                                      read_only=True))
        self.rec = Recorder(self, self.get_parameter("record_path").value)

    def close(self) -> None:
        self.rec.close()
