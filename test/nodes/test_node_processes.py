"""The installed executables start from lib/racecar_sim_ros/ (where `ros2 run` looks), join the
graph and exit cleanly on SIGINT/SIGTERM. (Generic process checks only: what each node
publishes and serves is tested with the node.)"""
import signal
from pathlib import Path

import pytest

from conftest import require_rclpy, wait_until

require_rclpy()

pytestmark = pytest.mark.timeout(90)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
@pytest.mark.parametrize('name', ['sim_node', 'filter_node', 'optimizer_node'])
def test_node_starts_joins_graph_and_exits_cleanly(name, sig, node_process, ros_graph):
    # an earlier test's node of that name must be gone first, or seeing the name proves nothing
    assert ros_graph.wait_for_nodes_gone([f'/racecar/{name}'])
    proc = node_process(name)
    seen = ros_graph.wait_for_nodes([name])
    assert name in seen, f'{name} not discovered on the graph (saw {sorted(seen)}):\n' \
        + proc.output()
    # the event: this process is up (its name guard passed, its signal handlers are in place)
    assert proc.wait_for_output(f'no other node named /racecar/{name} on the graph', timeout=180), proc.output()
    assert proc.proc.poll() is None, f'{name} exited early:\n{proc.output()}'
    rc = proc.stop(sig)
    assert rc == 0, f'{name} exited with {rc} on {sig!r}:\n{proc.output()}'
    assert 'Traceback' not in proc.output(), proc.output()


def test_suite_starts_all_three_nodes(node_process, ros_graph):
    proc = node_process('suite')
    names = ['sim_node', 'filter_node', 'optimizer_node']
    seen = ros_graph.wait_for_nodes(names)
    assert set(names) <= seen, f'saw {sorted(seen)}\n{proc.output()}'

    assert proc.proc.poll() is None, proc.output()
    rc = proc.stop(signal.SIGINT)
    assert rc == 0, proc.output()
    assert 'Traceback' not in proc.output(), proc.output()


def test_suite_stopped_during_startup_exits_cleanly(node_process):
    """A stop while the nodes are still importing is handled, not fatal (signals are blocked
    in the children until their handlers are installed)."""
    proc = node_process('suite', '--only', 'sim_node,optimizer_node')
    # the event: the suite has started its children (they are importing now); not a fixed sleep,
    # which on a loaded machine could hit the suite itself before its handlers are installed
    children = Path(f'/proc/{proc.proc.pid}/task/{proc.proc.pid}/children')
    wait_until(lambda: proc.proc.poll() is not None or len(children.read_text().split()) >= 2, 60, 0.01)
    rc = proc.stop(signal.SIGTERM)
    assert rc == 0, proc.output()
    assert 'Traceback' not in proc.output(), proc.output()


def test_suite_passes_ros_args_and_rejects_unknown_nodes(node_process, ros_graph):
    proc = node_process('suite', '--only', 'sim_node', '--ros-args', '-r', '__ns:=/car7')
    probe = ros_graph.node('probe')

    def found():
        return ('sim_node', '/car7') in probe.get_node_names_and_namespaces()

    assert ros_graph.spin_until(found, timeout=15, step=0.1), \
        f'{probe.get_node_names_and_namespaces()}\n{proc.output()}'
    assert proc.stop() == 0, proc.output()

    bad = node_process('suite', '--only', 'sim_node,nav_node')
    assert bad.proc.wait(30) == 2 and "unknown node(s) ['nav_node']" in bad.output()


def test_suite_namespace_option_and_default(node_process, ros_graph):
    proc = node_process('suite', '--only', 'sim_node', '--namespace', '/car8', '--ros-args', '-p', 'autostart:=false')
    probe = ros_graph.node('probe')
    assert ros_graph.spin_until(lambda: ('sim_node', '/car8') in probe.get_node_names_and_namespaces(),
                                timeout=60, step=0.1), f'{probe.get_node_names_and_namespaces()}\n{proc.output()}'
    assert proc.stop() == 0, proc.output()

    both = node_process('suite', '--namespace', '/a', '--ros-args', '-r', '__ns:=/b')
    assert both.proc.wait(30) == 2 and '--namespace and a __ns remap' in both.output(), both.output()

    default = node_process('suite', '--only', 'optimizer_node')
    assert ros_graph.spin_until(lambda: ('optimizer_node', '/racecar') in probe.get_node_names_and_namespaces(),
                                timeout=60, step=0.1), f'{probe.get_node_names_and_namespaces()}\n{default.output()}'
    assert default.stop() == 0, default.output()


def test_suite_says_which_node_made_its_exit_code_1(node_process, tmp_path):
    """A node that fails makes the suite's exit code 1, and the suite's last line says which node
    and how each ended (a signal shows as "killed by")."""
    missing = tmp_path / 'nope.yaml'
    proc = node_process('suite', '--only', 'sim_node', '--ros-args', '--params-file', str(missing))
    assert proc.proc.wait(150) == 1, proc.output()
    assert proc.wait_for_output('suite: exit code 1: sim_node exited 1 on its own', timeout=30), proc.output()
    assert 'Traceback' not in proc.output(), proc.output()
