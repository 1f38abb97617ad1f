"""The lap tasks on the one optimiser request path (issue 28): ``racecar_sim lap --optimize``,
optimizer_node's service and its action give the same answer, bit for bit, on the eco loop (the
least-energy gear ratio is not the fastest; both come with their time and energy; eco_marathon
with the burn / coast speeds); bad lap requests answer success=false in one line."""
import json
import math

import pytest

from conftest import require_rclpy

require_rclpy()

from action_msgs.msg import GoalStatus  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402

from racecar_sim_interfaces.action import OptimizeGearRatio as OptimizeAction  # noqa: E402
from racecar_sim_interfaces.srv import OptimizeGearRatio  # noqa: E402
from racecar_sim_ros.cli.main import main  # noqa: E402
from racecar_sim_ros.nodes.optimizer_node import OptimizerNode  # noqa: E402

pytestmark = pytest.mark.timeout(600)
NAME = "/racecar/optimize_gear_ratio"
#: the request fields and the same request on the command line
CASES = {
    "lap_time": (dict(task="lap_time", track="eco_loop"), ["--optimize", "lap_time"]),
    "lap_energy": (dict(task="lap_energy", track="eco_loop"), ["--optimize", "lap_energy"]),
    "eco_marathon": (dict(task="eco_marathon", track="eco_loop", laps=1, time_limit_s=230.0),
                     ["--laps", "1", "--time-limit-s", "230", "--optimize", "eco_marathon"]),
}
NUMBERS = ("optimum_ratio", "objective_at_optimum", "objective_at_present", "present_ratio", "gain", "evaluations",
           "objective_unit", "time_s", "energy_j", "v_lo_kmh", "v_hi_kmh")


@pytest.fixture(scope="module")
def cli_answers():
    """What ``racecar_sim lap --track eco_loop ... --optimize TASK`` prints: (summary line, JSON)."""
    import contextlib
    import io

    out = {}
    for task, (_, argv) in CASES.items():
        texts = []
        for extra in ([], ["--json"]):
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                assert main(["lap", "--track", "eco_loop", *argv, *extra]) == 0
            texts.append(buf.getvalue().strip())
        out[task] = (texts[0], json.loads(texts[1]))
    return out


@pytest.fixture
def optimizer(ros_graph):
    node = ros_graph.add(OptimizerNode(context=ros_graph.context))
    pit = ros_graph.node("pit_laptop")
    action = ActionClient(pit, OptimizeAction, NAME)
    client = pit.create_client(OptimizeGearRatio, NAME)
    assert ros_graph.spin_until(lambda: action.server_is_ready() and client.service_is_ready(), timeout=120)
    yield node, action, client
    node.close()
    action.destroy()


def _goal(ros_graph, action, fields, feedback):
    fut = action.send_goal_async(OptimizeAction.Goal(**fields), feedback_callback=feedback.append)
    assert ros_graph.spin_until(fut.done, timeout=120) and fut.result().accepted
    handle = fut.result()
    # the last feedback before the result (rclpy drops a goal's feedback callback once its result is in)
    assert ros_graph.spin_until(lambda: feedback and feedback[-1].feedback.fraction >= 1.0, timeout=540)
    res = handle.get_result_async()
    assert ros_graph.spin_until(res.done, timeout=120)
    return res.result()


def _expected(cli_json) -> dict:
    """The response fields of the command line's JSON answer."""
    a = cli_json["answer"]
    return {"optimum_ratio": cli_json["optimum"], "objective_at_optimum": cli_json["objective"],
            "objective_at_present": cli_json["objective_at_present"], "present_ratio": cli_json["present"],
            "gain": cli_json["gain"], "evaluations": cli_json["evaluations"],
            "objective_unit": cli_json["objective_unit"], "time_s": a["time"], "energy_j": a["energy"],
            "v_lo_kmh": a["driver"]["v_lo_kmh"], "v_hi_kmh": a["driver"]["v_hi_kmh"]}


def test_the_cli_the_service_and_the_action_give_the_same_lap_answers(ros_graph, optimizer, cli_answers):
    node, action, client = optimizer
    got = {}
    for task, (fields, _) in CASES.items():
        line, cli = cli_answers[task]
        srv = ros_graph.call(client, OptimizeGearRatio.Request(**fields), timeout=540)
        feedback = []
        act = _goal(ros_graph, action, fields, feedback)
        assert srv.success, srv.message
        assert act.status == GoalStatus.STATUS_SUCCEEDED and act.result.success, act.result.message
        assert srv.message == act.result.message == line  # the summary line racecar_sim lap prints
        for field, want in _expected(cli).items():
            assert getattr(srv, field) == want, (task, field)  # bit for bit
            assert getattr(act.result, field) == want, (task, field)
        assert feedback[-1].feedback.best_x == srv.optimum_ratio
        got[task] = srv
    fast, frugal, eco = got["lap_time"], got["lap_energy"], got["eco_marathon"]
    assert abs(fast.optimum_ratio - frugal.optimum_ratio) > 0.25  # the frugal gear is not the fast one
    assert fast.time_s < frugal.time_s and frugal.energy_j < fast.energy_j
    assert (fast.objective_unit, frugal.objective_unit, eco.objective_unit) == ("s", "J", "J")
    assert fast.objective_at_optimum == fast.time_s and frugal.objective_at_optimum == frugal.energy_j
    assert fast.v_lo_kmh == fast.v_hi_kmh == 0.0  # full throttle
    assert eco.time_s <= 230.0 and 0 < eco.v_lo_kmh <= eco.v_hi_kmh and eco.energy_j < 0.8 * fast.energy_j
    for r in got.values():
        assert math.isfinite(r.time_s) and math.isfinite(r.energy_j) and r.gain >= 0.0


@pytest.mark.parametrize("fields, words", [
    (dict(task="lap_time"), ["track = ''", "allowed", "eco_loop"]),
    (dict(task="lap_time", track="moon"), ["track 'moon'", "allowed", "eco_loop"]),
    (dict(task="eco_marathon", track="eco_loop"), ["time_limit_s = 0.0", "allowed > 0 s"]),
    (dict(task="lap_energy", track="eco_loop", method="annealing"), ["method = 'annealing'", "allowed 'exact'"]),
    (dict(task="lap_time", track="slalom", laps=3), ["laps = 3", "open track", "allowed 1"]),
    (dict(task="lap_time", track="oval", driver="eco", v_lo_kmh=30.0, v_hi_kmh=20.0), ["v_lo_kmh = 30.0", "allowed"]),
    (dict(task="time_to_speed", track="oval"), ["track = 'oval'", "time_to_speed", "only with a lap task"]),
    (dict(task="lap_time", track="oval", use_measured_voltage=True), ["use_measured_voltage"]),
])
def test_bad_lap_requests_answer_success_false_in_one_line(ros_graph, optimizer, fields, words):
    node, action, client = optimizer
    res = ros_graph.call(client, OptimizeGearRatio.Request(**fields), timeout=120)
    assert not res.success and "\n" not in res.message, res.message
    for w in words:
        assert w in res.message, (w, res.message)
