"""logger_bridge, source `file`: a CSV and a TDMS file written row by row while the bridge follows
them, rotated (renamed, a new file at the path) and, for the CSV, truncated: every row arrives once,
in order, with the file's own time stamps. A recorder with ``--log-time header`` records the
bridge on that clock."""
import math
import os
import threading
import time

import numpy as np
import pytest

from conftest import require_rclpy, wait_until

require_rclpy()

from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import BatteryState  # noqa: E402

from logger_bridge_helpers import NS, Lifecycle, collect, collect_status, stamp_ns, status_values  # noqa: E402
from racecar_sim_ros.logs.logimport import LogMapping, parse_start_time  # noqa: E402
from racecar_sim_ros.logs.sources import FileConfig, FileSource, SourceError  # noqa: E402
from racecar_sim_ros.nodes.logger_bridge import LoggerBridge  # noqa: E402
from racecar_sim_ros.nodes.recorder import BagRecorder  # noqa: E402

pytestmark = pytest.mark.timeout(240)
START = "2025-06-14T10:00:00"
T0_NS = parse_start_time(START)
PERIOD_NS = 10_000_000  # the logger writes a row every 10 ms of its own time


def _u(k):
    return 48.0 - 0.01 * k


def _i(k):
    return 5.0 + 0.1 * k


def _wait(cond, timeout=60.0):
    """The writer (a thread) waits for what the test's spinning observes."""
    if not wait_until(cond, timeout, 0.005):
        raise AssertionError("the bridge did not catch up")


def _all_published_arrived(ros_graph, life, bridge, battery) -> None:
    """Deactivate the bridge (it publishes no more), then until we hold every message it counted
    as published: a duplicate it sent would be one too many in ``battery`` from then on."""
    assert life.set("deactivate")
    assert ros_graph.spin_until(lambda: len(battery) == bridge.counts["battery_messages"], timeout=60), \
        (len(battery), bridge.counts)


def _bridge(ros_graph, path, **extra):
    params = {"source": "file", "file.path": str(path), "file.start_time": START, "status_period_s": 0.2, **extra}
    return ros_graph.add(LoggerBridge(context=ros_graph.context, namespace=NS, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()]))


def _csv_logger(path, battery, status):
    """A logger writing rows 0..119: row 17 in two writes, row 25 malformed, row 30 with no voltage;
    after row 44 the file is rotated (rows 40..44 still unread by then, most likely); after row 79,
    once the bridge has them all, truncated and written again from its header."""
    header = "time [s],voltage [V],current [A]\n"

    def row(k):
        return f"{k * 0.01:.2f},{'' if k == 30 else f'{_u(k):.3f}'},{_i(k):.2f}\n"

    with open(path, "w") as f:
        f.write("# logger v1.2, channel map: ai0 = pack voltage\n" + header)
        for k in range(45):
            line = "garbage;;\n" if k == 25 else row(k)
            if k == 17:
                f.write(line[:5])
                f.flush()
                time.sleep(0.06)
                line = line[5:]
            f.write(line)
            f.flush()
            time.sleep(0.002)
    os.rename(path, path.with_name(path.name + ".1"))  # rotation, right after rows 40..44
    with open(path, "w") as f:
        f.write(header)
        for k in range(45, 80):
            f.write(row(k))
            f.flush()
            time.sleep(0.002)
    _wait(lambda: len(battery) >= 79)  # rows 0..79 but the malformed one
    with open(path, "w") as f:  # truncated (copytruncate rotation): the bridge must notice before new rows
        pass
    _wait(lambda: status and status_values(status[-1]).get("truncations") == "1")
    with open(path, "a") as f:
        f.write(header)
        for k in range(80, 120):
            f.write(row(k))
            f.flush()
            time.sleep(0.002)


def test_csv_written_row_by_row_rotated_and_truncated(ros_graph, tmp_path):
    path = tmp_path / "log.csv"
    bridge = _bridge(ros_graph, path)
    probe = ros_graph.node("file_probe", namespace=NS)
    battery = collect(probe, BatteryState, "battery")
    status = collect_status(probe)
    rec = ros_graph.add(BagRecorder(str(tmp_path / "bridge.mcap"), [f"{NS}/battery"], log_time="header",
                                    context=ros_graph.context))
    life = Lifecycle(ros_graph, probe)
    assert life.set("configure")  # the file is not there yet: the logger starts it later
    assert ros_graph.spin_until(lambda: bridge.pub_battery.get_subscription_count() >= 2, timeout=30)
    assert life.set("activate")
    writer = threading.Thread(target=_csv_logger, args=(path, battery, status))
    writer.start()
    expected = [k for k in range(120) if k != 25]
    try:
        assert ros_graph.spin_until(lambda: len(battery) >= len(expected), timeout=120), len(battery)
    finally:
        writer.join()
    _all_published_arrived(ros_graph, life, bridge, battery)
    assert [stamp_ns(m) for m in battery] == [T0_NS + k * PERIOD_NS for k in expected]
    u = np.array([m.voltage for m in battery])
    assert math.isnan(u[expected.index(30)])  # handed over as logged: the filter node rejects and counts it
    ok = [j for j, k in enumerate(expected) if k != 30]
    np.testing.assert_allclose(u[ok], [_u(expected[j]) for j in ok], atol=1e-9)
    np.testing.assert_allclose([m.current for m in battery], [-_i(k) for k in expected], atol=1e-9)
    assert ros_graph.spin_until(lambda: status_values(status[-1]).get("rows") == str(len(expected)), timeout=60)
    s = status_values(status[-1])
    print("status:", {k: s[k] for k in ("rows", "malformed", "rotations", "truncations", "published", "rate_hz")})
    assert (s["rows"], s["malformed"], s["rotations"], s["truncations"]) == ("119", "1", "1", "1")
    assert s["published"] == "119" and float(s["rate_hz"]) == pytest.approx(100.0)

    # the recording lines up with the logger's clock: log time = header stamp
    assert ros_graph.spin_until(lambda: rec.counts.get(f"{NS}/battery", 0) >= len(expected), timeout=30)
    # and it knows it has everything: the bridge's delivery report (nodes.infra.delivery) says what it published
    assert ros_graph.spin_until(lambda: rec.summary()[f"{NS}/battery"]["published"] == len(expected), timeout=30)
    assert rec.summary()[f"{NS}/battery"]["missed"] == 0
    rec.close()
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(tmp_path / "bridge.mcap", "rb") as f:
        logged = [(m.log_time, stamp_ns(msg)) for _, _, m, msg in
                  make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    assert len(logged) == len(expected) and all(a == b for a, b in logged)
    assert life.set("cleanup")


def _tdms_row(path, k):
    from nptdms import ChannelObject, GroupObject, TdmsWriter

    with TdmsWriter(str(path), mode="a") as w:
        w.write_segment([GroupObject("Logger"),
                         ChannelObject("Logger", "time", np.array([k * 0.01]), {"unit_string": "s"}),
                         ChannelObject("Logger", "U_batt", np.array([_u(k)]), {"unit_string": "V"}),
                         ChannelObject("Logger", "I_batt", np.array([_i(k) * 1000.0]), {"unit_string": "mA"})])


def _tdms_logger(path, n, rotate_at):
    for k in range(n):
        if k == rotate_at:
            os.rename(path, path.with_name(path.name + ".1"))
        _tdms_row(path, k)
        time.sleep(0.003)


def test_tdms_written_segment_by_segment_and_rotated(ros_graph, tmp_path):
    path = tmp_path / "log.tdms"
    n = 60
    bridge = _bridge(ros_graph, path, **{"file.voltage_column": "U_batt", "file.current_column": "I_batt"})
    probe = ros_graph.node("tdms_probe", namespace=NS)
    battery = collect(probe, BatteryState, "battery")
    status = collect_status(probe)
    life = Lifecycle(ros_graph, probe)
    assert life.set("configure") and life.set("activate")
    assert ros_graph.spin_until(lambda: bridge.pub_battery.get_subscription_count() >= 1, timeout=30)
    writer = threading.Thread(target=_tdms_logger, args=(path, n, 25))
    writer.start()
    try:
        assert ros_graph.spin_until(lambda: len(battery) >= n, timeout=120), len(battery)
    finally:
        writer.join()
    _all_published_arrived(ros_graph, life, bridge, battery)
    assert [stamp_ns(m) for m in battery] == [T0_NS + k * PERIOD_NS for k in range(n)]
    np.testing.assert_allclose([m.voltage for m in battery], [_u(k) for k in range(n)], atol=1e-9)
    np.testing.assert_allclose([m.current for m in battery], [-_i(k) for k in range(n)], atol=1e-9)  # mA -> A
    assert ros_graph.spin_until(lambda: status_values(status[-1]).get("rows") == str(n), timeout=60)
    s = status_values(status[-1])
    assert s["rotations"] == "1" and s["published"] == str(n) and s["channel"] == "U_batt"


def test_file_source_refuses_a_mapping_that_does_not_fit(tmp_path):
    """Reasons configure gives for the file source (one line, naming the parameter or column)."""
    with pytest.raises(SourceError, match="file.path = ''"):
        FileConfig(path="")
    with pytest.raises(SourceError, match=r"file.path / file.format: .*log.bin.*pass format csv, tdms or mdf"):
        FileConfig(path=str(tmp_path / "log.bin"))
    with pytest.raises(SourceError, match="follows csv or tdms files"):
        FileConfig(path=str(tmp_path / "log.mf4"))
    with pytest.raises(SourceError, match="file.start_time"):
        FileConfig(path=str(tmp_path / "log.csv"), start_time="yesterday")
    p = tmp_path / "log.csv"
    p.write_text("time [s],pack [V]\n0.0,48.0\n")
    src = FileSource(FileConfig(path=str(p), mapping=LogMapping(voltage="U_batt")))
    with pytest.raises(SourceError) as ei:
        src.open()
    assert "voltage column 'U_batt' not found; columns found: 'time [s]', 'pack [V]'" in str(ei.value)
    src.close()


def test_high_rate_tdms_waveform_goes_out_as_voltage_samples_batches(ros_graph, tmp_path):
    """A 5 kHz waveform channel (wf_start_time, wf_increment): above high_rate_hz the rows go out as
    VoltageSamples batches on the waveform's clock, a segment appended while running included."""
    from nptdms import ChannelObject, GroupObject, TdmsWriter

    from racecar_sim_interfaces.msg import VoltageSamples

    rate, n1, n2 = 5000.0, 7000, 3000
    u = 48.0 + 0.001 * np.arange(n1 + n2) % 1.0
    wf0 = np.datetime64("2025-06-14T10:00:00", "us")
    path = tmp_path / "fast.tdms"
    with TdmsWriter(str(path)) as w:
        w.write_segment([GroupObject("Logger"), ChannelObject("Logger", "ai0", u[:n1], {
            "unit_string": "V", "wf_increment": 1 / rate, "wf_start_offset": 0.0, "wf_start_time": wf0})])
    bridge = ros_graph.add(LoggerBridge(context=ros_graph.context, namespace=NS, parameter_overrides=[
        Parameter("source", value="file"), Parameter("file.path", value=str(path))]))
    probe = ros_graph.node("fast_probe", namespace=NS)
    batches = collect(probe, VoltageSamples, "battery_samples")
    life = Lifecycle(ros_graph, probe)
    assert life.set("configure")
    assert ros_graph.spin_until(lambda: bridge.pub_samples.get_subscription_count() >= 1, timeout=30)
    assert life.set("activate")
    assert ros_graph.spin_until(lambda: sum(len(b.samples) for b in batches) >= n1, timeout=60)
    with TdmsWriter(str(path), mode="a") as w:
        w.write_segment([ChannelObject("Logger", "ai0", u[n1:])])
    assert ros_graph.spin_until(lambda: sum(len(b.samples) for b in batches) >= n1 + n2, timeout=60)
    t0 = int(wf0.astype("datetime64[ns]").astype(np.int64))
    k = 0
    for b in batches:  # each batch on the waveform clock: header stamp = t0 + k / rate
        assert b.sample_period == pytest.approx(1 / rate, rel=1e-9) and b.channel == "voltage"
        assert abs(stamp_ns(b) - (t0 + round(k * 1e9 / rate))) <= 1
        k += len(b.samples)
    assert k == n1 + n2 and [b.sequence for b in batches] == list(range(len(batches)))
    np.testing.assert_allclose(np.concatenate([np.asarray(b.samples) for b in batches]), u, rtol=2e-7)
    assert all(len(b.samples) <= 500 for b in batches)  # batch_s = 0.1 s
