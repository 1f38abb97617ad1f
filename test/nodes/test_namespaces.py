"""Relative names: a namespace moves a whole suite (one per car); /racecar is the default; /clock
and /diagnostics stay global; a replayed log moves into another namespace."""
import pytest

from conftest import require_rclpy

require_rclpy()

from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import BatteryState  # noqa: E402

from racecar_sim_interfaces.msg import VoltageEstimate  # noqa: E402
from racecar_sim_ros.logs import topics  # noqa: E402
from racecar_sim_ros.logs.mcap_io import McapRecorder  # noqa: E402
from racecar_sim_ros.nodes.infra.qos import qos_for  # noqa: E402
from racecar_sim_ros.nodes.replay import Replayer  # noqa: E402
from racecar_sim_ros.nodes.sim_node import SimNode  # noqa: E402

pytestmark = pytest.mark.timeout(300)
NODES = ('sim_node', 'filter_node', 'optimizer_node')


def test_relocate_moves_suite_topics_and_keeps_global_ones():
    assert topics.relocate('/racecar/battery', '/car1') == '/car1/battery'
    assert topics.relocate('/car2/filter/status', 'car1') == '/car1/filter/status'
    assert topics.relocate('/racecar/measured/velocity', '/car1/') == '/car1/measured/velocity'
    for name in ('/clock', '/diagnostics', '/tf', '/racecar/not_ours'):
        assert topics.relocate(name, '/car1') == name
    for ns in (None, '', '/'):  # a node's default namespace: as recorded
        assert topics.relocate('/racecar/battery', ns) == '/racecar/battery'
    assert topics.relative('/car1/battery') == 'battery' and topics.relative('/clock') is None


def test_nodes_default_to_racecar_and_an_ns_remap_moves_every_name(ros_graph):
    default = ros_graph.add(SimNode(context=ros_graph.context,
                                    parameter_overrides=[Parameter('autostart', value=False)]))
    car1 = ros_graph.add(SimNode(context=ros_graph.context, cli_args=['--ros-args', '-r', '__ns:=/car1'],
                                 parameter_overrides=[Parameter('autostart', value=False)]))
    assert default.get_fully_qualified_name() == '/racecar/sim_node'
    assert car1.get_fully_qualified_name() == '/car1/sim_node'
    probe = ros_graph.node('probe')

    def names(ns):
        pubs = {t for t, _ in probe.get_publisher_names_and_types_by_node('sim_node', ns)}
        srvs = {s for s, _ in probe.get_service_names_and_types_by_node('sim_node', ns)}
        subs = {t for t, _ in probe.get_subscriber_names_and_types_by_node('sim_node', ns)}
        return pubs, srvs, subs

    def both_seen():
        return all('/clock' in names(ns)[0] for ns in ('/racecar', '/car1'))

    assert ros_graph.spin_until(both_seen, timeout=15), (names('/racecar'), names('/car1'))
    for ns in ('/racecar', '/car1'):
        pubs, srvs, subs = names(ns)
        for t in (topics.VELOCITY, topics.STATE, topics.MOTOR_CURRENT, topics.RUN_RESULT):
            assert f'{ns}/{t.name}' in pubs, (ns, pubs)
        assert '/clock' in pubs  # global
        assert f'{ns}/sim_node/start' in srvs, srvs
        assert f'{ns}/{topics.VOLTAGE_ESTIMATE.name}' in subs, subs
    assert not any(t.startswith('/racecar/') for t in names('/car1')[0]), names('/car1')[0]


def _estimates(ros_graph, node, ns):
    got = []
    node.create_subscription(VoltageEstimate, f'{ns}/{topics.VOLTAGE_ESTIMATE.name}', got.append,
                             qos_for(topics.VOLTAGE_ESTIMATE))
    return got


def test_two_suites_in_two_namespaces_each_filter_sees_only_its_own_voltage(node_process, ros_graph):
    quiet = ['-p', 'autostart:=false', '-p', 'report_on_start:=false', '-p', 'auto_rerun:=false']
    suites = [node_process('suite', '--namespace', '/car1', '--ros-args', *quiet),
              node_process('suite', '--ros-args', '-r', '__ns:=/car2', *quiet)]  # the same, spelled as a remap
    probe = ros_graph.node('probe')
    want = {(n, ns) for n in NODES for ns in ('/car1', '/car2')}
    ok = ros_graph.spin_until(lambda: want <= set(probe.get_node_names_and_namespaces()), timeout=180, step=0.1)
    assert ok, f'{sorted(probe.get_node_names_and_namespaces())}\n' + '\n'.join(s.output()[-3000:] for s in suites)

    volts = {'/car1': 48.0, '/car2': 40.0}
    n = 300  # 0.3 s of log at 1 kHz
    pubs = {ns: probe.create_publisher(BatteryState, f'{ns}/{topics.BATTERY.name}', qos_for(topics.BATTERY))
            for ns in volts}
    got = {ns: _estimates(ros_graph, probe, ns) for ns in volts}
    assert ros_graph.spin_until(lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()), timeout=60), \
        {ns: p.get_subscription_count() for ns, p in pubs.items()}
    for k in range(n):
        for ns, u in volts.items():
            m = BatteryState()
            m.header.stamp.sec = 1000 + k // 1000
            m.header.stamp.nanosec = (k % 1000) * 1_000_000
            m.voltage = u
            pubs[ns].publish(m)

    # one estimate per 10 ms of log time: the last one counts every sample but the last <= 10
    def all_counted():
        return all(g and g[-1].samples_accepted >= n - 10 for g in got.values())

    assert ros_graph.spin_until(all_counted, timeout=60), \
        {ns: (len(g), g[-1].samples_accepted if g else None) for ns, g in got.items()}
    for ns, u in volts.items():
        est = got[ns]
        # only its own samples: at most n accepted (not 2n), every estimate at its own voltage
        # (the other car's samples have the same stamps: they would count as duplicates)
        last = est[-1]
        assert n - 10 <= last.samples_accepted <= n, (ns, last)
        assert last.samples_rejected_duplicate == last.samples_rejected_order == last.samples_rejected_nan == 0, last
        assert all(abs(e.voltage - u) < 0.5 for e in est), (ns, [e.voltage for e in est][:5])
    # the other services of each suite are in its namespace too (waited for: a node is on the graph
    # before its services are; optimizer_node offers them once its kernels are loaded)
    expected = {f'{ns}/{s}' for ns in volts for s in (topics.OPTIMIZE_GEAR_RATIO, topics.RUN_FILTER, 'sim_node/start')}
    ros_graph.spin_until(lambda: expected <= {s for s, _ in probe.get_service_names_and_types()}, timeout=120)
    services = {s for s, _ in probe.get_service_names_and_types()}
    for ns in volts:
        for s in (topics.OPTIMIZE_GEAR_RATIO, topics.RUN_FILTER, 'sim_node/start'):
            assert f'{ns}/{s}' in services, (ns, s, sorted(services))
    for s in suites:
        assert s.stop() == 0, s.output()[-3000:]
        assert 'Traceback' not in s.output(), s.output()[-3000:]


def test_a_replayed_log_moves_into_another_namespace(ros_graph, tmp_path):
    path = tmp_path / 'log.mcap'
    n = 50
    with McapRecorder(path) as rec:
        rec.add_topic('/racecar/battery', topics.BATTERY.type)
        for k in range(n):
            m = BatteryState()
            m.header.stamp.nanosec = k * 1_000_000
            m.voltage = 47.0
            rec.write('/racecar/battery', serialize_message(m), 1_000_000_000 + k * 1_000_000)
    got = []
    probe = ros_graph.node('probe')
    probe.create_subscription(BatteryState, '/car1/battery', got.append, qos_for(topics.BATTERY))
    replay = ros_graph.add(Replayer(str(path), rate=0.0, clock=False, namespace='/car1', context=ros_graph.context))
    assert replay.pubs['/racecar/battery'].topic_name == '/car1/battery'
    assert ros_graph.spin_until(lambda: replay.pubs['/racecar/battery'].get_subscription_count() >= 1, timeout=15)
    assert probe.count_publishers('/racecar/battery') == 0  # nothing stays in the recorded namespace
    replay.run()
    assert ros_graph.spin_until(lambda: len(got) >= n, timeout=30), len(got)
    assert len(got) == n and all(m.voltage == 47.0 for m in got)
    # without a namespace the log replays where it was recorded
    same = ros_graph.add(Replayer(str(path), rate=0.0, clock=False, context=ros_graph.context))
    assert same.pubs['/racecar/battery'].topic_name == '/racecar/battery'
