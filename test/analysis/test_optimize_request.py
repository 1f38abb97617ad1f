"""One optimiser request path (issue 27): the command line (``racecar_sim optimize``) and the
ROS service (optimizer_node, /racecar/optimize_gear_ratio) build one OptimizeRequest, resolved
and dispatched once, so the same request gets the same answer (optimum, evaluations) from both,
also annealing with bounds that exclude the configured start and the sprocket method."""
import json
import math

import pytest

from conftest import require_rclpy

require_rclpy()

from rclpy.parameter import Parameter  # noqa: E402
from racecar_sim_interfaces.srv import OptimizeGearRatio  # noqa: E402
from racecar_sim_ros.cli import main as cli  # noqa: E402
from racecar_sim_ros.nodes.optimizer_node import OptimizerNode  # noqa: E402

pytestmark = pytest.mark.timeout(600)  # a failure bound: the first request may compile the kernels
#: a small annealing budget (both sides read this file), the configured start 3.5 kept
CONFIG = "annealing:\n  x0: 3.5\n  maxiter: 30\n  max_evaluations: 80\n"

#: (command-line options, the service request's fields) asking the same
CASES = {
    "exact": (["--bounds", "3", "5", "--tol", "1e-3"], dict(lower=3.0, upper=5.0, tolerance=1e-3)),
    "defaults": ([], dict()),
    "annealing-bounds-exclude-start": (["--method", "annealing", "--bounds", "4", "5", "--seed", "1"],
                                       dict(method="annealing", lower=4.0, upper=5.0, seed=1)),
    "sprocket": (["--task", "time_over_distance", "--target", "100m", "--method", "sprocket", "--z1", "11", "14",
                  "--z2", "40", "60"],
                 dict(task="time_over_distance", target=100.0, method="sprocket", z1_min=11, z1_max=14, z2_min=40,
                      z2_max=60)),
    # the event options (issue 27: one event vocabulary) ask what the service's task/target ask
    "event-distance": (["--distance-m", "100", "--bounds", "3", "5", "--tol", "1e-3"],
                       dict(task="time_over_distance", target=100.0, lower=3.0, upper=5.0, tolerance=1e-3)),
    "event-speed-at-distance": (["--task", "speed_at_distance", "--distance-m", "100", "--bounds", "3", "5",
                                 "--tol", "1e-3"],
                                dict(task="speed_at_distance", target=100.0, lower=3.0, upper=5.0, tolerance=1e-3)),
}


@pytest.fixture
def config_file(tmp_path):
    path = tmp_path / "optimization.yaml"
    path.write_text(CONFIG)
    return path


def _cli_answer(options, config_file, capsys):
    rc = cli.main(["optimize", *options, "--config", str(config_file), "--json", "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0, out
    return json.loads(out[out.index("\n{") + 1:])


@pytest.mark.parametrize("case", list(CASES))
def test_cli_and_service_give_the_same_answer(ros_graph, config_file, capsys, case):
    options, fields = CASES[case]
    node = ros_graph.add(OptimizerNode(context=ros_graph.context, parameter_overrides=[
        Parameter("optimization_file", value=str(config_file))]))
    client = ros_graph.node("pit_laptop").create_client(OptimizeGearRatio, "/racecar/optimize_gear_ratio")
    try:
        res = ros_graph.call(client, OptimizeGearRatio.Request(**fields), timeout=300)
    finally:
        node.close()
    assert res.success, res.message
    ans = _cli_answer(options, config_file, capsys)
    assert ans["success"] and ans["optimum"] == res.optimum_ratio and ans["evaluations"] == res.evaluations
    assert ans["objective"] == res.objective_at_optimum and ans["method"] == (fields.get("method") or "exact")
    if case.startswith("annealing"):
        assert ans["details"]["x0"] == 4.5 and 4.0 <= res.optimum_ratio <= 5.0  # the configured 3.5 moved in
    if case == "sprocket":
        assert (ans["z1"], ans["z2"]) == (res.z1, res.z2) and math.isclose(res.optimum_ratio, res.z2 / res.z1)
