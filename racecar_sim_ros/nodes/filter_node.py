"""filter_node: measured battery voltage in, voltage estimate and the filtering process out.

Subscribes (reliable, deep queues):
  /racecar/battery          sensor_msgs/BatteryState (voltage [V] at header.stamp)
  /racecar/battery_samples  racecar_sim_interfaces/VoltageSamples (batched logger samples)
Every sample is validated (NaN, range, out-of-order, duplicate timestamps), counted and, if
accepted, low-pass filtered (measured.stream). Publishes:
  /racecar/voltage_estimate    VoltageEstimate (every estimate_period_s of log time)
  /racecar/filter/status       diagnostic_msgs/DiagnosticArray (counters, 1 Hz; also /diagnostics)
  /racecar/sensitivity_report  SensitivityReport (latched): the filtering process of model.md
Service ~/run_filter and /racecar/run_filter (RunFilter) run the filtering process on request;
it also runs by itself when the measured voltage moves by more than rerun_threshold_v.
With the measured voltage, U is no longer the Table 1 estimate: U_term(t) is the measured
series and its uncertainty is the measurement's.
"""
from __future__ import annotations

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor

from racecar_sim_interfaces.msg import SensitivityReport, VoltageEstimate, VoltageSamples
from racecar_sim_interfaces.srv import RunFilter
from sensor_msgs.msg import BatteryState

from racecar_sim_ros import __version__
from racecar_sim_ros.analysis.sensitivity import Budget, OutputSpec, screen
from racecar_sim_ros.logs import topics
from racecar_sim_ros.measured import VoltageStream, primary_source
from racecar_sim_ros.model import Car, Event
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.nodes import conversions
from racecar_sim_ros.nodes.qos import qos_for
from racecar_sim_ros.nodes.recording import RecordingNode
from racecar_sim_ros.nodes.runner import node_main
from racecar_sim_ros.nodes.shared import CarParameters, float_range

BATTERY = topics.full(topics.BATTERY.name)
BATTERY_SAMPLES = topics.full(topics.BATTERY_SAMPLES.name)


class FilterNode(RecordingNode):
    RECORD_DESCRIPTION = "MCAP of everything this node publishes and accepts ('' = off)"

    def __init__(self, **kwargs):
        super().__init__("filter_node", **kwargs)
        d = self.declare_parameter
        # the stream settings are fixed at start-up (streams exist per source from the first sample on)
        d("voltage_min_v", 0.0, ParameterDescriptor(description="lowest plausible sample [V]", read_only=True))
        d("voltage_max_v", 100.0, ParameterDescriptor(description="highest plausible sample [V]", read_only=True))
        d("filter_time_constant_s", 0.05, ParameterDescriptor(
            description="low-pass time constant [s]", floating_point_range=float_range(1e-5, 100.0), read_only=True))
        d("estimate_period_s", 0.01, ParameterDescriptor(
            description="one voltage estimate per this much log time [s]", floating_point_range=float_range(1e-4, 10.0),
            read_only=True))
        d("logger_gain_error", 0.002, ParameterDescriptor(description="logger gain error, relative, 1 sigma [1]",
                                                          read_only=True))
        d("logger_offset_error_v", 0.01, ParameterDescriptor(description="logger offset error, 1 sigma [V]",
                                                             read_only=True))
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
        d("event_speed_kmh", 40.0, ParameterDescriptor(description="the task of the screen: target speed [km/h]"))
        self.car = CarParameters(self)
        self._new_stream()  # refuses bad settings now, not at the first sample
        self.streams: dict[str, VoltageStream] = {}  # one per source: "battery", "samples:<channel>"
        self._pub_est = self.rec.publisher_for(VoltageEstimate, topics.VOLTAGE_ESTIMATE)
        self._pub_status = self.rec.publisher_for(DiagnosticArray, topics.FILTER_STATUS)
        self._pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name, qos_for(topics.DIAGNOSTICS))
        self._pub_report = self.rec.publisher_for(SensitivityReport, topics.SENSITIVITY_REPORT)
        # what was accepted is recorded too (the raw inputs of every estimate)
        self.rec.add_topic(BATTERY, BatteryState)
        self.rec.add_topic(BATTERY_SAMPLES, VoltageSamples)
        self.create_subscription(BatteryState, BATTERY, self._on_battery, qos_for(topics.BATTERY))
        self.create_subscription(VoltageSamples, BATTERY_SAMPLES, self._on_samples, qos_for(topics.BATTERY_SAMPLES))
        self.create_service(RunFilter, f"~/{topics.RUN_FILTER}", self._on_run_filter)
        self.create_service(RunFilter, topics.full(topics.RUN_FILTER), self._on_run_filter)
        self.create_timer(1.0, self._tick)
        self.batches_rejected = 0
        self.batches_lost = 0
        self._last_seq: dict[str, int] = {}
        self._restarts_seen: dict[str, int] = {}
        self.reports = 0
        self.reruns_failed = 0  # automatic reruns that raised (counted, logged, retried)
        self._report_voltage = math.nan
        self._last_auto = 0.0
        self.last_report = None
        self.get_logger().info(f"filter_node {__version__}: car {self.car.name}")
        if self.get_parameter("report_on_start").value:
            self.run_filter(use_measured=False)

    def _new_stream(self) -> VoltageStream:
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        return VoltageStream(u_min_v=g("voltage_min_v"), u_max_v=g("voltage_max_v"), tau_s=g("filter_time_constant_s"),
                             estimate_period_s=g("estimate_period_s"), gain_rel=g("logger_gain_error"),
                             offset_v=g("logger_offset_error_v"))

    def stream(self, source: str) -> VoltageStream:
        """The stream of one source (created on first use with the node's filter settings)."""
        if source not in self.streams:
            self.streams[source] = self._new_stream()
        return self.streams[source]

    @property
    def primary(self) -> tuple[str, VoltageStream] | tuple[None, None]:
        """The source that drives the filtering process and the simulation (measured.stream.primary_source)."""
        def span(st):
            e = st.estimates
            return (e[-1].t_ns - e[0].t_ns if len(e) > 1 else 0), st.counters.accepted
        src = primary_source({k: span(st) for k, st in self.streams.items()})
        return (src, self.streams[src]) if src is not None else (None, None)

    def _on_battery(self, msg: BatteryState) -> None:
        self.rec.write(BATTERY, msg)
        st = self.stream("battery")
        self._emit("battery", st, st.add(*conversions.battery_sample(msg)))

    def _on_samples(self, msg: VoltageSamples) -> None:
        self.rec.write(BATTERY_SAMPLES, msg)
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
        self._emit(source, st, st.add(t_ns, u_v))

    def _emit(self, source: str, stream: VoltageStream, estimates) -> None:
        c = stream.counters
        for e in estimates:
            if c.restarts != self._restarts_seen.get(source, 0):
                self._restarts_seen[source] = c.restarts
                self.get_logger().info(f"{source}: the log time went back by more than "
                                       f"{stream.restart_jump_s} s: a new log, the series restarted")
            self._pub_est.publish(conversions.voltage_estimate(e, c, source, stream.tau_s))

    def status(self) -> dict:
        """Counters of every source, batch losses, and the primary source's noise and mean."""
        d = {"batches_rejected": self.batches_rejected, "batches_lost": self.batches_lost, "reports": self.reports,
             "reruns_failed": self.reruns_failed}
        for src, st in self.streams.items():
            for k, v in st.counters.as_dict().items():
                d[f"{src}.{k}"] = v
            d[f"{src}.estimates"] = len(st.estimates)
        src, st = self.primary
        d["primary_source"] = src or ""
        d["noise_sigma_v"] = st.noise_sigma_v if st else math.nan
        d["mean_voltage_v"] = st.mean_voltage() if st else math.nan
        return d

    @property
    def rejected(self) -> int:
        return sum(st.counters.rejected for st in self.streams.values())

    @property
    def accepted(self) -> int:
        return sum(st.counters.accepted for st in self.streams.values())

    def _tick(self) -> None:
        """The 1 Hz timer: publish the status, then rerun the filtering process if the voltage moved."""
        bad = self.rejected + self.batches_rejected + self.batches_lost
        arr = conversions.diagnostic_array(
            self.status(), name="racecar_sim: filter_node voltage stream", hardware_id="battery", ok=bad == 0,
            message=f"{self.accepted} samples accepted, {bad} rejected or lost (batches: {self.batches_lost} lost)",
            stamp=self.get_clock().now().to_msg())
        self._pub_status.publish(arr)
        self._pub_diag.publish(arr)
        self._auto_rerun()

    def _auto_rerun(self) -> None:
        if not self.get_parameter("auto_rerun").value:
            return
        src, stream = self.primary
        sup = stream.supply() if stream else None
        if sup is None or sup.t[-1] < self.get_parameter("min_series_s").value:
            return
        moved = not math.isfinite(self._report_voltage) or \
            abs(stream.mean_voltage() - self._report_voltage) > self.get_parameter("rerun_threshold_v").value
        if moved and time.monotonic() - self._last_auto >= self.get_parameter("rerun_min_period_s").value:
            self._last_auto = time.monotonic()
            try:
                self.run_filter(use_measured=True)
            except Exception as e:  # e.g. a live series still shorter than the nominal run: retried, node stays up
                self.reruns_failed += 1
                self.get_logger().warning(f"automatic rerun of the filtering process skipped (retried every "
                                          f"rerun_min_period_s): {e}", throttle_duration_sec=30.0)

    def _on_run_filter(self, request, response):
        try:
            res = self.run_filter(use_measured=request.use_measured_voltage, output=request.output or None,
                                  delta=request.delta or None, budget_total=request.budget_total or None,
                                  threshold_pct=request.threshold_pct or None)
        except Exception as e:  # bad request or no data: answer, stay up
            response.success = False
            response.message = f"{e}"
            return response
        response.success = True
        response.message = res.summary()
        response.report = self.last_report
        return response

    def run_filter(self, use_measured: bool, output=None, delta=None, budget_total=None, threshold_pct=None):
        """Run the screen with Table 1's U or the measured voltage; publish the report (latched)."""
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        supply = None
        src, stream = self.primary
        if use_measured:
            supply = stream.supply() if stream else None
            if supply is None:
                raise ValueError(f"use_measured_voltage: no measured voltage accepted yet on {BATTERY} or "
                                 f"{BATTERY_SAMPLES} (need at least 2 estimates)")
        car = Car(self.car.params, self.car.uncertainty, self.car.name)
        res = screen(car, delta=delta if delta is not None else g("delta"),
                     budget=Budget(total=budget_total if budget_total is not None else g("budget_total")),
                     threshold_pct=threshold_pct if threshold_pct is not None else g("threshold_pct"),
                     event=Event.speed_kmh(g("event_speed_kmh")), output=OutputSpec(output or g("output")),
                     supply=supply)
        msg = conversions.sensitivity_report(res, self.get_clock().now().to_msg())
        self.last_report = msg
        self._pub_report.publish(msg)
        self.reports += 1
        if use_measured:
            self._report_voltage = stream.mean_voltage()
        self.get_logger().info(f"filtering process ({'measured ' + src if use_measured else 'Table 1'} U): "
                               f"{res.summary()}")
        return res

main = node_main(FilterNode)


if __name__ == "__main__":
    sys.exit(main())
