"""What a ROS 2 user tries works as written (issue 26): the logger bridge in /racecar, its file
source's start time and missing file, parameter ranges named with their units (the same line from
every node that declares the parameter), a refused duplicate that acts on nothing, ``--help`` on
every executable, bounded action feedback, ``service-call`` with nested messages and its exit
codes, and the launch file's params-file check. Real rclpy graphs and the installed executables."""
import ast
import os
import subprocess
import time
from pathlib import Path

import pytest

from conftest import installed_executable, require_rclpy

require_rclpy()

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from logger_bridge_helpers import Lifecycle, status_values  # noqa: E402
from racecar_sim_interfaces.action import OptimizeGearRatio as OptimizeAction  # noqa: E402
from racecar_sim_ros.logs import topics  # noqa: E402
from racecar_sim_ros.nodes.filter_node import FilterNode  # noqa: E402
from racecar_sim_ros.nodes.infra.qos import qos_for  # noqa: E402
from racecar_sim_ros.nodes.infra.runner import StartupError  # noqa: E402
from racecar_sim_ros.nodes.logger_bridge import LoggerBridge  # noqa: E402
from racecar_sim_ros.nodes.optimizer_node import OptimizerNode  # noqa: E402
from racecar_sim_ros.nodes.suite import NODES  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.timeout(300)
NODE_EXES = ("sim_node", "filter_node", "optimizer_node", "logger_bridge")


def _csv(path: Path, rows: int = 50) -> Path:
    path.write_text("time,voltage\n" + "".join(f"{k * 0.01:.2f},{48.0 - k * 0.001:.3f}\n" for k in range(rows)))
    return path


def _set(graph, probe, node: str, name: str, value):
    client = probe.create_client(SetParameters, f"{node}/set_parameters")
    res = graph.call(client, SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()]))
    return res.results[0]


def _one_line_exit_1(exe: str, *args, env) -> str:
    p = subprocess.run([str(installed_executable(exe)), *args], env=env, stdin=subprocess.DEVNULL,
                       capture_output=True, text=True, timeout=200)
    out = (p.stdout + p.stderr).strip()
    assert p.returncode == 1 and "Traceback" not in out and len(out.splitlines()) == 1, f"exit {p.returncode}:\n{out}"
    assert out.startswith(f"{exe}: error: "), out
    return out.removeprefix(f"{exe}: error: ")


# item 10: a time-out is exit 1 (no answer), one line; bad input stays 2 (test_fault_service_call)
def test_service_call_time_out_is_exit_1(ros_env):
    p = subprocess.run([str(installed_executable("racecar_sim")), "service-call", "/racecar/no_such_service",
                        "std_srvs/srv/Trigger", "--timeout-s", "0.5"], env=ros_env, capture_output=True, text=True,
                       timeout=120)
    err = p.stderr.strip().splitlines()
    assert p.returncode == 1 and len(err) == 1 and "/racecar/no_such_service not available within 0.5 s" in err[0], \
        (p.returncode, p.stderr)


def test_service_call_refuses_a_bad_nested_field(ros_env):
    p = subprocess.run([str(installed_executable("racecar_sim")), "service-call", "/racecar/logger_bridge/change_state",
                        "lifecycle_msgs/srv/ChangeState", "{transition: {lable: configure}}"], env=ros_env,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "transition.'lable' unknown; fields: id, label" in p.stderr, (p.returncode, p.stderr)


# item 2: a file in a folder that is not there is refused at configure; a file not there yet is waited for, said
def test_missing_file_path_is_refused_or_waited_for_with_a_warning(ros_graph, tmp_path):
    ns = "/u2"
    typo = tmp_path / "no_such_folder" / "run.csv"
    bridge = ros_graph.add(LoggerBridge(context=ros_graph.context, namespace=ns, parameter_overrides=[
        Parameter("source", value="file"), Parameter("file.path", value=str(typo))]))
    probe = ros_graph.node("u2_probe", namespace=ns)
    life = Lifecycle(ros_graph, probe, f"{ns}/logger_bridge")
    assert not life.set("configure") and life.state() == "unconfigured"
    assert "file.path" in bridge.last_error and str(typo.parent) in bridge.last_error, bridge.last_error
    later = tmp_path / "later.csv"
    assert _set(ros_graph, probe, f"{ns}/logger_bridge", "file.path", str(later)).successful
    statuses = []
    probe.create_subscription(DiagnosticArray, f"{ns}/{topics.BRIDGE_STATUS.name}", statuses.append,
                              qos_for(topics.BRIDGE_STATUS))
    assert life.set("configure") and life.state() == "inactive"
    assert ros_graph.spin_until(lambda: any("waiting for" in status_values(a).get("problem", "") for a in statuses))
    last = status_values(next(a for a in reversed(statuses) if "waiting for" in status_values(a).get("problem", "")))
    assert str(later) in last["problem"] and last["_level"] == 1 and "waiting for" in last["_message"], last


# item 9: file.start_time as an integer (epoch seconds), from -p and from ros2 param set
def test_file_start_time_takes_an_integer(ros_graph, tmp_path):
    ns = "/u9"
    csv = _csv(tmp_path / "log.csv")
    bridge = ros_graph.add(LoggerBridge(context=ros_graph.context, namespace=ns, parameter_overrides=[
        Parameter("source", value="file"), Parameter("file.path", value=str(csv)),
        Parameter("file.start_time", value=1766540000)]))
    probe = ros_graph.node("u9_probe", namespace=ns)
    life = Lifecycle(ros_graph, probe, f"{ns}/logger_bridge")
    assert life.set("configure"), bridge.last_error
    assert bridge.source.cfg.t0_ns == 1766540000 * 10 ** 9
    assert life.set("cleanup")
    assert _set(ros_graph, probe, f"{ns}/logger_bridge", "file.start_time", 1766540100).successful
    assert life.set("configure"), bridge.last_error
    assert bridge.source.cfg.t0_ns == 1766540100 * 10 ** 9


# items 3 and 6: a range refusal names the parameter, the unit and the range; applied only when accepted
def test_event_speed_kmh_range_is_refused_with_unit_and_range(ros_graph):
    ns = "/u6"
    node = ros_graph.add(FilterNode(context=ros_graph.context, namespace=ns, parameter_overrides=[
        Parameter("report_on_start", value=False), Parameter("auto_rerun", value=False)]))
    probe = ros_graph.node("u6_probe", namespace=ns)
    for bad in (-5.0, 0.0):
        r = _set(ros_graph, probe, f"{ns}/filter_node", "event.speed_kmh", bad)
        assert not r.successful
        assert r.reason == f"parameter event.speed_kmh = {bad} km/h: out of range, allowed 0.1 .. 300.0 km/h", r.reason
    assert node.get_parameter("event.speed_kmh").value == 40.0
    assert _set(ros_graph, probe, f"{ns}/filter_node", "event.speed_kmh", 30).successful  # an integer, too
    assert node.get_parameter("event.speed_kmh").value == 30.0
    r = _set(ros_graph, probe, f"{ns}/filter_node", "car.m0", -5.0)
    assert not r.successful and r.reason.startswith("parameter car.m0 = -5.0 kg: out of range, allowed "), r.reason
    m0 = node.car.params.m0
    r = _set(ros_graph, probe, f"{ns}/filter_node", "car.m0", m0 + 10.0)
    assert r.successful and node.car.params.m0 == m0 + 10.0  # applied after acceptance (post-set)


def test_filter_node_refuses_event_speed_kmh_at_start_up(ros_env):
    line = _one_line_exit_1("filter_node", "--ros-args", "-p", "event.speed_kmh:=0.0", env=ros_env)
    assert line == "parameter event.speed_kmh = 0.0 km/h: out of range, allowed 0.1 .. 300.0 km/h", line


# item 3: one bad value in a shared /** file, the same one line from every node that declares it
def test_a_bad_shared_value_gives_every_node_the_same_refusal(ros_env, tmp_path):
    f = tmp_path / "shared.yaml"
    f.write_text("/**:\n  ros__parameters:\n    car.m0: -5.0\n    event.kind: distance\n")
    lines = {exe: _one_line_exit_1(exe, "--ros-args", "--params-file", str(f), env=ros_env) for exe in NODES}
    assert len(set(lines.values())) == 1, lines
    assert lines["sim_node"].startswith("parameter car.m0 = -5.0 kg: out of range, allowed "), lines


# item 4: a refused duplicate publishes no run_result
def test_a_refused_duplicate_sim_node_publishes_nothing(node_process, ros_graph):
    assert ros_graph.wait_for_nodes_gone(["/racecar/sim_node"])
    first = node_process("sim_node", "--ros-args", "-p", "autostart:=false")
    assert first.wait_for_output("no other node named /racecar/sim_node on the graph", timeout=150), first.output()
    probe = ros_graph.node("dup_probe")
    results = []
    probe.create_subscription(String, f"/racecar/{topics.RUN_RESULT.name}", results.append, qos_for(topics.RUN_RESULT))
    second = node_process("sim_node")  # autostart: true
    publishers = []

    def refused() -> bool:
        publishers.append(probe.count_publishers(f"/racecar/{topics.RUN_RESULT.name}"))
        return second.proc.poll() is not None

    ros_graph.spin_until(refused, timeout=200, step=0.05)
    assert second.proc.returncode == 1, second.output()
    assert "another node named /racecar/sim_node" in second.output().strip().splitlines()[-1]
    assert max(publishers) >= 2, "the probe never saw the duplicate's run_result publisher"
    assert results == [], [m.data for m in results]
    assert first.proc.poll() is None and first.stop() == 0, first.output()


# item 4: a refused duplicate logger_bridge with autostart reads and publishes nothing before it refuses
def test_a_refused_duplicate_logger_bridge_with_autostart_publishes_nothing(node_process, ros_graph, tmp_path):
    from sensor_msgs.msg import BatteryState

    bridge = "/racecar/logger_bridge"
    assert ros_graph.wait_for_nodes_gone([bridge])
    first = node_process("logger_bridge")  # unconfigured: it publishes a status, never a battery
    assert first.wait_for_output(f"no other node named {bridge} on the graph", timeout=150), first.output()
    probe = ros_graph.node("dup_probe")
    battery, states = [], []
    probe.create_subscription(BatteryState, topics.full(topics.BATTERY.name), battery.append,
                              qos_for(topics.BATTERY))
    probe.create_subscription(DiagnosticArray, topics.full(topics.BRIDGE_STATUS.name),
                              lambda a: states.append(status_values(a)["state"]), qos_for(topics.BRIDGE_STATUS))
    assert ros_graph.spin_until(lambda: "unconfigured" in states, timeout=60), states
    second = node_process("logger_bridge", "--ros-args", "-p", "source:=file", "-p",
                          f"file.path:={_csv(tmp_path / 'run.csv')}", "-p", "min_subscribers:=0",
                          "-p", "autostart:=true")
    battery_writers = []

    def refused() -> bool:
        battery_writers.append(probe.count_publishers(topics.full(topics.BATTERY.name)))
        return second.proc.poll() is not None

    ros_graph.spin_until(refused, timeout=200, step=0.05)
    assert second.proc.returncode == 1, second.output()
    assert f"another node named {bridge}" in second.output().strip().splitlines()[-1]
    assert "configured: " not in second.output() and "active: reading" not in second.output(), second.output()
    assert (max(battery_writers), battery) == (0, []), (max(battery_writers), len(battery))
    assert set(states) == {"unconfigured"}, states
    assert first.proc.poll() is None and first.stop() == 0, first.output()


def test_the_name_window_in_the_ros_guide_is_the_codes():
    """docs/ros.md's name window, check period, confirmation time and the main job's window are the
    code's (runner, main_job), so the page cannot drift from what a user sees."""
    from racecar_sim_ros.app import main_job
    from racecar_sim_ros.nodes.infra import runner

    text = " ".join((REPO / "docs" / "ros.md").read_text().split())
    assert f"for its first {runner.STARTUP_WINDOW_S:g} s" in text
    assert f"every {runner.NAME_CHECK_PERIOD_S:g} s" in text
    assert f"still there {runner.DUPLICATE_CONFIRM_S:g} s later" in text
    assert f"`{runner.NAME_CHECK_ENV}`, 0.1 .. 60 s" in text
    assert 'env.setdefault(NAME_CHECK_ENV, "0.5")' in Path(main_job.__file__).read_text() and "uses 0.5 s" in text


# item 5: --help and -h print the usage with the parameters (units, defaults) and exit 0
@pytest.mark.parametrize("exe", NODE_EXES)
def test_help_prints_the_parameters_and_exits_0(exe, ros_env):
    for flag in ("--help", "-h"):
        p = subprocess.run([str(installed_executable(exe)), flag], env=ros_env, stdin=subprocess.DEVNULL,
                           capture_output=True, text=True, timeout=200)
        assert p.returncode == 0 and p.stdout.startswith(f"usage: {exe} "), (flag, p.returncode, p.stdout, p.stderr)
        assert f"/racecar/{exe}: parameters" in p.stdout and "record_path" in p.stdout or exe == "logger_bridge"
        assert p.stderr.strip() == "", p.stderr
    expected = {"sim_node": "publish_rate_hz = 100.0: samples per simulated second published on the topics [Hz]; "
                            "1.0 .. 10000.0",
                "filter_node": "event.speed_kmh = 40.0: target speed of event.kind = speed [km/h]; 0.1 .. 300.0",
                "optimizer_node": "feedback_max_hz = 10.0:",
                "logger_bridge": "file.poll_period_s = 0.05: how often the file is checked for new rows [s]"}[exe]
    assert expected in p.stdout, p.stdout


@pytest.mark.parametrize("exe", ["suite", "recorder", "replay", "foxglove_bridge", "racecar_sim"])
def test_help_of_the_other_executables_exits_0(exe, ros_env):
    p = subprocess.run([str(installed_executable(exe)), "--help"], env=ros_env, stdin=subprocess.DEVNULL,
                       capture_output=True, text=True, timeout=200)
    assert p.returncode == 0 and "usage:" in p.stdout, (p.returncode, p.stdout, p.stderr)


# item 8: action feedback at most feedback_max_hz, and the last report always
def test_action_feedback_is_bounded_and_ends_with_the_last_report(ros_graph):
    ns = "/u8"
    ros_graph.add(OptimizerNode(context=ros_graph.context, namespace=ns))
    probe = ros_graph.node("u8_probe", namespace=ns)
    client = ActionClient(probe, OptimizeAction, f"{ns}/{topics.OPTIMIZE_GEAR_RATIO_ACTION}")
    assert ros_graph.spin_until(lambda: client.server_is_ready(), timeout=120)
    feedback = []
    goal = OptimizeAction.Goal(task="time_to_speed", target=40 / 3.6, lower=3.0, upper=5.0, method="annealing", seed=3)
    t0 = time.monotonic()
    sent = client.send_goal_async(goal, feedback_callback=lambda f: feedback.append(f.feedback))
    assert ros_graph.spin_until(sent.done, timeout=120) and sent.result().accepted
    result = sent.result().get_result_async()
    assert ros_graph.spin_until(result.done, timeout=240)
    wall = time.monotonic() - t0
    res = result.result().result
    assert res.success, res.message
    assert ros_graph.spin_until(lambda: feedback and feedback[-1].evaluations == res.evaluations, timeout=60), \
        (len(feedback), feedback[-1] if feedback else None, res.evaluations)
    assert feedback[-1].fraction == 1.0
    assert res.evaluations > 500  # one report per evaluation before: far more than the bound below
    assert len(feedback) <= 2 + 10.0 * wall, (len(feedback), wall)


# item 7: the launch file's nodes and its params-file check (launch itself is not on PyPI)
def test_launch_refuses_a_missing_params_file_and_passes_a_good_one(tmp_path):
    from racecar_sim_ros.nodes.suite import launch_nodes

    missing = tmp_path / "nope.yaml"
    with pytest.raises(StartupError) as e:
        launch_nodes(str(missing), "/racecar")
    assert str(e.value) == f"params file {missing}: no such file"
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    car.m0: [1\n")
    with pytest.raises(StartupError, match="not valid YAML"):
        launch_nodes(str(bad), "/racecar")
    good = tmp_path / "good.yaml"
    good.write_text("/**:\n  ros__parameters:\n    car.m0: 250.0\n")
    specs = launch_nodes(str(good), "/car1")
    assert [s["executable"] for s in specs] == list(NODES)
    assert all(s["parameters"] == [str(good)] and s["namespace"] == "/car1" for s in specs)
    assert all(s["parameters"] == [] and s["namespace"] == "/racecar" for s in launch_nodes("", "/racecar"))


def test_the_launch_file_starts_what_launch_nodes_says():
    """The installed launch file builds its nodes from launch_nodes inside an OpaqueFunction (so a
    raised StartupError is launch's one-line error), from its two arguments."""
    tree = ast.parse((installed_executable("suite").parents[2] / "share/racecar_sim_ros/launch/racecar_sim.launch.py")
                     .read_text())
    calls = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    assert {"OpaqueFunction", "launch_nodes", "Node", "DeclareLaunchArgument"} <= calls, calls
    args = [n.args[0].value for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") ==
            "DeclareLaunchArgument"]
    assert args == ["params_file", "namespace"]
