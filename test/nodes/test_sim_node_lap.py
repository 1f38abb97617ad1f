"""sim_node's lap mode on a real rclpy graph (issue 28): with ``track`` set it runs laps of the
track, the track arrives as a latched nav_msgs/Path (also to a subscriber that comes late), the
car's Odometry poses lie on the track, the signal topics are as today; a bad ``track`` is
refused naming the parameter, the value and what is allowed."""
import json

import numpy as np
import pytest

from conftest import require_rclpy

require_rclpy()

from rclpy.parameter import Parameter  # noqa: E402
from nav_msgs.msg import Odometry, Path  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from racecar_sim_interfaces.msg import VehicleState  # noqa: E402
from racecar_sim_ros.logs import topics  # noqa: E402
from racecar_sim_ros.model import load_car  # noqa: E402
from racecar_sim_ros.model.laps import simulate_lap  # noqa: E402
from racecar_sim_ros.model.track import STATION_STEP_M, load_track  # noqa: E402
from racecar_sim_ros.nodes.infra.qos import qos_for  # noqa: E402
from racecar_sim_ros.nodes.sim_node import SimNode  # noqa: E402

pytestmark = pytest.mark.timeout(240)
RATE_HZ = 20.0


def _sim(ros_graph, **params):
    return ros_graph.add(SimNode(context=ros_graph.context,
                                 parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]))


def _distance_to_polyline(px, py, x, y) -> np.ndarray:
    """The distance of each point (px, py) to the polyline through (x, y)."""
    ax, ay, dx, dy = x[:-1], y[:-1], np.diff(x), np.diff(y)
    d2 = np.maximum(dx * dx + dy * dy, 1e-300)
    out = np.empty(len(px))
    for k, (u, v) in enumerate(zip(px, py)):
        t = np.clip(((u - ax) * dx + (v - ay) * dy) / d2, 0.0, 1.0)
        out[k] = np.sqrt(np.min((ax + t * dx - u) ** 2 + (ay + t * dy - v) ** 2))
    return out


def test_a_lap_publishes_the_pose_on_the_track_and_the_track_latched(ros_graph):
    _sim(ros_graph, autostart=False, track="oval", publish_rate_hz=RATE_HZ)
    got = {"odom": [], "state": [], "result": []}
    n = ros_graph.node("listener")
    n.create_subscription(Odometry, "/racecar/odom", got["odom"].append, qos_for(topics.ODOM))
    n.create_subscription(VehicleState, "/racecar/state", got["state"].append, qos_for(topics.STATE))
    n.create_subscription(String, "/racecar/run_result", got["result"].append, qos_for(topics.RUN_RESULT))
    assert ros_graph.spin_until(lambda: all(s.get_publisher_count() >= 1 for s in n.subscriptions), timeout=60)
    res = ros_graph.call(n.create_client(Trigger, "/racecar/sim_node/start"), Trigger.Request(), timeout=120)
    track = load_track("oval")
    lap = simulate_lap(load_car().params, track)
    assert res.success and res.message == lap.summary(), res.message
    samples = int(np.ceil(lap.rows["t"][-1] * RATE_HZ)) + 1  # every 1/RATE_HZ s and the end
    assert ros_graph.spin_until(lambda: len(got["odom"]) >= samples and len(got["state"]) >= samples
                                and got["result"], timeout=180)
    summary = json.loads(got["result"][-1].data)
    assert summary["track"] == track.name and summary["event_time_s"] == lap.time and summary["energy_J"] == lap.energy
    odom, state = got["odom"], got["state"]
    assert len(odom) == len(state) == samples
    x, y, heading = track.plan()
    px = np.array([m.pose.pose.position.x for m in odom])
    py = np.array([m.pose.pose.position.y for m in odom])
    assert np.ptp(py) > 40.0  # a loop, not the straight event's x = s
    assert _distance_to_polyline(px, py, x, y).max() < 1e-6  # on the track's own (station) resolution
    s = np.array([m.s for m in state])
    near = np.argmin(np.hypot(px[:, None] - x[None, :], py[:, None] - y[None, :]), axis=1)
    assert np.abs(track.s[near] - np.mod(s, track.length)).max() <= STATION_STEP_M  # where the car is along it
    yaw = np.array([2 * np.arctan2(m.pose.pose.orientation.z, m.pose.pose.orientation.w) for m in odom])
    turn = np.angle(np.exp(1j * (yaw - heading[near])))
    assert np.abs(turn).max() <= STATION_STEP_M / 25.0 + 1e-9  # within one station of the 25 m turns
    assert [m.twist.twist.linear.x for m in odom] == [m.v for m in state]
    assert state[-1].e_cons == pytest.approx(lap.final_state["E_cons"], rel=1e-3)
    assert odom[-1].header.stamp == state[-1].header.stamp
    # the track, latched: a subscriber that comes after the run still gets it
    late, paths = ros_graph.node("late_viewer"), []
    late.create_subscription(Path, "/racecar/track", paths.append, qos_for(topics.TRACK))
    assert ros_graph.spin_until(lambda: paths, timeout=60)
    poses = paths[0].poses
    assert paths[0].header.frame_id == odom[0].header.frame_id == "track" and len(poses) == track.s.size
    assert [p.pose.position.x for p in poses] == x.tolist() and [p.pose.position.y for p in poses] == y.tolist()


def test_a_bad_track_or_lap_parameter_is_refused_and_the_node_stays_up(ros_graph):
    node = _sim(ros_graph, autostart=False)
    r = node.set_parameters([Parameter("track", value="moon")])[0]
    assert not r.successful and "\n" not in r.reason
    for w in ("parameter track = 'moon'", "allowed", "'' (the straight event)", "eco_loop"):
        assert w in r.reason, (w, r.reason)
    r = node.set_parameters_atomically([Parameter("track", value="slalom"), Parameter("lap.laps", value=2)])
    assert not r.successful and "lap.laps = 2" in r.reason and "open track" in r.reason, r.reason
    r = node.set_parameters([Parameter("lap.driver", value="sporty")])[0]
    assert not r.successful and "lap.driver = 'sporty'" in r.reason and "'full' or 'eco'" in r.reason, r.reason
    assert node.get_parameter("track").value == ""
    missing = "/nowhere/track.yaml"
    r = node.set_parameters([Parameter("track", value=missing)])[0]
    assert not r.successful and f"parameter track = {missing!r}" in r.reason, r.reason
    assert "no such file" in r.reason.lower(), r.reason
    eco_oval = [Parameter("lap.driver", value="eco"), Parameter("track", value="oval")]
    assert node.set_parameters_atomically(eco_oval).successful
    assert node.start_run().lap.driver.kind == "eco"
