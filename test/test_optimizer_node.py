"""optimizer_node on a real rclpy graph: the service, progress topic, bad requests, measured voltage."""
import math

import pytest

from conftest import require_rclpy

require_rclpy()

from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from racecar_sim_interfaces.msg import OptimizerProgress, VoltageEstimate  # noqa: E402
from racecar_sim_interfaces.srv import OptimizeGearRatio  # noqa: E402
from racecar_sim_ros.model import load_car  # noqa: E402
from racecar_sim_ros.analysis.optimize import optimize_gear_ratio  # noqa: E402
from racecar_sim_ros.nodes.optimizer_node import OptimizerNode  # noqa: E402

pytestmark = pytest.mark.timeout(180)
RELIABLE = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture
def optimizer(ros_graph):
    node = ros_graph.add(OptimizerNode(context=ros_graph.context))
    pit = ros_graph.node("pit_laptop")
    progress = []
    pit.create_subscription(OptimizerProgress, "/racecar/optimizer/progress", progress.append, RELIABLE)
    client = pit.create_client(OptimizeGearRatio, "/racecar/optimize_gear_ratio")
    return node, pit, client, progress


def test_gear_ratio_query_matches_the_core(ros_graph, optimizer):
    node, pit, client, progress = optimizer
    ros_graph.spin_for(0.3)
    res = ros_graph.call(client, OptimizeGearRatio.Request(task="time_to_speed", target=40 / 3.6, lower=3.0,
                                                           upper=5.0, method="exact"), timeout=60)
    assert res.success, res.message
    core = optimize_gear_ratio(load_car().params, "time_to_speed", 40 / 3.6, (3.0, 5.0), "exact")
    assert res.optimum_ratio == pytest.approx(core.optimum, abs=1e-6)
    assert res.objective_at_optimum == pytest.approx(core.objective, abs=1e-9)
    assert res.present_ratio == pytest.approx(4.0)
    assert res.gain == pytest.approx(res.objective_at_present - res.objective_at_optimum, abs=1e-9)
    assert res.objective_unit == "s" and res.evaluations == core.evaluations and res.wall_time > 0
    ros_graph.spin_until(lambda: any(p.fraction >= 1.0 for p in progress), timeout=5)
    assert progress and progress[-1].best_x == pytest.approx(core.optimum, abs=1e-6)
    assert all(p.request_id == 1 for p in progress)
    # the sprocket search answers a tooth pair
    res = ros_graph.call(client, OptimizeGearRatio.Request(task="time_over_distance", target=100.0, method="sprocket",
                                                           z1_min=11, z1_max=14, z2_min=40, z2_max=60), timeout=60)
    assert res.success, res.message
    assert 11 <= res.z1 <= 14 and 40 <= res.z2 <= 60
    assert res.optimum_ratio == pytest.approx(res.z2 / res.z1)


@pytest.mark.parametrize("fields, words", [
    (dict(task="fastest_lap"), ["fastest_lap"]),
    (dict(lower=5.0, upper=3.0), ["5", "3"]),
    (dict(lower=-1.0, upper=3.0), ["-1"]),
    (dict(method="genetic"), ["genetic"]),
    (dict(method="sprocket", z1_min=15, z1_max=12, z2_min=40, z2_max=50), ["z1"]),
    (dict(task="time_to_speed", target=200.0), ["720 km/h", "cannot be reached"]),
    (dict(use_measured_voltage=True), ["voltage"]),
])
def test_bad_requests_answer_success_false_and_the_node_stays_up(ros_graph, optimizer, fields, words):
    node, pit, client, progress = optimizer
    req = OptimizeGearRatio.Request(**fields)
    res = ros_graph.call(client, req, timeout=60)
    assert not res.success
    for w in words:
        assert w in res.message, res.message
    ok = ros_graph.call(client, OptimizeGearRatio.Request(task="time_to_speed", lower=3.0, upper=5.0), timeout=60)
    assert ok.success, ok.message


def test_measured_voltage_changes_the_answer(ros_graph, optimizer):
    node, pit, client, progress = optimizer
    pub = ros_graph.node("filter_stand_in").create_publisher(VoltageEstimate, "/racecar/voltage_estimate", RELIABLE)
    ros_graph.spin_for(0.3)
    for k in range(100):
        m = VoltageEstimate()
        m.header.stamp.sec = k // 10
        m.header.stamp.nanosec = (k % 10) * 100_000_000
        m.voltage = 44.0
        m.uncertainty = 0.1
        pub.publish(m)
    assert ros_graph.spin_until(lambda: len(node.voltage.samples) == 100, timeout=10)
    base = ros_graph.call(client, OptimizeGearRatio.Request(task="time_to_speed", lower=3.0, upper=5.0), timeout=60)
    meas = ros_graph.call(client, OptimizeGearRatio.Request(task="time_to_speed", lower=3.0, upper=5.0,
                                                            use_measured_voltage=True), timeout=60)
    assert base.success and meas.success, (base.message, meas.message)
    assert not math.isclose(base.objective_at_optimum, meas.objective_at_optimum, abs_tol=1e-3)
