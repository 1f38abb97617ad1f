"""filter_node faults (issues 11 and 16), each on a real graph: what went wrong, now right.

* a best-effort publisher on battery was silently not received (status OK, "0 rejected or lost"):
  now an ERROR on /diagnostics naming the topic, the policy and the fix in reliable mode, and the
  samples are taken in with ``input_reliability:=best_effort``;
* the counts a consumer took from the last VoltageEstimate missed the samples after it: the final
  status (published on shutdown) has them all;
* a bad request during a screen, a shutdown during a screen: answered, the screen goes on / stops;
* a bad ``input_reliability`` at start-up: one line naming the parameter, no traceback.
"""
import pytest

from conftest import require_rclpy

require_rclpy()

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import BatteryState  # noqa: E402

from racecar_sim_interfaces.msg import VoltageEstimate  # noqa: E402
from racecar_sim_interfaces.srv import RunFilter  # noqa: E402
from racecar_sim_ros.nodes.filter_node import QOS_STATUS, STREAM_STATUS, FilterNode  # noqa: E402

pytestmark = pytest.mark.timeout(240)
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
QUIET = [Parameter("auto_rerun", value=False), Parameter("report_on_start", value=False)]


def _battery(k: int, v: float = 46.0) -> BatteryState:
    m = BatteryState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)  # 1 kHz log time
    m.voltage = v
    return m


def _status(arr: DiagnosticArray, name: str) -> DiagnosticStatus | None:
    return next((s for s in arr.status if s.name == name), None)


def _last(diag: list, name: str) -> DiagnosticStatus | None:
    """The newest status ``name`` among the arrays received (not every array on /diagnostics has it)."""
    return next((s for arr in reversed(diag) if (s := _status(arr, name)) is not None), None)


def _level(s: DiagnosticStatus) -> bytes:
    return s.level  # a byte, as DiagnosticStatus.OK / WARN / ERROR


def test_a_best_effort_publisher_is_an_error_on_diagnostics_in_reliable_mode(ros_graph):
    node = ros_graph.add(FilterNode(context=ros_graph.context, parameter_overrides=QUIET))
    bridge = ros_graph.node("sensor_bridge")
    diag = []
    bridge.create_subscription(DiagnosticArray, "/diagnostics", diag.append, DEEP)
    pub = bridge.create_publisher(BatteryState, "/racecar/battery", qos_profile_sensor_data)  # best effort
    for k in range(50):
        pub.publish(_battery(k))

    def error():
        for arr in diag:
            s = _status(arr, QOS_STATUS)
            if s is not None and _level(s) == DiagnosticStatus.ERROR:
                return s
        return None

    assert ros_graph.spin_until(lambda: error() is not None, timeout=30), \
        [(_status(a, QOS_STATUS) or DiagnosticStatus()).message for a in diag[-2:]]
    s = error()
    assert "/racecar/battery" in s.message and "RELIABILITY" in s.message
    assert "input_reliability:=best_effort" in s.message and "sensor_bridge" in s.message
    assert node.accepted == 0  # nothing was received: that is what the ERROR says
    # the stream status beside it is not what tells (no sample, nothing rejected): the QoS one does
    assert _level(_last(diag, STREAM_STATUS)) == DiagnosticStatus.OK
    # once the publisher is gone the ERROR clears (hold_s after the last event)
    bridge.destroy_publisher(pub)
    n = len(diag)

    def cleared():
        return _level(_last(diag[n:], QOS_STATUS) or DiagnosticStatus(level=DiagnosticStatus.ERROR)) == DiagnosticStatus.OK

    assert ros_graph.spin_until(cleared, timeout=40)
    assert any(kv.key == "/racecar/battery.incompatible_publishers_seen" for kv in _last(diag, QOS_STATUS).values)


def test_best_effort_samples_are_taken_in_with_input_reliability_best_effort(ros_graph):
    node = ros_graph.add(FilterNode(context=ros_graph.context, parameter_overrides=[
        *QUIET, Parameter("input_reliability", value="best_effort")]))
    bridge = ros_graph.node("sensor_bridge")
    diag = []
    bridge.create_subscription(DiagnosticArray, "/diagnostics", diag.append, DEEP)
    pub = bridge.create_publisher(BatteryState, "/racecar/battery", qos_profile_sensor_data)
    assert ros_graph.spin_until(lambda: pub.get_subscription_count() > 0, timeout=20)
    n = 300
    for k in range(n):  # at the pace the node takes them (best effort does not retransmit)
        pub.publish(_battery(k))
        assert ros_graph.spin_until(lambda: node.accepted >= k + 1, timeout=10), f"sample {k} not received"
    assert node.accepted == n and node.rejected == 0 and node.missing == 0
    m = len(diag)
    assert ros_graph.spin_until(lambda: len(diag) > m, timeout=10)
    q = _status(diag[-1], QOS_STATUS)
    assert _level(q) == DiagnosticStatus.OK and "best_effort" in q.message
    # a reliable publisher matches a best-effort subscription too
    rel = bridge.create_publisher(BatteryState, "/racecar/battery", DEEP)
    assert ros_graph.spin_until(lambda: rel.get_subscription_count() > 0, timeout=20)
    rel.publish(_battery(n))
    assert ros_graph.spin_until(lambda: node.accepted == n + 1, timeout=10)


def test_the_final_status_has_the_samples_the_last_estimate_missed(ros_graph):
    """The main job took its counts from the last VoltageEstimate: the samples after its stamp
    were not in them. The status published on shutdown is complete."""
    node = ros_graph.add(FilterNode(context=ros_graph.context, parameter_overrides=QUIET))
    bridge = ros_graph.node("logger_bridge")
    est, status = [], []
    bridge.create_subscription(VoltageEstimate, "/racecar/voltage_estimate", est.append, DEEP)
    bridge.create_subscription(DiagnosticArray, "/racecar/filter/status", status.append, DEEP)
    pub = bridge.create_publisher(BatteryState, "/racecar/battery", DEEP)
    assert ros_graph.spin_until(lambda: pub.get_subscription_count() > 0, timeout=20)
    n = 1007  # estimates every 10 ms of log time: the last one at 1000 ms, 7 samples after it
    for k in range(n):
        pub.publish(_battery(k))
        if k % 200 == 199:
            assert ros_graph.spin_until(lambda: node.accepted >= k + 1, timeout=20)
    assert ros_graph.spin_until(lambda: node.accepted == n, timeout=20)
    assert ros_graph.spin_until(lambda: est and est[-1].header.stamp.sec == 1, timeout=10)
    assert est[-1].samples_accepted < n  # the fault: counts from the last estimate miss the tail
    node.close()  # what a SIGINT does in main: publishes the final status
    assert ros_graph.spin_until(lambda: status and _values(status[-1]).get("final") == "True", timeout=10)
    v = _values(status[-1])
    assert int(v["battery.accepted"]) == n and int(v["accepted"]) == n and int(v["battery.missing"]) == 0
    for key in ("rejected_nan", "rejected_range", "rejected_order", "rejected_duplicate", "missing"):
        assert f"battery.{key}" in v


def _values(arr: DiagnosticArray) -> dict:
    return {kv.key: kv.value for kv in _status(arr, STREAM_STATUS).values}


def _slow_node(ros_graph):
    return ros_graph.add(FilterNode(context=ros_graph.context, parameter_overrides=[
        *QUIET, Parameter("screen_dt_s", value=1e-4), Parameter("screen_chunk_rows", value=4)]))


def test_a_bad_request_during_a_screen_is_answered_at_once_and_supersedes_nothing(ros_graph):
    node = _slow_node(ros_graph)
    client = ros_graph.node("pit").create_client(RunFilter, "/racecar/run_filter")
    assert ros_graph.spin_until(client.service_is_ready, timeout=20)
    running = client.call_async(RunFilter.Request())
    assert ros_graph.spin_until(lambda: node.status()["screen_runs_done"] > 0, timeout=120)
    for bad, field in ((RunFilter.Request(output="torque"), "torque"), (RunFilter.Request(delta=1.5), "1.5"),
                       (RunFilter.Request(budget_total=3.0), "budget"),
                       (RunFilter.Request(use_measured_voltage=True), "no measured voltage")):
        fut = client.call_async(bad)
        assert ros_graph.spin_until(fut.done, timeout=20)
        assert not fut.result().success and field in fut.result().message
        assert not running.done()  # the screen goes on
    assert ros_graph.spin_until(running.done, timeout=180)
    assert running.result().success, running.result().message
    assert node.status()["screens_superseded"] == 0 and node.reports == 1


def test_shutdown_stops_a_running_screen_and_answers_its_request(ros_graph):
    """Shutdown cancels the running screen (after its running batch): the waiting request is
    answered, no report is published, a later request is refused with the reason."""
    node = _slow_node(ros_graph)
    client = ros_graph.node("pit").create_client(RunFilter, "/racecar/run_filter")
    assert ros_graph.spin_until(client.service_is_ready, timeout=20)
    fut = client.call_async(RunFilter.Request())
    assert ros_graph.spin_until(lambda: node.status()["screen_runs_done"] > 0, timeout=120)
    assert node.worker.close(timeout_s=120)  # what close() does first on SIGINT / SIGTERM
    assert ros_graph.spin_until(fut.done, timeout=30)
    assert not fut.result().success and "shutting down" in fut.result().message
    st = node.status()
    assert node.reports == 0 and st["screens_cancelled"] == 1 and st["screen_running"] == ""
    res = ros_graph.call(client, RunFilter.Request(), timeout=30)
    assert not res.success and "shutting down" in res.message


def test_a_bad_input_reliability_stops_the_start_with_one_line(node_process):
    proc = node_process("filter_node", "--ros-args", "-p", "input_reliability:=sometimes")
    assert proc.proc.wait(timeout=60) != 0
    out = proc.output()
    assert "input_reliability" in out and "'sometimes'" in out and "reliable | best_effort" in out
    assert "Traceback" not in out
