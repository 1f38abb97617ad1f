"""Faults of optimizer_node (issue 16): no request may vanish; a measured series from two
publishers, or too short for the event, never gives success.

* A burst of 20 concurrent gear-ratio requests: before, 11-15 were answered and the rest never
  reached the node (clients timed out); now 20 responses, each an answer or success=false "busy".
* Two publishers of one estimate source (e.g. two filter_nodes with the same name): before, the
  node restarted its series at every back-jump (1014 times) and answered success=True from a
  series of one or two estimates; now success=false naming the problem, until one stream is left.
* A measured series shorter than the event: before, success=True with the last value held; now
  success=false saying how long the series is and how long it would need to be.
"""
import math

import pytest
import yaml

from conftest import require_rclpy

require_rclpy()

from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from racecar_sim_interfaces.msg import VoltageEstimate  # noqa: E402
from racecar_sim_interfaces.srv import OptimizeGearRatio  # noqa: E402
from racecar_sim_ros.analysis.optimize import OptimizeRequest, default_config_path, run_request  # noqa: E402
from racecar_sim_ros.measured import EstimateCollector, VoltageSeries  # noqa: E402
from racecar_sim_ros.model import load_car  # noqa: E402
from racecar_sim_ros.nodes.optimizer_node import OptimizerNode  # noqa: E402

pytestmark = pytest.mark.timeout(240)
RELIABLE = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
NAME = "/racecar/optimize_gear_ratio"
TTS = dict(task="time_to_speed", lower=3.0, upper=5.0)  # 40 km/h: 4.60 s for the Table 1 car


# --- the collector (measured layer, no ROS) ------------------------------------------------------
def feed(collector, stamps_s, volts, source="battery", seqs=None):
    seqs = seqs or [None] * len(stamps_s)
    for t, u, q in zip(stamps_s, volts, seqs):
        collector.add(source, int(round(t * 1e9)), u, 0.1, publisher_seq=q)


def test_collector_one_stream_and_a_new_log_are_consistent():
    c = EstimateCollector()
    feed(c, [k * 0.01 for k in range(300)], [48.0] * 300, seqs=range(1, 301))
    assert c.problem() is None and len(c.samples) == 300
    feed(c, [k * 0.01 for k in range(50)], [47.0] * 50, seqs=range(301, 351))  # the log replayed again
    assert c.problem() is None and len(c.samples) == 50 and c.history["battery"].restarts == 1
    # a restarted filter_node (its sequence numbers start again, the stamps continue): the list is kept
    feed(c, [0.5 + k * 0.01 for k in range(20)], [47.0] * 20, seqs=range(1, 21))
    assert c.problem() is None and len(c.samples) == 70 and c.history["battery"].publisher_changes == 1


def test_collector_two_publishers_of_one_source_are_inconsistent_until_one_stream_is_left():
    c = EstimateCollector()
    a = [k * 0.01 for k in range(200)]
    for k, t in enumerate(a):  # the same stamps from two publishers (one log, two filter_nodes)
        feed(c, [t, t], [44.0, 52.0], seqs=[k + 1, k + 1])
    h = c.history["battery"]
    assert h.restarts == 200 and len(c.samples) <= 2
    problem = c.problem()
    assert problem and "inconsistent" in problem and "went back in time 200 times" in problem
    assert "two publishers" in problem
    feed(c, a, [44.0] * 200, seqs=range(201, 401))  # one of them replays the log again, alone
    assert c.problem() is None and len(c.samples) == 200 and {u for _, u, _ in c.samples} == {44.0}
    feed(c, a[:30], [45.0] * 30, seqs=range(401, 431))  # and once more: a new log, not two publishers
    assert c.problem() is None and len(c.samples) == 30


def test_collector_interleaved_publishers_with_increasing_stamps_are_told_by_their_sequence_numbers():
    c = EstimateCollector()
    for k in range(100):  # two logs whose stamps happen to interleave in time order
        feed(c, [k * 0.02, k * 0.02 + 0.01], [44.0, 52.0], seqs=[k + 1, k + 1])
    assert c.history["battery"].restarts == 0
    problem = c.problem()
    assert problem and "changed publisher" in problem and "inconsistent" in problem
    assert len({u for _, u, _ in c.samples}) == 1  # never a mixture of the two streams


# --- the node ------------------------------------------------------------------------------------
@pytest.fixture
def small_config(tmp_path):
    """config/optimization.yaml with an annealing budget of 150 evaluations (~1 s): the burst's
    two accepted requests end soon."""
    cfg = yaml.safe_load(default_config_path().read_text())
    cfg["annealing"]["max_evaluations"] = 150
    path = tmp_path / "optimization.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


@pytest.fixture
def optimizer(ros_graph, small_config):
    node = ros_graph.add(OptimizerNode(context=ros_graph.context, parameter_overrides=[
        Parameter("optimization_file", value=str(small_config))]))
    pit = ros_graph.node("pit_laptop")
    client = pit.create_client(OptimizeGearRatio, NAME)
    assert ros_graph.spin_until(client.service_is_ready, timeout=30)
    yield node, pit, client
    node.close()


def test_a_burst_of_20_requests_gets_20_responses(ros_graph, optimizer):
    node, pit, _ = optimizer
    clients = [pit.create_client(OptimizeGearRatio, NAME) for _ in range(20)]
    assert ros_graph.spin_until(lambda: all(c.service_is_ready() for c in clients), timeout=30)
    futures = [c.call_async(OptimizeGearRatio.Request(method="annealing", **TTS)) for c in clients]
    assert ros_graph.spin_until(lambda: all(f.done() for f in futures), timeout=180), \
        f"{sum(f.done() for f in futures)} of 20 answered"
    answers = [f.result() for f in futures]
    ok = [a for a in answers if a.success]
    busy = [a for a in answers if not a.success]
    print(f"burst of 20: {len(ok)} answered, {len(busy)} refused at once: {busy[0].message if busy else ''}")
    assert len(ok) + len(busy) == 20 and len(ok) >= 2 and busy
    for a in ok:
        assert 3.0 < a.optimum_ratio < 5.0 and a.evaluations > 0
    for a in busy:
        assert a.message.startswith("busy: 2 requests running (max_workers = 2); try again or use the action"), \
            a.message
        assert a.wall_time < 1.0  # refused at once, not after waiting
    assert node.requests == 20


def _publish_until_received(ros_graph, node, pairs):
    """Publish (publisher, stamp s, V) in order, waiting for each message to arrive (so two
    publishers really interleave at the subscriber)."""
    for pub, t, u in pairs:
        m = VoltageEstimate(voltage=float(u), uncertainty=0.1, source="battery")
        m.header.stamp.sec, m.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
        n = node.voltage.received
        pub.publish(m)
        assert ros_graph.spin_until(lambda: node.voltage.received > n, timeout=60)


@pytest.fixture
def two_filter_nodes(ros_graph):
    """Two publishers of /racecar/voltage_estimate in nodes both named /racecar/filter_node."""
    nodes = [Node("filter_node", namespace="/racecar", context=ros_graph.context) for _ in range(2)]
    for n in nodes:
        ros_graph.executor.add_node(n)
    pubs = [n.create_publisher(VoltageEstimate, "voltage_estimate", RELIABLE) for n in nodes]
    yield pubs
    for n in nodes:
        ros_graph.executor.remove_node(n)
        n.destroy_node()


@pytest.mark.parametrize("offset_s", [0.0, 0.025], ids=["same-stamps", "interleaved-stamps"])
def test_two_publishers_of_one_source_never_give_success(ros_graph, optimizer, two_filter_nodes, offset_s):
    node, pit, client = optimizer
    a, b = two_filter_nodes
    # matched, not only seen on the graph: the first message published must arrive
    assert ros_graph.spin_until(lambda: a.get_subscription_count() >= 1 and b.get_subscription_count() >= 1, timeout=60)
    stamps = [k * 0.05 for k in range(200)]  # 10 s of estimates: covers the 4.6 s event
    _publish_until_received(ros_graph, node, [x for t in stamps for x in ((a, t, 44.0), (b, t + offset_s, 52.0))])
    res = ros_graph.call(client, OptimizeGearRatio.Request(use_measured_voltage=True, **TTS), timeout=60)
    print(f"two publishers ({offset_s} s apart): success={res.success}: {res.message}")
    assert not res.success
    for words in ("inconsistent", "'battery'", "two publishers", "filter_node"):
        assert words in res.message, res.message
    assert ("went back in time" if offset_s == 0 else "changed publisher") in res.message
    # one publisher left, the log replayed again: one stream, and the answer is that stream's
    _publish_until_received(ros_graph, node, [(a, t, 44.0) for t in stamps])
    res = ros_graph.call(client, OptimizeGearRatio.Request(use_measured_voltage=True, **TTS), timeout=60)
    assert res.success, res.message
    ref = VoltageSeries.from_estimates([int(round(t * 1e9)) for t in stamps], [44.0] * 200, [0.1] * 200)
    core = run_request(OptimizeRequest(**TTS), load_car().params, supply=ref.supply)
    assert res.optimum_ratio == pytest.approx(core.optimum, abs=1e-9)


def test_a_measured_series_shorter_than_the_event_never_gives_success(ros_graph, optimizer):
    node, pit, client = optimizer
    pub = ros_graph.node("filter_stand_in").create_publisher(VoltageEstimate, "/racecar/voltage_estimate", RELIABLE)
    assert ros_graph.spin_until(lambda: pub.get_subscription_count() >= 1, timeout=60)  # matched: nothing lost
    _publish_until_received(ros_graph, node, [(pub, k * 0.05, 46.0) for k in range(40)])  # 1.95 s
    res = ros_graph.call(client, OptimizeGearRatio.Request(use_measured_voltage=True, **TTS), timeout=60)
    print(f"short series: success={res.success}: {res.message}")
    assert not res.success
    assert "covers 1.95 s" in res.message and "4.60 s" in res.message and "at least 4.60 s" in res.message
    # an event the series covers is answered: speed 1.5 s after the start
    ok = ros_graph.call(client, OptimizeGearRatio.Request(task="speed_at_time", target=1.5, lower=3.0, upper=5.0,
                                                          use_measured_voltage=True), timeout=60)
    assert ok.success and math.isfinite(ok.objective_at_optimum), ok.message
