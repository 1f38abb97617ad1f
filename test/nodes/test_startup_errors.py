"""Bad start-up input of each kind gives one line ``<exe>: error: ...`` naming the file or the
parameter, exit code 1 and no traceback (the installed executables, as child processes); an integer
is taken where a double is meant; a second node of the same full name refuses to start (or, when
it appears later, is an ERROR on /diagnostics)."""
import subprocess

import pytest

from conftest import installed_executable, require_rclpy

require_rclpy()

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rcl_interfaces.msg import ParameterType  # noqa: E402
from rcl_interfaces.srv import GetParameters  # noqa: E402

from racecar_sim_ros.logs import topics  # noqa: E402
from racecar_sim_ros.nodes.infra.qos import qos_for  # noqa: E402
from racecar_sim_ros.nodes.infra.runner import NameGuard  # noqa: E402

pytestmark = pytest.mark.timeout(180)


def _fails_with_one_line(ros_env, exe, *ros_args, expect=()):
    """Run ``exe --ros-args ...``; it must exit 1 printing exactly one line; returns that line."""
    p = subprocess.run([str(installed_executable(exe)), '--ros-args', *ros_args], env=ros_env,
                       stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=150)
    out = (p.stdout + p.stderr).strip()
    assert p.returncode == 1, f'exit {p.returncode}:\n{out}'
    assert 'Traceback' not in out, out
    lines = out.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f'{exe}: error: '), out
    for text in expect:
        assert text in lines[0], (text, lines[0])
    return lines[0]


def test_missing_params_file(ros_env, tmp_path):
    missing = tmp_path / 'nope.yaml'
    _fails_with_one_line(ros_env, 'sim_node', '--params-file', str(missing), expect=(str(missing), 'no such file'))


def test_malformed_params_file_names_the_file_and_the_line(ros_env, tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    car.m0: [250.0\n    car.eta: 0.9\n')
    line = _fails_with_one_line(ros_env, 'filter_node', '--params-file', str(bad), expect=(str(bad), 'YAML'))
    assert 'line ' in line


def test_params_file_that_is_not_a_ros_params_file(ros_env, tmp_path):
    flat = tmp_path / 'flat.yaml'
    flat.write_text('car.m0: 250.0\n')  # valid YAML, but no <node>: ros__parameters:
    _fails_with_one_line(ros_env, 'optimizer_node', '--params-file', str(flat), expect=(str(flat), 'ros__parameters'))


def test_bad_override_rule(ros_env):
    _fails_with_one_line(ros_env, 'sim_node', '-p', 'car.m0', expect=("'-p car.m0'", 'NAME:=VALUE'))


@pytest.mark.parametrize('exe', ['sim_node', 'filter_node', 'optimizer_node'])
def test_unknown_car_parameter_is_refused(ros_env, exe):
    _fails_with_one_line(ros_env, exe, '-p', 'car.no_such:=1.0',
                         expect=('car.no_such', f'/racecar/{exe}', 'unknown parameter'))


def test_unknown_car_key_in_a_params_file_with_a_suggestion(ros_env, tmp_path):
    f = tmp_path / 'typo.yaml'
    f.write_text('/**:\n  ros__parameters:\n    car.m00: 250.0\n    event.kind: distance\n')
    # sim_node has event.*: event.kind is fine, the typo is not
    _fails_with_one_line(ros_env, 'sim_node', '--params-file', str(f), expect=('car.m00', 'did you mean car.m0'))


def test_wrong_type(ros_env):
    _fails_with_one_line(ros_env, 'filter_node', '-p', 'car.m0:=heavy',
                         expect=('parameter car.m0', "'heavy'", 'string', 'double'))


def test_out_of_range(ros_env):
    _fails_with_one_line(ros_env, 'optimizer_node', '-p', 'car.eta:=1.5', expect=('car.eta', '1.5', 'out of range'))


def test_a_bad_track_is_refused_naming_the_parameter_and_what_is_allowed(ros_env):
    _fails_with_one_line(ros_env, 'sim_node', '-p', 'track:=moon',
                         expect=("parameter track = 'moon'", "allowed '' (the straight event)", 'eco_loop'))


def test_bad_car_file(ros_env, tmp_path):
    missing = tmp_path / 'no_car.yaml'
    _fails_with_one_line(ros_env, 'sim_node', '-p', f'car_file:={missing}', expect=(str(missing),))


def test_bad_remap_and_unknown_ros_argument(ros_env):
    _fails_with_one_line(ros_env, 'sim_node', '-r', '__ns:=car1', expect=('__ns:=car1', '/car1'))
    _fails_with_one_line(ros_env, 'filter_node', '--no-such-flag', expect=('unknown ROS argument', '--no-such-flag'))


def test_an_integer_is_taken_where_a_double_is_meant(node_process, ros_graph, tmp_path):
    f = tmp_path / 'ints.yaml'
    f.write_text('/**:\n  ros__parameters:\n    car.i12: 4\n')
    proc = node_process('sim_node', '--ros-args', '--params-file', str(f), '-p', 'car.m0:=250',
                        '-p', 'autostart:=false')
    client = ros_graph.node('probe').create_client(GetParameters, '/racecar/sim_node/get_parameters')
    res = ros_graph.call(client, GetParameters.Request(names=['car.m0', 'car.i12']), timeout=90)
    assert [v.type for v in res.values] == [ParameterType.PARAMETER_DOUBLE] * 2, proc.output()
    assert [v.double_value for v in res.values] == [250.0, 4.0]
    assert proc.proc.poll() is None and 'error' not in proc.output(), proc.output()
    assert proc.stop() == 0, proc.output()


def test_a_second_node_of_the_same_name_refuses_to_start(node_process, ros_graph):
    # the event, not luck: an earlier test's filter_node has left the graph before the first starts
    assert ros_graph.wait_for_nodes_gone(['/racecar/filter_node'])
    first = node_process('filter_node', '--ros-args', '-p', 'report_on_start:=false')
    assert first.wait_for_output('no other node named /racecar/filter_node on the graph', timeout=120), \
        first.output()
    errors = []

    def on_diag(msg):
        errors.extend(s for s in msg.status if s.level == DiagnosticStatus.ERROR and
                      s.name == 'racecar_sim: /racecar/filter_node name')

    probe = ros_graph.node('probe')
    probe.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, on_diag, qos_for(topics.DIAGNOSTICS))
    second = node_process('filter_node', '--ros-args', '-p', 'report_on_start:=false')
    # normally the second one refuses at once; when its discovery is slower than the start-up
    # window, both report the duplicate as an ERROR on /diagnostics instead
    assert ros_graph.spin_until(lambda: second.proc.poll() is not None or errors, timeout=120, step=0.1), \
        second.output()
    if second.proc.poll() is not None:
        out = second.output().strip().splitlines()
        assert second.proc.returncode == 1 and 'Traceback' not in second.output(), second.output()
        assert out[-1].startswith('filter_node: error: another node named /racecar/filter_node is already running'), \
            second.output()
    else:
        assert 'another' in errors[0].message or 'other node' in errors[0].message, errors[0]
    assert first.proc.poll() is None, first.output()  # the node that was there first keeps running
    assert first.stop() == 0, first.output()


def test_name_guard_refuses_within_the_window_and_reports_a_late_duplicate(ros_graph):
    """The same rule in one process (deterministic): a duplicate seen within the window is a
    refusal; one that appears later is an ERROR on /diagnostics, and an OK when it is gone."""
    early = ros_graph.node('guarded', namespace='/t1')
    ros_graph.node('guarded', namespace='/t1')
    guard = NameGuard(early, window_s=600.0)
    assert ros_graph.spin_until(lambda: guard.refusal is not None, timeout=60)
    assert '/t1/guarded' in guard.refusal and '__ns' in guard.refusal

    node = ros_graph.node('guarded', namespace='/t2')
    late = NameGuard(node, window_s=0.0)
    levels = []
    probe = ros_graph.node('probe')
    probe.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name,
                              lambda m: levels.extend(s.level for s in m.status if s.name.endswith('/t2/guarded name')),
                              qos_for(topics.DIAGNOSTICS))
    assert ros_graph.spin_until(lambda: not late._in_window, timeout=60)
    assert ros_graph.spin_until(lambda: probe.count_publishers(topics.DIAGNOSTICS.name) >= 1, timeout=60)
    dup = ros_graph.node('guarded', namespace='/t2')
    assert ros_graph.spin_until(lambda: DiagnosticStatus.ERROR in levels, timeout=60), levels
    assert late.refusal is None and late.duplicate
    ros_graph.executor.remove_node(dup)
    ros_graph._nodes.remove(dup)
    dup.destroy_node()
    assert ros_graph.spin_until(lambda: levels and levels[-1] == DiagnosticStatus.OK, timeout=60), levels
    assert not late.duplicate


def test_a_params_section_without_the_namespace_is_pointed_out(node_process, tmp_path):
    """``sim_node:`` is /sim_node; the node is /racecar/sim_node, so rcl skips the section: said at start."""
    f = tmp_path / 'old_style.yaml'
    f.write_text('sim_node:\n  ros__parameters:\n    car.m0: 260.0\n')
    proc = node_process('sim_node', '--ros-args', '--params-file', str(f), '-p', 'autostart:=false')
    assert proc.wait_for_output("name it '/**/sim_node' or '/racecar/sim_node'", timeout=120), proc.output()
    assert proc.proc.poll() is None and proc.stop() == 0, proc.output()
