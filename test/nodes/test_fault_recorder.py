"""Fault corpus (issue 25), the recorder: a full disk, a FIFO, a raw log or a chunk size out of
range; and (issue 23) the suite's action topics recorded and replayed.

* A recorder writing to a 2 MB tmpfs logged nothing while its writes failed, printed ``error
  while closing node: [Errno 28] No space left on device`` at SIGINT and exited 0, without the
  per-topic accounting. Now the first refused write is an ERROR line and a /diagnostics status
  naming the file and the reason; the recorder stops, prints the accounting, exits 1, and the
  file holds the complete chunks written before.
* A FIFO as the output hung the recorder (SIGINT ignored); ``--chunk-size-kib 0``, ``-5`` and
  ``99999999999`` were accepted. Now each is one line and exit 1 before anything is recorded.
* ``racecar_sim_interfaces/action/..._FeedbackMessage`` "is not available here": the action
  feedback topics were never recorded, and a bag holding them was refused by replay.
"""
import array
import os
import signal
import subprocess

import pytest

from conftest import installed_executable, require_rclpy

require_rclpy()

from action_msgs.msg import GoalStatus, GoalStatusArray  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from std_msgs.msg import UInt8MultiArray  # noqa: E402

from racecar_sim_interfaces.action import OptimizeGearRatio as OptimizeAction  # noqa: E402
from racecar_sim_ros.logs import topics  # noqa: E402
from racecar_sim_ros.logs.mcap_io import McapFormatError, read_messages  # noqa: E402
from racecar_sim_ros.nodes.infra.conversions import interface_class  # noqa: E402
from racecar_sim_ros.nodes.infra.qos import qos_for  # noqa: E402
from racecar_sim_ros.nodes.optimizer_node import OptimizerNode  # noqa: E402
from racecar_sim_ros.nodes.recorder import CHUNK_SIZE_KIB  # noqa: E402

pytestmark = pytest.mark.timeout(300)
DATA = "/fault/data"
PAYLOAD = 20_000  # bytes of random (incompressible) data per message
FEEDBACK_TYPE = "racecar_sim_interfaces/action/OptimizeGearRatio_FeedbackMessage"
ACTION = "/racecar/optimize_gear_ratio"


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB tmpfs (as root; CI runs as root on this kind of machine): a disk that fills."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    got = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)], capture_output=True, text=True)
    if got.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {got.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def _payload(i: int) -> UInt8MultiArray:
    m = UInt8MultiArray()
    m.data = array.array("B", i.to_bytes(4, "little") + os.urandom(PAYLOAD - 4))
    return m


def test_a_full_disk_stops_the_recorder_at_once_with_the_reason(small_disk, node_process, ros_graph):
    out = small_disk / "full.mcap"
    rec = node_process("recorder", str(out), "--topics", DATA, "--chunk-size-kib", "64")
    assert rec.wait_for_output(f"to {out}", timeout=60), rec.output()
    node = ros_graph.node("fault_disk_filler")
    pub = node.create_publisher(UInt8MultiArray, DATA, QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    diags = []
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, diags.append, qos_for(topics.DIAGNOSTICS))
    assert ros_graph.spin_until(lambda: pub.get_subscription_count() >= 1, timeout=60), rec.output()
    sent = []

    def fill() -> bool:  # publish until the recorder stops by itself (the disk holds ~100 of them)
        if rec.proc.poll() is None and len(sent) < 2000:
            pub.publish(_payload(len(sent)))
            sent.append(1)
        return rec.proc.poll() is not None

    assert ros_graph.spin_until(fill, timeout=240), f"still running after {len(sent)} messages:\n{rec.output()}"
    code = rec.stop()
    log = rec.output()
    print(log[-3000:])
    assert code == 1, log
    error = next(ln for ln in log.splitlines() if "ERROR" in ln and "recording stopped" in ln)
    assert str(out) in error and "No space left on device" in error, error
    assert "recording finished" in log and f"{DATA} " in log and "recording INCOMPLETE" in log
    assert "error while closing node" not in log
    # the /diagnostics entry names the file and the reason
    assert ros_graph.spin_until(lambda: any(str(out) in st.message for arr in diags for st in arr.status
                                            if st.level == DiagnosticStatus.ERROR), timeout=30), diags
    errors = [st for arr in diags for st in arr.status if st.level == DiagnosticStatus.ERROR]
    assert "No space left on device" in errors[0].message and errors[0].hardware_id == str(out)
    # finished as far as it can be: complete chunks, intact messages in order, no summary
    with pytest.raises(McapFormatError, match="incomplete"):
        list(read_messages(out))
    got = list(read_messages(out, allow_truncated=True))
    assert got, "no complete chunk was kept"
    msgs = [deserialize_message(m.data, UInt8MultiArray) for m in got]
    assert all(len(m.data) == PAYLOAD for m in msgs)
    assert [int.from_bytes(bytes(m.data[:4]), "little") for m in msgs] == sorted(
        int.from_bytes(bytes(m.data[:4]), "little") for m in msgs)


def _recorder(*args, timeout=120):
    return subprocess.run([str(installed_executable("recorder")), *args], capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)


def test_a_fifo_a_folder_and_a_raw_log_are_refused_before_recording(tmp_path, ros_env):
    fifo = tmp_path / "pipe.mcap"
    os.mkfifo(fifo)
    raw = tmp_path / "run3.csv"
    raw.write_text("time [s],ai0 [V]\n0.0,4.8\n")
    for path, reason in ((fifo, "not a regular file"), (tmp_path, "is a folder"), (raw, "not an MCAP file")):
        got = _recorder(str(path))  # before: the FIFO hung here (and ignored SIGINT)
        lines = got.stderr.strip().splitlines()
        assert got.returncode == 1 and len(lines) == 1 and lines[0].startswith("recorder: error:"), got
        assert str(path) in lines[0] and reason in lines[0], lines
    assert raw.read_text() == "time [s],ai0 [V]\n0.0,4.8\n"


@pytest.mark.parametrize("kib", ["0", "-5", "99999999999"])
def test_the_chunk_size_has_a_range(tmp_path, kib, ros_env):
    out = tmp_path / "x.mcap"
    got = _recorder(str(out), "--chunk-size-kib", kib)
    lines = got.stderr.strip().splitlines()
    assert got.returncode == 1 and len(lines) == 1, got
    lo, hi = CHUNK_SIZE_KIB
    assert f"--chunk-size-kib {kib}" in lines[0] and f"from {lo} to {hi} KiB" in lines[0], lines
    assert not out.exists()


def test_action_feedback_and_status_are_recorded_and_replayed(tmp_path, node_process, ros_graph, ros_env):
    out = tmp_path / "action.mcap"
    rec = node_process("recorder", str(out), "--topics", f"{ACTION}/_action/*")
    ros_graph.add(OptimizerNode(context=ros_graph.context, parameter_overrides=[Parameter("max_workers", value=1)]))
    pit = ros_graph.node("pit_laptop")
    action = ActionClient(pit, OptimizeAction, ACTION)
    assert ros_graph.spin_until(action.server_is_ready, timeout=120)
    for t in ("feedback", "status"):  # before: "not recording ...: ... is not available here"
        assert rec.wait_for_output(f"recording {ACTION}/_action/{t} (", timeout=60), rec.output()
    fb = []
    fut = action.send_goal_async(OptimizeAction.Goal(task="time_to_speed", lower=3.0, upper=5.0, method="exact"),
                                 feedback_callback=fb.append)
    assert ros_graph.spin_until(fut.done, timeout=120) and fut.result().accepted
    handle = fut.result()
    assert ros_graph.spin_until(lambda: fb and fb[-1].feedback.fraction >= 1.0, timeout=180)
    res = handle.get_result_async()
    assert ros_graph.spin_until(res.done, timeout=180) and res.result().status == GoalStatus.STATUS_SUCCEEDED
    # the recorder holds every feedback the client saw, and the final status
    feedback_topic, status_topic = f"{ACTION}/_action/feedback", f"{ACTION}/_action/status"
    assert rec.stop(signal.SIGINT) == 0 and "recording complete" in rec.output(), rec.output()
    assert "not available here" not in rec.output()
    got = list(read_messages(out))
    fbs = [m for m in got if m.topic == feedback_topic]
    sts = [m for m in got if m.topic == status_topic]
    assert fbs and fbs[0].type_name == FEEDBACK_TYPE and sts[0].type_name == "action_msgs/msg/GoalStatusArray"
    decoded = [deserialize_message(m.data, interface_class(FEEDBACK_TYPE)) for m in fbs]
    assert len(decoded) == len(fb)
    assert all(bytes(d.goal_id.uuid) == bytes(handle.goal_id.uuid) for d in decoded)
    assert decoded[-1].feedback.fraction == fb[-1].feedback.fraction == 1.0
    last = deserialize_message(sts[-1].data, GoalStatusArray).status_list
    assert [s.status for s in last if bytes(s.goal_info.goal_id.uuid) == bytes(handle.goal_id.uuid)] == \
        [GoalStatus.STATUS_SUCCEEDED]
    # replay reads them back onto the graph (before: the whole bag refused, "not available here")
    reader = ros_graph.node("feedback_reader")
    replayed = []
    reader.create_subscription(interface_class(FEEDBACK_TYPE), "/replayed" + feedback_topic, replayed.append,
                               QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE))
    replay = subprocess.Popen([str(installed_executable("replay")), str(out), "--rate", "0", "--topics",
                               feedback_topic, status_topic, "--wait-for", "/replayed" + feedback_topic,
                               "--ros-args", "-r", f"{feedback_topic}:=/replayed{feedback_topic}"],
                              env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert ros_graph.spin_until(lambda: replay.poll() is not None and len(replayed) >= len(fbs), timeout=180), \
        (len(replayed), replay.poll())
    text = replay.stdout.read()
    assert replay.returncode == 0, text
    assert f"{feedback_topic} {len(fbs)}" in text and f"{status_topic} {len(sts)}" in text, text
    assert [bytes(m.goal_id.uuid) for m in replayed] == [bytes(d.goal_id.uuid) for d in decoded]
    assert [m.feedback.fraction for m in replayed] == [d.feedback.fraction for d in decoded]


@pytest.mark.parametrize("type_name", [
    f"racecar_sim_interfaces/action/{a}_{part}" for a in ("RunFilter", "OptimizeGearRatio")
    for part in ("Goal", "Result", "Feedback", "FeedbackMessage", "SendGoal_Request", "SendGoal_Response",
                 "GetResult_Request", "GetResult_Response", "SendGoal_Event", "GetResult_Event")
] + [f"racecar_sim_interfaces/srv/{s}_{part}" for s in ("RunFilter", "OptimizeGearRatio")
     for part in ("Request", "Response", "Event")])
def test_the_schema_of_every_action_and_service_message_has_the_generated_fields(type_name):
    """The ros2msg text written for the messages rosidl makes from .action / .srv files names the
    fields of the generated class, in its order (what a reader decodes the CDR bytes with)."""
    from racecar_sim_ros.logs.mcap_io import SEPARATOR, ros2_schema_text

    text = ros2_schema_text(type_name).split(SEPARATOR)[0]
    fields = [line.split("#")[0].split() for line in text.splitlines()]
    names = [f[1] for f in fields if len(f) >= 2 and "=" not in f[1] and not (len(f) > 2 and f[2].startswith("="))]
    assert names == list(interface_class(type_name).get_fields_and_field_types()), text
