"""filter_node stays responsive while it runs the filtering process (issue 11).

The installed ``filter_node`` executable (its MultiThreadedExecutor and screen worker, as
``ros2 run`` starts it) on a real graph with this process as the logger bridge: a 1 kHz
BatteryState stream is taken in with zero loss while a screen runs, the status keeps its 1 Hz,
the RunFilter action reports progress and can be cancelled, a newer request supersedes a running
screen, and the last status on shutdown carries the complete counts.
"""
import threading
import time

import pytest

from conftest import require_rclpy, wait_until

require_rclpy()

from action_msgs.msg import GoalStatus  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import BatteryState  # noqa: E402

from racecar_sim_interfaces.action import RunFilter as RunFilterAction  # noqa: E402
from racecar_sim_interfaces.srv import RunFilter  # noqa: E402

pytestmark = pytest.mark.timeout(300)
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
STATUS = "/racecar/filter/status"
# a screen of several seconds (the default step takes a fraction of a second on a fast machine)
SLOW = ("-p", "screen_dt_s:=0.0001", "-p", "screen_chunk_rows:=4")


def _values(arr: DiagnosticArray) -> dict:
    vals = {kv.key: kv.value for kv in arr.status[0].values}
    out = {}
    for k, v in vals.items():
        try:
            out[k] = int(v)
        except ValueError:
            out[k] = v
    return out


class Bridge:
    """This process as the logger bridge: a 1 kHz BatteryState publisher (a thread, paced by the
    wall clock, log time = 1 ms per sample), the status listener and the request clients."""

    def __init__(self, ros_graph):
        self.g = ros_graph
        self.node = ros_graph.node("logger_bridge")
        self.pub = self.node.create_publisher(BatteryState, "/racecar/battery", DEEP)
        self.status: list[tuple[float, dict]] = []  # (monotonic arrival, values of status[0])
        self.node.create_subscription(DiagnosticArray, STATUS, self._on_status, DEEP)
        self.action = ActionClient(self.node, RunFilterAction, "/racecar/run_filter")
        self.service = self.node.create_client(RunFilter, "/racecar/run_filter")
        self.sent = 0
        self.sent_at: list[tuple[float, int]] = [(time.monotonic(), 0)]  # (monotonic, published by then)
        self._stop = threading.Event()
        self._thread = None

    def _on_status(self, msg):
        self.status.append((time.monotonic(), _values(msg)))

    def wait_ready(self):
        assert self.g.spin_until(lambda: self.status and self.pub.get_subscription_count() > 0
                                 and self.action.server_is_ready() and self.service.service_is_ready(), timeout=90), \
            "filter_node did not come up"

    def start_stream(self):
        def run():
            m = BatteryState()
            t0 = time.monotonic()
            while not self._stop.is_set():
                k = self.sent
                wait = t0 + k * 1e-3 - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
                m.voltage = 46.0 + 0.001 * (k % 7)
                self.pub.publish(m)
                self.sent = k + 1
                if k % 20 == 0:
                    self.sent_at.append((time.monotonic(), self.sent))

        self._thread = threading.Thread(target=run, daemon=True)
        self._thread.start()

    def stop_stream(self) -> int:
        self._stop.set()
        self._thread.join()
        return self.sent

    def published_by(self, t: float) -> int:
        return max((n for ts, n in self.sent_at if ts <= t), default=0)

    def last(self, key, default=0):
        return self.status[-1][1].get(key, default) if self.status else default

    def send_goal(self, request: RunFilterAction.Goal, feedback: list):
        fut = self.action.send_goal_async(request, feedback_callback=lambda f: feedback.append(
            (time.monotonic(), f.feedback)))
        assert self.g.spin_until(fut.done, timeout=30)
        handle = fut.result()
        assert handle.accepted
        return handle, time.monotonic()


@pytest.fixture
def bridge(ros_graph, node_process):
    proc = node_process("filter_node", "--ros-args", "-p", "auto_rerun:=false", "-p", "report_on_start:=false", *SLOW)
    b = Bridge(ros_graph)
    b.wait_ready()
    b.proc = proc
    yield b
    if b._thread is not None and not b._stop.is_set():
        b.stop_stream()


def test_a_1khz_stream_is_taken_in_with_zero_loss_and_the_status_keeps_1hz_during_a_screen(ros_graph, bridge):
    b = bridge
    b.start_stream()
    assert ros_graph.spin_until(lambda: b.last("battery.accepted") >= 500, timeout=60)
    feedback = []
    handle, t_start = b.send_goal(RunFilterAction.Goal(), feedback)
    res_fut = handle.get_result_async()
    assert ros_graph.spin_until(res_fut.done, timeout=240), "the screen did not finish"
    t_end = time.monotonic()
    res = res_fut.result()
    assert res.status == GoalStatus.STATUS_SUCCEEDED and res.result.success, res.result.message
    assert res.result.report.voltage_source == "table1" and len(res.result.report.inputs) == 29
    # the screen really ran a while: otherwise this test would show nothing
    window = t_end - t_start
    assert window > 2.0, f"the screen took only {window:.2f} s"
    # progress: runs done of the 59, after every batch
    runs = [f.runs_done for _, f in feedback]
    assert feedback and all(f.runs_total == 59 for _, f in feedback) and runs == sorted(runs) and len(set(runs)) >= 3
    # the 1 Hz status went on during the screen (at least ~1 per 1.5 s of wall time) ...
    during = [(t, v) for t, v in b.status if t_start <= t <= t_end]
    assert len(during) >= int(window / 1.5), f"{len(during)} status messages in {window:.1f} s of screen"
    assert any(v.get("screen_running") == "request" for _, v in during)
    # ... and so did the ingestion: the accepted count grew across the screen (it stood still while
    # the screen ran in the executor); a bound against what was published meanwhile, not a rate: the
    # machine is shared
    grew = during[-1][1]["battery.accepted"] - during[0][1]["battery.accepted"]
    published = b.published_by(during[-1][0]) - b.published_by(during[0][0])
    assert published > 500 and grew >= 0.1 * published, \
        f"{grew} samples taken in during the screen, {published} published meanwhile"
    # zero loss: every sample published is accepted; nothing rejected, nothing missing
    after = b.sent
    assert wait_until(lambda: b.sent >= after + 200, timeout=60)  # a little more stream after the screen
    sent = b.stop_stream()
    assert ros_graph.spin_until(lambda: b.last("battery.accepted") >= sent, timeout=60)
    last = b.status[-1][1]
    assert last["battery.accepted"] == sent and last["rejected"] == 0 and last["battery.missing"] == 0
    # on shutdown the last status carries the complete counts (the main job reads it)
    assert b.proc.stop() == 0
    assert ros_graph.spin_until(lambda: b.last("final") == "True", timeout=10)
    assert b.last("battery.accepted") == sent and b.last("accepted") == sent


def test_a_newer_request_supersedes_a_running_screen_and_a_goal_can_be_cancelled(ros_graph, bridge):
    b = bridge
    feedback = []
    handle, _ = b.send_goal(RunFilterAction.Goal(), feedback)
    res_a = handle.get_result_async()
    assert ros_graph.spin_until(lambda: len(feedback) >= 2, timeout=120)  # it runs
    # a newer request (the service) supersedes it: the goal ends without a report, the newer one answers
    fut = b.service.call_async(RunFilter.Request(threshold_pct=0.5))
    assert ros_graph.spin_until(res_a.done, timeout=120)
    a = res_a.result()
    assert a.status == GoalStatus.STATUS_ABORTED and not a.result.success and "superseded" in a.result.message
    assert a.result.report.inputs == []
    assert ros_graph.spin_until(fut.done, timeout=240)
    assert fut.result().success, fut.result().message
    # a goal cancelled while it runs stops at its next batch
    feedback.clear()
    handle, _ = b.send_goal(RunFilterAction.Goal(), feedback)
    res_c = handle.get_result_async()
    assert ros_graph.spin_until(lambda: len(feedback) >= 2, timeout=120)
    t_cancel = time.monotonic()
    cancel = handle.cancel_goal_async()
    assert ros_graph.spin_until(cancel.done, timeout=30) and cancel.result().goals_canceling
    assert ros_graph.spin_until(res_c.done, timeout=120)
    c = res_c.result()
    assert c.status == GoalStatus.STATUS_CANCELED and not c.result.success, c.result.message
    done_at_cancel = max(f.runs_done for _, f in feedback)
    assert done_at_cancel < 59, "the screen finished before the cancel: nothing was cancelled"
    assert time.monotonic() - t_cancel < 60
    assert ros_graph.spin_until(lambda: b.last("screens_cancelled") >= 1 and b.last("screens_superseded") >= 1,
                                timeout=10)
    # the node stays up and answers
    bad = b.service.call_async(RunFilter.Request(output="torque"))
    assert ros_graph.spin_until(bad.done, timeout=60)
    assert not bad.result().success and "torque" in bad.result().message
    assert b.proc.proc.poll() is None
