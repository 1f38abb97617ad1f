"""Round trips with the project's own types on a real rclpy graph (in-process executor)."""
import math
import time

import pytest

from conftest import require_rclpy

require_rclpy()

from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from racecar_sim_interfaces.msg import VehicleState, VoltageSamples  # noqa: E402
from racecar_sim_interfaces.srv import OptimizeGearRatio  # noqa: E402

pytestmark = pytest.mark.timeout(60)

TASKS = ('time_to_speed', 'time_over_distance', 'speed_at_distance', 'speed_at_time')


def _echo_optimizer(request, response):
    """A small real server: answers from the request (never raises across the wire)."""
    t0 = time.perf_counter()
    if request.task not in TASKS:
        response.success = False
        response.message = f'task: {request.task!r} not one of {", ".join(TASKS)}'
        return response
    if not request.lower < request.upper:
        response.success = False
        response.message = f'bounds: lower={request.lower} must be < upper={request.upper}'
        return response
    response.success = True
    response.optimum_ratio = 0.5 * (request.lower + request.upper)
    response.z1 = request.z1_min
    response.z2 = request.z2_max
    response.present_ratio = request.lower
    response.objective_at_optimum = request.target / response.optimum_ratio
    response.objective_at_present = request.target / response.present_ratio
    response.gain = response.objective_at_present - response.objective_at_optimum
    response.objective_unit = 's' if request.task.startswith('time') else 'm/s'
    response.evaluations = request.seed % 1000
    response.message = f'{request.task}/{request.method}'
    response.wall_time = time.perf_counter() - t0
    return response


def test_service_round_trip(ros_graph):
    server = ros_graph.node('echo_optimizer')
    server.create_service(OptimizeGearRatio, 'optimize_gear_ratio', _echo_optimizer)
    client = ros_graph.node('pit_laptop').create_client(OptimizeGearRatio, 'optimize_gear_ratio')

    req = OptimizeGearRatio.Request(task='time_over_distance', target=75.0, lower=2.0, upper=6.0,
                                    method='exact', z1_min=11, z1_max=15, z2_min=40, z2_max=65,
                                    use_measured_voltage=True, seed=123456, tolerance=1e-6)
    res = ros_graph.call(client, req)
    assert res.success, res.message
    assert res.message == 'time_over_distance/exact'
    assert res.optimum_ratio == 4.0
    assert (res.z1, res.z2) == (11, 65)
    assert res.objective_at_optimum == pytest.approx(75.0 / 4.0)
    assert res.gain == pytest.approx(75.0 / 2.0 - 75.0 / 4.0)
    assert res.objective_unit == 's' and res.evaluations == 456
    assert 0.0 <= res.wall_time < 1.0

    bad = ros_graph.call(client, OptimizeGearRatio.Request(task='fastest', lower=1.0, upper=2.0))
    assert not bad.success and "'fastest'" in bad.message


def _full_state(k):
    """A VehicleState with every field set to a distinct value."""
    msg = VehicleState()
    msg.header.stamp.sec = 12 + k
    msg.header.stamp.nanosec = 345_000_000
    msg.header.frame_id = 'car'
    for i, (name, typ) in enumerate(VehicleState.get_fields_and_field_types().items()):
        if typ == 'double':
            setattr(msg, name, (i + 1) * 1.25 + k)
        elif typ == 'boolean':
            setattr(msg, name, bool((i + k) % 2))
    return msg


def test_vehicle_state_pub_sub_round_trip(ros_graph):
    qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    received = []
    sub_node = ros_graph.node('listener')
    sub_node.create_subscription(VehicleState, 'vehicle_state', received.append, qos)
    pub = ros_graph.node('sim').create_publisher(VehicleState, 'vehicle_state', qos)
    assert ros_graph.spin_until(lambda: pub.get_subscription_count() > 0), 'no subscriber matched'

    sent = [_full_state(k) for k in range(5)]
    for msg in sent:
        pub.publish(msg)
    assert ros_graph.spin_until(lambda: len(received) >= len(sent)), f'got {len(received)}/5'
    assert received == sent  # every field, in order


def test_voltage_samples_pub_sub_round_trip(ros_graph):
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    received = []
    ros_graph.node('filter').create_subscription(VoltageSamples, 'battery/samples',
                                                 received.append, qos)
    pub = ros_graph.node('logger_bridge').create_publisher(VoltageSamples, 'battery/samples', qos)
    assert ros_graph.spin_until(lambda: pub.get_subscription_count() > 0), 'no subscriber matched'

    n = 5000  # 0.1 s at 50 kS/s
    samples = [48.0 + 0.001 * (i % 100) for i in range(n)]
    samples[17] = float('nan')
    msg = VoltageSamples(sequence=2**63 + 5, channel='ai0', sample_period=1 / 50_000,
                         unit='V', samples=samples)
    msg.header.stamp.sec = 1_700_000_000
    msg.header.frame_id = 'ni9239'
    pub.publish(msg)
    assert ros_graph.spin_until(lambda: received), 'VoltageSamples not received'

    got = received[0]
    assert got.sequence == 2**63 + 5 and got.channel == 'ai0' and got.unit == 'V'
    assert got.sample_period == 1 / 50_000
    assert got.header.stamp.sec == 1_700_000_000 and got.header.frame_id == 'ni9239'
    assert len(got.samples) == n and math.isnan(got.samples[17])
    expected = [x for i, x in enumerate(msg.samples) if i != 17]
    assert [x for i, x in enumerate(got.samples) if i != 17] == expected  # float32, bit-exact
