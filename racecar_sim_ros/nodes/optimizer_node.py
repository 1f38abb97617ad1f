"""optimizer_node: answers gear-ratio queries from the pit laptop.

Service ~/optimize_gear_ratio and /racecar/optimize_gear_ratio (racecar_sim_interfaces/srv/
OptimizeGearRatio): task, target (SI), bounds, method (exact | annealing | sprocket), tooth
ranges, use_measured_voltage, seed, tolerance; zeros take config/optimization.yaml's defaults.
The answer carries success/message (never an exception across the wire), the optimum (and the
tooth pair), the objective there and at the present ratio, the gain, evaluations and wall time.
Progress of every search: /racecar/optimizer/progress (OptimizerProgress). The car: car_file and
car.* parameters as in sim_node; measured voltage: filter_node's estimates.
"""
from __future__ import annotations

import math
import sys
import time

from rcl_interfaces.msg import ParameterDescriptor

from racecar_sim_interfaces.msg import OptimizerProgress
from racecar_sim_interfaces.srv import OptimizeGearRatio
from racecar_sim_ros import __version__
from racecar_sim_ros.analysis.optimize import load_optimization_config, run_request
from racecar_sim_ros.logs import topics
from racecar_sim_ros.nodes import conversions
from racecar_sim_ros.nodes.recording import RecordingNode
from racecar_sim_ros.nodes.runner import node_main
from racecar_sim_ros.nodes.shared import CarParameters, VoltageEstimates


class OptimizerNode(RecordingNode):
    def __init__(self, **kwargs):
        super().__init__("optimizer_node", **kwargs)
        self.declare_parameter("optimization_file", "", ParameterDescriptor(
            description="optimiser defaults YAML (default: config/optimization.yaml)", read_only=True))
        self.declare_parameter("progress_every", 1, ParameterDescriptor(
            description="publish every n-th progress report (1 = all)"))
        self.config = load_optimization_config(self.get_parameter("optimization_file").value or None)
        self.car = CarParameters(self)
        self.voltage = VoltageEstimates(self)
        self._progress = self.rec.publisher_for(OptimizerProgress, topics.OPTIMIZER_PROGRESS)
        self.create_service(OptimizeGearRatio, f"~/{topics.OPTIMIZE_GEAR_RATIO}", self._on_request)
        self.create_service(OptimizeGearRatio, topics.full(topics.OPTIMIZE_GEAR_RATIO), self._on_request)
        self.requests = 0
        self.get_logger().info(f"optimizer_node {__version__}: car {self.car.name}")

    def _progress_callback(self, rid: int):
        """Publishes every progress_every-th report of request ``rid`` (and the last one)."""
        every = max(1, int(self.get_parameter("progress_every").value))
        count = [0]

        def progress(p):
            count[0] += 1
            if count[0] % every == 0 or p.phase == "done":
                self._progress.publish(conversions.optimizer_progress(p, rid, self.get_clock().now().to_msg()))
        return progress

    @staticmethod
    def _refused(response, t0: float, message: str):
        response.success = False
        response.message = message
        response.wall_time = time.perf_counter() - t0
        return response

    def _on_request(self, request, response):
        self.requests += 1
        rid = self.requests
        t0 = time.perf_counter()
        try:
            supply = self.voltage.supply() if request.use_measured_voltage else None
            if request.use_measured_voltage and supply is None:
                return self._refused(response, t0, f"use_measured_voltage: no voltage estimate received on "
                                     f"{topics.full(topics.VOLTAGE_ESTIMATE.name)} yet (start filter_node and a "
                                     "logger bridge or replay)")
            res = run_request(conversions.optimize_request(request), self.car.params, supply=supply,
                              progress=self._progress_callback(rid), config=self.config)
        except Exception as e:  # anything unexpected still answers, and the node stays up
            self.get_logger().error(f"request {rid} failed: {type(e).__name__}: {e}")
            return self._refused(response, t0, f"{type(e).__name__}: {e}")
        response.success = bool(res.success)
        response.message = res.summary() if res.success else res.message
        if supply is not None and res.success and math.isfinite(res.objective) and res.objective_unit == "s" \
                and supply.t[-1] < res.objective:
            response.message += (f" (the measured voltage covers {supply.t[-1]:.2f} s of the {res.objective:.2f} s "
                                  "event: its last value was held)")
        conversions.fill_optimize_response(response, res)
        response.wall_time = time.perf_counter() - t0
        self.get_logger().info(f"request {rid} ({request.task}, {request.method or 'exact'}): {response.message}")
        return response

main = node_main(OptimizerNode)


if __name__ == "__main__":
    sys.exit(main())
