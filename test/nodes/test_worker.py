"""The one worker of the computing nodes (nodes.infra.worker.Workers) on a real rclpy node:
queue, supersede, cancel, busy refusal, shutdown; what filter_node and optimizer_node build on."""
import threading

from conftest import require_rclpy

require_rclpy()

from racecar_sim_ros.nodes.infra.worker import Job, Workers  # noqa: E402


def _gated(started: threading.Event, gate: threading.Event, name: str):
    """Work that runs until it is cancelled, then finishes once ``gate`` opens (a batch running out)."""
    def work(cancel):
        started.set()
        assert cancel.wait(120)
        assert gate.wait(120)
        return f"{name} stopped"
    return work


def test_the_newest_job_supersedes_the_running_one_and_drops_the_queued_ones(ros_graph):
    node = ros_graph.node("worker_test")
    workers = Workers(node, max_workers=1, watch_period_s=None)
    finished = []
    on_finish = lambda job, answer: finished.append((job.name, answer))  # noqa: E731
    started, gate = threading.Event(), threading.Event()
    a = Job("a", _gated(started, gate, "a"), on_finish=on_finish)
    assert workers.enqueue(a) and started.wait(60)
    b = Job("b", lambda cancel: "b done", on_finish=on_finish)
    assert workers.supersede(b, "superseded by b")
    assert a.cancel.is_set() and a.cancel_reason == "superseded by b" and workers.queued == [b]
    c = Job("c", lambda cancel: "c done", on_finish=on_finish)
    assert workers.supersede(c, "superseded by c")
    assert b.future.done() and b.future.result() is None and b.cancel_reason == "superseded by c"
    assert a.cancel_reason == "superseded by b"  # the first reason stands
    assert workers.queued == [c] and workers.running == [a]
    gate.set()
    assert ros_graph.spin_until(c.future.done, timeout=60)
    assert a.future.result() == "a stopped" and c.future.result() == "c done"
    assert finished == [("b", None), ("a", "a stopped"), ("c", "c done")]
    assert ros_graph.spin_until(lambda: not workers.running, timeout=60)


def test_a_service_request_is_refused_while_busy_and_a_goal_waits_in_the_queue(ros_graph):
    node = ros_graph.node("worker_test")
    workers = Workers(node, max_workers=1, max_queued=1, watch_period_s=None)
    started, gate = threading.Event(), threading.Event()
    running = Job("running", _gated(started, gate, "running"))
    assert workers.try_start(running) and started.wait(60)
    assert not workers.try_start(Job("refused", lambda cancel: "never"))
    assert workers.busy_message() == "busy: 1 requests running (max_workers = 1)"
    waiting = Job("waiting", lambda cancel: "served")
    assert workers.enqueue(waiting) and not workers.enqueue(Job("beyond", lambda cancel: "never"))
    assert workers.busy_message() == "busy: 1 requests running (max_workers = 1), 1 queued"
    workers.cancel(running, "the client cancelled the goal")
    gate.set()
    assert ros_graph.spin_until(waiting.future.done, timeout=60)
    assert running.future.result() == "running stopped" and waiting.future.result() == "served"
    assert running.cancel_reason == "the client cancelled the goal" and not waiting.cancel.is_set()


def test_close_cancels_every_job_answers_the_queued_ones_and_refuses_new_ones(ros_graph):
    node = ros_graph.node("worker_test")
    workers = Workers(node, max_workers=1, max_queued=5, watch_period_s=None)
    started, gate = threading.Event(), threading.Event()
    gate.set()  # the running job stops as soon as it is cancelled
    running = Job("running", _gated(started, gate, "running"))
    queued = Job("queued", lambda cancel: "never")
    assert workers.enqueue(running) and started.wait(60) and workers.enqueue(queued)
    assert workers.close(timeout_s=60)
    assert running.future.result() == "running stopped" and queued.future.result() is None
    assert running.cancel_reason == queued.cancel_reason == "the node is shutting down"
    late = Job("late", lambda cancel: "never")
    assert not workers.enqueue(late) and not workers.try_start(late) and not workers.supersede(late, "x")


def test_an_exception_of_the_work_is_the_futures_and_the_worker_goes_on(ros_graph):
    node = ros_graph.node("worker_test")
    workers = Workers(node, max_workers=1, watch_period_s=None)

    def bad(cancel):
        raise ValueError("bad request")
    failing = Job("failing", bad)
    assert workers.enqueue(failing)
    assert ros_graph.spin_until(failing.future.done, timeout=60)
    assert isinstance(failing.future.exception(), ValueError)
    ok = Job("ok", lambda cancel: 42)
    assert workers.enqueue(ok) and ros_graph.spin_until(ok.future.done, timeout=60) and ok.future.result() == 42
