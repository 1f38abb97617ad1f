"""One measured-log contract (logs.stream_contract): the same CSV followed by the logger bridge (source
file, a real rclpy graph, what it publishes recorded) and imported by import-log (the MCAP read back
with the mcap library and mcap_ros2's decoder) gives the same messages, per sample and in batches;
a batch spans the bridge's reads and the partial last one goes out at deactivate."""
import math

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from conftest import require_rclpy

require_rclpy()

from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import BatteryState  # noqa: E402

from logger_bridge_helpers import NS, Lifecycle, collect, stamp_ns  # noqa: E402
from racecar_sim_interfaces.msg import VoltageSamples  # noqa: E402
from racecar_sim_ros.logs.logimport import ImportOptions, LogMapping, import_log  # noqa: E402
from racecar_sim_ros.nodes.logger_bridge import LoggerBridge  # noqa: E402

pytestmark = pytest.mark.timeout(240)
START = "2025-06-14T10:00:00"
MAPPING = dict(time="t", voltage="U", current="I")


def _rows(n: int, period: float, gap_after: int | None) -> list[str]:
    """CSV rows ``t,U,I``; after row ``gap_after`` the time jumps by 7 periods (a new segment)."""
    out = []
    for k in range(n):
        t = (k + (7 if gap_after is not None and k > gap_after else 0)) * period
        out.append(f"{t:.6f},{48.0 - 0.001 * k:.4f},{5.0 + 0.01 * k:.3f}\n")
    return out


def _battery(m) -> tuple:
    c = m.current
    return stamp_ns(m), m.header.frame_id, m.voltage, "nan" if math.isnan(c) else c, m.location


def _samples(m) -> tuple:
    return stamp_ns(m), m.header.frame_id, m.sequence, m.channel, m.unit, tuple(m.samples)


def _imported(csv, out, batch_s):
    """(battery, battery_samples) messages of import-log's MCAP, decoded by mcap_ros2."""
    import_log(csv, out, mapping=LogMapping(**MAPPING), options=ImportOptions(batch_s=batch_s), start_time=START)
    got = {"battery": [], "battery_samples": []}
    with open(out, "rb") as fh:
        for _, ch, _, m in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=[f"{NS}/battery", f"{NS}/battery_samples"]):
            got[ch.topic.rsplit("/", 1)[1]].append(m)
    return got["battery"], got["battery_samples"]


def _bridged(ros_graph, csv, rows, chunks, batch_s, n_battery, n_samples):
    """What the bridge publishes while ``rows`` are appended to ``csv`` in ``chunks`` (each one read on
    its own), then deactivated."""
    params = {"source": "file", "file.path": str(csv), "file.start_time": START, "batch_s": batch_s,
              **{f"file.{role}_column": name for role, name in MAPPING.items()}}
    bridge = ros_graph.add(LoggerBridge(context=ros_graph.context, namespace=NS, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()]))
    probe = ros_graph.node("contract_probe", namespace=NS)
    battery = collect(probe, BatteryState, "battery")
    samples = collect(probe, VoltageSamples, "battery_samples")
    csv.write_text("t,U,I\n")
    life = Lifecycle(ros_graph, probe)
    assert life.set("configure")
    assert ros_graph.spin_until(lambda: bridge.pub_battery.get_subscription_count() >= 1
                                and bridge.pub_samples.get_subscription_count() >= 1, timeout=60)
    assert life.set("activate")
    written = 0
    for n in chunks:
        with open(csv, "a") as f:
            f.writelines(rows[written:written + n])
        written += n
        assert ros_graph.spin_until(lambda: bridge.source.counts["rows"] >= written, timeout=60), written
    assert life.set("deactivate")  # the partial batch held goes out now
    assert ros_graph.spin_until(lambda: len(battery) >= n_battery and len(samples) >= n_samples, timeout=60), (
        len(battery), len(samples))
    assert bridge.counts["dropped"] == 0
    return battery, samples


@pytest.mark.parametrize("period, n, gap_after, chunks, batch_s", [
    (0.01, 100, None, (37, 41, 22), 0.1),  # 100 Hz: one BatteryState per sample
    (1e-4, 1030, 599, (137, 250, 333, 310), 0.01),  # 10 kHz: batches of 100, a new segment after row 599
], ids=["per_sample", "batched"])
def test_the_bridge_publishes_what_import_log_writes(ros_graph, tmp_path, period, n, gap_after, chunks, batch_s):
    csv = tmp_path / "log.csv"
    rows = _rows(n, period, gap_after)
    whole = tmp_path / "whole.csv"
    whole.write_text("t,U,I\n" + "".join(rows))
    want_b, want_s = _imported(whole, tmp_path / "log.mcap", batch_s)
    got_b, got_s = _bridged(ros_graph, csv, rows, chunks, batch_s, len(want_b), len(want_s))
    assert [_battery(m) for m in got_b] == [_battery(m) for m in want_b]
    assert [_samples(m) for m in got_s] == [_samples(m) for m in want_s]
    # the period: the bridge's from the first rows in ns, import-log's the whole file's median in s
    assert [m.sample_period for m in got_s] == pytest.approx([m.sample_period for m in want_s], rel=1e-12)
    if period < 1e-3:
        sizes = [len(m.samples) for m in want_s]
        assert sizes == [100] * 6 + [100] * 4 + [30] and len(want_b) == len(sizes)  # the case is what it says
    else:
        assert not want_s and len(want_b) == n
