"""logger_bridge, source `nidaqmx`.

The block loop (racecar_sim_ros.logs.sources.nidaqmx_source) runs against ``StandInNiTask``: a
deterministic sample generator behind the interface of the NI task that the loop reads
(``read_many_sample`` of nidaqmx's AnalogSingleChannelReader, the coerced sample rate,
start/stop/close), raising nidaqmx's own DaqReadError for a timeout with a partial read and for a
buffer overflow. It is THE ONLY STAND-IN OF THE TEST SUITE: there is no NI hardware or driver
here. The driver-missing error is tested for real: this machine has the nidaqmx package but no
NI-DAQmx driver, and configure says so in one line.
"""
import math

import numpy as np
import pytest

from conftest import require_rclpy

require_rclpy()

from nidaqmx.errors import DaqNotFoundError, DaqReadError  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from logger_bridge_helpers import NS, Lifecycle, collect, collect_status, stamp_ns, status_values  # noqa: E402
from racecar_sim_interfaces.msg import VoltageEstimate, VoltageSamples  # noqa: E402
from racecar_sim_ros.logs.sources import DRIVER_MISSING, NidaqmxConfig, NidaqmxSource, SourceError  # noqa: E402
from racecar_sim_ros.logs.sources.nidaqmx_source import OVERFLOW, TIMEOUT  # noqa: E402
from racecar_sim_ros.nodes.filter_node import FilterNode  # noqa: E402
from racecar_sim_ros.nodes.logger_bridge import LoggerBridge  # noqa: E402

pytestmark = pytest.mark.timeout(600)  # a failure bound only


def reading(k):
    """The generator's reading [V] of sample k (before a 1:10 divider): 4.8 V with a slow ripple."""
    k = np.asarray(k, dtype=np.float64)
    return 4.8 + 0.01 * np.sin(2 * np.pi * k / 5000.0)


class StandInNiTask:
    """STAND-IN for the NI-DAQmx task (the only one in the suite): deterministic samples
    ``reading(k)``, ``total`` of them, then nothing (every read times out). The rate is coerced as an
    NI 9239 does (50 kS/s / n). ``script`` maps a read call number to what happens there:
    ``("partial", m)``: a timeout after m samples; ``("overflow",)``: samples lost."""

    instances: list = []

    def __init__(self, cfg, total=60_000, script=None):
        self.cfg = cfg
        self.rate_hz = 50_000.0 / math.ceil(50_000.0 / cfg.rate_hz)
        self.total = total
        self.script = dict(script or {})
        self.k = 0
        self.calls = 0
        self.log: list[str] = []
        StandInNiTask.instances.append(self)

    def start(self):
        self.log.append("start")

    def stop(self):
        self.log.append("stop")

    def close(self):
        self.log.append("close")

    def read_many_sample(self, data, number_of_samples_per_channel, timeout):
        self.calls += 1
        what = self.script.get(self.calls)
        n = min(number_of_samples_per_channel, self.total - self.k)
        if what and what[0] == "overflow":
            raise DaqReadError("Attempted to read samples that are no longer available.", OVERFLOW[0], 0)
        if what and what[0] == "partial":
            n = min(n, what[1])
        data[:n] = reading(self.k + np.arange(n))
        self.k += n
        if n < number_of_samples_per_channel:
            raise DaqReadError("Some or all of the samples requested have not yet been acquired.", TIMEOUT, n)
        return n


def test_block_loop_stamps_every_sample_on_the_sample_clock():
    cfg = NidaqmxConfig(rate_hz=30_000.0, block_s=0.1, voltage_scale=10.0, voltage_offset_v=0.05)
    src = NidaqmxSource(cfg, lambda c: StandInNiTask(c, total=20_000, script={3: ("partial", 700)}))
    src.open()
    assert src.rate_hz == 25_000.0 and src.status()["block_samples"] == 2500  # the coerced rate is the one used
    src.start()
    blocks = []
    while True:
        b = src.read(0.05)
        if b is None:
            break
        blocks.append(b)
    sizes = [len(b) for b in blocks]
    assert sizes == [2500, 2500, 700] + [2500] * 5 + [1800], sizes  # the partial read of call 3 is kept
    stamps = np.concatenate([b.stamps_ns for b in blocks])
    k = np.arange(20_000)
    np.testing.assert_array_equal(stamps, src.clock.start_ns + np.round(k * 40_000.0).astype(np.int64))  # 40 us
    np.testing.assert_allclose(np.concatenate([b.voltage_v for b in blocks]), 10.0 * reading(k) + 0.05, rtol=1e-12)
    assert all(b.period_s == 1 / 25_000.0 and b.current_a is None for b in blocks)
    assert src.counts["samples_read"] == 20_000 and src.counts["read_timeouts"] >= 2
    src.stop()
    src.close()
    assert StandInNiTask.instances[-1].log == ["start", "stop", "close"]


def test_block_loop_overflow_restarts_the_task_and_its_clock():
    src = NidaqmxSource(NidaqmxConfig(rate_hz=50_000.0), lambda c: StandInNiTask(c, total=50_000,
                                                                                 script={2: ("overflow",)}))
    src.open()
    src.start()
    first_start = src.clock.start_ns
    b1 = src.read(0.05)
    with pytest.raises(SourceError, match="samples lost \\(buffer overflow, NI-DAQmx -200279\\).*restarted"):
        src.read(0.05)
    assert src.counts["overflows"] == 1 and src.counts["restarts"] == 1
    assert StandInNiTask.instances[-1].log == ["start", "stop", "start"]
    b2 = src.read(0.05)
    assert len(b1) == len(b2) == 5000
    assert src.clock.start_ns >= first_start and b2.stamps_ns[0] == src.clock.start_ns  # k = 0 again
    np.testing.assert_array_equal(np.diff(b2.stamps_ns), 20_000)
    src.close()


def test_nidaqmx_bridge_publishes_batches_into_the_filter_node(ros_graph):
    total = 100_000  # 2 s at 50 kS/s
    filt = ros_graph.add(FilterNode(context=ros_graph.context, namespace=NS, parameter_overrides=[
        Parameter("report_on_start", value=False), Parameter("auto_rerun", value=False)]))
    bridge = ros_graph.add(LoggerBridge(
        nidaqmx_task=lambda c: StandInNiTask(c, total=total), context=ros_graph.context, namespace=NS,
        parameter_overrides=[Parameter("source", value="nidaqmx"), Parameter("nidaqmx.device", value="cDAQ9Mod1"),
                             Parameter("nidaqmx.rate_hz", value=50000), Parameter("voltage_scale", value=10.0),
                             Parameter("status_period_s", value=0.2)]))
    probe = ros_graph.node("daq_probe", namespace=NS)
    batches = collect(probe, VoltageSamples, "battery_samples")
    estimates = collect(probe, VoltageEstimate, "voltage_estimate")
    status = collect_status(probe)
    life = Lifecycle(ros_graph, probe)
    assert life.set("configure")
    assert ros_graph.spin_until(lambda: bridge.pub_samples.get_subscription_count() >= 2, timeout=180)
    assert life.set("activate")
    assert ros_graph.spin_until(lambda: sum(len(b.samples) for b in batches) >= total, timeout=180)
    assert [b.sequence for b in batches] == list(range(len(batches))) and len(batches) == 20
    assert all(b.sample_period == 2e-5 and b.unit == "V" and b.channel == "cDAQ9Mod1/ai0" for b in batches)
    t0 = stamp_ns(batches[0])
    assert [stamp_ns(b) - t0 for b in batches] == [j * 5000 * 20_000 for j in range(20)]
    u = np.concatenate([np.asarray(b.samples) for b in batches])
    np.testing.assert_allclose(u, 10.0 * reading(np.arange(total)), rtol=2e-7)  # float32 on the wire
    last = t0 + (total - 1) * 20_000
    assert ros_graph.spin_until(lambda: estimates and stamp_ns(estimates[-1]) >= last - 20_000_000, timeout=180)
    # an estimate's counters are those at its stamp: every sample up to it accepted, none lost
    # (the last 999 samples wait in the window that the next estimate would close)
    e = estimates[-1]
    assert e.samples_accepted == (stamp_ns(e) - t0) // 20_000 + 1 > total - 1000 and abs(e.voltage - 48.0) < 0.2
    assert ros_graph.spin_until(lambda: status and status_values(status[-1]).get("published") == str(total))
    s = status_values(status[-1])
    assert s["samples_read"] == str(total) and s["dropped"] == "0" and float(s["rate_hz"]) == 50000.0
    assert life.set("deactivate") and life.set("cleanup")
    assert StandInNiTask.instances[-1].log == ["start", "stop", "close"]
    assert ros_graph.spin_until(lambda: filt.count_publishers(f"{NS}/battery_samples") == 0)  # cleanup released it


def _driver_installed() -> bool:
    import nidaqmx.system

    try:
        nidaqmx.system.System.local().driver_version
        return True
    except DaqNotFoundError:
        return False


@pytest.mark.skipif(_driver_installed(), reason="this machine has the NI-DAQmx driver: the error cannot occur")
def test_driver_missing_fails_configure_with_one_line(ros_graph):
    with pytest.raises(SourceError) as ei:  # the real nidaqmx package, the real (absent) driver
        NidaqmxSource(NidaqmxConfig()).open()
    assert str(ei.value) == DRIVER_MISSING and "\n" not in DRIVER_MISSING
    assert "python -m nidaqmx installdriver" in DRIVER_MISSING and "not installed" in DRIVER_MISSING

    ros_graph.add(LoggerBridge(context=ros_graph.context, namespace=NS,
                               parameter_overrides=[Parameter("source", value="nidaqmx")]))
    probe = ros_graph.node("daq_probe2", namespace=NS)
    status = collect_status(probe)
    life = Lifecycle(ros_graph, probe)
    assert life.set("configure") is False and life.state() == "unconfigured"
    assert ros_graph.spin_until(lambda: status and status_values(status[-1])["last_error"].startswith("configure"))
    s = status_values(status[-1])
    print(s["last_error"])
    assert s["last_error"] == f"configure failed: {DRIVER_MISSING}" and s["_level"] == 1
