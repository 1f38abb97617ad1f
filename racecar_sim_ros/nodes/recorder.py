"""recorder: record topics of the graph into one MCAP file (PyPI has no ros2 bag).

    recorder OUT.mcap [--topics /racecar/state /clock ...]   (default: every topic but /rosout)

Topics are discovered as they appear (every 0.2 s); each is subscribed raw (CDR bytes, no
decoding) with a QoS matching its publishers (latched topics are recorded from their last
sample). Log time = receive time. SIGINT/SIGTERM finish the file (summary + index); a killed
recorder leaves a file whose complete chunks are readable.
"""
from __future__ import annotations

import argparse
import fnmatch
import sys
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from racecar_sim_ros.logs.mcap_io import McapRecorder
from racecar_sim_ros.logs.topics import NOT_RECORDED, Delivery
from racecar_sim_ros.nodes import runner as _runner
from racecar_sim_ros.nodes.conversions import interface_class
from racecar_sim_ros.nodes.qos import qos
from racecar_sim_ros.nodes.runner import run_node


class BagRecorder(Node):
    def __init__(self, path: str, topics=None, chunk_size: int = 256 * 1024, **kwargs):
        super().__init__("recorder", **kwargs)
        self.patterns = list(topics) if topics else ["*"]
        self.mcap = McapRecorder(path, chunk_size=chunk_size)
        self.path = path
        self._subs = {}
        self.create_timer(0.2, self.discover)
        self.discover()
        self.get_logger().info(f"recording {' '.join(self.patterns)} to {path}")

    def _wanted(self, topic: str) -> bool:
        return topic not in NOT_RECORDED and any(fnmatch.fnmatchcase(topic, p) for p in self.patterns)

    def discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or not self._wanted(topic) or not types:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            try:
                cls = interface_class(types[0])
            except ValueError as e:
                self.get_logger().warn(f"not recording {topic}: {e}")
                self._subs[topic] = None
                continue
            latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
            # reliable topics: KEEP_ALL, so a busy recorder slows the writer instead of losing samples
            delivery = Delivery(reliable=reliable, keep_all=reliable, depth=10000, latched=latched)
            self.mcap.add_topic(topic, types[0])
            self._subs[topic] = self.create_subscription(
                cls, topic, lambda data, t=topic: self.mcap.write(t, data, time.time_ns()), qos(delivery), raw=True)
            self.get_logger().info(f"recording {topic} ({types[0]})")

    @property
    def counts(self) -> dict[str, int]:
        return dict(self.mcap.counts)

    def close(self) -> None:
        if not self.mcap.closed:
            self.mcap.close()
            self.get_logger().info(f"recording finished: {self.path} ({sum(self.mcap.counts.values())} messages)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="recorder", description=__doc__.splitlines()[0])
    ap.add_argument("mcap", help="output file")
    ap.add_argument("--topics", nargs="+", help="topic names or glob patterns (default: all)")
    ap.add_argument("--chunk-size-kib", type=int, default=256, help="MCAP chunk size; a killed recorder "
                    "loses at most the last chunk")
    argv, ros_args = _runner.split_ros_args(sys.argv[1:] if argv is None else argv)
    args = ap.parse_args(argv)
    return run_node(lambda: BagRecorder(args.mcap, args.topics, args.chunk_size_kib * 1024), ["recorder"] + ros_args)


if __name__ == "__main__":
    sys.exit(main())
