"""optimizer_node: answers gear-ratio queries from the pit laptop.

Service ~/optimize_gear_ratio and optimize_gear_ratio (relative: /racecar/optimize_gear_ratio in the
default namespace; racecar_sim_interfaces/srv/OptimizeGearRatio): task, target (SI), bounds, method
(exact | annealing | sprocket), tooth ranges, use_measured_voltage, seed, tolerance; zeros take
config/optimization.yaml's defaults. The lap tasks (lap_time, lap_energy, eco_marathon) take track,
laps, time_limit_s, driver and the eco speeds, and answer time_s and energy_j too (one request
path: analysis.optimize.request).
The answer carries success/message (never an exception across the wire), the optimum (and the
tooth pair), the objective there and at the present ratio, the gain, evaluations and wall time.

Action optimize_gear_ratio (racecar_sim_interfaces/action/OptimizeGearRatio, the same name as
the service: ``ros2 action send_goal /racecar/optimize_gear_ratio ...``): goal = the
service's request, feedback = progress (evaluations, current and best point, fraction), result =
the service's response; cancel stops the search within a sub-batch of simulations (~0.1 s). Both
share one implementation. Progress of every search: optimizer/progress (OptimizerProgress).

Responsive while computing: every search runs on a worker thread (:class:`~.infra.worker.Workers`),
never in the executor, so parameter services, the voltage subscription and further requests are
served meanwhile. At most ``max_workers`` searches run at once; a service request beyond that is
answered at once with success=false ("busy: ..."), an action goal waits for a worker (at most
``max_queued_goals`` wait). The service's request queue is deep (nothing the node accepts is
lost). A search is cancelled when its client is gone (action: no feedback subscriber left;
service: no client of the service left) and on shutdown (SIGINT/SIGTERM: :meth:`close`).

The car: car_file and car.* parameters as in sim_node; measured voltage: filter_node's estimates
(:class:`~.infra.shared.VoltageEstimates`). With use_measured_voltage the answer is success=false when
the series is inconsistent (two publishers of its source), has holes (estimates filter_node
numbered or reported that never arrived: it waits up to SERIES_WAIT_S for those still on the way,
then refuses and says which are missing) or does not cover the event (it must reach at least the
event time of the present car with Table 1 U, and, for time tasks, the event times at the optimum
and at the present ratio). The rules are analysis.optimize.coverage's (request_refusal,
coverage_problem, coverage_after). A measured-voltage answer's message ends
with the series it used ("measured voltage: R of P estimates received, ...").

An action's status agrees with its result: a search that finished before its cancel took effect
is SUCCEEDED with its answer; a cancelled goal is CANCELED with success=false and no answer.
"""
from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass
from functools import partial

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.action import ActionServer, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup

from racecar_sim_interfaces.action import OptimizeGearRatio as OptimizeGearRatioAction
from racecar_sim_interfaces.msg import OptimizerProgress
from racecar_sim_interfaces.srv import OptimizeGearRatio
from racecar_sim_ros import __version__
from racecar_sim_ros.analysis.optimize import (OptimizeRequest, coverage_after, coverage_problem,
                                              load_optimization_config, request_refusal, run_request)
from racecar_sim_ros.logs import topics
from racecar_sim_ros.model import MeasuredVoltage
from racecar_sim_ros.nodes.infra import conversions
from racecar_sim_ros.nodes.infra.qos import qos
from racecar_sim_ros.nodes.infra.recording import RecordingNode
from racecar_sim_ros.nodes.infra.runner import node_main
from racecar_sim_ros.nodes.infra.shared import CarParameters, VoltageEstimates, float_range
from racecar_sim_ros.nodes.infra.worker import Job, Workers, end_goal, until

#: the service's and the action's request queues: deep and reliable (a burst waits, nothing is lost)
REQUEST_QOS = qos(topics.RELIABLE)
#: on shutdown, how long close() waits for the cancelled searches (each stops within a sub-batch,
#: ~0.1 s) before it finishes the recording: the whole stop must take under 2 s on a busy machine
STOP_WAIT_S = 0.5
#: a measured-voltage request waits this long for estimates the sender reported that are still on the way [s]
SERIES_WAIT_S = 10.0
FEEDBACK_FIELDS = ("evaluations", "current_x", "current_f", "best_x", "best_f", "fraction", "method")
#: default and range of feedback_max_hz [Hz]: an annealing goal evaluates ~2000 times in a few seconds
FEEDBACK_MAX_HZ, FEEDBACK_HZ_RANGE = 10.0, (0.1, 1000.0)


@dataclass
class Prepared:
    """One request as the worker runs it: taken in the executor thread (a snapshot of the car,
    the measured voltage and the settings), so the worker touches no node state."""

    rid: int
    kind: str  # "request" (service) or "goal" (action)
    request: OptimizeRequest
    params: object  # CarParams
    supply: MeasuredVoltage | None
    progress_every: int
    feedback_period_s: float = 1.0 / FEEDBACK_MAX_HZ
    series: str = ""  # the measured series used, for the answer's message


@dataclass
class Answer:
    """What a worker hands back: a result of the core, or a refusal (success=false, message)."""

    result: object = None
    refusal: str = ""


def _int_param(lo: int, hi: int, description: str) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, read_only=True,
                               integer_range=[IntegerRange(from_value=lo, to_value=hi, step=1)])


class OptimizerNode(RecordingNode):
    def __init__(self, **kwargs):
        super().__init__("optimizer_node", **kwargs)
        self.declare_parameter("optimization_file", "", ParameterDescriptor(
            description="optimiser defaults YAML (default: config/optimization.yaml)", read_only=True))
        self.declare_parameter("progress_every", 1, ParameterDescriptor(
            description="publish every n-th progress report (1 = all) [1]"))
        self.declare_parameter("feedback_max_hz", FEEDBACK_MAX_HZ, ParameterDescriptor(
            description="at most this many action feedback messages per second per goal [Hz]; the last report "
                        "of a search is always sent", floating_point_range=float_range(*FEEDBACK_HZ_RANGE)))
        self.declare_parameter("max_workers", 2, _int_param(1, 64, (
            "searches run at once, each on a worker thread [1]; a service request beyond that is answered "
            "success=false (busy), an action goal waits")))
        self.declare_parameter("max_queued_goals", 10, _int_param(0, 1000, (
            "action goals waiting for a worker [1]; beyond that a goal is answered success=false (busy)")))
        self.config = load_optimization_config(self.get_parameter("optimization_file").value or None)
        self.car = CarParameters(self)
        self.voltage = VoltageEstimates(self)
        self._progress = self.rec.publisher_for(OptimizerProgress, topics.OPTIMIZER_PROGRESS)
        self._progress_lock = threading.Lock()
        self._group = ReentrantCallbackGroup()  # requests: many at once, each awaiting its worker
        self.pool = Workers(self, self.get_parameter("max_workers").value,
                               self.get_parameter("max_queued_goals").value)
        for name in (f"~/{topics.OPTIMIZE_GEAR_RATIO}", topics.OPTIMIZE_GEAR_RATIO):
            srv = self.create_service(OptimizeGearRatio, name, None, qos_profile=REQUEST_QOS,
                                      callback_group=self._group)
            srv.callback = partial(self._on_request, srv.service_name)  # resolved name: its clients are counted
        self.action_name = self.resolve_service_name(topics.OPTIMIZE_GEAR_RATIO_ACTION)
        self._action = ActionServer(
            self, OptimizeGearRatioAction, topics.OPTIMIZE_GEAR_RATIO_ACTION, self._execute_goal,
            callback_group=self._group, goal_callback=lambda goal: GoalResponse.ACCEPT,
            cancel_callback=self.pool.cancel_goal, goal_service_qos_profile=REQUEST_QOS,
            result_service_qos_profile=REQUEST_QOS, cancel_service_qos_profile=REQUEST_QOS)
        self._count_lock = threading.Lock()
        self.requests = 0
        self.get_logger().info(f"optimizer_node {__version__}: car {self.car.name}; max_workers "
                               f"{self.pool.max_workers}; service and action {self.action_name}")

    # -- one implementation for the service and the action ---------------------------------------
    def _next_id(self) -> int:
        with self._count_lock:
            self.requests += 1
            return self.requests

    def _prepare(self, msg, rid: int, kind: str) -> Prepared | str:
        """The request's snapshot, or why it is refused before any work (executor thread)."""
        supply = None
        if msg.use_measured_voltage:
            problem, missing = self.voltage.problem(), self.voltage.missing()
            supply = self.voltage.supply()  # after the checks: it holds at least what they saw
            why = request_refusal(problem, missing, supply, self.resolve_topic_name(topics.VOLTAGE_ESTIMATE.name))
            if why:
                return why
        return Prepared(rid, kind, conversions.optimize_request(msg), self.car.params, supply,
                        max(1, int(self.get_parameter("progress_every").value)),
                        1.0 / self.get_parameter("feedback_max_hz").value,
                        self.voltage.describe() if supply is not None else "")

    async def _series_arrived(self, msg) -> None:
        """With use_measured_voltage: until no estimate the sender reported is still on the way
        (at most SERIES_WAIT_S; what is still missing then is refused by _prepare)."""
        if msg.use_measured_voltage and self.voltage.on_the_way():
            deadline = time.monotonic() + SERIES_WAIT_S
            await until(lambda: not self.voltage.on_the_way() or time.monotonic() > deadline)

    def _work(self, prep: Prepared, goal_handle, cancel: threading.Event) -> Answer:
        """The search (worker thread); never raises."""
        try:
            if prep.supply is not None:
                short = coverage_problem(prep.request, prep.params, prep.supply)
                if short:
                    return Answer(refusal=short)
            progress = _Progress(self, prep, goal_handle)
            res = run_request(prep.request, prep.params, supply=prep.supply, config=self.config, cancel=cancel,
                              progress=progress)
            progress.flush()
            return Answer(result=res)
        except Exception as e:  # anything unexpected still answers, and the node stays up
            self.get_logger().error(f"{prep.kind} {prep.rid} failed: {type(e).__name__}: {e}")
            return Answer(refusal=f"{type(e).__name__}: {e}")

    def _fill(self, out, prep: Prepared | None, answer: Answer | None, job: Job | None, t0: float, refusal: str = ""):
        """The service response / action result ``out`` (the same fields) from the answer; ``t0``:
        time.monotonic() when the request came in."""
        res = answer.result if answer is not None else None
        if res is None:
            out.success = False
            out.message = refusal or (answer.refusal if answer is not None else "") or \
                f"cancelled ({job.cancel_reason if job is not None else 'no worker'})"
            out.wall_time = time.monotonic() - t0
            return out
        conversions.fill_optimize_response(out, res)
        out.success = bool(res.success)
        out.message = res.summary() if res.success else res.message
        if not res.success and job is not None and job.cancel.is_set() and job.cancel_reason:
            out.message += f" ({job.cancel_reason})"
        if res.success and prep.supply is not None:
            short = coverage_after(res, prep.supply)
            if short:
                out.success = False
                out.message = f"{short}; the search found {out.message}"
            out.message += f" ({prep.series})"
        started = job.started if job is not None and job.started is not None else t0
        out.wall_time = time.monotonic() - started  # the search's, not a queued goal's wait
        return out

    def _log(self, prep_or_rid, kind: str, msg, out) -> None:
        rid = prep_or_rid.rid if isinstance(prep_or_rid, Prepared) else prep_or_rid
        self.get_logger().info(f"{kind} {rid} ({msg.task}, {msg.method or 'exact'}): {out.message}")

    # -- the service -------------------------------------------------------------------------------
    async def _on_request(self, service_name: str, request, response):
        rid = self._next_id()
        t0 = time.monotonic()
        await self._series_arrived(request)
        prep = self._prepare(request, rid, "request")
        if isinstance(prep, str):
            out = self._fill(response, None, None, None, t0, refusal=prep)
            self._log(rid, "request", request, out)
            return out
        job = Job(f"request {rid}", partial(self._work, prep, None),
                  clients=lambda: self.count_clients(service_name))
        if not self.pool.try_start(job):
            out = self._fill(response, prep, None, None, t0, refusal=(
                f"{self.pool.busy_message()}; try again or use the action {self.action_name} "
                "(racecar_sim_interfaces/action/OptimizeGearRatio: it waits for a worker, with feedback and cancel)"))
            self._log(rid, "request", request, out)
            return out
        answer = await job.future
        out = self._fill(response, prep, answer, job, t0)
        self._log(rid, "request", request, out)
        return out

    # -- the action --------------------------------------------------------------------------------
    async def _execute_goal(self, goal_handle):
        rid = self._next_id()
        t0 = time.monotonic()
        goal = goal_handle.request
        result = OptimizeGearRatioAction.Result()
        await self._series_arrived(goal)
        prep = self._prepare(goal, rid, "goal")
        job = None
        if isinstance(prep, str):
            self._fill(result, None, None, None, t0, refusal=prep)
        elif goal_handle.is_cancel_requested:
            self._fill(result, prep, None, None, t0,
                       refusal="cancelled: the client cancelled the goal before it started")
        else:
            # the action's clients are those of its get_result service: the feedback topic's readers
            # also count recorders (the main job's records /racecar/*), which never go away with the client
            job = Job(f"goal {rid}", partial(self._work, prep, goal_handle),
                      clients=lambda: self.count_clients(f"{self.action_name}/_action/get_result"))
            self.pool.bind_goal(goal_handle, job)
            if self.pool.enqueue(job):
                answer = await job.future
                self._fill(result, prep, answer, job, t0)
            else:
                self._fill(result, prep, None, None, t0, refusal=(
                    f"{self.pool.busy_message()} (max_queued_goals = {self.pool.max_queued}); try again later"))
            self.pool.release_goal(goal_handle)
        if end_goal(goal_handle, result.success):  # a cancelled goal has no answer
            result = OptimizeGearRatioAction.Result(success=False, message=result.message or "cancelled",
                                                    wall_time=result.wall_time)
        self._log(rid, "goal", goal, result)
        return result

    # -- shutdown ----------------------------------------------------------------------------------
    def close(self) -> None:
        """Cancel every search (each stops within a sub-batch of simulations), then finish the recording."""
        n = len(self.pool.running) + len(self.pool.queued)
        if n and not self.pool.closed:
            self.get_logger().info(f"cancelling {n} search(es): the node is shutting down")
        if not self.pool.close(timeout_s=STOP_WAIT_S):
            self.get_logger().warn(f"a search did not stop within {STOP_WAIT_S:g} s of its cancel; the recording is "
                                   "finished anyway")
        super().close()

    def destroy_node(self):
        self.pool.close(timeout_s=0.0)
        self._action.destroy()
        return super().destroy_node()


class _Progress:
    """A search's progress callback (worker thread): every progress_every-th report (and the last)
    on the progress topic; for an action goal, feedback at most once per ``feedback_period_s``
    (the newest report then), the last report always (:meth:`flush` after the search)."""

    def __init__(self, node: OptimizerNode, prep: Prepared, goal_handle=None):
        self.node, self.prep, self.goal_handle = node, prep, goal_handle
        self.count = 0
        self.next_feedback = 0.0  # monotonic time the next feedback may go out
        self.held = None  # the newest report not sent as feedback yet

    def __call__(self, p) -> None:
        self.count += 1
        last = p.phase == "done"
        if self.count % self.prep.progress_every and not last:
            return
        node = self.node
        msg = conversions.optimizer_progress(p, self.prep.rid, node.get_clock().now().to_msg())
        try:
            with node._progress_lock:
                node._progress.publish(msg)
            if self.goal_handle is not None:
                self.held = msg
                now = time.monotonic()
                if last or now >= self.next_feedback:
                    self.next_feedback = now + self.prep.feedback_period_s
                    self.flush()
        except Exception as e:  # shutting down: the publishers are gone; the search is being cancelled
            node.get_logger().debug(f"progress of {self.prep.kind} {self.prep.rid} not published: {e}")

    def flush(self) -> None:
        """Send the held report as feedback (the search's last one, when called after it)."""
        msg, self.held = self.held, None
        if msg is None or self.goal_handle is None:
            return
        fb = OptimizeGearRatioAction.Feedback()
        for f in FEEDBACK_FIELDS:
            setattr(fb, f, getattr(msg, f))
        try:
            self.goal_handle.publish_feedback(fb)
        except Exception as e:  # shutting down
            self.node.get_logger().debug(f"feedback of goal {self.prep.rid} not published: {e}")


main = node_main(OptimizerNode)


if __name__ == "__main__":
    sys.exit(main())
