"""Handoffs that must not lose data (issue 22, docs/handoffs.md), with each race provoked on purpose:
estimates sent before a collector was matched (optimizer_node and sim_node refuse and say what is
missing), a logger bridge started before its reader, a replay whose estimate readers are on the
graph but not matched by their sender, a recorder that never got the publisher's final count, and
a main job whose process is stopped for 2.5 s while the log is replayed."""
import os
import re
import signal
import subprocess

import pytest

from conftest import REPO_ROOT, installed_executable, require_rclpy

require_rclpy()

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import BatteryState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from racecar_sim_interfaces.msg import VoltageEstimate  # noqa: E402
from racecar_sim_interfaces.srv import OptimizeGearRatio  # noqa: E402
from racecar_sim_ros.logs import topics  # noqa: E402
from racecar_sim_ros.logs.mcap_io import McapRecorder  # noqa: E402
from racecar_sim_ros.logs.stamps import ns_to_stamp  # noqa: E402
from racecar_sim_ros.app.handoffs import HandoffWatch  # noqa: E402
from racecar_sim_ros.nodes.infra.delivery import DeliveryReport, reported_key  # noqa: E402
from racecar_sim_ros.nodes.infra.handoff import SequenceLedger  # noqa: E402
from racecar_sim_ros.nodes.infra.qos import qos_for  # noqa: E402
from racecar_sim_ros.nodes.optimizer_node import OptimizerNode  # noqa: E402
from racecar_sim_ros.nodes.recorder import Accounting, metadata  # noqa: E402
from racecar_sim_ros.nodes.sim_node import SimNode  # noqa: E402

pytestmark = pytest.mark.timeout(600)
ESTIMATES = topics.full(topics.VOLTAGE_ESTIMATE.name)
BATTERY = topics.full(topics.BATTERY.name)
T0_NS = 1_750_000_000 * 10**9


def test_the_ledger_names_a_missed_start_holes_and_a_tail():
    led = SequenceLedger()
    assert led.missing("x") is None
    for seq in (3, 4, 6, 7):
        led.take(seq)
    led.sent(9)
    text = led.missing("/racecar/voltage_estimate")
    assert text == ("/racecar/voltage_estimate: received 4 of 9 published; missing the first 2 (sent before this "
                    "node was matched), 1 in holes between 3 and 7, 2 after number 7 (numbers 8..9)"), text
    led.take(1)  # a number going back: a new writer (restarted publisher), counted from there
    assert led.as_dict()["received"] == 1 and led.missing("x") is None
    led.take(2)
    led.sent(2)
    assert led.missing("x") is None and led.holes == 0
    led.take(5, new_series=True)  # a new log from the same writer: the series starts here, 3..4 do not count
    led.take(6)
    led.sent(6)
    assert led.missing("x") is None and not led.on_the_way
    led.sent(8)
    assert led.on_the_way and led.missing("x") == "x: received 2 of 4 published; missing 2 after number 6 (numbers 7..8)"


def test_a_sender_count_before_any_message_is_named_not_a_crash():
    # the delivery report can come before the first estimate (sim_node died of this on CI)
    led = SequenceLedger()
    led.sent(0)
    assert led.missing("x") is None and not led.on_the_way
    led.sent(5)
    assert led.on_the_way and led.missing("x") == "x: received 0 of 5 published; missing 5 after number 0 (numbers 1..5)"


def _estimate(k: int) -> VoltageEstimate:
    m = VoltageEstimate(voltage=48.0 - 1e-3 * k, uncertainty=0.05, source="battery", window=0.05)
    ns_to_stamp(T0_NS + k * 10_000_000, m.header.stamp)
    return m


def test_estimates_sent_before_a_collector_matched_are_named_and_refused(ros_graph):
    """A filter_node stand-in publishes 50 estimates before anyone reads them (gone: VOLATILE), then,
    once its writer has matched the readers (the sending side's count), 1000 more (10 s, long enough
    for the event) and its delivery report (1050). Before: optimizer_node answered from estimates
    51..1050 as if they were the series, and sim_node ran on them."""
    filt = ros_graph.node("filter_node", namespace="/racecar")
    pub = filt.create_publisher(VoltageEstimate, ESTIMATES, qos_for(topics.VOLTAGE_ESTIMATE))
    sent = [0]
    report = DeliveryReport(filt)
    report.track(pub.topic_name, pub, lambda: sent[0])
    for k in range(50):
        pub.publish(_estimate(k))
        sent[0] += 1
    opt = ros_graph.add(OptimizerNode(context=ros_graph.context))
    sim = ros_graph.add(SimNode(context=ros_graph.context, parameter_overrides=[
        Parameter("use_measured_voltage", value=True), Parameter("autostart", value=False)]))
    pit = ros_graph.node("pit_laptop")
    client = pit.create_client(OptimizeGearRatio, "/racecar/optimize_gear_ratio")
    start = pit.create_client(Trigger, "/racecar/sim_node/start")
    assert ros_graph.spin_until(lambda: pub.get_subscription_count() >= 2, timeout=120)
    for k in range(50, 1050):
        pub.publish(_estimate(k))
        sent[0] += 1
    report.publish()
    whole = lambda n: n.voltage.ledger.received == 1000 and n.voltage.ledger.sender_published == 1050  # noqa: E731
    assert ros_graph.spin_until(lambda: whole(opt) and whole(sim), timeout=120), (
        opt.voltage.ledger.as_dict(), sim.voltage.ledger.as_dict())
    res = ros_graph.call(client, OptimizeGearRatio.Request(task="time_to_speed", target=40 / 3.6, lower=3.0,
                                                           upper=5.0, use_measured_voltage=True), timeout=180)
    assert not res.success, res.message
    assert "received 1000 of 1050 published; missing the first 50 (sent before this node was matched)" in res.message
    run = ros_graph.call(start, Trigger.Request(), timeout=120)
    assert not run.success and "series with holes" in run.message and "missing the first 50" in run.message, \
        run.message
    opt.close()


def test_every_estimate_collector_reports_the_writers_it_matched_to_the_sending_side(ros_graph):
    """sim_node, optimizer_node and the main job's collector say on /diagnostics how many writers
    their estimate subscription matched (``<topic>.writers``), as filter_node and the recorder do
    for their inputs: a filter_node stand-in sees each of them count its writer, then a second
    one. Before: only the sender's own matched count said so."""
    filt = ros_graph.node("filter_node", namespace="/racecar")
    seen: dict[str, int] = {}  # delivery report name -> the writers it reported

    def on_diagnostics(arr) -> None:
        seen.update({name: n for (name, _), n in reported_key(arr, ESTIMATES, "writers").items()})
    filt.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, on_diagnostics, qos_for(topics.DIAGNOSTICS))
    opt = ros_graph.add(OptimizerNode(context=ros_graph.context))
    ros_graph.add(SimNode(context=ros_graph.context, parameter_overrides=[Parameter("autostart", value=False)]))
    HandoffWatch(ros_graph.node("main_job"))
    names = [f"racecar_sim: {n} delivery" for n in ("/racecar/optimizer_node", "/racecar/sim_node", "/main_job")]
    assert ros_graph.spin_until(lambda: all(seen.get(n) == 0 for n in names), timeout=120), seen
    filt.create_publisher(VoltageEstimate, ESTIMATES, qos_for(topics.VOLTAGE_ESTIMATE))
    assert ros_graph.spin_until(lambda: all(seen.get(n) == 1 for n in names), timeout=120), seen
    ros_graph.node("filter_node_b", namespace="/racecar").create_publisher(
        VoltageEstimate, ESTIMATES, qos_for(topics.VOLTAGE_ESTIMATE))
    assert ros_graph.spin_until(lambda: all(seen.get(n) == 2 for n in names), timeout=120), seen
    opt.close()


def _status_received(arr, out: dict) -> None:
    for st in arr.status:
        if st.name == "racecar_sim: filter_node voltage stream":
            out.update({kv.key: kv.value for kv in st.values})


def test_a_bridge_started_before_its_reader_delivers_every_row(tmp_path, node_process, ros_graph):
    """logger_bridge autostarts on a 5000-row file before filter_node exists. Before: it published
    every row at once into the void (filter_node, started later, got none of them)."""
    n = 5000
    csv = tmp_path / "log.csv"
    csv.write_text("time [s],voltage [V]\n" + "".join(f"{k * 0.001:.3f},{48.0 - k * 1e-4:.4f}\n" for k in range(n)))
    bridge = node_process("logger_bridge", "--ros-args", "-r", "__ns:=/racecar", "-p", "source:=file",
                          "-p", f"file.path:={csv}", "-p", "file.start_time:=2025-06-14T10:00:00",
                          "-p", "autostart:=true")
    assert bridge.wait_for_output("active: reading", timeout=120), bridge.output()
    status: dict = {}
    probe = ros_graph.node("probe")
    probe.create_subscription(DiagnosticArray, topics.full(topics.FILTER_STATUS.name),
                              lambda a: _status_received(a, status), qos_for(topics.FILTER_STATUS))
    filt = node_process("filter_node", "--ros-args", "-p", "auto_rerun:=false", "-p", "report_on_start:=false")
    assert ros_graph.spin_until(lambda: status.get("received.battery") == str(n), timeout=240), \
        (status.get("received.battery"), bridge.output()[-2000:])
    assert status["battery.accepted"] == str(n) and status["battery.missing"] == "0", status
    assert "waiting for 1 matched reader(s)" in bridge.output()
    codes = (filt.stop(), bridge.stop())  # both stopped, whatever the first says
    assert codes == (0, 0), (codes, filt.output()[-2000:], bridge.output()[-2000:])


def _small_log(path, n=200):
    with McapRecorder(path) as w:
        w.add_topic(BATTERY, "sensor_msgs/msg/BatteryState")
        for k in range(n):
            m = BatteryState(voltage=48.0)
            ns_to_stamp(T0_NS + k * 10**6, m.header.stamp)
            w.write(BATTERY, serialize_message(m), log_time_ns=T0_NS + k * 10**6)


def test_replay_waits_for_readers_matched_by_the_sender_not_the_graph(tmp_path, ros_graph, ros_env):
    """A reader of the estimates is on the graph, but no sender says it matched it: the replay does
    not take the graph's word (before: it started at once). Once the sender reports the reader
    matched (its delivery report), the replay starts without a complaint."""
    log = tmp_path / "log.mcap"
    _small_log(log)
    reader = ros_graph.node("reader")
    got = []
    reader.create_subscription(VoltageEstimate, ESTIMATES, got.append, qos_for(topics.VOLTAGE_ESTIMATE))
    cmd = [str(installed_executable("replay")), str(log), "--rate", "0", "--wait-for-readers", f"{ESTIMATES}=1"]
    graph_only = subprocess.run(cmd + ["--wait-timeout-s", "3"], env=ros_env, capture_output=True, text=True, timeout=180)
    assert graph_only.returncode == 0, graph_only.stderr
    assert "fewer readers than" in graph_only.stderr, graph_only.stderr
    sender = ros_graph.node("filter_node", namespace="/racecar")
    pub = sender.create_publisher(VoltageEstimate, ESTIMATES, qos_for(topics.VOLTAGE_ESTIMATE))
    report = DeliveryReport(sender)
    report.track(pub.topic_name, pub)
    assert ros_graph.spin_until(lambda: pub.get_subscription_count() >= 1, timeout=120)
    sender.create_timer(0.2, report.publish)
    proc = subprocess.Popen(cmd + ["--wait-timeout-s", "120"], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert ros_graph.spin_until(lambda: proc.poll() is not None, timeout=240)
    err = proc.stderr.read()
    assert proc.returncode == 0 and "fewer" not in err, err


def test_the_recorder_says_complete_only_against_a_final_count(tmp_path):
    """The stale-count case of a recorder stopped for 20 s: it holds 1455 messages, the newest
    report it got said 1001 (the final one never came). Before: ``complete: true``."""
    with McapRecorder(tmp_path / "a.mcap") as mcap:
        mcap.add_topic(BATTERY, "sensor_msgs/msg/BatteryState")
        for k in range(1455):
            mcap.write(BATTERY, serialize_message(BatteryState(voltage=48.0)), log_time_ns=T0_NS + k)
        acc = Accounting(mcap)
        acc.on_diagnostics(_replay_report(published=1001, final=False))
        stale = metadata(acc.summary(lambda t: True))
        acc.on_diagnostics(_replay_report(published=1455, final=True))
        final = metadata(acc.summary(lambda t: True))
        acc.on_diagnostics(_replay_report(published=2956, final=True))
        short = metadata(acc.summary(lambda t: True))
    assert stale["complete"] == "unknown" and stale[f"{BATTERY}.complete"] == "unknown", stale
    assert stale["not_final"] == BATTERY
    assert final["complete"] == "true" and final[f"{BATTERY}.complete"] == "true", final
    assert short["complete"] == "false" and short["missed_total"] == str(2956 - 1455), short


def test_a_latched_topics_replaced_value_is_lost_in_transport_not_missed(tmp_path):
    # an action's status (TRANSIENT_LOCAL, depth 1) overwritten under load made a recording "incomplete"
    from collections import namedtuple

    lost = namedtuple("MessageLost", "total_count total_count_change")(1, 1)  # the event info's two fields
    status, series = "/racecar/optimize_gear_ratio/_action/status", BATTERY
    with McapRecorder(tmp_path / "a.mcap") as mcap:
        acc = Accounting(mcap)
        acc.add(status).latched = True
        acc.add(series)
        for t in (status, series):
            acc.on_lost(t, lost)
        s = acc.summary(lambda t: True)
    assert s[status]["missed"] == 0 and s[status]["lost_in_transport"] == 1 and s[status]["complete"] == "unknown"
    assert s[series]["missed"] == 1 and s[series]["complete"] == "false"  # a series' lost message is missed


def _replay_report(published: int, final: bool) -> DiagnosticArray:
    """A replay's delivery report as it arrives on /diagnostics (the real message type)."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    st = DiagnosticStatus(name="racecar_sim: /replay delivery", hardware_id="pid 1")
    st.values = [KeyValue(key=f"{BATTERY}.published", value=str(published)),
                 KeyValue(key="final", value=str(final))]
    return DiagnosticArray(status=[st])


class _Job:
    """What app.handoffs.confirm needs of the main job: its executor, its logs, its process check."""

    def __init__(self, ros_graph, logs):
        self.executor, self.logs = ros_graph.executor, logs

    def check(self) -> None:
        pass


def test_a_handoff_that_stops_short_is_one_line_with_received_and_expected(ros_graph, tmp_path):
    """A filter_node stand-in says it took in the whole log and published 5 estimates, but only 3
    reach the job: the main job's confirmation names the handoff, received and expected, and where
    the logs are (before: "the voltage estimates not settled within 60 s")."""
    from racecar_sim_ros.app.handoffs import HandoffError, HandoffWatch, confirm
    from racecar_sim_ros.nodes.infra.conversions import diagnostic_array

    job_node = ros_graph.node("main_job")
    watch = HandoffWatch(job_node)
    filt = ros_graph.node("filter_node", namespace="/racecar")
    est = filt.create_publisher(VoltageEstimate, ESTIMATES, qos_for(topics.VOLTAGE_ESTIMATE))
    status = filt.create_publisher(DiagnosticArray, topics.full(topics.FILTER_STATUS.name),
                                   qos_for(topics.FILTER_STATUS))
    assert ros_graph.spin_until(lambda: est.get_subscription_count() >= 1 and status.get_subscription_count() >= 1)
    for k in range(3):
        est.publish(_estimate(k))
    status.publish(diagnostic_array({"received.battery": 10, "estimates_published": 5},
                                    name="racecar_sim: filter_node voltage stream", hardware_id="battery", ok=True,
                                    message=""))
    with pytest.raises(HandoffError) as e:
        confirm(_Job(ros_graph, tmp_path), watch, {BATTERY: 10}, ("main_job",), timeout_s=3.0)
    assert str(e.value) == (f"main job: handoff filter_node -> main_job {ESTIMATES}: received 3 of the 5 estimates "
                            f"sent (numbers 1..3, 0 in holes) within 3 s (logs in {tmp_path})")
    assert "\n" not in str(e.value)


def test_a_main_job_stopped_for_2_5_s_while_replaying_completes(tmp_path, ros_env):
    """SIGSTOP of the main job's process for 2.5 s when ``[2/8`` is printed, then SIGCONT. Before:
    it failed every time ("the voltage estimates not settled within 60 s")."""
    out = tmp_path / "job"
    cli = installed_executable("racecar_sim")
    p = subprocess.Popen([str(cli), "main-job", "--out", str(out)], env=ros_env, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, cwd=REPO_ROOT)
    lines = []
    for line in p.stdout:
        lines.append(line)
        if line.startswith("[2/8"):
            os.kill(p.pid, signal.SIGSTOP)
            try:
                p.wait(timeout=2.5)  # the stop itself is the test (the process cannot exit while stopped)
            except subprocess.TimeoutExpired:
                pass
            os.kill(p.pid, signal.SIGCONT)
    assert p.wait() == 0, "".join(lines[-20:])
    report = (out / "report.md").read_text()
    handoffs = next(x for x in report.splitlines() if x.startswith("Handoffs"))
    pairs = re.findall(r"(\d+)/(\d+)", handoffs)
    assert len(pairs) == 6 and all(a == b for a, b in pairs), handoffs


def test_filter_node_reports_the_writers_its_inputs_matched(ros_graph, tmp_path):
    # replay --confirmed-by waits for this: the reader's word that it matched the writer
    from racecar_sim_ros.nodes.filter_node import FilterNode
    from racecar_sim_ros.nodes.infra.delivery import reported_key

    ros_graph.add(FilterNode(context=ros_graph.context, parameter_overrides=[
        Parameter("auto_rerun", value=False), Parameter("record_path", value=str(tmp_path / "f.mcap"))]))
    probe = ros_graph.node("writers_probe")
    seen = {}
    probe.create_subscription(DiagnosticArray, "/diagnostics",
                              lambda arr: seen.update(reported_key(arr, BATTERY, "writers")), qos_for(topics.DIAGNOSTICS))
    assert ros_graph.spin_until(lambda: seen and max(seen.values()) == 0, timeout=60), seen  # no writer yet
    probe.create_publisher(BatteryState, BATTERY, qos_for(topics.BATTERY))
    assert ros_graph.spin_until(lambda: seen and max(seen.values()) == 1, timeout=60), seen


def test_a_bad_confirmed_by_is_one_line(tmp_path, ros_env):
    r = subprocess.run([installed_executable("replay"), str(tmp_path / "x.mcap"), "--confirmed-by", "battery=0"],
                       env=ros_env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.strip() == \
        "replay: error: --confirmed-by 'battery=0': allowed /TOPIC=N with N >= 1", r.stderr


def test_replay_confirmed_by_waits_for_its_writer_to_match_the_confirming_reader(tmp_path, ros_graph, ros_env):
    """--confirmed-by: a node's word that its reader matched the writer is not enough while the
    replay's graph shows no reader of that node (CI: the writer had matched the recorder and the
    Foxglove bridge, filter_node had confirmed, and its first 0.77 s of samples never reached it).
    Here node ``confirmer`` reports ``<battery>.writers = 1`` for a reader of another node: the
    replay waits (and says so); once ``confirmer``'s own reader is on the graph and matched, the
    replay starts and that reader gets every message. A reader the writer can never match (it
    asks for a deadline) is on the graph all along and is not waited for."""
    from rclpy.duration import Duration

    log = tmp_path / "log.mcap"
    _small_log(log)
    never = qos_for(topics.BATTERY)
    never.deadline = Duration(seconds=0.1)
    ros_graph.node("deadline_reader").create_subscription(BatteryState, BATTERY, lambda m: None, never)
    elsewhere = ros_graph.node("elsewhere").create_subscription(BatteryState, BATTERY, lambda m: None,
                                                                qos_for(topics.BATTERY))
    confirmer = ros_graph.node("confirmer")
    report = DeliveryReport(confirmer)
    report.listen(BATTERY, elsewhere)  # says "matched" for a reader that is not its own
    confirmer.create_timer(0.1, report.publish)
    cmd = [str(installed_executable("replay")), str(log), "--rate", "0", "--no-clock", "--confirmed-by", f"{BATTERY}=1"]
    early = subprocess.Popen(cmd + ["--wait-timeout-s", "3"], env=ros_env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    assert ros_graph.spin_until(lambda: early.poll() is not None, timeout=240)  # the reports go out meanwhile
    err = early.stderr.read()
    assert early.returncode == 0 and "fewer confirmed than" in err, err
    assert f"{BATTERY}: writer matched 1 reader(s); the graph shows 1 (/elsewhere); confirmed by /confirmer" in err, err
    got = []
    own = confirmer.create_subscription(BatteryState, BATTERY, got.append, qos_for(topics.BATTERY))
    report.listen(BATTERY, own)
    proc = subprocess.Popen(cmd + ["--wait-timeout-s", "120"], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert ros_graph.spin_until(lambda: proc.poll() is not None and len(got) == 200, timeout=240), len(got)
    err = proc.stderr.read()
    assert proc.returncode == 0 and "fewer" not in err, err
    assert "writer matched 2 reader(s); the graph shows 2 (/confirmer, /elsewhere); confirmed by /confirmer" in err, err
