"""The installed executables start from lib/racecar_sim_ros/ (where `ros2 run` looks), join the
graph and exit cleanly on SIGINT/SIGTERM."""
import signal
import time

import pytest

from conftest import require_rclpy

require_rclpy()

from racecar_sim_interfaces.srv import OptimizeGearRatio, RunFilter  # noqa: E402

pytestmark = pytest.mark.timeout(90)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
@pytest.mark.parametrize('name', ['sim_node', 'filter_node', 'optimizer_node'])
def test_node_starts_joins_graph_and_exits_cleanly(name, sig, node_process, ros_graph):
    proc = node_process(name)
    assert proc.wait_for_output(f'{name} 0.1.0 started'), proc.output()
    seen = ros_graph.wait_for_nodes([name])
    assert name in seen, f'{name} not discovered on the graph (saw {sorted(seen)})'
    rc = proc.stop(sig)
    assert rc == 0, f'{name} exited with {rc} on {sig!r}:\n{proc.output()}'
    out = proc.output()
    assert 'shutting down' in out, out
    assert 'Traceback' not in out, out


def test_suite_starts_all_three_nodes(node_process, ros_graph):
    proc = node_process('suite')
    names = ['sim_node', 'filter_node', 'optimizer_node']
    seen = ros_graph.wait_for_nodes(names)
    assert set(names) <= seen, f'saw {sorted(seen)}\n{proc.output()}'

    # the services answer with success/message (never an exception across the wire)
    client_node = ros_graph.node('pit_laptop')
    res = ros_graph.call(client_node.create_client(OptimizeGearRatio, 'optimize_gear_ratio'),
                         OptimizeGearRatio.Request(task='time_to_speed', target=10.0,
                                                   lower=2.0, upper=6.0))
    assert isinstance(res.success, bool) and res.message
    res = ros_graph.call(client_node.create_client(RunFilter, 'run_filter'),
                         RunFilter.Request(output='event_time'))
    assert isinstance(res.success, bool) and res.message

    rc = proc.stop(signal.SIGINT)
    assert rc == 0, proc.output()
    assert proc.output().count('shutting down') == 3, proc.output()
    assert 'Traceback' not in proc.output(), proc.output()


def test_suite_stopped_during_startup_exits_cleanly(node_process):
    """A stop while the nodes are still importing is handled, not fatal (signals are blocked
    in the children until their handlers are installed)."""
    proc = node_process('suite', '--only', 'sim_node,optimizer_node')
    time.sleep(0.2)
    rc = proc.stop(signal.SIGTERM)
    assert rc == 0, proc.output()
    assert proc.output().count('shutting down') == 2, proc.output()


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
