"""MCAP recording: ROS 2 profile round trip with an independent reader, killed and foreign files."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from conftest import require_rclpy

from racecar_sim_ros.logs.mcap_io import McapFormatError, McapRecorder, read_messages, summarize


def _state(i):
    from racecar_sim_interfaces.msg import VehicleState
    m = VehicleState()
    m.header.stamp.sec = i // 100
    m.header.stamp.nanosec = (i % 100) * 10_000_000
    m.t = i * 0.01
    m.v = 0.1 * i
    m.current = 200.0 - i * 0.01
    m.sliding_b = bool(i % 2)
    return m


def test_round_trip_read_by_mcap_ros2(tmp_path):
    require_rclpy()
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import BatteryState
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = tmp_path / "run.mcap"
    with McapRecorder(path, chunk_size=16 * 1024) as rec:
        rec.add_topic("/racecar/state", "racecar_sim_interfaces/msg/VehicleState")
        rec.add_topic("/battery", "sensor_msgs/msg/BatteryState")
        for i in range(2000):
            rec.write("/racecar/state", serialize_message(_state(i)), log_time_ns=1_000_000 * i)
            if i % 10 == 0:
                b = BatteryState()
                b.voltage = 48.0 - i * 1e-3
                rec.write("/battery", serialize_message(b), log_time_ns=1_000_000 * i + 1)
    assert rec.counts == {"/racecar/state": 2000, "/battery": 200}
    # independent reader: mcap-ros2-support decodes with the recorded ros2msg schemas
    with open(path, "rb") as f:
        msgs = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    states = [m for m in msgs if m[1].topic == "/racecar/state"]
    batts = [m for m in msgs if m[1].topic == "/battery"]
    assert len(states) == 2000 and len(batts) == 200
    assert states[1234][3].v == pytest.approx(123.4)
    assert states[1235][3].sliding_b is True
    assert batts[5][3].voltage == pytest.approx(47.95, abs=1e-5)
    assert states[0][0].encoding == "ros2msg" and states[0][1].message_encoding == "cdr"
    s = summarize(path)
    assert s["/racecar/state"]["count"] == 2000 and s["/battery"]["type"] == "sensor_msgs/msg/BatteryState"


WRITER = textwrap.dedent("""
    import sys, time
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import BatteryState
    from racecar_sim_ros.logs.mcap_io import McapRecorder
    rec = McapRecorder(sys.argv[1], chunk_size=8 * 1024)
    rec.add_topic('/battery', 'sensor_msgs/msg/BatteryState')
    n = int(sys.argv[2])
    for i in range(n):
        b = BatteryState(); b.voltage = float(i)
        rec.write('/battery', serialize_message(b), log_time_ns=i)
    print('WROTE', n, len(serialize_message(BatteryState())), flush=True)
    time.sleep(60)
""")


def test_killed_recorder_loses_at_most_the_last_chunk(tmp_path, ros_env):
    require_rclpy()
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path), "5000"], stdout=subprocess.PIPE,
                            text=True, env=ros_env)
    line = proc.stdout.readline()
    assert line.startswith("WROTE"), line
    n, size = int(line.split()[1]), int(line.split()[2])
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    with pytest.raises(McapFormatError, match="incomplete"):
        list(read_messages(path))
    got = [m for m in read_messages(path, allow_truncated=True)]
    per_chunk = 8 * 1024 // size + 1
    print(f"written {n}, readable {len(got)}, messages per chunk ~{per_chunk}")
    assert n - per_chunk <= len(got) < n
    assert [int(m.log_time_ns) for m in got] == list(range(len(got)))  # in order, none missing


def test_foreign_and_broken_files_are_refused(tmp_path):
    from mcap.writer import Writer
    p = tmp_path / "json.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="test")
        sid = w.register_schema("Foo", "jsonschema", b"{}")
        ch = w.register_channel("/foo", "json", sid)
        w.add_message(ch, log_time=1, data=json.dumps({"a": 1}).encode(), publish_time=1)
        w.finish()
    with pytest.raises(McapFormatError, match="not ROS 2"):
        list(read_messages(p))
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello world, not an mcap file")
    with pytest.raises(McapFormatError, match="not an MCAP file"):
        list(read_messages(junk))
    with pytest.raises(McapFormatError, match="no such file"):
        list(read_messages(tmp_path / "missing.mcap"))


def _battery_log(path, log_times_ns, first=0, chunk_size=4096):
    """BatteryState messages; message k (file order) has voltage first + k."""
    require_rclpy()
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import BatteryState

    with McapRecorder(path, chunk_size=chunk_size) as rec:
        rec.add_topic("/battery", "sensor_msgs/msg/BatteryState")
        for k, ns in enumerate(log_times_ns):
            b = BatteryState()
            b.voltage = float(first + k)
            rec.write("/battery", serialize_message(b), log_time_ns=ns)
    return path


def _voltages(msgs):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import BatteryState

    return [deserialize_message(m.data, BatteryState).voltage for m in msgs]


def test_file_order_is_the_order_of_the_file_and_log_order_sorts(tmp_path):
    order = [0, 1, 2, 5, 3, 4, 6, 9, 7, 8] * 1 + list(range(10, 400))  # late arrivals at the start
    path = _battery_log(tmp_path / "late.mcap", [k * 1000 for k in order], chunk_size=512)
    assert _voltages(read_messages(path, order="file")) == [float(k) for k in range(len(order))]
    log = list(read_messages(path))  # default: log time
    assert [m.log_time_ns for m in log] == sorted(k * 1000 for k in order)
    assert _voltages(log)[3:6] == [4.0, 5.0, 3.0]
    with pytest.raises(McapFormatError, match="order 'time'"):
        list(read_messages(path, order="time"))


def test_a_rosbag2_folder_reads_its_files_in_the_listed_order(tmp_path):
    bag = tmp_path / "bag"
    bag.mkdir()
    _battery_log(bag / "z_0.mcap", [k * 10 for k in range(50)])  # listed first, sorts last by name
    _battery_log(bag / "a_1.mcap", [k * 10 + 5 for k in range(50)], first=50)  # overlaps in time
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  storage_identifier: mcap\n"
                                       "  relative_file_paths: [z_0.mcap, a_1.mcap]\n")
    assert _voltages(read_messages(bag, order="file")) == [float(k) for k in range(100)]
    merged = list(read_messages(bag))
    assert [m.log_time_ns for m in merged] == sorted(m.log_time_ns for m in merged)
    assert _voltages(merged)[:4] == [0.0, 50.0, 1.0, 51.0]
    assert summarize(bag)["/battery"]["count"] == 100


@pytest.mark.parametrize("meta,fragment", [
    (None, "without metadata.yaml is not a rosbag2 folder"),
    ("rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n  relative_file_paths: [x.db3]\n",
     "storage 'sqlite3'; only 'mcap' is read"),
    ("rosbag2_bagfile_information:\n  relative_file_paths: [gone.mcap]\n", "lists gone.mcap, not in the folder"),
    ("rosbag2_bagfile_information: [\n", "not a rosbag2 metadata.yaml"),
])
def test_bad_rosbag2_folders_are_refused_with_the_reason(tmp_path, meta, fragment):
    bag = tmp_path / "bag"
    bag.mkdir()
    if meta is not None:
        (bag / "metadata.yaml").write_text(meta)
    with pytest.raises(McapFormatError, match=None) as e:
        list(read_messages(bag))
    assert fragment in str(e.value)


def test_metadata_round_trip(tmp_path):
    from racecar_sim_ros.logs.mcap_io import read_metadata

    path = tmp_path / "meta.mcap"
    with McapRecorder(path) as rec:
        rec.add_topic("/battery", "sensor_msgs/msg/BatteryState")
        rec.write("/battery", b"\x00\x01\x00\x00" + bytes(60), log_time_ns=1)
        rec.add_metadata("racecar_sim_ros.recording", {"complete": "true", "/battery.received": 1})
    assert read_metadata(path) == {"racecar_sim_ros.recording": {"complete": "true", "/battery.received": "1"}}
    with pytest.raises(McapFormatError, match="closed"):
        rec.add_metadata("late", {})
