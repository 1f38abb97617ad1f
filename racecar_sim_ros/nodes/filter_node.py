"""filter_node: measured battery voltage in, voltage estimate and the filtering process out.

Subscribes (relative names, in the node's namespace, ``/racecar`` by default; the contract's
lossless delivery with the reliability of the ``input_reliability`` parameter):
  battery          sensor_msgs/BatteryState (voltage [V] at header.stamp)
  battery_samples  racecar_sim_interfaces/VoltageSamples (batched logger samples)
Every sample is validated (NaN, range, out-of-order, duplicate timestamps), counted and, if
accepted, low-pass filtered (measured.stream.VoltageFilter); samples missing against the nominal
rate are counted too (``missing``). The battery subscription is raw: its callback takes every
BatteryState already queued behind the one it got (recording.take_pending), reads stamp and
voltage from the CDR bytes (:func:`battery_cdr`) and hands them to the filter as one array, so a
burst (a replay at --rate 0) costs a few callbacks and numpy passes, not one of each per sample;
the estimates do not depend on how the samples were grouped. Publishes:
  voltage_estimate    VoltageEstimate (every estimate_period_s of log time)
  filter/status       diagnostic_msgs/DiagnosticArray, 1 Hz (also on /diagnostics): status[0] the
                      counters of every source and the running screen, status[1] the input QoS
                      (ERROR naming topic, policy and fix while a publisher cannot match); one last
                      status with ``final = True`` when the node shuts down: the complete counts
  sensitivity_report  SensitivityReport (latched): the filtering process of model.md
The service run_filter (and ~/run_filter) and the action run_filter (RunFilter: feedback runs_done,
runs_total, fraction; cancel) run the filtering process on request, one implementation; it also
runs by itself when the measured voltage moves by more than rerun_threshold_v.

Responsive while it computes: the screen runs in a worker thread (the model's kernels release the
GIL), one batch of ``screen_chunk_rows`` runs at a time, on all cores but one. A newer
request supersedes a running screen (the older request answers success=false), a moved voltage
supersedes a running automatic screen, a cancelled goal stops it, shutdown stops it; each at the
next batch. The service and the action callbacks are coroutines in their own (reentrant)
callback group: while they wait for the worker, the executor thread goes on taking samples in and
publishing the status, on any executor (the SingleThreadedExecutor of ``main`` costs the least per
message; a MultiThreadedExecutor cost about twice the CPU per BatteryState, measured).

The final status is what a consumer takes the counts from (the main job): the last message on
filter/status, status[0] (name "racecar_sim: filter_node voltage stream"), key/values
``<source>.accepted``, ``<source>.rejected_nan|_range|_order|_duplicate``, ``<source>.missing`` per
source (``battery``, ``samples:<channel>``), the totals ``accepted``, ``rejected``, ``missing``,
``<source>.estimates`` (held for the series, at most ``max_estimates``; the oldest roll off,
counted in ``<source>.estimates_dropped``), ``primary_source``, ``received.battery`` / ``received.battery_samples`` (messages taken in per
input topic), ``estimates_published``, and ``final`` = "True" on the one published at shutdown. A
VoltageEstimate's counters are those at its stamp: the samples after the last estimate are not in
them. The /diagnostics copy of every status carries one more DiagnosticStatus, the node's delivery
report (nodes.infra.delivery: ``<voltage_estimate>.published`` and ``.subscribers``, the matched
readers; ``final`` at shutdown): the sender's count a collector of the estimates compares with
(docs/handoffs.md).

With the measured voltage, U is no longer the Table 1 estimate: U_term(t) is the measured series
and its uncertainty is the measurement's.
"""
from __future__ import annotations

import math
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.action import ActionServer, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.duration import Duration

from racecar_sim_interfaces.action import RunFilter as RunFilterAction
from racecar_sim_interfaces.msg import SensitivityReport, VoltageEstimate, VoltageSamples
import numpy as np
from racecar_sim_interfaces.srv import RunFilter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import BatteryState

from racecar_sim_ros import __version__
from racecar_sim_ros.analysis.sensitivity.settings import check_screen_settings
from racecar_sim_ros.logs import topics
from racecar_sim_ros.logs.cdr_battery import battery_fields
from racecar_sim_ros.measured import (ESTIMATE_PERIOD_S, GAIN_REL, MAX_ESTIMATES, OFFSET_V, TAU_S, U_MAX_V, U_MIN_V,
                                      VoltageFilter, primary_source)
from racecar_sim_ros.measured.rerun import RerunRule
from racecar_sim_ros.model import Car
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.sim import DEFAULT_DT, DT_RANGE
from racecar_sim_ros.nodes.infra import conversions
from racecar_sim_ros.nodes.infra.delivery import DeliveryReport, on_change
from racecar_sim_ros.nodes.infra.params import parameter_rules
from racecar_sim_ros.nodes.infra.qos import RELIABILITY, IncompatibleQosMonitor, input_qos, policy_name, qos_for
from racecar_sim_ros.nodes.infra.recording import RecordingNode, take_pending
from racecar_sim_ros.nodes.infra.runner import node_main, when_name_checked
from racecar_sim_ros.nodes.infra.event_params import declare_event_parameters, event_from_parameters
from racecar_sim_ros.nodes.infra.shared import CarParameters, float_range
from racecar_sim_ros.nodes.infra.worker import Workers, end_goal, until
from racecar_sim_ros.nodes.screen_jobs import ScreenJob

STREAM_STATUS = "racecar_sim: filter_node voltage stream"  # status[0] of filter/status and /diagnostics
QOS_STATUS = "racecar_sim: filter_node input QoS"  # status[1]
INPUTS = ((topics.BATTERY, BatteryState), (topics.BATTERY_SAMPLES, VoltageSamples))


def battery_cdr(data: bytes) -> tuple[int, float]:
    """(header.stamp [ns], voltage [V]) of a serialized sensor_msgs/BatteryState, read at its fixed
    layout by the package's one BatteryState CDR reader (logs/cdr_battery.battery_fields);
    bytes not in that layout are read by rclpy (conversions.battery_sample of the same message)."""
    fields = battery_fields(data)
    if fields is None:
        msg = deserialize_message(data, BatteryState)
        return int(conversions.battery_sample(msg)[0][0]), float(msg.voltage)
    return fields[0], fields[1]


def _declare(node) -> None:
    """The node's parameters (units in the names or the descriptions); the stream and QoS
    settings are fixed at start-up, the filter defaults are measured's (the CLI's)."""
    d = node.declare_parameter
    ro = dict(read_only=True)
    d("voltage_min_v", U_MIN_V, ParameterDescriptor(description="lowest plausible sample [V]", **ro))
    d("voltage_max_v", U_MAX_V, ParameterDescriptor(description="highest plausible sample [V]", **ro))
    d("filter_time_constant_s", TAU_S, ParameterDescriptor(
        description="low-pass time constant [s]", floating_point_range=float_range(1e-5, 100.0), **ro))
    d("estimate_period_s", ESTIMATE_PERIOD_S, ParameterDescriptor(
        description="one voltage estimate per this much log time [s]", floating_point_range=float_range(1e-4, 10.0),
        **ro))
    d("max_estimates", MAX_ESTIMATES, ParameterDescriptor(
        description="estimates held per source for the series the screens use (24 B each; beyond it the oldest "
                    "roll off, counted in <source>.estimates_dropped) [1]",
        integer_range=[IntegerRange(from_value=2, to_value=100_000_000, step=1)], **ro))
    d("logger_gain_error", GAIN_REL, ParameterDescriptor(description="logger gain error, relative, 1 sigma [1]", **ro))
    d("logger_offset_error_v", OFFSET_V, ParameterDescriptor(description="logger offset error, 1 sigma [V]", **ro))
    d("input_reliability", "reliable", ParameterDescriptor(
        description="QoS reliability of the voltage inputs (battery, battery_samples): reliable (nothing lost in "
                    "transport; a best-effort publisher cannot match and is reported as an ERROR on /diagnostics) | "
                    "best_effort (takes sensor-data publishers too; samples lost in transport count as missing)",
        additional_constraints="reliable | best_effort", **ro))
    d("auto_rerun", True, ParameterDescriptor(description="rerun the filtering process when the voltage moves"))
    d("rerun_threshold_v", 0.5, ParameterDescriptor(
        description="mean measured voltage change that reruns the filtering process [V]"))
    d("rerun_min_period_s", 2.0, ParameterDescriptor(description="at most one automatic rerun per this wall time [s]"))
    d("min_series_s", 0.5, ParameterDescriptor(description="log time needed before the measured voltage is used [s]"))
    d("report_on_start", True, ParameterDescriptor(description="publish a Table 1 report at start-up"))
    d("delta", 0.05, ParameterDescriptor(description="default relative perturbation of the screen [1]",
                                         floating_point_range=float_range(1e-6, 0.999)))
    d("budget_total", 0.10, ParameterDescriptor(description="default total output budget [1]",
                                                floating_point_range=float_range(1e-6, 1.0)))
    d("threshold_pct", 0.25, ParameterDescriptor(description="default keep threshold on A1 [%]"))
    d("output", "speed_at_t_star", ParameterDescriptor(
        description="default output: speed_at_t_star | event_time | speed_at_distance | energy"))
    declare_event_parameters(node)
    d("screen_dt_s", DEFAULT_DT, ParameterDescriptor(
        description="longest integration step of the screen's simulations [s]", floating_point_range=float_range(*DT_RANGE)))
    d("screen_chunk_rows", 8, ParameterDescriptor(
        description="simulations per batch of the screen [1]; a superseded or cancelled screen stops after its "
                    "running batch", integer_range=[IntegerRange(from_value=1, to_value=512, step=1)]))


#: the parameters a screen request takes when its field is 0 / '' (check_screen_settings' order)
SCREEN_DEFAULTS = ("output", "delta", "budget_total", "threshold_pct")
#: the status follows new samples or estimates within this period [s] (besides the 1 Hz status)
STATUS_PROMPT_S = 0.2


class FilterNode(RecordingNode):
    RECORD_DESCRIPTION = "MCAP of everything this node publishes and accepts ('' = off)"

    def __init__(self, **kwargs):
        super().__init__("filter_node", **kwargs)
        _declare(self)
        rules = parameter_rules(self)
        rules.check(self._check_screen_defaults, names=SCREEN_DEFAULTS)  # a bad default is refused, not run
        self._check_screen_defaults({})  # and at start-up (-p, a params file): one line, exit 1
        self.car = CarParameters(self)
        self._new_stream()  # refuses bad settings now, not at the first sample
        reliability = self.get_parameter("input_reliability").value
        if reliability not in RELIABILITY:
            raise RacecarError(f"input_reliability = {reliability!r}: allowed {' | '.join(RELIABILITY)}")
        # the streams, counters, recorder and jobs are shared by the executor and the worker thread
        self._lock = threading.RLock()
        self.streams: dict[str, VoltageFilter] = {}  # one per source: "battery", "samples:<channel>"
        self._pub_est = self.rec.publisher_for(VoltageEstimate, topics.VOLTAGE_ESTIMATE)
        self._pub_status = self.rec.publisher_for(DiagnosticArray, topics.FILTER_STATUS)
        self._pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name, qos_for(topics.DIAGNOSTICS))
        self._pub_report = self.rec.publisher_for(SensitivityReport, topics.SENSITIVITY_REPORT)
        self.received = {topics.BATTERY.name: 0, topics.BATTERY_SAMPLES.name: 0}  # messages taken in per input
        self.estimates_published = 0
        self.delivery = DeliveryReport(self)
        self.delivery.track(self._pub_est.topic, self._pub_est, lambda: self.estimates_published)
        # the replay starts once the estimates' readers are matched: say so at once (the whole status
        # once the name is checked, the delivery report alone before)
        self._begun = False
        self.delivery.publish_on_match(publish=lambda: self.publish_status() if self._begun else self.delivery.publish())
        # the requests wait (as coroutines) for the worker: a group of their own, so the ingestion and
        # the status timer (the node's default group) are never held by a waiting request
        requests = ReentrantCallbackGroup()
        self.qos_monitor = IncompatibleQosMonitor(self, self._qos_fix, on_change=self.publish_status)
        self._subs = {}
        self.battery_callbacks = 0  # callbacks of the battery subscription (each takes what is queued)
        for (topic, msg_type), cb in zip(INPUTS, (self._on_battery, self._on_samples)):
            self.rec.add_topic(topic.name, msg_type)  # what was accepted is recorded too (the raw inputs)
            profile = input_qos(topic, reliability)
            self._subs[topic.name] = self.create_subscription(
                msg_type, topic.name, cb, profile, raw=msg_type is BatteryState,
                event_callbacks=self.qos_monitor.event_callbacks(topic.name, profile))
            self.delivery.listen(self._subs[topic.name].topic_name, self._subs[topic.name])
        self.create_service(RunFilter, f"~/{topics.RUN_FILTER}", self._on_run_filter, callback_group=requests)
        self.create_service(RunFilter, topics.RUN_FILTER, self._on_run_filter, callback_group=requests)
        self._action = ActionServer(self, RunFilterAction, topics.RUN_FILTER_ACTION, self._execute_goal,
                                    callback_group=requests, goal_callback=lambda _goal: GoalResponse.ACCEPT,
                                    cancel_callback=lambda goal_handle: self.worker.cancel_goal(goal_handle))
        self.batches_rejected = 0
        self.batches_lost = 0
        self._last_seq: dict[str, int] = {}
        self._restarts_seen: dict[str, int] = {}
        self.reports = 0
        self.reruns_failed = 0  # automatic reruns that failed (counted, logged, retried)
        self.screens_superseded = 0
        self.screens_cancelled = 0
        self._report_voltage = math.nan
        self._last_auto = 0.0
        self.last_report = None
        self._job: ScreenJob | None = None  # the newest screen
        self._jobs: dict[int, ScreenJob] = {}  # open ones
        self._next_id = 0
        # one screen at a time; the newest supersedes the running one (it stops after its batch)
        self.worker = Workers(self, max_workers=1, max_queued=0, watch_period_s=None)
        self.get_logger().info(f"filter_node {__version__}: car {self.car.name}, inputs {reliability}")
        when_name_checked(self._begin)  # a refused duplicate publishes no report and no status

    def _begin(self) -> None:
        """Once the name is this node's own: the 1 Hz status (and reruns), the status within
        STATUS_PROMPT_S of new samples (a sender confirming its handoff by counts learns them at
        once, not at the next second), the start-up report."""
        self._begun = True
        self.create_timer(1.0, self._tick)
        on_change(self, STATUS_PROMPT_S, lambda: [*self.received.values(), self.estimates_published],
                  self.publish_status)
        if self.get_parameter("report_on_start").value:
            self._submit("start", use_measured=False)

    def _check_screen_defaults(self, changes: dict) -> None:
        """On-set: the screen's defaults (output, delta, budget_total, threshold_pct) as a request would get them."""
        check_screen_settings(*(parameter_rules(self).value(n, changes) for n in SCREEN_DEFAULTS))

    def _new_stream(self) -> VoltageFilter:
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        return VoltageFilter(u_min_v=g("voltage_min_v"), u_max_v=g("voltage_max_v"), tau_s=g("filter_time_constant_s"),
                             estimate_period_s=g("estimate_period_s"), max_estimates=g("max_estimates"),
                             gain_rel=g("logger_gain_error"),
                             offset_v=g("logger_offset_error_v"))

    def _qos_fix(self, topic: str, policy: str) -> str:
        if policy == "RELIABILITY" and self.get_parameter("input_reliability").value == "reliable":
            return ("the publisher is best effort (e.g. the sensor-data QoS of a sensor bridge): publish reliable, or "
                    "start filter_node with -p input_reliability:=best_effort")
        ours = policy_name(self.qos_monitor.subscriptions[topic])
        return f"make the publisher's {policy} policy compatible with {ours}"

    # --- ingestion ----------------------------------------------------------------------------------
    def stream(self, source: str) -> VoltageFilter:
        """The stream of one source (created on first use with the node's filter settings)."""
        with self._lock:
            if source not in self.streams:
                self.streams[source] = self._new_stream()
            return self.streams[source]

    @property
    def primary(self) -> tuple[str, VoltageFilter] | tuple[None, None]:
        """The source that drives the filtering process and the simulation (measured.stream.primary_source)."""
        def span(st):
            e = st.estimates
            return (e[-1].t_ns - e[0].t_ns if len(e) > 1 else 0), st.counters.accepted
        with self._lock:
            src = primary_source({k: span(st) for k, st in self.streams.items()})
            return (src, self.streams[src]) if src is not None else (None, None)

    def _on_battery(self, data: bytes) -> None:
        """A serialized BatteryState and every one queued behind it: one filter pass for all."""
        self.battery_callbacks += 1
        self._take_battery([data] + take_pending(self._subs[topics.BATTERY.name]))

    def _take_battery(self, batch: list[bytes]) -> None:
        stamps_volts = [battery_cdr(d) for d in batch]
        with self._lock:
            self.received[topics.BATTERY.name] += len(batch)
            for d in batch:
                self.rec.write_serialized(topics.BATTERY.name, d)
            st = self.stream("battery")
            t_ns, u_v = zip(*stamps_volts)
            self._emit("battery", st, st.add(np.array(t_ns, dtype=np.int64), np.array(u_v, dtype=np.float64)))

    def _on_samples(self, msg: VoltageSamples) -> None:
        with self._lock:
            self.rec.write(topics.BATTERY_SAMPLES.name, msg)
            self.received[topics.BATTERY_SAMPLES.name] += 1
            ch = msg.channel
            last = self._last_seq.get(ch)
            if last is not None and msg.sequence > last + 1:
                self.batches_lost += int(msg.sequence - last - 1)
            # a sequence that goes back is a restarted bridge: count from there
            self._last_seq[ch] = int(msg.sequence)
            try:
                t_ns, u_v = conversions.samples_si(msg)
            except RacecarError as e:
                self.batches_rejected += 1
                self.get_logger().warn(f"batch {msg.sequence} on channel {ch!r} rejected: {e}")
                return
            source = f"samples:{ch}"
            st = self.stream(source)
            self._emit(source, st, st.add(t_ns, u_v, period_s=msg.sample_period))

    def _emit(self, source: str, stream: VoltageFilter, estimates) -> None:
        c = stream.counters
        for e in estimates:
            if c.restarts != self._restarts_seen.get(source, 0):
                self._restarts_seen[source] = c.restarts
                self.get_logger().info(f"{source}: the log time went back by more than "
                                       f"{stream.restart_jump_s} s: a new log, the series restarted")
            self._pub_est.publish(conversions.voltage_estimate(e, c if e.counters is None else e.counters, source,
                                                                stream.tau_s))
            self.estimates_published += 1

    # --- status ------------------------------------------------------------------------------------
    def _sum(self, name: str) -> int:
        with self._lock:
            return sum(getattr(st.counters, name) for st in self.streams.values())

    @property
    def rejected(self) -> int:
        return self._sum("rejected")

    @property
    def accepted(self) -> int:
        return self._sum("accepted")

    @property
    def missing(self) -> int:
        return self._sum("missing")

    def status(self) -> dict:
        """Counters of every source (``<source>.accepted``, ``.rejected_*``, ``.missing``, ...) and
        their totals, batch losses, the screens, and the primary source's noise and mean."""
        with self._lock:
            d = {"batches_rejected": self.batches_rejected, "batches_lost": self.batches_lost, "reports": self.reports,
                 "reruns_failed": self.reruns_failed, "accepted": self.accepted, "rejected": self.rejected,
                 "missing": self.missing, "estimates_published": self.estimates_published}
            d.update({f"received.{t}": n for t, n in self.received.items()})
            for src, st in self.streams.items():
                for k, v in st.counters.as_dict().items():
                    d[f"{src}.{k}"] = v
                d[f"{src}.estimates"] = len(st.estimates)
                d[f"{src}.estimates_dropped"] = st.estimates.dropped
                d[f"{src}.nominal_period_s"] = st.nominal_period_s()
            src, st = self.primary
            d["primary_source"] = src or ""
            d["noise_sigma_v"] = st.noise_sigma_v if st else math.nan
            d["mean_voltage_v"] = st.mean_voltage() if st else math.nan
            job = self._job if self._job is not None and not self._job.done else None
            d.update(screen_running=job.kind if job else "", screen_runs_done=job.runs_done if job else 0,
                     screen_runs_total=job.runs_total if job else 0, screens_superseded=self.screens_superseded,
                     screens_cancelled=self.screens_cancelled,
                     input_reliability=self.get_parameter("input_reliability").value)
            return d

    def publish_status(self, final: bool = False) -> DiagnosticArray:
        """status[0]: the stream counters (OK, WARN when anything was rejected, lost or missing);
        status[1]: the input QoS (ERROR while a publisher cannot match). ``final``: the last one."""
        with self._lock:
            values = self.status()
            values["final"] = final
            bad = values["rejected"] + self.batches_rejected + self.batches_lost
            arr = conversions.diagnostic_array(
                values, name=STREAM_STATUS, hardware_id="battery", ok=bad == 0 and values["missing"] == 0,
                message=f"{values['accepted']} samples accepted, {bad} rejected or lost (batches: {self.batches_lost} "
                        f"lost), {values['missing']} missing against the nominal rate" + (" (final)" if final else ""),
                stamp=self.get_clock().now().to_msg())
            arr.status.append(self.qos_monitor.status(QOS_STATUS, "battery"))
            self._pub_status.publish(arr)
            self._pub_diag.publish(DiagnosticArray(header=arr.header, status=[*arr.status, self.delivery.status(final)]))
            return arr

    def _tick(self) -> None:
        """The 1 Hz timer: publish the status, then rerun the filtering process if the voltage moved."""
        self.publish_status()
        self._auto_rerun()

    # --- the screens -------------------------------------------------------------------------------
    def _auto_rerun(self) -> None:
        if not self.get_parameter("auto_rerun").value:
            return
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        rule = RerunRule(g("rerun_threshold_v"), g("min_series_s"), g("rerun_min_period_s"))
        with self._lock:
            src, stream = self.primary
            sup = stream.supply() if stream else None
            if sup is None:
                return
            mean = stream.mean_voltage()
            running = self._job if self._job is not None and not self._job.done else None
            if not rule.due(float(sup.t[-1]), mean, running.kind if running else "",
                            running.voltage_v if running is not None and running.use_measured else math.nan,
                            self._report_voltage, time.monotonic() - self._last_auto):
                return
            self._last_auto = time.monotonic()
            self._submit("auto", use_measured=True, supply=(src, sup, mean))

    def _submit(self, kind: str, use_measured: bool, output=None, delta=None, budget_total=None, threshold_pct=None,
                supply=None) -> ScreenJob:
        """Start a screen in the worker (it supersedes the running one); raises ValueError when it
        cannot start (no measured voltage yet). ``supply``: (source, MeasuredVoltage, mean V)."""
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        with self._lock:
            if use_measured and supply is None:
                src, stream = self.primary
                sup = stream.supply() if stream else None
                if sup is None:
                    raise ValueError(f"use_measured_voltage: no measured voltage accepted yet on "
                                     f"{self.resolve_topic_name(topics.BATTERY.name)} or "
                                     f"{self.resolve_topic_name(topics.BATTERY_SAMPLES.name)} "
                                     "(need at least 2 estimates)")
                supply = (src, sup, stream.mean_voltage())
            src, sup, mean = supply if supply is not None else ("", None, math.nan)
            kw = dict(car=Car(self.car.params, self.car.uncertainty, self.car.name),
                      event=event_from_parameters(self, {}), output=output or g("output"), supply=sup,
                      delta=delta if delta is not None else g("delta"),
                      budget_total=budget_total if budget_total is not None else g("budget_total"),
                      threshold_pct=threshold_pct if threshold_pct is not None else g("threshold_pct"),
                      dt=g("screen_dt_s"), chunk_rows=g("screen_chunk_rows"))
            # a bad request is answered at once and supersedes nothing
            check_screen_settings(kw["output"], kw["delta"], kw["budget_total"], kw["threshold_pct"])
            self._next_id += 1
            job = ScreenJob(self._next_id, kind, use_measured, kw, self._on_screen_done, mean, src)
            older = self._job if self._job is not None and not self._job.done else None
            if older is not None:
                older.superseded_by = job.id
            self._jobs[job.id] = job
            if not self.worker.supersede(job, f"superseded by screen {job.id}"):
                del self._jobs[job.id]
                if older is not None:
                    older.superseded_by = 0
                raise RacecarError("filter_node is shutting down: no new screen")
            self._job = job
            return job

    def _on_screen_done(self, job: ScreenJob, answer) -> None:
        """A screen's answer (in the thread that finished it): the result, an error, cancelled."""
        kind, payload = answer if answer is not None else ("cancelled", None)
        with self._lock:
            if self._jobs.pop(job.id, None) is None:
                return
            if kind == "done":
                self._publish_report(job, payload)
            elif kind == "error":
                if job.kind == "auto":  # e.g. a live series still shorter than the nominal run: retried
                    self.reruns_failed += 1
                    self.get_logger().warning(f"automatic rerun of the filtering process skipped (retried every "
                                              f"rerun_min_period_s): {payload}", throttle_duration_sec=30.0)
                job.finish(False, payload)
            elif job.superseded_by:
                self.screens_superseded += 1
                job.finish(False, f"superseded by a newer screen (screen {job.superseded_by}) before it finished; "
                                  "no report from this one")
            else:
                self.screens_cancelled += 1
                job.finish(False, f"cancelled ({job.cancel_reason or 'by the node'}) before it finished; no report")
        self._wake()

    def _wake(self) -> None:
        """Wake the executor: a request waiting for its screen goes on (called from the worker thread)."""
        ex = self.executor
        if ex is not None:
            ex.wake()

    def _publish_report(self, job: ScreenJob, res) -> None:
        msg = conversions.sensitivity_report(res, self.get_clock().now().to_msg())
        self.last_report = msg
        self._pub_report.publish(msg)
        self.reports += 1
        if job.use_measured:
            self._report_voltage = job.voltage_v
        self.get_logger().info(f"filtering process ({'measured ' + job.source if job.use_measured else 'Table 1'} U): "
                               f"{res.summary()}")
        job.finish(True, res.summary(), msg)

    def _request(self, request) -> ScreenJob:
        """The screen of a RunFilter request or goal (0 / '' = the node's default)."""
        return self._submit("request", use_measured=request.use_measured_voltage, output=request.output or None,
                            delta=request.delta or None, budget_total=request.budget_total or None,
                            threshold_pct=request.threshold_pct or None)

    @staticmethod
    def _answer(job: ScreenJob, out):
        out.success, out.message = job.success, job.message
        if job.report is not None:
            out.report = job.report
        return out

    def run_filter(self, use_measured: bool, output=None, delta=None, budget_total=None, threshold_pct=None,
                   timeout_s: float | None = None) -> ScreenJob:
        """Run the screen with Table 1's U or the measured voltage and wait for it (published latched)."""
        job = self._submit("request", use_measured, output, delta, budget_total, threshold_pct)
        job.wait(timeout=timeout_s)
        return job

    async def _on_run_filter(self, request, response):
        try:
            job = self._request(request)
        except Exception as e:  # bad request or no data: answer, stay up
            response.success = False
            response.message = f"{e}"
            return response
        await until(lambda: job.done)  # the executor goes on meanwhile (ingestion, status, other requests)
        return self._answer(job, response)

    async def _execute_goal(self, goal_handle):
        result = RunFilterAction.Result()
        try:
            job = self._request(goal_handle.request)
        except Exception as e:
            goal_handle.abort()
            result.success, result.message = False, f"{e}"
            return result
        self.worker.bind_goal(goal_handle, job)
        try:
            seen, cancelled = -1, False
            while not job.done:
                if goal_handle.is_cancel_requested and not cancelled:  # (the cancel callback did it already)
                    self.worker.cancel(job, "the client cancelled the goal")
                    cancelled = True
                if job.version != seen and job.runs_total:
                    goal_handle.publish_feedback(RunFilterAction.Feedback(
                        runs_done=job.runs_done, runs_total=job.runs_total,
                        fraction=job.runs_done / job.runs_total))
                seen = job.version
                await until(lambda: job.done or job.version != seen
                            or (goal_handle.is_cancel_requested and not cancelled))
        finally:
            self.worker.release_goal(goal_handle)
        self._answer(job, result)
        end_goal(goal_handle, job.success)
        return result

    # --- shutdown ----------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the running screen and the worker, publish the final status (complete counts),
        finish the recording."""
        self.worker.close(timeout_s=10.0)
        self._drain_inputs()
        try:
            self.publish_status(final=True)
            deadline = time.monotonic() + 2.0  # both acknowledged within one 2 s window (they go out together)
            self._pub_status.wait_for_all_acked(2.0)
            self._pub_diag.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
        except Exception as e:  # the context is already shut down: the counts are in the log
            self.get_logger().warn(f"final status not published ({e}): {self.status()}")
        super().close()

    def _drain_inputs(self) -> None:
        """What the subscriptions received but no callback had yet (the stop came between): taken and
        counted before the final status, so a sample the sender saw delivered is in the counts."""
        try:
            for batch in iter(lambda: take_pending(self._subs[topics.BATTERY.name]), []):
                self._take_battery(batch)
            for msg in take_pending(self._subs[topics.BATTERY_SAMPLES.name]):
                self._on_samples(msg)
        except Exception as e:  # the context is already shut down: nothing more can be taken
            self.get_logger().warn(f"inputs not drained at shutdown ({e})")

    def destroy_node(self):
        self.worker.close(timeout_s=10.0)
        self._action.destroy()  # rclpy's destroy_node leaves waitables: the node would stay on the graph
        return super().destroy_node()


main = node_main(FilterNode)


if __name__ == "__main__":
    sys.exit(main())
