"""replay: publish a recorded MCAP log back onto the graph with its original timing.

    replay LOG.mcap [--rate 1.0] [--topics /racecar/battery ...] [--no-clock] [--start-s 0]

Messages go out in log-time order, spaced as recorded divided by --rate (0 = as fast as the
subscribers take them, with reliable, deep queues), as raw CDR (nothing is re-encoded). /clock
is published from the log time unless --no-clock (or the log has its own /clock). A measured
voltage log (BatteryState / VoltageSamples) then drives filter_node exactly as the live logger
bridge would. Truncated, foreign or unknown-type files are refused with the reason.
"""
from __future__ import annotations

import argparse
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from racecar_sim_ros.logs.mcap_io import McapFormatError, read_messages
from racecar_sim_ros.logs.stamps import ns_to_stamp
from racecar_sim_ros.logs.topics import CLOCK, LOSSLESS
from racecar_sim_ros.nodes import runner as _runner
from racecar_sim_ros.nodes.conversions import interface_class
from racecar_sim_ros.nodes.qos import qos, qos_for


class Replayer(Node):
    """Publishes the messages of one MCAP log; call :meth:`run`."""

    def __init__(self, path: str, rate: float = 1.0, topics=None, clock: bool = True, start_s: float = 0.0,
                 allow_truncated: bool = False, **kwargs):
        super().__init__("replay", **kwargs)
        if rate < 0:
            raise ValueError(f"--rate {rate!r}: must be >= 0 (0 = as fast as possible)")
        self.path, self.rate, self.clock, self.start_s = path, rate, clock, start_s
        # read everything first: a broken file is refused before anything is published
        self.messages = list(read_messages(path, topics=topics, allow_truncated=allow_truncated))
        if not self.messages:
            raise McapFormatError(f"{path}: no messages" + (f" on {', '.join(topics)}" if topics else ""))
        # KEEP_ALL + reliable: the replay waits for slow readers (flow control) instead of dropping
        lossless = qos(LOSSLESS)
        self.pubs = {}
        for m in self.messages:
            if m.topic not in self.pubs:
                self.pubs[m.topic] = self.create_publisher(interface_class(m.type_name), m.topic, lossless)
        self.clock = clock and CLOCK.name not in self.pubs
        if self.clock:
            from rosgraph_msgs.msg import Clock
            self._clock_msg = Clock()
            self._clock_pub = self.create_publisher(Clock, CLOCK.name, qos_for(CLOCK))
        self.sent = {t: 0 for t in self.pubs}
        self.retries = 0  # publishes repeated while a reader's queue was full

    def wait_for_subscribers(self, topics, timeout_s: float, n: int = 1) -> bool:
        """Wait until every topic in ``topics`` that is replayed has ``n`` subscribers (e.g. the
        filter node and a recorder, which subscribes once it has seen this publisher)."""
        deadline = time.monotonic() + timeout_s
        want = [t for t in topics if t in self.pubs]
        while time.monotonic() < deadline:
            if all(self.pubs[t].get_subscription_count() >= n for t in want):
                return True
            time.sleep(0.05)
        return False

    def run(self, stop=None) -> int:
        """Publish every message (pacing by log time / rate); returns the number published."""
        t0_log = self.messages[0].log_time_ns + int(self.start_s * 1e9)
        wall0 = time.monotonic()
        n = 0
        for m in self.messages:
            if m.log_time_ns < t0_log:
                continue
            if stop is not None and stop():
                break
            if self.rate > 0:
                due = wall0 + (m.log_time_ns - t0_log) * 1e-9 / self.rate
                while time.monotonic() < due:  # in short naps: a stop request ends a long gap too
                    if stop is not None and stop():
                        return n
                    time.sleep(min(0.1, max(0.0, due - time.monotonic())))
            if self.clock:
                ns_to_stamp(m.log_time_ns, self._clock_msg.clock)
                self._clock_pub.publish(self._clock_msg)
            self._publish(self.pubs[m.topic], m.data)
            self.sent[m.topic] += 1
            n += 1
        return n

    def wait_for_acks(self, timeout_s: float) -> bool:
        """Block until every reliable reader has acknowledged everything published (a process that
        exits earlier takes its unsent samples with it)."""
        from rclpy.duration import Duration

        ok = True
        for topic, pub in self.pubs.items():
            if not pub.wait_for_all_acked(Duration(seconds=timeout_s)):
                print(f"replay: {topic}: not every subscriber acknowledged within {timeout_s} s", file=sys.stderr)
                ok = False
        return ok

    def _publish(self, pub, data: bytes, give_up_s: float = 30.0) -> None:
        """Publish; while a reliable reader's queue is full (KEEP_ALL blocks, then rcl reports a
        failure), wait and retry: the log is replayed more slowly, never with holes."""
        deadline = None
        while True:
            try:
                pub.publish(data)
                return
            except Exception as e:  # rclpy RCLError "cannot publish data"
                now = time.monotonic()
                deadline = deadline or now + give_up_s
                if now > deadline:
                    raise RuntimeError(f"replay: a subscriber of {pub.topic_name} took nothing for {give_up_s} s: {e}")
                self.retries += 1
                time.sleep(0.005)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="replay", description=__doc__.splitlines()[0])
    ap.add_argument("mcap", help="recorded log (MCAP, ROS 2 profile)")
    ap.add_argument("--rate", type=float, default=1.0, help="playback speed factor (0 = as fast as possible)")
    ap.add_argument("--topics", nargs="+", help="replay only these topics")
    ap.add_argument("--no-clock", action="store_true", help="do not publish /clock from the log time")
    ap.add_argument("--start-s", type=float, default=0.0, help="skip the first seconds of the log")
    ap.add_argument("--wait-for", nargs="*", default=[], metavar="TOPIC",
                    help="wait until these topics have a subscriber before starting")
    ap.add_argument("--min-subscribers", type=int, default=1, help="subscribers each --wait-for topic needs")
    ap.add_argument("--wait-timeout-s", type=float, default=30.0)
    ap.add_argument("--allow-truncated", action="store_true",
                    help="replay what is readable of a log whose recorder was killed")
    argv, ros_args = _runner.split_ros_args(sys.argv[1:] if argv is None else argv)
    args = ap.parse_args(argv)
    _runner.install_signal_handlers()
    rclpy.init(args=["replay"] + ros_args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = Replayer(args.mcap, args.rate, args.topics, not args.no_clock, args.start_s, args.allow_truncated)
        if args.wait_for and not node.wait_for_subscribers(args.wait_for, args.wait_timeout_s, args.min_subscribers):
            print(f"replay: no subscriber on {args.wait_for} after {args.wait_timeout_s} s; replaying anyway",
                  file=sys.stderr)
        n = node.run(stop=_runner.stop_requested.is_set)
        node.wait_for_acks(args.wait_timeout_s)
        print(f"replay: published {n} messages from {args.mcap}: " +
              ", ".join(f"{t} {c}" for t, c in node.sent.items()) +
              (f" ({node.retries} publishes waited for a slow reader)" if node.retries else ""))
        return 0
    except (McapFormatError, ValueError, OSError, RuntimeError) as e:
        print(f"replay: error: {e}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
