"""sim_node on a real rclpy graph: topics, the start service, parameters, recording, measured voltage."""
import json
import math

import numpy as np
import pytest

from conftest import require_rclpy

require_rclpy()

from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from geometry_msgs.msg import TwistStamped  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import BatteryState  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from racecar_sim_interfaces.msg import VehicleState, VoltageEstimate  # noqa: E402
from racecar_sim_ros.model import Event, MeasuredVoltage, load_car, simulate  # noqa: E402
from racecar_sim_ros.logs.mcap_io import read_messages  # noqa: E402
from racecar_sim_ros.nodes.sim_node import SimNode  # noqa: E402

pytestmark = pytest.mark.timeout(120)
RELIABLE = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _sim(ros_graph, **params):
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return ros_graph.add(SimNode(context=ros_graph.context, parameter_overrides=overrides))


def _listen(ros_graph):
    got = {"state": [], "vel": [], "cur": [], "clock": [], "result": []}
    n = ros_graph.node("listener")
    n.create_subscription(VehicleState, "/racecar/state", got["state"].append, RELIABLE)
    n.create_subscription(TwistStamped, "/racecar/velocity", got["vel"].append, RELIABLE)
    n.create_subscription(BatteryState, "/racecar/motor_current", got["cur"].append, RELIABLE)
    n.create_subscription(Clock, "/clock", got["clock"].append, QoSProfile(depth=5000))
    n.create_subscription(String, "/racecar/run_result", got["result"].append, LATCHED)
    # discovery as an event: every subscription is matched to its publisher (not "0.5 s passed")
    assert ros_graph.spin_until(lambda: all(s.get_publisher_count() >= 1 for s in n.subscriptions), timeout=60), \
        {s.topic_name: s.get_publisher_count() for s in n.subscriptions}
    return n, got


def test_run_on_demand_publishes_the_core_result(ros_graph, tmp_path):
    path = tmp_path / "sim.mcap"
    node = _sim(ros_graph, autostart=False, **{"event.kind": "distance", "event.distance_m": 100.0,
                                                "record_path": str(path), "publish_rate_hz": 50.0})
    listener, got = _listen(ros_graph)
    client = listener.create_client(Trigger, "/racecar/sim_node/start")
    res = ros_graph.call(client, Trigger.Request(), timeout=60)
    assert res.success, res.message
    assert "100 m:" in res.message
    expected = simulate(load_car().params, Event.distance(100), record_dt=0.02)
    n = expected.t.size
    assert ros_graph.spin_until(lambda: min(len(got[k]) for k in ("state", "vel", "cur", "clock")) >= n
                                and len(got["result"]) >= 1, timeout=120)
    # nothing more may arrive: the run is over and we hold what sim_node counted as published
    sent = {"state": "/racecar/state", "vel": "/racecar/velocity", "cur": "/racecar/motor_current", "clock": "/clock"}
    assert ros_graph.spin_until(lambda: not node.busy and all(
        len(got[k]) == node.delivery.counts()[t]["published"] for k, t in sent.items()), timeout=120), \
        ({k: len(got[k]) for k in sent}, node.delivery.counts())
    states = got["state"]
    assert len(states) == n and len(got["vel"]) == n and len(got["cur"]) == n
    v = np.array([m.v for m in states])
    assert np.allclose(v, expected["v"], rtol=0, atol=1e-9)
    assert states[-1].s == pytest.approx(100.0, abs=0.5)
    assert got["cur"][10].current == pytest.approx(-expected["I"][10])
    assert got["vel"][-1].twist.linear.x == pytest.approx(states[-1].v)
    # stamps are simulation time, and /clock follows them
    assert states[25].header.stamp.sec + states[25].header.stamp.nanosec * 1e-9 == pytest.approx(expected.t[25])
    assert len(got["clock"]) == n
    summary = json.loads(got["result"][-1].data)
    assert summary["reached"] and summary["event_time_s"] == pytest.approx(expected.event_time)
    node.close()
    rec = {}
    for m in read_messages(path):
        rec[m.topic] = rec.get(m.topic, 0) + 1
    assert rec["/racecar/state"] == n and rec["/racecar/velocity"] == n and rec["/clock"] == n
    assert rec["/racecar/run_result"] == 1


def test_parameters_are_validated_and_the_node_stays_up(ros_graph):
    node = _sim(ros_graph, autostart=False)
    # range from the descriptor
    r = node.set_parameters([Parameter("car.eta", value=1.5)])[0]
    assert not r.successful
    # physical consistency from the core: mu_c > mu_s
    r = node.set_parameters([Parameter("car.mu_c", value=0.95)])[0]
    assert not r.successful and "mu_c" in r.reason and "mu_s" in r.reason
    # wrong type
    r = node.set_parameters([Parameter("car.m0", value="heavy")])[0]
    assert not r.successful and "type" in r.reason.lower()
    assert node.get_parameter("car.m0").value == pytest.approx(247.7)
    r = node.set_parameters([Parameter("event.kind", value="lap")])[0]
    assert not r.successful and "lap" in r.reason
    # a good change is taken and used by the next run
    assert node.set_parameters([Parameter("car.i12", value=3.5)])[0].successful
    result = node.start_run()
    assert result.event_time == pytest.approx(simulate(load_car().params.replace(i12=3.5), Event.speed_kmh(40)).event_time)
    descr = node.describe_parameter("car.m0")
    assert "kg" in descr.description and descr.floating_point_range[0].to_value == 1e4


def test_measured_voltage_estimates_replace_the_battery_model(ros_graph):
    node = _sim(ros_graph, autostart=False, **{"event.kind": "distance", "event.distance_m": 100.0})
    pub = ros_graph.node("filter_stand_in").create_publisher(VoltageEstimate, "/racecar/voltage_estimate", RELIABLE)
    assert ros_graph.spin_until(lambda: pub.get_subscription_count() >= 1, timeout=60)  # sim_node is matched
    ts = np.arange(0.0, 12.0, 0.1)
    us = 46.0 - 3.0 * ts / 12.0
    for t, u in zip(ts, us):
        m = VoltageEstimate()
        m.header.stamp.sec = 1000 + int(t)
        m.header.stamp.nanosec = int(round((t - int(t)) * 1e9))
        m.voltage = float(u)
        m.uncertainty = 0.05
        pub.publish(m)
    bad = VoltageEstimate()
    bad.voltage = float("nan")
    assert ros_graph.spin_until(lambda: len(node.voltage.samples) == ts.size, timeout=60)
    pub.publish(bad)  # ignored with a warning, not fatal
    assert ros_graph.spin_until(lambda: node.voltage.received == ts.size + 1, timeout=60)  # it arrived
    assert len(node.voltage.samples) == ts.size
    r = node.start_run()
    expected = simulate(load_car().params, Event.distance(100), supply=MeasuredVoltage(ts, us))
    assert r.event_time == pytest.approx(expected.event_time, abs=1e-9)
    assert r.event_time != pytest.approx(simulate(load_car().params, Event.distance(100)).event_time, abs=1e-3)
    assert not math.isnan(r.event_time)


def test_an_integer_is_taken_where_a_double_parameter_is_meant(ros_graph):
    node = _sim(ros_graph, autostart=False, **{"car.m0": 250})  # an INTEGER override (as -p car.m0:=250 gives)
    assert node.get_parameter("car.m0").value == 250.0 and isinstance(node.get_parameter("car.m0").value, float)
    assert node.car.params.m0 == 250.0
    r = node.set_parameters([Parameter("car.i12", value=4)])[0]
    assert r.successful, r.reason
    assert node.get_parameter("car.i12").value == 4.0 and node.car.params.i12 == 4.0
    r = node.set_parameters([Parameter("car.i12", value=True)])[0]  # still typed: a bool is not a number here
    assert not r.successful and node.get_parameter("car.i12").value == 4.0


def test_in_a_namespace_topics_and_the_recording_move_with_it(ros_graph, tmp_path):
    path = tmp_path / "car1.mcap"
    overrides = [Parameter(k, value=v) for k, v in {"record_path": str(path), "event.kind": "distance",
                                                    "event.distance_m": 20.0, "publish_rate_hz": 50.0}.items()]
    node = ros_graph.add(SimNode(context=ros_graph.context, cli_args=["--ros-args", "-r", "__ns:=/car1"],
                                 parameter_overrides=overrides))  # autostart: runs at once
    assert node.get_fully_qualified_name() == "/car1/sim_node"
    assert ros_graph.spin_until(lambda: not node.busy, timeout=120)
    node.close()
    recorded = {m.topic for m in read_messages(path)}
    assert {"/car1/state", "/car1/velocity", "/car1/run_result", "/clock"} <= recorded, recorded
    assert not any(t.startswith("/racecar/") for t in recorded), recorded
