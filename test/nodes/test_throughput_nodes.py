"""Throughput paths of the nodes on a real graph (issue 12), without timings: a burst is taken in
whole, counted in whole and recorded in whole.

* filter_node takes a burst of BatteryStates a drained queue at a time (fewer callbacks than
  messages), counts every sample as accepted or rejected, and its estimates (with their
  counters) are those of the same samples fed to one VoltageFilter in one call;
* the recorder's subscriptions keep taking messages while its disk is stalled (a file object
  that blocks until the test releases it: a stand-in for a slow SD card), and once released the
  file holds every message;
* replay --rate 0 of a log longer than the lossless history (10000) into a recorder: every
  message is in the recording, in order, and the recording says it is complete.
"""
import threading

import numpy as np
import pytest

from conftest import installed_executable, require_rclpy

require_rclpy()

from mcap.reader import make_reader  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import BatteryState  # noqa: E402

from racecar_sim_interfaces.msg import VoltageEstimate  # noqa: E402
from racecar_sim_ros.logs import topics  # noqa: E402
from racecar_sim_ros.logs.mcap_io import McapRecorder, read_metadata  # noqa: E402
from racecar_sim_ros.measured import VoltageFilter  # noqa: E402
from racecar_sim_ros.nodes.filter_node import FilterNode, battery_cdr  # noqa: E402
from racecar_sim_ros.nodes.infra.qos import qos_for  # noqa: E402
from racecar_sim_ros.nodes.recorder import METADATA_NAME, BagRecorder  # noqa: E402

pytestmark = pytest.mark.timeout(300)
BATTERY = topics.full(topics.BATTERY.name)


def _battery(t_ns: int, v: float, frame: str = "logger") -> BatteryState:
    m = BatteryState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 10**9)
    m.header.frame_id = frame
    m.voltage = float(v)
    return m


def _burst(n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """n samples at ~1 kHz with jitter, a gap, NaNs, spikes, one out of order and one duplicate stamp."""
    t = np.cumsum(rng.integers(900_000, 1_100_000, n)).astype(np.int64)
    t[n // 2:] += 250_000_000  # a gap of 0.25 s
    u = 47.0 + rng.normal(0.0, 0.02, n)
    u[[10, 500, 2500]] = np.nan
    u[[20, 3000 % n]] = 900.0
    t[700] = t[650]  # out of order
    t[1200] = t[1199]  # duplicate stamp
    return t, u


def test_battery_cdr_reads_what_rclpy_reads():
    for frame in ("", "a", "ab", "abc", "abcd", "logger_bridge/ai0"):
        m = _battery(1_234_567_891_011, 47.125, frame)
        assert battery_cdr(serialize_message(m)) == (1_234_567_891_011, 47.125)
    m = deserialize_message(serialize_message(_battery(5, float("nan"))), BatteryState)
    assert np.isnan(battery_cdr(serialize_message(m))[1])


def test_filter_counts_every_sample_of_a_fast_burst(ros_graph):
    node = ros_graph.add(FilterNode(context=ros_graph.context, parameter_overrides=[
        Parameter("auto_rerun", value=False), Parameter("report_on_start", value=False)]))
    bridge = ros_graph.node("burst_bridge")
    est = []
    bridge.create_subscription(VoltageEstimate, topics.full(topics.VOLTAGE_ESTIMATE.name), est.append,
                               qos_for(topics.VOLTAGE_ESTIMATE))
    pub = bridge.create_publisher(BatteryState, BATTERY, qos_for(topics.BATTERY))
    assert ros_graph.spin_until(lambda: pub.get_subscription_count() > 0, timeout=60)
    n = 4000  # in one process (one participant) a burst must fit the reader's queue (Fast DDS: 5000)
    t, u = _burst(n, np.random.default_rng(7))
    for tk, uk in zip(t.tolist(), u.tolist()):  # all at once, nothing spun meanwhile: a burst
        pub.publish(_battery(tk, uk))
    assert ros_graph.spin_until(lambda: node.accepted + node.rejected == n, timeout=120), node.status()
    c = node.streams["battery"].counters
    assert (c.rejected_nan, c.rejected_range, c.rejected_order, c.rejected_duplicate) == (3, 2, 1, 1)
    assert c.accepted == n - 7
    assert node.battery_callbacks < n  # a drained queue per callback, not one callback per sample
    # the same samples (float32, as BatteryState carries them) in one call: the same estimates,
    # stamps, values (VoltageEstimate.voltage is float32 too) and counters
    ref = VoltageFilter()
    ref_est = ref.add(t, u.astype(np.float32).astype(np.float64))
    assert ros_graph.spin_until(lambda: len(est) >= len(ref_est), timeout=60)
    assert len(est) == len(ref_est)
    for got, want in zip(est, ref_est):
        assert got.header.stamp.sec * 10**9 + got.header.stamp.nanosec == want.t_ns
        assert got.voltage == pytest.approx(want.voltage, abs=1e-5)  # a float32 step at 47 V: 4e-6
        assert (got.samples_accepted, got.samples_rejected_nan, got.samples_rejected_range) == \
            (want.counters.accepted, want.counters.rejected_nan, want.counters.rejected_range)


class StalledDisk:
    """Stand-in for a slow disk (an SD card that stalls): every write blocks until ``release()``."""

    def __init__(self, f):
        self._f = f
        self.released = threading.Event()
        self.blocked = threading.Event()

    def write(self, data):
        if not self.released.is_set():
            self.blocked.set()
            self.released.wait()
        return self._f.write(data)

    def __getattr__(self, name):
        return getattr(self._f, name)

    def release(self):
        self.released.set()


def test_the_recorder_takes_every_message_while_its_disk_stalls(ros_graph, tmp_path):
    topic = "/racecar_test/burst"
    path = tmp_path / "burst.mcap"
    rec = ros_graph.add(BagRecorder(str(path), [topic], chunk_size=4096, context=ros_graph.context))
    flushing = rec.mcap.mcap._file  # logs.mcap_io's unbuffered file under the MCAP writer
    disk = flushing._f = StalledDisk(flushing._f)  # from now on the writer thread's chunks go to the stalled disk
    src = ros_graph.node("burst_source")
    pub = src.create_publisher(BatteryState, topic, qos_for(topics.BATTERY))
    assert ros_graph.spin_until(lambda: pub.get_subscription_count() > 0, timeout=60)
    n = 4000  # within the reader's queue (in one process nothing is resent)
    for k in range(n):
        pub.publish(_battery(k * 10**6, 40.0 + k * 1e-3))
    # every message taken by the subscription while the disk holds the writer (not one written)
    assert ros_graph.spin_until(lambda: rec.counts.get(topic, 0) == n, timeout=120), rec.counts
    assert disk.blocked.wait(timeout=120)  # the writer thread reached the stalled disk (an event, not a moment)
    assert rec.mcap.mcap.counts[topic] < n  # and holds there, while the subscription took every message
    disk.release()
    rec.close()
    with open(path, "rb") as f:
        got = [deserialize_message(m.data, BatteryState).voltage
               for _, ch, m in make_reader(f).iter_messages() if ch.topic == topic]
    assert got == pytest.approx([40.0 + k * 1e-3 for k in range(n)], abs=1e-4)
    meta = read_metadata(path)[METADATA_NAME]
    # nothing missed, but the source reported no count: "unknown", never "true" (issue 22)
    assert meta[f"{topic}.received"] == str(n) and meta["complete"] == "unknown" and meta["missed_total"] == "0"


def test_replay_rate_0_into_a_recorder_loses_nothing(tmp_path, node_process, ros_env):
    import subprocess

    n = 12_000  # more than the lossless history (10000): the flow control is used
    log = tmp_path / "log.mcap"
    with McapRecorder(log, chunk_size=65536) as w:
        w.add_topic(BATTERY, "sensor_msgs/msg/BatteryState")
        for k in range(n):
            w.write(BATTERY, serialize_message(_battery(k * 10**6, 30.0 + k * 1e-3)), log_time_ns=k * 10**6)
    out = tmp_path / "recorded.mcap"
    rec = node_process("recorder", str(out), "--topics", BATTERY, "/clock")
    assert rec.wait_for_output(f"to {out}", timeout=60), rec.output()
    rp = subprocess.run([str(installed_executable("replay")), str(log), "--rate", "0", "--wait-for", BATTERY,
                         "--wait-timeout-s", "120"], env=ros_env, capture_output=True, text=True, timeout=240)
    assert rp.returncode == 0, rp.stderr
    assert f"published {n} messages" in rp.stdout and "x the log's real time" in rp.stdout
    assert rec.stop() == 0, rec.output()
    with open(out, "rb") as f:
        msgs = [(ch.topic, m.data) for _, ch, m in make_reader(f).iter_messages()]
    volts = [battery_cdr(d)[1] for t, d in msgs if t == BATTERY]
    assert volts == pytest.approx([30.0 + k * 1e-3 for k in range(n)], abs=1e-4)
    assert sum(1 for t, _ in msgs if t == "/clock") == n
    meta = read_metadata(out)[METADATA_NAME]
    assert meta["complete"] == "true" and meta[f"{BATTERY}.received"] == str(n), meta
