"""optimizer_node on a real rclpy graph: the service, progress topic, bad requests, measured voltage;
responsive while a long search runs (issue 11); SIGTERM/SIGINT during a search (a child process)."""
import math
import signal
import time

import numpy as np
import pytest

from conftest import require_rclpy

require_rclpy()

from rcl_interfaces.srv import GetParameters, ListParameters  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from racecar_sim_interfaces.msg import OptimizerProgress, VoltageEstimate  # noqa: E402
from racecar_sim_interfaces.srv import OptimizeGearRatio  # noqa: E402
from racecar_sim_ros.model import load_car  # noqa: E402
from racecar_sim_ros.analysis.optimize import optimize_gear_ratio  # noqa: E402
from racecar_sim_ros.nodes.optimizer_node import OptimizerNode  # noqa: E402

pytestmark = pytest.mark.timeout(600)  # a failure bound: the first request may compile the kernels
RELIABLE = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture
def optimizer(ros_graph):
    node = ros_graph.add(OptimizerNode(context=ros_graph.context))
    pit = ros_graph.node("pit_laptop")
    progress = []
    sub = pit.create_subscription(OptimizerProgress, "/racecar/optimizer/progress", progress.append, RELIABLE)
    client = pit.create_client(OptimizeGearRatio, "/racecar/optimize_gear_ratio")
    # the events, not a pause: the progress subscription is matched and the service is there
    assert ros_graph.spin_until(lambda: sub.get_publisher_count() >= 1 and client.service_is_ready(), timeout=180)
    yield node, pit, client, progress
    node.close()  # cancels a search still running (its worker thread stops within a sub-batch)


def test_gear_ratio_query_matches_the_core(ros_graph, optimizer):
    node, pit, client, progress = optimizer
    res = ros_graph.call(client, OptimizeGearRatio.Request(task="time_to_speed", target=40 / 3.6, lower=3.0,
                                                           upper=5.0, method="exact"), timeout=180)
    assert res.success, res.message
    core = optimize_gear_ratio(load_car().params, "time_to_speed", 40 / 3.6, (3.0, 5.0), "exact")
    assert res.optimum_ratio == pytest.approx(core.optimum, abs=1e-6)
    assert res.objective_at_optimum == pytest.approx(core.objective, abs=1e-9)
    assert res.present_ratio == pytest.approx(4.0)
    assert res.gain == pytest.approx(res.objective_at_present - res.objective_at_optimum, abs=1e-9)
    assert res.objective_unit == "s" and res.evaluations == core.evaluations and res.wall_time > 0
    ros_graph.spin_until(lambda: any(p.fraction >= 1.0 for p in progress), timeout=180)
    assert progress and progress[-1].best_x == pytest.approx(core.optimum, abs=1e-6)
    assert all(p.request_id == 1 for p in progress)
    # the sprocket search answers a tooth pair
    res = ros_graph.call(client, OptimizeGearRatio.Request(task="time_over_distance", target=100.0, method="sprocket",
                                                           z1_min=11, z1_max=14, z2_min=40, z2_max=60), timeout=180)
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
    res = ros_graph.call(client, req, timeout=180)
    assert not res.success
    for w in words:
        assert w in res.message, res.message
    ok = ros_graph.call(client, OptimizeGearRatio.Request(task="time_to_speed", lower=3.0, upper=5.0), timeout=180)
    assert ok.success, ok.message


def test_measured_voltage_changes_the_answer(ros_graph, optimizer):
    node, pit, client, progress = optimizer
    pub = ros_graph.node("filter_stand_in").create_publisher(VoltageEstimate, "/racecar/voltage_estimate", RELIABLE)
    assert ros_graph.spin_until(lambda: pub.get_subscription_count() >= 1, timeout=180)  # the node is matched
    for k in range(100):
        m = VoltageEstimate()
        m.header.stamp.sec = k // 10
        m.header.stamp.nanosec = (k % 10) * 100_000_000
        m.voltage = 44.0
        m.uncertainty = 0.1
        pub.publish(m)
    assert ros_graph.spin_until(lambda: len(node.voltage.samples) == 100, timeout=180)
    base = ros_graph.call(client, OptimizeGearRatio.Request(task="time_to_speed", lower=3.0, upper=5.0), timeout=180)
    meas = ros_graph.call(client, OptimizeGearRatio.Request(task="time_to_speed", lower=3.0, upper=5.0,
                                                            use_measured_voltage=True), timeout=180)
    assert base.success and meas.success, (base.message, meas.message)
    assert not math.isclose(base.objective_at_optimum, meas.objective_at_optimum, abs_tol=1e-3)


def _latency(ros_graph, client, request, timeout=180.0):
    """(seconds from sending to the answer, the answer), spinning the test's executor meanwhile."""
    assert ros_graph.spin_until(client.service_is_ready, timeout)
    t0 = time.perf_counter()
    fut = client.call_async(request)
    assert ros_graph.spin_until(fut.done, timeout), f"no answer from {client.srv_name} within {timeout} s"
    return time.perf_counter() - t0, fut.result()


def test_parameters_and_a_second_request_answer_during_a_long_search(ros_graph, optimizer):
    """Issue 11: while an annealing request runs (default budget, 13 s unloaded), list_parameters,
    get_parameters and a second exact request are answered, all before the annealing search ends
    (an executor blocked by the search would answer them only after it). Their latency (printed
    here) is measured in bench/bench_service_latency.py (case ``busy``, a ratio to the idle node),
    not asserted: the suite must pass on a busy machine."""
    node, pit, client, progress = optimizer
    long = client.call_async(OptimizeGearRatio.Request(task="time_to_speed", lower=3.0, upper=5.0, method="annealing"))
    assert ros_graph.spin_until(lambda: any(p.request_id == 1 for p in progress), timeout=180), "annealing never started"
    lister = pit.create_client(ListParameters, "/racecar/optimizer_node/list_parameters")
    getter = pit.create_client(GetParameters, "/racecar/optimizer_node/get_parameters")
    t_list, listed = _latency(ros_graph, lister, ListParameters.Request())
    t_get, got = _latency(ros_graph, getter, GetParameters.Request(names=["max_workers", "car.i12"]))
    t_exact, exact = _latency(ros_graph, client, OptimizeGearRatio.Request(task="time_to_speed", lower=3.0, upper=5.0))
    assert not long.done(), "the annealing request ended before the other calls: nothing overlapped"
    assert "max_workers" in listed.result.names and "car.i12" in listed.result.names
    assert [v.integer_value for v in got.values[:1]] == [2] and got.values[1].double_value == pytest.approx(4.0)
    assert exact.success, exact.message
    waited = t_exact - exact.wall_time
    print(f"during annealing: list_parameters {t_list:.3f} s, get_parameters {t_get:.3f} s, exact request "
          f"{t_exact:.3f} s ({exact.wall_time:.3f} s computing, {waited:.3f} s waiting)")
    assert len(node.pool.running) == 1 and not long.done()  # the annealing search is still on its worker


def _progress(path):
    """The OptimizerProgress messages of a recording, decoded."""
    from rclpy.serialization import deserialize_message
    from racecar_sim_ros.logs.mcap_io import read_messages

    return [deserialize_message(m.data, OptimizerProgress) for m in read_messages(path, ["/racecar/optimizer/progress"])]


def _read_back(path):
    """The recording read back with the mcap reader: (summary, message counts per topic)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = {}
        for _, channel, _ in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return summary, counts


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_a_search_cancels_it_and_the_process_exits_with_a_complete_recording(
        ros_graph, node_process, tmp_path, sig):
    """Issue 11: SIGTERM / SIGINT while an annealing request runs: the node cancels it (the search
    never reaches its end: no progress at fraction 1), finishes its recording (summary and index:
    the mcap reader's summary) and exits 0. How long that takes is printed, not asserted (no wall
    time in tests: the suite must pass on a busy machine); unloaded it is well under 2 s."""
    mcap = tmp_path / "optimizer.mcap"
    proc = node_process("optimizer_node", "--ros-args", "-p", f"record_path:={mcap}")
    pit = ros_graph.node("pit_laptop")
    progress = []
    pit.create_subscription(OptimizerProgress, "/racecar/optimizer/progress", progress.append, RELIABLE)
    client = pit.create_client(OptimizeGearRatio, "/racecar/optimize_gear_ratio")
    assert ros_graph.spin_until(client.service_is_ready, timeout=180), proc.output()
    fut = client.call_async(OptimizeGearRatio.Request(task="time_to_speed", lower=3.0, upper=5.0, method="annealing"))
    assert ros_graph.spin_until(lambda: len(progress) >= 5, timeout=180), proc.output()
    assert not fut.done()
    t0 = time.monotonic()
    proc.proc.send_signal(sig)
    code = proc.proc.wait(timeout=180)
    took = time.monotonic() - t0
    out = proc.output()
    print(f"{signal.Signals(sig).name} during annealing: exit {code} after {took:.2f} s (at {time.time():.3f})")
    assert code == 0, out
    assert "the node is shutting down" in out or "cancelled" in out, out
    summary, counts = _read_back(mcap)
    # cancelled, not run to its end: the final report jumps to 1 from where the search stood
    recorded = [p.fraction for p in _progress(mcap)]
    step = float(np.median(np.diff(recorded[:-1])))
    assert len(recorded) >= 5 and recorded[-1] - recorded[-2] > 10 * step, recorded[-5:]
    assert summary is not None and summary.statistics is not None and summary.chunk_indexes, "recording not finished"
    assert counts.get("/racecar/optimizer/progress", 0) >= 5
    assert summary.statistics.message_count == sum(counts.values())


def test_a_request_whose_client_is_gone_is_cancelled(ros_graph, optimizer):
    """Issue 16, work dropped when its client is gone: the only client of the private service goes
    away during an annealing request: the search is cancelled and its worker is free."""
    from rclpy.node import Node

    node = optimizer[0]
    gone = Node("pit_laptop_gone", context=ros_graph.context)
    ros_graph.executor.add_node(gone)
    try:
        client = gone.create_client(OptimizeGearRatio, "/racecar/optimizer_node/optimize_gear_ratio")
        assert ros_graph.spin_until(client.service_is_ready, timeout=180)
        client.call_async(OptimizeGearRatio.Request(task="time_to_speed", lower=3.0, upper=5.0, method="annealing"))
        assert ros_graph.spin_until(lambda: node.pool.running, timeout=180)
        # the pool only cancels after it saw the client on the graph: wait for exactly that
        assert ros_graph.spin_until(lambda: node.pool.running and node.pool.running[0]._client_seen, timeout=180)
        assert len(node.pool.running) == 1
    finally:
        ros_graph.executor.remove_node(gone)
        gone.destroy_node()
    t0 = time.perf_counter()
    assert ros_graph.spin_until(lambda: not node.pool.running, timeout=180), "the search still runs"
    print(f"client gone: search cancelled after {time.perf_counter() - t0:.2f} s")
