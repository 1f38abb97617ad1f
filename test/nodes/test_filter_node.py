"""filter_node on a real rclpy graph: validation counts, estimates, the filtering process, reports."""
import math

import numpy as np
import pytest

from conftest import require_rclpy

require_rclpy()

from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import BatteryState  # noqa: E402

from racecar_sim_interfaces.msg import SensitivityReport, VoltageEstimate, VoltageSamples  # noqa: E402
from racecar_sim_interfaces.srv import RunFilter  # noqa: E402
from racecar_sim_ros.model import INPUTS  # noqa: E402
from racecar_sim_ros.logs.mcap_io import read_messages  # noqa: E402
from racecar_sim_ros.nodes.filter_node import FilterNode  # noqa: E402

pytestmark = pytest.mark.timeout(180)
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _battery(t_s, v):
    m = BatteryState()
    m.header.stamp.sec = int(t_s)
    m.header.stamp.nanosec = int(round((t_s - int(t_s)) * 1e9))
    m.voltage = float(v)
    return m


@pytest.fixture
def graph(ros_graph, tmp_path):
    node = ros_graph.add(FilterNode(context=ros_graph.context, parameter_overrides=[
        Parameter("auto_rerun", value=False), Parameter("record_path", value=str(tmp_path / "filter.mcap"))]))
    bridge = ros_graph.node("logger_bridge")
    got = {"est": [], "report": []}
    subs = [bridge.create_subscription(VoltageEstimate, "/racecar/voltage_estimate", got["est"].append, DEEP),
            bridge.create_subscription(SensitivityReport, "/racecar/sensitivity_report", got["report"].append,
                                       LATCHED)]
    pub_b = bridge.create_publisher(BatteryState, "/racecar/battery", DEEP)
    pub_s = bridge.create_publisher(VoltageSamples, "/racecar/battery_samples", DEEP)
    assert ros_graph.spin_until(lambda: pub_b.get_subscription_count() and pub_s.get_subscription_count()
                                and all(s.get_publisher_count() for s in subs), timeout=60)  # all matched
    return node, bridge, pub_b, pub_s, got, tmp_path


def test_bad_samples_are_counted_and_good_ones_filtered(ros_graph, graph):
    node, bridge, pub_b, pub_s, got, tmp = graph
    # the latched Table 1 report from start-up reaches a late subscriber
    assert ros_graph.spin_until(lambda: len(got["report"]) >= 1, timeout=20)
    assert got["report"][0].voltage_source == "table1" and set(got["report"][0].inputs) == set(INPUTS)
    ts = np.arange(0, 6.0, 0.001)
    for k, t in enumerate(ts):
        v = 46.0
        if k == 100:
            v = float("nan")
        if k == 200:
            v = 480.0  # a spike out of range
        pub_b.publish(_battery(t, v))
        if k % 500 == 499:  # a logger bridge streams; it does not dump 6000 samples at once
            ros_graph.spin_until(lambda: node.accepted + node.rejected >= k - 100, timeout=10)
    pub_b.publish(_battery(0.5, 46.0))  # out of order
    pub_b.publish(_battery(ts[-1], 46.0))  # duplicate stamp
    batch = VoltageSamples(sequence=0, channel="ai0", sample_period=2e-5, unit="mV")
    batch.header.stamp.sec = 7
    batch.samples = [46000.0] * 5000
    pub_s.publish(batch)
    bad = VoltageSamples(sequence=2, channel="ai0", sample_period=2e-5, unit="kV", samples=[1.0])  # 1 lost, bad unit
    bad.header.stamp.sec = 8
    pub_s.publish(bad)
    n_expected = ts.size + 2 + 5000
    # (the bad batch is a callback of its own, after the good one's samples are counted)
    assert ros_graph.spin_until(lambda: node.accepted + node.rejected >= n_expected and node.batches_rejected >= 1,
                                timeout=30)
    c = node.streams["battery"].counters  # each source is its own stream
    assert (c.rejected_nan, c.rejected_range, c.rejected_order, c.rejected_duplicate) == (1, 1, 1, 1)
    assert c.accepted == ts.size - 2
    assert node.streams["samples:ai0"].counters.accepted == 5000 and node.streams["samples:ai0"].counters.rejected == 0
    assert node.batches_rejected == 1 and node.batches_lost == 1
    assert node.primary[0] == "battery"  # the longest series
    # an estimate every 10 ms of log time, each with the counters of its source at that moment
    assert ros_graph.spin_until(lambda: any(e.source == "battery" and e.samples_accepted >= c.accepted - 10
                                            for e in got["est"]), timeout=10)
    last = [e for e in got["est"] if e.source == "battery"][-1]
    assert node.status()["battery.rejected_order"] == 1 and node.status()["primary_source"] == "battery"
    assert last.voltage == pytest.approx(46.0, abs=1e-6) and last.samples_rejected_nan == 1
    assert 0 < last.uncertainty < 0.5
    # the filtering process with the measured voltage, on request
    client = bridge.create_client(RunFilter, "/racecar/run_filter")
    res = ros_graph.call(client, RunFilter.Request(use_measured_voltage=True), timeout=60)
    assert res.success, res.message
    r = res.report
    assert r.voltage_source == "measured" and r.voltage == pytest.approx(46.0, abs=0.01)
    assert r.voltage_uncertainty < 0.5  # the measurement's, not Table 1's 2.4 V
    ui = list(r.inputs).index("U")
    assert r.uncertainty[ui] == pytest.approx(r.voltage_uncertainty)
    assert len(r.a1_pct) == 29 and all(a >= 0 for a in r.a1_pct) and "U" in r.kept
    assert all(abs(a1 * a2 - 10000 * 0.05 * r.budget_per_input) < 1e-6 * max(1, a1 * a2)
               for a1, a2 in zip(r.a1_pct, r.a2_pct) if a1 > 0 and math.isfinite(a2))
    assert ros_graph.spin_until(lambda: got["report"][-1].voltage_source == "measured", timeout=10)
    # bad requests answer success=false and the node stays up
    res = ros_graph.call(client, RunFilter.Request(output="torque"), timeout=30)
    assert not res.success and "torque" in res.message
    res = ros_graph.call(client, RunFilter.Request(delta=1.5), timeout=30)
    assert not res.success and "1.5" in res.message
    node.close()
    recorded = {}
    for m in read_messages(tmp / "filter.mcap"):
        recorded[m.topic] = recorded.get(m.topic, 0) + 1
    assert recorded["/racecar/battery"] == ts.size + 2  # everything received is in the log
    assert recorded["/racecar/battery_samples"] == 2
    assert recorded["/racecar/voltage_estimate"] == len(got["est"])


def _stream(ros_graph, pub, node, stamps_s, v=46.0):
    """Publish one BatteryState per stamp as a logger bridge does (in bursts of 500), until the
    node has taken every one."""
    n0 = node.accepted + node.rejected
    for k, t in enumerate(stamps_s):
        pub.publish(_battery(t, v))
        if k % 500 == 499 or k == len(stamps_s) - 1:
            assert ros_graph.spin_until(lambda: node.accepted + node.rejected >= n0 + k + 1, timeout=30)


def test_automatic_rerun_waits_for_a_series_that_covers_the_run(ros_graph):
    """A live stream is short at first: the automatic rerun must not take the node down (the
    screen refuses a series shorter than the nominal run); it is retried and succeeds later."""
    node = ros_graph.add(FilterNode(context=ros_graph.context, parameter_overrides=[
        Parameter("auto_rerun", value=True), Parameter("report_on_start", value=False),
        Parameter("rerun_min_period_s", value=0.0), Parameter("min_series_s", value=0.5)]))
    pub = ros_graph.node("logger_bridge").create_publisher(BatteryState, "/racecar/battery", DEEP)
    assert ros_graph.spin_until(lambda: pub.get_subscription_count() > 0)
    _stream(ros_graph, pub, node, np.arange(0.0, 1.0, 0.001))  # 1 s of log time: past min_series_s, shorter than the run
    # the 1 Hz timer tries the rerun; a raised SensitivityError took the executor down before
    ros_graph.spin_until(lambda: node.status()["reruns_failed"] >= 2, timeout=10)
    assert node.reports == 0 and node.status()["reruns_failed"] >= 2
    assert node.context.ok()
    _stream(ros_graph, pub, node, np.arange(1.0, 8.0, 0.001))
    assert ros_graph.spin_until(lambda: node.reports >= 1, timeout=90)
    assert node.last_report.voltage_source == "measured"
    assert node.last_report.voltage == pytest.approx(46.0, abs=0.01)


def test_lost_batches_are_counted_and_a_restarted_bridge_is_not_a_loss(ros_graph):
    node = ros_graph.add(FilterNode(context=ros_graph.context, parameter_overrides=[
        Parameter("auto_rerun", value=False), Parameter("report_on_start", value=False)]))
    pub = ros_graph.node("logger_bridge").create_publisher(VoltageSamples, "/racecar/battery_samples", DEEP)
    assert ros_graph.spin_until(lambda: pub.get_subscription_count() > 0)
    t = 0
    for seq in (0, 1, 3, 0, 1, 3):  # one batch lost, the bridge restarts, one more lost
        m = VoltageSamples(sequence=seq, channel="ai0", sample_period=1e-4, unit="V", samples=[46.0] * 100)
        m.header.stamp.sec = t
        t += 1
        pub.publish(m)
    assert ros_graph.spin_until(lambda: node.accepted == 600, timeout=10)  # every batch taken
    assert node.batches_lost == 2 and node.status()["batches_lost"] == 2


def test_missing_samples_are_counted_per_source_and_reported(ros_graph):
    """Gaps against the nominal rate: a BatteryState stream's median spacing, a batch's
    sample_period (a lost batch is its samples missing, beside batches_lost)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    node = ros_graph.add(FilterNode(context=ros_graph.context, parameter_overrides=[
        Parameter("auto_rerun", value=False), Parameter("report_on_start", value=False)]))
    bridge = ros_graph.node("logger_bridge")
    status = []
    bridge.create_subscription(DiagnosticArray, "/racecar/filter/status", status.append, DEEP)
    pub_b = bridge.create_publisher(BatteryState, "/racecar/battery", DEEP)
    pub_s = bridge.create_publisher(VoltageSamples, "/racecar/battery_samples", DEEP)
    assert ros_graph.spin_until(lambda: pub_b.get_subscription_count() > 0 and pub_s.get_subscription_count() > 0)
    ts = np.arange(0, 2.0, 0.001)
    ts = np.delete(ts, [700, 701, 702, 1500, 1900, 1901, 1902, 1903])  # 8 missing in 3 gaps
    _stream(ros_graph, pub_b, node, ts)
    for seq in (0, 1, 3):  # batch 2 lost: 200 samples
        m = VoltageSamples(sequence=seq, channel="ai0", sample_period=1e-4, unit="V", samples=[46.0] * 200)
        m.header.stamp.sec, m.header.stamp.nanosec = 5, seq * 20_000_000
        pub_s.publish(m)
    assert ros_graph.spin_until(lambda: node.streams.get("samples:ai0") is not None
                                and node.streams["samples:ai0"].counters.accepted == 600, timeout=20)
    st = node.status()
    assert (st["battery.missing"], st["battery.gaps"]) == (8, 3) and st["battery.accepted"] == ts.size
    assert st["samples:ai0.missing"] == 200 and st["batches_lost"] == 1 and st["missing"] == 208
    assert st["battery.nominal_period_s"] == pytest.approx(1e-3) and st["rejected"] == 0
    # reported: the status says so (WARN), with the counts per source (statuses published before the
    # last batch was taken in may still arrive first on a busy machine)
    assert ros_graph.spin_until(lambda: status and "208 missing" in status[-1].status[0].message, timeout=10)
    s0 = status[-1].status[0]
    vals = {kv.key: kv.value for kv in s0.values}
    assert s0.level == DiagnosticStatus.WARN and "208 missing" in s0.message
    assert vals["battery.missing"] == "8" and vals["samples:ai0.missing"] == "200" and vals["final"] == "False"


def test_the_filter_defaults_are_the_measured_contract(ros_graph):
    """filter_node's range and filter constants are measured's (the CLI's): they cannot disagree."""
    from racecar_sim_ros import measured as M

    node = ros_graph.add(FilterNode(context=ros_graph.context, parameter_overrides=[
        Parameter("auto_rerun", value=False), Parameter("report_on_start", value=False)]))
    g = lambda n: node.get_parameter(n).value  # noqa: E731
    assert (g("voltage_min_v"), g("voltage_max_v")) == (M.U_MIN_V, M.U_MAX_V)
    assert (g("filter_time_constant_s"), g("estimate_period_s")) == (M.TAU_S, M.ESTIMATE_PERIOD_S)
    assert (g("logger_gain_error"), g("logger_offset_error_v")) == (M.GAIN_REL, M.OFFSET_V)
    flt, default = node.stream("battery"), M.VoltageFilter()
    assert (flt.u_min_v, flt.u_max_v, flt.tau_s, flt.estimate_period_s, flt.gain_rel, flt.offset_v) == \
        (default.u_min_v, default.u_max_v, default.tau_s, default.estimate_period_s, default.gain_rel, default.offset_v)
    assert g("input_reliability") == "reliable"


def test_a_long_stream_holds_a_bounded_series_and_counts_what_rolled_off(ros_graph):
    """A generated 1 kHz log far longer than max_estimates, as logger batches: the node holds at
    most max_estimates estimates per source at every moment, publishes every one, and says how
    many rolled off; the series it keeps is the newest estimates exactly (those of the same
    filter over the same batches with room for all)."""
    from racecar_sim_ros.measured import VoltageFilter
    from racecar_sim_ros.nodes.infra import conversions

    node = ros_graph.add(FilterNode(context=ros_graph.context, parameter_overrides=[
        Parameter("auto_rerun", value=False), Parameter("report_on_start", value=False),
        Parameter("max_estimates", value=200)]))
    bridge = ros_graph.node("logger_bridge")
    pub_s = bridge.create_publisher(VoltageSamples, "/racecar/battery_samples", DEEP)
    assert ros_graph.spin_until(lambda: pub_s.get_subscription_count() > 0)
    rng = np.random.default_rng(5)
    n_batches, per_batch = 60, 1000  # 60 s of log: 6000 estimates
    held, reference = [], VoltageFilter()
    for seq in range(n_batches):
        m = VoltageSamples(sequence=seq, channel="ai0", sample_period=1e-3, unit="V",
                           samples=(46.0 + 0.01 * rng.standard_normal(per_batch)).tolist())
        m.header.stamp.sec = seq
        pub_s.publish(m)
        reference.add(*conversions.samples_si(m), period_s=m.sample_period)
        assert ros_graph.spin_until(lambda: node.received["battery_samples"] >= seq + 1, timeout=30)
        held.append(node.status()["samples:ai0.estimates"])
    st = node.status()
    assert st["samples:ai0.accepted"] == n_batches * per_batch and max(held) == 200
    assert st["estimates_published"] == 6000 and st["samples:ai0.estimates_dropped"] == 6000 - 200
    assert len(reference.estimates) == 6000
    mine, want = node.stream("samples:ai0").estimate_arrays(), reference.estimate_arrays()
    for a, b in zip(mine, want):
        assert a.tolist() == b[-200:].tolist()


def test_samples_delivered_but_not_yet_taken_are_counted_at_shutdown(ros_graph, graph):
    # CI: a stop that came while the transport held acknowledged samples no callback had taken
    # gave a final status short of what the sender saw delivered
    from rclpy.duration import Duration

    node, bridge, pub_b, pub_s, got, tmp = graph
    assert ros_graph.spin_until(lambda: pub_b.get_subscription_count() >= 1, timeout=30)
    before = node.accepted + node.rejected
    for k in range(300):
        pub_b.publish(_battery(100.0 + 0.001 * k, 46.0))
    assert pub_b.wait_for_all_acked(Duration(seconds=30))  # the sender's side: every sample is with the reader
    assert node.accepted + node.rejected == before  # no callback ran: the executor was not spun
    node.close()
    assert node.accepted + node.rejected == before + 300
    assert node.streams["battery"].counters.accepted == 300
