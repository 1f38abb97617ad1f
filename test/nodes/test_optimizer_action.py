"""optimizer_node's action /racecar/optimize_gear_ratio on a real rclpy graph (issue 11): goal = the
service's request, feedback = progress, result = the service's response; cancel stops the search
within a second; a goal waits for a worker; a goal whose client is gone is cancelled."""
import time

import pytest

from conftest import require_rclpy

require_rclpy()

from action_msgs.msg import GoalStatus  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from racecar_sim_interfaces.action import OptimizeGearRatio as OptimizeAction  # noqa: E402
from racecar_sim_interfaces.srv import OptimizeGearRatio  # noqa: E402
from racecar_sim_ros.nodes.optimizer_node import OptimizerNode  # noqa: E402

pytestmark = pytest.mark.timeout(240)
NAME = "/racecar/optimize_gear_ratio"  # the service and the action share it
ANNEALING = dict(task="time_to_speed", lower=3.0, upper=5.0, method="annealing")  # 13 s unloaded: cancelled
EXACT = dict(task="time_to_speed", lower=3.0, upper=5.0, method="exact")


@pytest.fixture
def optimizer(ros_graph, request):
    workers = getattr(request, "param", 2)
    node = ros_graph.add(OptimizerNode(context=ros_graph.context,
                                       parameter_overrides=[Parameter("max_workers", value=workers)]))
    pit = ros_graph.node("pit_laptop")
    action = ActionClient(pit, OptimizeAction, NAME)
    client = pit.create_client(OptimizeGearRatio, NAME)
    assert ros_graph.spin_until(lambda: action.server_is_ready() and client.service_is_ready(), timeout=120)
    yield node, pit, action, client
    node.close()
    if action in pit.waitables:
        action.destroy()


def send(ros_graph, action, feedback=None, **fields):
    """Send a goal; returns its (accepted) client goal handle."""
    fut = action.send_goal_async(OptimizeAction.Goal(**fields), feedback_callback=feedback)
    assert ros_graph.spin_until(fut.done, timeout=120), "no goal response"
    handle = fut.result()
    assert handle.accepted
    return handle


def result_of(ros_graph, handle, timeout=180.0):
    fut = handle.get_result_async()
    assert ros_graph.spin_until(fut.done, timeout=timeout), "no result"
    return fut.result()


def test_the_goal_answers_what_the_service_answers_with_feedback(ros_graph, optimizer):
    node, pit, action, client = optimizer
    fb = []
    handle = send(ros_graph, action, fb.append, **EXACT)
    # the final feedback before asking for the result: rclpy's ActionClient drops a goal's feedback
    # callback once its result is in, and feedback (a topic) may arrive after the result (a
    # service response) on a busy machine (seen in a CI run with two busy loops)
    assert ros_graph.spin_until(lambda: fb and fb[-1].feedback.fraction >= 1.0, timeout=120)
    res = result_of(ros_graph, handle)
    srv = ros_graph.call(client, OptimizeGearRatio.Request(**EXACT), timeout=180)
    assert res.status == GoalStatus.STATUS_SUCCEEDED and res.result.success, res.result.message
    assert srv.success, srv.message
    for field in ("optimum_ratio", "objective_at_optimum", "objective_at_present", "present_ratio", "gain",
                  "evaluations", "objective_unit"):
        assert getattr(res.result, field) == getattr(srv, field), field
    last = fb[-1].feedback
    assert last.method == "exact" and last.evaluations == res.result.evaluations
    assert last.best_x == pytest.approx(res.result.optimum_ratio, abs=1e-9)
    # a bad goal: aborted with the reason, the node stays up
    bad = result_of(ros_graph, send(ros_graph, action, task="fastest_lap"))
    assert bad.status == GoalStatus.STATUS_ABORTED and not bad.result.success
    assert "fastest_lap" in bad.result.message


@pytest.mark.parametrize("optimizer", [1], indirect=True)
def test_cancel_stops_the_search_and_the_node_is_free_within_1_s(ros_graph, optimizer):
    """Goal -> feedback -> cancel: the result (CANCELED) comes within 1 s, and a new request (with
    max_workers = 1 it would be refused while the search ran) is served: the node is free within
    1 s of the cancel (the new request's own computing time aside)."""
    node, pit, action, client = optimizer
    fb = []
    handle = send(ros_graph, action, fb.append, **ANNEALING)
    assert ros_graph.spin_until(lambda: len(fb) >= 3, timeout=60), "no feedback"
    assert fb[-1].feedback.method == "annealing" and fb[-1].feedback.evaluations >= 1
    busy = ros_graph.call(client, OptimizeGearRatio.Request(**EXACT), timeout=30)
    assert not busy.success and busy.message.startswith("busy: 1 requests running (max_workers = 1)"), busy.message
    t0 = time.perf_counter()
    cancel = handle.cancel_goal_async()
    res = result_of(ros_graph, handle, timeout=30)
    t_result = time.perf_counter() - t0
    assert ros_graph.spin_until(cancel.done, timeout=10) and len(cancel.result().goals_canceling) == 1
    fut = client.call_async(OptimizeGearRatio.Request(**EXACT))
    assert ros_graph.spin_until(fut.done, timeout=60)
    new = fut.result()
    t_free = time.perf_counter() - t0 - new.wall_time
    print(f"cancel: result after {t_result:.3f} s, node free (new request answered, its {new.wall_time:.3f} s of "
          f"computing aside) after {t_free:.3f} s")
    assert res.status == GoalStatus.STATUS_CANCELED, res.status
    assert not res.result.success and res.result.message.startswith("cancelled"), res.result.message
    assert "the client cancelled the goal" in res.result.message
    assert new.success, new.message
    assert t_result < 1.0 and t_free < 1.0, (t_result, t_free)


@pytest.mark.parametrize("optimizer", [1], indirect=True)
def test_the_status_agrees_with_the_result_whenever_the_cancel_comes(ros_graph, optimizer):
    """A cancel storm (issue 22): goals cancelled at their last feedback (the search done, its answer
    not yet sent, or sent) are SUCCEEDED with the answer; a goal cancelled mid-search is CANCELED
    with no answer. Before: a goal ended CANCELED with success=True and the full answer, and a
    cancelled search's result carried its best point so far."""
    node, pit, action, client = optimizer
    for _ in range(8):
        fb = []
        handle = send(ros_graph, action, fb.append, **EXACT)
        assert ros_graph.spin_until(lambda: fb and fb[-1].feedback.fraction >= 1.0, timeout=120)
        handle.cancel_goal_async()
        res = result_of(ros_graph, handle)
        assert res.status == GoalStatus.STATUS_SUCCEEDED, (res.status, res.result.message)
        assert res.result.success and 3.0 <= res.result.optimum_ratio <= 5.0 and res.result.evaluations > 0
    fb = []
    handle = send(ros_graph, action, fb.append, **ANNEALING)
    assert ros_graph.spin_until(lambda: len(fb) >= 3, timeout=60), "no feedback"
    handle.cancel_goal_async()
    res = result_of(ros_graph, handle, timeout=60)
    assert res.status == GoalStatus.STATUS_CANCELED, res.status
    assert not res.result.success and res.result.message.startswith("cancelled"), res.result.message
    assert res.result.optimum_ratio == 0.0 and res.result.evaluations == 0, res.result  # no answer


@pytest.mark.parametrize("optimizer", [1], indirect=True)
def test_a_goal_waits_for_a_worker_where_a_service_request_is_refused(ros_graph, optimizer):
    node, pit, action, client = optimizer
    fb_long, fb_next = [], []
    long = send(ros_graph, action, fb_long.append, **ANNEALING)
    assert ros_graph.spin_until(lambda: fb_long, timeout=60)
    queued = send(ros_graph, action, fb_next.append, **EXACT)
    assert ros_graph.spin_until(lambda: len(node.pool.queued) == 1, timeout=10)
    busy = ros_graph.call(client, OptimizeGearRatio.Request(**EXACT), timeout=30)
    assert not busy.success and "1 queued" in busy.message and "use the action" in busy.message, busy.message
    assert not fb_next  # it has not started
    long.cancel_goal_async()
    assert result_of(ros_graph, long).status == GoalStatus.STATUS_CANCELED
    # its feedback before its result (rclpy drops a goal's feedback once the result is in)
    assert ros_graph.spin_until(lambda: fb_next and fb_next[-1].feedback.fraction >= 1.0, timeout=120)
    res = result_of(ros_graph, queued)
    assert res.status == GoalStatus.STATUS_SUCCEEDED and res.result.success, res.result.message
    assert 3.0 < res.result.optimum_ratio < 5.0


def test_a_goal_whose_client_is_gone_is_cancelled(ros_graph, optimizer):
    """The only action client goes away during its goal (no feedback subscriber left, twice in a
    row): the search is cancelled and the worker is free."""
    node, pit, pit_action, _ = optimizer
    pit_action.destroy()  # the fixture's client would still subscribe to the feedback
    gone = Node("pit_laptop_gone", context=ros_graph.context)
    ros_graph.executor.add_node(gone)
    action = ActionClient(gone, OptimizeAction, NAME)
    try:
        assert ros_graph.spin_until(action.server_is_ready, timeout=30)
        fb = []
        send(ros_graph, action, fb.append, **ANNEALING)
        assert ros_graph.spin_until(lambda: fb, timeout=60)
        assert len(node.pool.running) == 1
    finally:
        action.destroy()
        ros_graph.executor.remove_node(gone)
        gone.destroy_node()
    t0 = time.perf_counter()
    assert ros_graph.spin_until(lambda: not node.pool.running, timeout=20), "the search still runs"
    print(f"client gone: search cancelled after {time.perf_counter() - t0:.2f} s")
