"""Run-time parameter changes as ``ros2 param set`` makes them (the nodes' SetParameters and
GetParameters services): validated on-set (a refused change changes nothing, not the stored value
and not the node's state), applied post-set (an accepted one is the node's state at once);
one helper for every node (nodes.infra.params)."""
import pytest
from conftest import require_rclpy

require_rclpy()

from rcl_interfaces.srv import GetParameters, SetParameters  # noqa: E402
from rclpy.parameter import Parameter, parameter_value_to_python  # noqa: E402

from racecar_sim_ros.cli.common import event_from_args  # noqa: E402
from racecar_sim_ros.cli.main import build_parser  # noqa: E402
from racecar_sim_ros.model import Event  # noqa: E402
from racecar_sim_ros.nodes.filter_node import FilterNode  # noqa: E402
from racecar_sim_ros.nodes.infra.event_params import event_from_parameters  # noqa: E402
from racecar_sim_ros.nodes.infra.params import parameter_rules  # noqa: E402
from racecar_sim_ros.nodes.logger_bridge import LoggerBridge  # noqa: E402
from racecar_sim_ros.nodes.optimizer_node import OptimizerNode  # noqa: E402
from racecar_sim_ros.nodes.sim_node import SimNode  # noqa: E402

pytestmark = pytest.mark.timeout(300)
QUIET = [Parameter("auto_rerun", value=False), Parameter("report_on_start", value=False)]


class ParamClient:
    """``ros2 param set`` / ``get`` against one node, through its parameter services."""

    def __init__(self, graph, node):
        probe = graph.node("param_user")
        name = node.get_fully_qualified_name()
        self.graph = graph
        self.set_client = probe.create_client(SetParameters, f"{name}/set_parameters")
        self.get_client = probe.create_client(GetParameters, f"{name}/get_parameters")

    def set(self, name: str, value):
        req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        return self.graph.call(self.set_client, req).results[0]

    def get(self, name: str):
        res = self.graph.call(self.get_client, GetParameters.Request(names=[name]))
        return parameter_value_to_python(res.values[0])


def test_a_bad_screen_default_is_refused_and_changes_nothing_a_good_one_is_taken(ros_graph):
    node = ros_graph.add(FilterNode(context=ros_graph.context, parameter_overrides=QUIET))
    ros2 = ParamClient(ros_graph, node)
    for name, bad, words in (("output", "torque", "torque"), ("delta", 1.5, "delta = 1.5"),
                             ("threshold_pct", -1.0, "threshold_pct = -1.0")):
        before = ros2.get(name)
        r = ros2.set(name, bad)
        assert not r.successful and words in r.reason, (name, r.reason)
        assert ros2.get(name) == before
    assert ros2.set("output", "energy").successful and ros2.get("output") == "energy"
    assert ros2.set("output", "speed_at_t_star").successful and ros2.set("delta", 0.1).successful
    job = node.run_filter(use_measured=False, timeout_s=240)  # a request without delta runs the new default
    assert job.success, job.message
    assert job.report.output_name == "speed_at_t_star" and job.report.delta == 0.1


def test_a_refused_event_leaves_the_present_event_an_accepted_one_is_applied_at_once(ros_graph):
    node = ros_graph.add(SimNode(context=ros_graph.context, parameter_overrides=[Parameter("autostart", value=False)]))
    ros2 = ParamClient(ros_graph, node)
    event, car = node._event, node.car.params
    r = ros2.set("event.kind", "lap")
    assert not r.successful and "lap" in r.reason
    assert ros2.get("event.kind") == "speed" and node._event == event
    assert ros2.set("event.t_max_s", 300.0).successful and node._event.t_max == 300.0
    event = node._event
    r = ros2.set("publish_rate_hz", 10000.0)  # 300 s at 10 kHz: more samples than a run may hold
    assert not r.successful and "publish_rate_hz" in r.reason and node._event == event
    assert ros2.get("publish_rate_hz") == 100.0
    r = ros2.set("car.eta", 1.5)
    assert not r.successful and "eta" in r.reason and node.car.params == car
    assert ros2.set("event.speed_kmh", 18.0).successful
    assert node._event.target == 18.0 / 3.6 and node._event.kind == "speed"
    assert ros2.set("car.i12", 3.5).successful and node.car.params.i12 == 3.5


def _ours(callbacks) -> list:
    """The callbacks of this package (rclpy's TimeSource adds one of its own for use_sim_time)."""
    return [cb for cb in callbacks if type(getattr(cb, "__self__", None)).__module__.startswith("racecar_sim_ros")]


def test_every_node_has_one_on_set_and_one_post_set_callback_of_its_rules(ros_graph):
    c = ros_graph.context
    nodes = (FilterNode(context=c, parameter_overrides=QUIET), OptimizerNode(context=c),
             SimNode(context=c, parameter_overrides=[Parameter("autostart", value=False)]),
             LoggerBridge(context=c, parameter_overrides=[Parameter("autostart", value=False)]))
    for node in map(ros_graph.add, nodes):
        rules = parameter_rules(node)
        assert _ours(node._on_set_parameters_callbacks) == [rules._on_set], node.get_name()
        assert _ours(node._post_set_parameters_callbacks) == [rules._on_applied], node.get_name()


def test_a_bad_screen_default_at_start_up_is_one_line_and_exit_1(node_process):
    proc = node_process("filter_node", "--ros-args", "-p", "output:=torque")
    assert proc.proc.wait(timeout=120) == 1
    out = proc.output()
    assert "filter_node: error: " in out and "'torque'" in out and "Traceback" not in out, out



#: the event on the command line and the same one as node parameters (issue 27: one vocabulary)
EVENTS = [(["--distance-m", "100"], {"event.kind": "distance", "event.distance_m": 100.0}),
          (["--duration-s", "30"], {"event.kind": "duration", "event.duration_s": 30.0}),
          (["--speed-kmh", "25"], {"event.kind": "speed", "event.speed_kmh": 25.0})]


def test_sim_node_and_filter_node_take_the_event_of_the_command_line_by_the_same_names(ros_graph):
    sim = ros_graph.add(SimNode(context=ros_graph.context, parameter_overrides=[Parameter("autostart", value=False)]))
    flt = ros_graph.add(FilterNode(context=ros_graph.context, parameter_overrides=QUIET))
    clients = [ParamClient(ros_graph, sim), ParamClient(ros_graph, flt)]
    for options, params in EVENTS:
        cli_event = event_from_args(build_parser().parse_args(["simulate", *options]))
        for ros2 in clients:
            for name, value in params.items():
                assert ros2.set(name, value).successful, (name, value)
        assert sim._event == cli_event == event_from_parameters(flt, {}), options
    for ros2 in clients:  # a bad event: one line naming the parameter, the value and what is allowed
        r = ros2.set("event.kind", "lap")
        assert not r.successful and r.reason == "parameter event.kind 'lap' unknown; allowed: speed, distance, duration"
        r = ros2.set("event.distance_m", -1.0)
        assert not r.successful and r.reason == "parameter event.distance_m = -1.0 m: out of range, allowed 0.1 .. 100000.0 m"
        assert ros2.get("event.kind") == "speed"
    assert sim._event == Event.speed_kmh(25.0)


@pytest.mark.parametrize("exe,old,new", [("sim_node", "event.target:=100.0", "event.kind with event.speed_kmh"),
                                         ("filter_node", "event_speed_kmh:=30.0", "event.speed_kmh")])
def test_a_retired_event_parameter_at_start_up_names_the_new_ones(node_process, exe, old, new):
    proc = node_process(exe, "--ros-args", "-p", old)
    assert proc.proc.wait(timeout=120) == 1
    out = proc.output()
    assert f"parameter {old.split(':=')[0]} is retired: use {new}" in out and "Traceback" not in out, out
