"""What the replay tests share: the installed ``replay`` executable started as a process (as a
user starts it) into a real rclpy graph, a BatteryState log written with the package's MCAP
writer, and a subscriber that keeps the voltages it gets. Import it after ``require_rclpy()``."""
import subprocess

from rclpy.serialization import serialize_message
from sensor_msgs.msg import BatteryState

from conftest import installed_executable
from racecar_sim_ros.logs import topics
from racecar_sim_ros.logs.mcap_io import McapRecorder
from racecar_sim_ros.nodes.infra.qos import qos_for

BATTERY = topics.full(topics.BATTERY.name)
REPLAY = str(installed_executable("replay"))


def write_battery_log(path, log_times_ns, voltages=None, topic=BATTERY, chunk_size=4096):
    """A BatteryState log: message k (in file order) has log time ``log_times_ns[k]``, stamped so,
    and voltage ``voltages[k]`` (default: k); small chunks, so a log of a few hundred messages
    has many."""
    voltages = range(len(log_times_ns)) if voltages is None else voltages
    with McapRecorder(path, chunk_size=chunk_size) as rec:
        rec.add_topic(topic, "sensor_msgs/msg/BatteryState")
        for ns, u in zip(log_times_ns, voltages, strict=True):
            m = BatteryState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(ns), 10**9)
            m.voltage = float(u)
            rec.write(topic, serialize_message(m), log_time_ns=int(ns))
    return path


def listen(ros_graph, topic=BATTERY) -> list:
    """The voltages a subscriber of ``topic`` gets, in order of arrival."""
    got = []
    ros_graph.node("listener").create_subscription(BatteryState, topic, lambda m: got.append(m.voltage),
                                                   qos_for(topics.BATTERY))
    return got


def start_replay(*args, env) -> subprocess.Popen:
    """``replay ARGS`` as a process, its output read as text through pipes."""
    return subprocess.Popen([REPLAY, *map(str, args)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def run_replay(*args, env, timeout=120) -> subprocess.CompletedProcess:
    """``replay ARGS`` to its end (a refusal: exit code and one line on stderr)."""
    return subprocess.run([REPLAY, *map(str, args)], env=env, capture_output=True, text=True, timeout=timeout)


def replay_into(ros_graph, got, n, *args, env, wait_for=BATTERY, timeout=180):
    """Run ``replay ARGS --wait-for WAIT_FOR`` (it waits for our subscriber) while spinning until it
    exited and ``got`` holds ``n``; returns (exit code, stdout, stderr)."""
    proc = start_replay(*args, "--wait-for", wait_for, env=env)
    try:
        ros_graph.spin_until(lambda: proc.poll() is not None and len(got) >= n, timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
    out, err = proc.communicate(timeout=30)
    return proc.returncode, out, err
