"""End to end on a real graph of processes: a replayed voltage log drives filter_node, sim_node
runs with the measured voltage, optimizer_node answers; everything is recorded to MCAP and read
back with mcap-ros2-support; SIGTERM finishes recordings, SIGKILL loses at most a chunk."""
import json
import re
import signal
import subprocess

import numpy as np
import pytest

from conftest import installed_executable, require_rclpy

require_rclpy()

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from sensor_msgs.msg import BatteryState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from racecar_sim_interfaces.msg import VehicleState, VoltageEstimate  # noqa: E402
from racecar_sim_interfaces.srv import OptimizeGearRatio, RunFilter  # noqa: E402
from racecar_sim_ros.model import Event, load_car, simulate  # noqa: E402
from racecar_sim_ros.logs.mcap_io import McapFormatError, McapRecorder, read_messages, read_metadata  # noqa: E402
from racecar_sim_ros.nodes.infra.delivery import reported_key  # noqa: E402
from racecar_sim_ros.nodes.recorder import METADATA_NAME  # noqa: E402

pytestmark = pytest.mark.timeout(480)  # a failure bound only: the tests wait for events
RELIABLE = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)


def make_voltage_log(path, rate_hz=500.0, seconds=12.0):
    """A measured-voltage log as a logger bridge records it: the model's battery voltage + noise."""
    r = simulate(load_car().params, Event.duration(seconds), record_dt=1.0 / rate_hz)
    rng = np.random.default_rng(5)
    u = r["U_batt"] + rng.normal(0, 0.03, r.t.size)
    with McapRecorder(path) as rec:
        rec.add_topic("/racecar/battery", "sensor_msgs/msg/BatteryState")
        for t, v in zip(r.t, u):
            m = BatteryState()
            ns = int(round((100.0 + t) * 1e9))
            m.header.stamp.sec, m.header.stamp.nanosec = ns // 10**9, ns % 10**9
            m.voltage = float(v)
            rec.write("/racecar/battery", serialize_message(m), log_time_ns=ns)
    return r.t.size


def decoded_counts(path):
    counts = {}
    with open(path, "rb") as f:
        for _, channel, _, _ in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def test_replayed_log_through_the_suite_recorded_and_accounted_for(tmp_path, node_process, ros_graph, ros_env):
    log = tmp_path / "voltage_log.mcap"
    n_log = make_voltage_log(log)
    filt_mcap, sim_mcap, all_mcap = tmp_path / "filter.mcap", tmp_path / "sim.mcap", tmp_path / "all.mcap"
    rec = node_process("recorder", str(all_mcap))
    filt = node_process("filter_node", "--ros-args", "-p", f"record_path:={filt_mcap}", "-p", "auto_rerun:=false")
    sim = node_process("sim_node", "--ros-args", "-p", "autostart:=false", "-p", f"record_path:={sim_mcap}",
                       "-p", "event.kind:=distance", "-p", "event.distance_m:=100.0")
    opt = node_process("optimizer_node")
    assert set(ros_graph.wait_for_nodes(["filter_node", "sim_node", "optimizer_node", "recorder"], timeout=180)) >= \
        {"filter_node", "sim_node", "optimizer_node", "recorder"}
    spy = ros_graph.node("spy")
    est, states = [], []
    est_sub = spy.create_subscription(VoltageEstimate, "/racecar/voltage_estimate", est.append, RELIABLE)
    state_sub = spy.create_subscription(VehicleState, "/racecar/state", states.append, RELIABLE)
    diags = []
    spy.create_subscription(DiagnosticArray, "/diagnostics", diags.append, RELIABLE)
    # the events, not a pause: the recorder has subscribed to what the test counts exactly, and the
    # spy is matched to the publishers it counts (replay waits for the /racecar/battery readers itself,
    # and for filter_node to report the 4 readers of its estimates matched: the sending side's word)
    for topic in ("/racecar/voltage_estimate", "/racecar/state", "/clock", "/racecar/optimizer/progress"):
        assert rec.wait_for_output(f"recording {topic} (", timeout=120), rec.output()
    assert ros_graph.spin_until(lambda: est_sub.get_publisher_count() >= 1 and state_sub.get_publisher_count() >= 1,
                                timeout=120), (est_sub.get_publisher_count(), state_sub.get_publisher_count())
    replay = subprocess.run([str(installed_executable("replay")), str(log), "--rate", "2",  # 1000 msg/s
                             "--wait-for", "/racecar/battery", "--min-subscribers", "2",
                             "--confirmed-by", "/racecar/battery=2", "--wait-for-readers",
                             "/racecar/voltage_estimate=4"], env=ros_env, capture_output=True, text=True, timeout=300)
    assert replay.returncode == 0, replay.stderr
    assert f"/racecar/battery {n_log}" in replay.stdout
    ok = ros_graph.spin_until(lambda: est and est[-1].samples_accepted >= n_log - 10, timeout=180)
    assert ok, (len(est), est[-1].samples_accepted if est else None, n_log, filt.output()[-3000:])
    assert est[-1].samples_rejected_nan == 0
    # the simulation now runs on the measured voltage; the filtering process and the optimiser too
    pit = ros_graph.node("pit_laptop")
    # sim_node's writer has matched both readers of its state (its delivery report), not only the graph
    assert ros_graph.spin_until(lambda: any(n >= 2 for arr in diags for n in
                                            reported_key(arr, "/racecar/state", "subscribers").values()), timeout=120)
    res = ros_graph.call(pit.create_client(Trigger, "/racecar/sim_node/start"), Trigger.Request(), timeout=180)
    assert res.success and "100 m" in res.message, res.message
    assert sim.wait_for_output(" samples)", timeout=180), sim.output()
    n_run = int(re.search(r"run 1: .*, (\d+) samples\)", sim.output()).group(1))
    f = ros_graph.call(pit.create_client(RunFilter, "/racecar/run_filter"),
                       RunFilter.Request(use_measured_voltage=True), timeout=180)
    assert f.success and f.report.voltage_source == "measured", f.message
    o = ros_graph.call(pit.create_client(OptimizeGearRatio, "/racecar/optimize_gear_ratio"),
                       OptimizeGearRatio.Request(task="time_over_distance", target=100.0, lower=3.0, upper=5.0,
                                                 use_measured_voltage=True), timeout=180)
    assert o.success and 3.0 < o.optimum_ratio < 5.0, o.message
    # the run is published to the end (every sample reached the spy), not "2 s have passed"
    assert ros_graph.spin_until(lambda: len(states) >= n_run, timeout=120), (len(states), n_run, sim.output()[-2000:])
    spy.destroy_subscription(state_sub)
    for p in (sim, filt, opt):
        assert p.stop(signal.SIGTERM) == 0, p.output()
    assert rec.stop(signal.SIGTERM) == 0, rec.output()
    # every file is complete (indexed) and decodes with the independent reader
    c_all, c_sim, c_filt = decoded_counts(all_mcap), decoded_counts(sim_mcap), decoded_counts(filt_mcap)
    result = [json.loads(deserialize_message(m.data, String).data) for m in read_messages(sim_mcap, ["/racecar/run_result"])]
    n_sim = result[0]["samples"]
    assert result[0]["supply"] == "measured"
    assert c_sim["/racecar/state"] == n_sim and c_all["/racecar/state"] == n_sim
    assert c_all["/racecar/battery"] == n_log  # every replayed sample reached the recorder
    assert c_filt["/racecar/battery"] == n_log  # and the filter node, which logs what it accepted
    assert c_all["/racecar/voltage_estimate"] == c_filt["/racecar/voltage_estimate"] == len(est)
    assert c_all["/racecar/sensitivity_report"] >= 1 and c_all["/racecar/optimizer/progress"] >= 1
    # the recorder's accounting (MCAP metadata) agrees: what replay and sim_node reported published
    meta = read_metadata(all_mcap)[METADATA_NAME]
    assert meta["/racecar/battery.published"] == meta["/racecar/battery.received"] == str(n_log), meta
    assert meta["/racecar/state.published"] == meta["/racecar/state.received"] == str(n_sim), meta
    assert meta["/clock.published"] == meta["/clock.received"] == str(n_log + n_sim), meta
    assert meta["complete"] == "true" and meta["missed_total"] == "0", meta
    assert "recording complete" in rec.output()


def test_sigterm_mid_run_leaves_a_complete_file_and_sigkill_at_most_a_chunk(tmp_path, node_process, ros_graph):
    path = tmp_path / "paced.mcap"
    sim = node_process("sim_node", "--ros-args", "-p", f"record_path:={path}", "-p", "real_time_factor:=1.0",
                       "-p", "event.kind:=duration", "-p", "event.duration_s:=60.0", "-p", "publish_rate_hz:=200.0")
    assert sim.wait_for_output("run 1:", timeout=60), sim.output()
    # mid-run: 1 s of the 60 s paced run has been published (a count, not a pause)
    spy = ros_graph.node("spy")
    states = []
    sub = spy.create_subscription(VehicleState, "/racecar/state", states.append, RELIABLE)
    assert ros_graph.spin_until(lambda: len(states) >= 200, timeout=120), (len(states), sim.output()[-2000:])
    spy.destroy_subscription(sub)
    assert sim.stop(signal.SIGTERM) == 0, sim.output()
    counts = decoded_counts(path)  # no allow_truncated: summary and index are there
    result = json.loads(deserialize_message(next(read_messages(path, ["/racecar/run_result"])).data, String).data)
    assert result["samples"] > 10000
    assert counts["/racecar/state"] == result["samples"]  # close() publishes (and records) the rest of the run
    # a recorder killed hard: all but the last chunk can be read
    kpath = tmp_path / "killed.mcap"
    rec = node_process("recorder", str(kpath), "--topics", "/racecar/state", "--chunk-size-kib", "16")
    sim2 = node_process("sim_node", "--ros-args", "-p", "real_time_factor:=1.0", "-p", "event.kind:=duration",
                        "-p", "event.duration_s:=60.0", "-p", "publish_rate_hz:=500.0")
    # the subscription ("recording /racecar/state (<type>)"), not the start-up line "recording /racecar/state to ..."
    assert rec.wait_for_output("recording /racecar/state (", timeout=60), rec.output()
    # the event: the recorder has written complete chunks holding >= 1000 messages (the file grew),
    # however long that takes on this machine; then it is killed in the middle of its next chunk
    seen = []

    def readable(n):
        seen[:] = [len(list(read_messages(kpath, allow_truncated=True)))] if kpath.exists() else [0]
        return seen[0] >= n

    assert ros_graph.spin_until(lambda: readable(1000), timeout=120, step=0.2), (seen, rec.output()[-2000:])
    assert rec.proc.poll() is None, rec.output()
    rec.proc.send_signal(signal.SIGKILL)
    rec.proc.wait(10)
    sim2.stop(signal.SIGINT)
    with pytest.raises(McapFormatError, match="incomplete"):
        list(read_messages(kpath))
    got = list(read_messages(kpath, allow_truncated=True))
    size = len(got[0].data) if got else 300
    per_chunk = 16 * 1024 // size + 1
    print(f"killed recorder: {len(got)} messages readable (>= {seen[0]} before the kill), ~{per_chunk} per chunk")
    assert len(got) >= seen[0] >= 1000  # the kill loses nothing already in a complete chunk
    # no hole anywhere: consecutive samples of the run, 2 ms apart; only the open chunk is lost
    ts = np.array([deserialize_message(m.data, VehicleState).t for m in got])
    assert np.allclose(np.diff(ts), 0.002, atol=1e-9)
