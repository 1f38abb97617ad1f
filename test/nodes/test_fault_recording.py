"""Fault corpus (issue 16), recording: a dead reader never stalls a live publisher, and a recording
is either complete or says per topic what it missed.

* A SIGKILLed recorder stalled sim_node's stream for every other subscriber (1000 -> 0 msg/s for
  ~15 s: reliable KEEP_ALL writers block on a reader that stopped acknowledging until Fast DDS's
  20 s participant lease expires) and sim_node then gave messages up. Now the suite's processes
  announce a short lease (nodes.infra.delivery), and sim_node's delivery counts are on /diagnostics.
* The main job's recording at replay --rate 0 held /clock 8839..9147 of 15357 (depth-100 KEEP_LAST
  /clock overran the recorder). Now /clock is lossless, and the recorder writes per-topic
  received / published / missed into the MCAP metadata and logs them on exit.
"""
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import installed_executable, require_rclpy

require_rclpy()

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import UInt64  # noqa: E402

from racecar_sim_interfaces.msg import VehicleState  # noqa: E402
from racecar_sim_ros.logs import topics  # noqa: E402
from racecar_sim_ros.logs.mcap_io import read_messages, read_metadata, summarize  # noqa: E402
from racecar_sim_ros.nodes.infra.delivery import DeliveryReport  # noqa: E402
from racecar_sim_ros.nodes.infra.qos import qos_for  # noqa: E402
from racecar_sim_ros.nodes.recorder import METADATA_NAME  # noqa: E402

pytestmark = pytest.mark.timeout(240)
SAMPLE_LOG = Path(__file__).resolve().parents[2] / "data" / "sample_voltage_log.mcap"
STATE = topics.full(topics.STATE.name)
RATE_HZ = 500.0
#: sim_node's history: a dead reader that acknowledges nothing fills it after this many samples
HISTORY = 5000


def _delivery_values(arrays, node_suffix):
    """key -> value of the latest delivery report of the node whose name ends with node_suffix."""
    for arr in reversed(arrays):
        for st in arr.status:
            if st.name.endswith(f"{node_suffix} delivery"):
                return {kv.key: kv.value for kv in st.values}
    return {}


def test_a_sigkilled_recorder_does_not_stall_the_live_stream(tmp_path, node_process, ros_graph):
    rec = node_process("recorder", str(tmp_path / "killed.mcap"), "--topics", STATE, "--chunk-size-kib", "16")
    assert rec.wait_for_output(f"recording {STATE} to", timeout=60), rec.output()
    sim = node_process("sim_node", "--ros-args", "-p", "real_time_factor:=1.0", "-p", "event.kind:=duration",
                       "-p", "event.duration_s:=60.0", "-p", f"publish_rate_hz:={RATE_HZ}")
    arrivals, diags = [], []  # (monotonic, sim time t) of every sample; sim_node's /diagnostics
    live = ros_graph.node("live_subscriber")
    sub = live.create_subscription(VehicleState, STATE, lambda m: arrivals.append((time.monotonic(), m.t)),
                                   qos_for(topics.STATE))
    live.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, diags.append, qos_for(topics.DIAGNOSTICS))
    assert rec.wait_for_output(f"recording {STATE} (", timeout=60), rec.output()
    # both readers matched and the stream flowing at its rate
    assert ros_graph.spin_until(lambda: len(live.get_subscriptions_info_by_topic(STATE)) >= 2
                                and len(arrivals) >= RATE_HZ, timeout=60), (len(arrivals), sim.output())
    rec.proc.send_signal(signal.SIGKILL)
    rec.proc.wait(10)
    t_kill, k_kill = time.monotonic(), len(arrivals)
    gone = []  # when the graph dropped the dead recorder's subscription
    # enough samples that the dead reader would have filled sim_node's history (the stall began there)
    wanted = k_kill + HISTORY + int(3 * RATE_HZ)

    def progressed():
        if not gone and len(live.get_subscriptions_info_by_topic(STATE)) == 1:
            gone.append(time.monotonic())
        return len(arrivals) >= wanted and gone
    assert ros_graph.spin_until(progressed, timeout=120), (len(arrivals) - k_kill, gone, sim.output()[-2000:])
    after = arrivals[k_kill - 1:wanted]
    wall = np.array([a for a, _ in after])
    t_sim = np.array([t for _, t in after])
    gaps = np.diff(wall)
    per_s = np.bincount(((wall - wall[0]) // 1.0).astype(int))
    print(f"dead recorder dropped from the graph {gone[0] - t_kill:.2f} s after SIGKILL; after it "
          f"{len(after) - 1} samples in {wall[-1] - wall[0]:.1f} s, largest gap {gaps.max():.3f} s, per second "
          f"{per_s.tolist()}")
    # the live subscriber kept receiving: before the fix nothing came for ~10 s (1000 -> 0 msg/s);
    # a bound far above the 2 ms period and far below that stall
    assert gaps.max() < 3.0, per_s.tolist()
    # and it got every sample, none given up: consecutive samples of the run, 2 ms apart
    assert np.allclose(np.diff(t_sim), 1.0 / RATE_HZ, atol=1e-9)
    # sim_node's delivery report on /diagnostics: the subscriber that left, nothing not delivered
    assert ros_graph.spin_until(
        lambda: int(_delivery_values(diags, "sim_node").get(f"{STATE}.subscribers_left", 0)) >= 1, timeout=30), \
        _delivery_values(diags, "sim_node")
    values = _delivery_values(diags, "sim_node")
    assert values[f"{STATE}.not_delivered"] == "0" and values[f"{STATE}.subscribers"] == "1", values
    assert int(values[f"{STATE}.published"]) >= wanted - k_kill
    assert "subscriber took nothing" not in sim.output()
    live.destroy_subscription(sub)  # not spun any more: it would hold sim_node's shutdown up
    assert sim.stop(signal.SIGINT) == 0, sim.output()


def test_replay_at_rate_0_is_recorded_completely(tmp_path, node_process, ros_env):
    """The main job's situation: the recorder and a replay of the sample log as fast as the readers
    take it. Before: /clock 8839 of 15357 recorded, nothing said so."""
    out = tmp_path / "all.mcap"
    rec = node_process("recorder", str(out), "--topics", *topics.RECORDED)
    assert rec.wait_for_output(f"to {out}", timeout=60), rec.output()
    replay = subprocess.run([str(installed_executable("replay")), str(SAMPLE_LOG), "--rate", "0",
                             "--wait-for", topics.full(topics.BATTERY.name)],
                            env=ros_env, capture_output=True, text=True, timeout=180)
    assert replay.returncode == 0, replay.stderr
    assert rec.stop(signal.SIGINT) == 0, rec.output()
    log = {t: s["count"] for t, s in summarize(SAMPLE_LOG).items()}
    n = sum(log.values())
    got = {t: s["count"] for t, s in summarize(out).items()}
    meta = read_metadata(out)[METADATA_NAME]
    assert got[topics.CLOCK.name] == n, (got, meta, rec.output())  # one /clock per replayed message, all
    for t, c in log.items():
        assert got[t] == c, (t, got)
    assert meta["complete"] == "true", meta
    assert meta[f"{topics.CLOCK.name}.published"] == meta[f"{topics.CLOCK.name}.received"] == str(n)
    for t, c in log.items():
        assert meta[f"{t}.published"] == meta[f"{t}.received"] == str(c) and meta[f"{t}.missed"] == "0"
    assert "recording complete" in rec.output()


def test_the_recorder_reports_per_topic_what_it_missed(tmp_path, node_process, ros_graph):
    """Messages sent before the recorder subscribed, and messages a bounded-history writer
    overran, are counted per topic: in the file's metadata and on exit; the file says incomplete."""
    early, flood = "/fault/early", "/fault/flood"
    node = ros_graph.node("fault_publisher")
    reliable_all = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1, reliability=ReliabilityPolicy.RELIABLE)
    pub_early = node.create_publisher(UInt64, early, reliable_all)
    pub_flood = node.create_publisher(UInt64, flood, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    report = DeliveryReport(node, name="/fault_publisher")
    report.track(early, pub_early)
    report.track(flood, pub_flood)
    for i in range(100):  # nobody listens yet: gone
        pub_early.publish(UInt64(data=i))
        report.published(early)
    out = tmp_path / "missed.mcap"
    rec = node_process("recorder", str(out), "--topics", "/fault/*", "/diagnostics")
    assert ros_graph.spin_until(lambda: pub_early.get_subscription_count() >= 1
                                and pub_flood.get_subscription_count() >= 1
                                and report._pub.get_subscription_count() >= 1, timeout=60), rec.output()
    for i in range(100, 200):
        pub_early.publish(UInt64(data=i))
        report.published(early)
    n_flood = 20000
    for i in range(n_flood):  # as fast as possible into a 10-deep history: the recorder falls behind
        pub_flood.publish(UInt64(data=i))
        report.published(flood)
    report.publish()
    from rclpy.duration import Duration
    for p in (pub_early, pub_flood):
        assert p.wait_for_all_acked(Duration(seconds=60))
    assert report.wait_for_acked(30)
    # every writer has the recorder's acknowledgements (what it overran, it told the reader as lost):
    # what the recorder still has queued then, messages and lost-message events, its stop takes in
    assert rec.stop(signal.SIGINT) == 0, rec.output()
    meta = read_metadata(out)[METADATA_NAME]
    got = {t: s["count"] for t, s in summarize(out).items()}
    print({k: v for k, v in meta.items() if k.startswith("/fault")})
    assert got[early] == 100 and meta[f"{early}.received"] == "100"
    assert meta[f"{early}.published"] == "200" and meta[f"{early}.missed"] == "100"
    # the overrun: what the transport reported lost is exactly what did not arrive
    received, lost = int(meta[f"{flood}.received"]), int(meta[f"{flood}.lost_in_transport"])
    assert received == got.get(flood, 0) and received + lost == n_flood, meta
    assert int(meta[f"{flood}.missed"]) == n_flood - received
    assert meta["complete"] == "false" and int(meta["missed_total"]) == 100 + n_flood - received
    values = [int.from_bytes(m.data[4:12], "little") for m in read_messages(out, [flood])]
    assert values == sorted(values)  # what did arrive is in order
    line = next(ln for ln in rec.output().splitlines() if "recording INCOMPLETE" in ln)
    assert f"{early} missed 100 of 200" in line, line
