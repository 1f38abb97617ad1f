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
from rclpy.node import Node

from racecar_sim_interfaces.msg import OptimizerProgress
from racecar_sim_interfaces.srv import OptimizeGearRatio
from racecar_sim_ros import __version__
from racecar_sim_ros.analysis.optimize import OptimizeRequest, load_optimization_config, run_request
from racecar_sim_ros.nodes.recording import Recorder
from racecar_sim_ros.nodes.runner import run_node
from racecar_sim_ros.nodes.shared import RELIABLE, CarParameters, VoltageSeries


class OptimizerNode(Node):
    def __init__(self, **kwargs):
        super().__init__("optimizer_node", **kwargs)
        self.declare_parameter("optimization_file", "", ParameterDescriptor(
            description="optimiser defaults YAML (default: config/optimization.yaml)", read_only=True))
        self.declare_parameter("record_path", "", ParameterDescriptor(
            description="MCAP file recording everything this node publishes ('' = off)", read_only=True))
        self.declare_parameter("progress_every", 1, ParameterDescriptor(
            description="publish every n-th progress report (1 = all)"))
        self.config = load_optimization_config(self.get_parameter("optimization_file").value or None)
        self.car = CarParameters(self)
        self.voltage = VoltageSeries(self)
        self.rec = Recorder(self, self.get_parameter("record_path").value)
        self._progress = self.rec.publisher(OptimizerProgress, "/racecar/optimizer/progress", RELIABLE)
        self.create_service(OptimizeGearRatio, "~/optimize_gear_ratio", self._on_request)
        self.create_service(OptimizeGearRatio, "/racecar/optimize_gear_ratio", self._on_request)
        self.requests = 0
        self.get_logger().info(f"optimizer_node {__version__}: car {self.car.name}")

    def _on_request(self, request, response):
        self.requests += 1
        rid = self.requests
        t0 = time.perf_counter()
        every = max(1, int(self.get_parameter("progress_every").value))
        count = [0]

        def progress(p):
            count[0] += 1
            if count[0] % every and p.phase != "done":
                return None
            m = OptimizerProgress()
            m.header.stamp = self.get_clock().now().to_msg()
            m.request_id = rid
            m.evaluations = int(p.evaluations)
            m.current_x = float(p.current_x if isinstance(p.current_x, float) else p.current_x[0])
            m.current_f = float(p.current_f)
            m.best_x = float(p.best_x if isinstance(p.best_x, float) else p.best_x[0])
            m.best_f = float(p.best_f)
            m.fraction = float(p.fraction)
            m.method = p.method
            self._progress.publish(m)
            return None

        try:
            supply = None
            if request.use_measured_voltage:
                supply = self.voltage.supply()
                if supply is None:
                    response.success = False
                    response.message = ("use_measured_voltage: no voltage estimate received on "
                                        "/racecar/voltage_estimate yet (start filter_node and a logger bridge or replay)")
                    response.wall_time = time.perf_counter() - t0
                    return response
            req = OptimizeRequest(task=request.task or "time_to_speed", target=request.target, lower=request.lower,
                                  upper=request.upper, method=request.method or "exact", z1_min=request.z1_min,
                                  z1_max=request.z1_max, z2_min=request.z2_min, z2_max=request.z2_max,
                                  seed=request.seed, tolerance=request.tolerance)
            res = run_request(req, self.car.params, supply=supply, progress=progress, config=self.config)
        except Exception as e:  # anything unexpected still answers, and the node stays up
            self.get_logger().error(f"request {rid} failed: {type(e).__name__}: {e}")
            response.success = False
            response.message = f"{type(e).__name__}: {e}"
            response.wall_time = time.perf_counter() - t0
            return response
        response.success = bool(res.success)
        response.message = res.summary() if res.success else res.message
        if supply is not None and res.success and math.isfinite(res.objective) and res.objective_unit == "s" \
                and supply.t[-1] < res.objective:
            response.message += (f" (the measured voltage covers {supply.t[-1]:.2f} s of the {res.objective:.2f} s "
                                  "event: its last value was held)")
        f = lambda x: float(x) if x is not None and math.isfinite(x) else math.nan  # noqa: E731
        response.optimum_ratio = f(res.optimum)
        response.objective_at_optimum = f(res.objective)
        response.objective_at_present = f(res.objective_at_present)
        response.present_ratio = f(res.present)
        response.gain = f(res.gain)
        response.objective_unit = res.objective_unit
        response.evaluations = int(res.evaluations)
        response.wall_time = time.perf_counter() - t0
        response.z1 = int(getattr(res, "z1", 0) or 0)  # sprocket searches: the best tooth pair
        response.z2 = int(getattr(res, "z2", 0) or 0)
        self.get_logger().info(f"request {rid} ({request.task}, {request.method or 'exact'}): {response.message}")
        return response

    def close(self):
        self.rec.close()


def main(args=None):
    return run_node(OptimizerNode, args)


if __name__ == "__main__":
    sys.exit(main())
