"""sim_node: runs the configured event for the configured car and publishes the simulated signals.

Topics (stamped in simulation time, t = 0 at the start of the run):
  /racecar/velocity      geometry_msgs/TwistStamped   linear.x = v [m/s]
  /racecar/acceleration  geometry_msgs/AccelStamped   linear.x = a [m/s^2]
  /racecar/odom          nav_msgs/Odometry            pose.position.x = s [m], twist.linear.x = v (a lap: the
                         pose on the track, nodes.lap_publishing)
  /racecar/track         nav_msgs/Path                a lap's track (latched)
  /racecar/motor_current sensor_msgs/BatteryState     current = -I [A] (discharge), voltage = U_term [V]
  /racecar/state         racecar_sim_interfaces/VehicleState (every output of the model)
  /racecar/run_result    std_msgs/String (JSON summary, latched)
  /clock                 rosgraph_msgs/Clock          (publish_clock)
  /diagnostics           diagnostic_msgs/DiagnosticArray: "racecar_sim: /racecar/sim_node delivery", per
                         topic published / not delivered / subscribers / subscribers left (1 Hz while a
                         run is published, at its end, on a change and at shutdown; nodes.infra.delivery),
                         and the writers its estimate subscription matched (voltage_estimate.writers, with
                         the estimates received, every second and within 0.05 s of a match)
Subscribes /racecar/voltage_estimate (VoltageEstimate from filter_node): with
use_measured_voltage, the estimates received so far (from the launch on) replace the battery model by U_term(t).
Service ~/start (std_srvs/Trigger) starts a run. Parameters: car.* (every model parameter, SI,
described with its unit and range), event.kind / event.speed_kmh / event.distance_m / event.duration_s /
event.t_max_s (nodes.infra.event_params), track and lap.*
(laps of a track instead of the event: nodes.lap_publishing), dt_s,
publish_rate_hz, real_time_factor (0 = as fast as possible), autostart, record_path.

The signal topics are lossless (reliable KEEP_ALL): a subscriber that falls behind slows the
publishing. A subscriber that died is dropped by Fast DDS after its participant lease; the suite's
processes announce a short one (nodes.infra.delivery.use_short_lease), so a SIGKILLed recorder does
not stall the stream for the other subscribers. A message still not taken after
RecordingPublisher.RETRY_S is given up and counted as not delivered on /diagnostics.
"""
from __future__ import annotations

import sys
import time

from rcl_interfaces.msg import ParameterDescriptor

from geometry_msgs.msg import AccelStamped, TwistStamped
from nav_msgs.msg import Odometry, Path
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from racecar_sim_interfaces.msg import VehicleState
from racecar_sim_ros import __version__
from racecar_sim_ros.logs import topics
from racecar_sim_ros.logs.stamps import seconds_to_stamp
from racecar_sim_ros.measured.supply_rules import held_after, series_refusal
from racecar_sim_ros.model import Event, MeasuredVoltage, simulate
from racecar_sim_ros.model.sim import DEFAULT_DT, DT_RANGE
from racecar_sim_ros.model.encoding import dumps
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.nodes.infra import conversions
from racecar_sim_ros.nodes.infra.delivery import DeliveryReport
from racecar_sim_ros.nodes.infra.params import parameter_rules
from racecar_sim_ros.nodes.infra.recording import RecordingNode
from racecar_sim_ros.nodes.infra.event_params import declare_event_parameters, event_from_parameters
from racecar_sim_ros.nodes.infra.runner import node_main, when_name_checked
from racecar_sim_ros.nodes.infra.shared import CarParameters, VoltageEstimates, float_range
from racecar_sim_ros.nodes.lap_publishing import (LapRun, declare_lap_parameters, lap_from_parameters, run_lap,
                                                  track_path)


class SimNode(RecordingNode):
    def __init__(self, **kwargs):
        super().__init__("sim_node", **kwargs)
        declare_event_parameters(self)
        self.declare_parameter("dt_s", DEFAULT_DT, ParameterDescriptor(
            description="longest integration step [s]", floating_point_range=float_range(*DT_RANGE)))
        self.declare_parameter("publish_rate_hz", 100.0, ParameterDescriptor(
            description="samples per simulated second published on the topics [Hz]",
            floating_point_range=float_range(1.0, 10000.0)))
        self.declare_parameter("real_time_factor", 0.0, ParameterDescriptor(
            description="pacing: 1 = real time, 2 = twice as fast, 0 = as fast as possible",
            floating_point_range=float_range(0.0, 1000.0)))
        self.declare_parameter("publish_clock", True, ParameterDescriptor(description="publish /clock (sim time)"))
        self.declare_parameter("autostart", True, ParameterDescriptor(description="run the event once at start-up"))
        self.declare_parameter("use_measured_voltage", True, ParameterDescriptor(
            description="use the filter node's voltage estimates as U_term(t) when any were received"))
        declare_lap_parameters(self)
        self._event = self._event_from_parameters({})
        self._lap = self._lap_from_parameters({})
        # declared last: its on-set callback also validates event and lap changes (applied in post-set)
        self.car = CarParameters(self, extra_check=self._check_changes)
        parameter_rules(self).apply(self._on_applied)
        # lossless (topics.LOSSLESS): a recorder or plotter that falls behind slows the publishing down;
        # the standard-type views, then the full state (conversions.standard_messages, vehicle_state)
        pub = self.rec.publisher_for
        self._pubs = (pub(TwistStamped, topics.VELOCITY), pub(AccelStamped, topics.ACCELERATION),
                      pub(Odometry, topics.ODOM), pub(BatteryState, topics.MOTOR_CURRENT),
                      pub(VehicleState, topics.STATE))
        self._pub_result = pub(String, topics.RUN_RESULT)
        self._pub_track = pub(Path, topics.TRACK)
        self._pub_clock = pub(Clock, topics.CLOCK)
        self.delivery = DeliveryReport(self)
        for p in (*self._pubs, self._pub_result, self._pub_track, self._pub_clock):
            self.delivery.track(p.topic, p)
        self._reported = None  # the counts last sent on /diagnostics
        self.voltage = VoltageEstimates(self, delivery=self.delivery)
        self.create_service(Trigger, topics.SIM_START, self._on_start)
        self._run = None  # (SimResult, next index, wall start)
        # of the last run: (it ran on the measured series, held_after's note), for ~/start's reply
        self._run_supply = (False, "")
        # 100 Hz only while a run is published (start_run resets it, the last sample cancels it):
        # an idle node spends no CPU (a running 100 Hz timer cost 12 % of a core doing nothing)
        self._timer = self.create_timer(0.01, self._publish_some)
        self._timer.cancel()
        self.runs = 0
        self.get_logger().info(f"sim_node {__version__}: car {self.car.name}, " + (
            f"event {self._event.describe()}" if self._lap is None else
            f"{self._lap.laps} lap(s) of {self._lap.track.name}, {self._lap.driver.describe()}"))
        when_name_checked(self._begin)  # a refused duplicate publishes no run_result, no delivery report

    def _begin(self) -> None:
        """Once the name is this node's own: the 1 Hz delivery report, then the autostart run."""
        self.create_timer(1.0, self._report_delivery)
        if not self.get_parameter("autostart").value:
            return
        try:
            self.start_run()
        except Exception as e:  # the node stays up; ~/start runs it again
            self.get_logger().error(f"autostart run failed: {type(e).__name__}: {e}")

    def _on_applied(self, _names) -> None:
        """Post-set: the accepted event (and lap) becomes the present one."""
        self._event = self._event_from_parameters({})
        self._lap = self._lap_from_parameters({})

    def _lap_from_parameters(self, changes: dict):
        """The lap of the parameters (with pending changes; None: the straight event); raises for a bad one."""
        return lap_from_parameters(lambda k: changes[k] if k in changes else self.get_parameter(k).value)

    def _check_changes(self, changes: dict) -> None:
        self._event_from_parameters(changes)
        self._lap_from_parameters(changes)

    def _event_from_parameters(self, changes: dict) -> Event:
        """The event from the parameters (with pending changes); raises for a bad one. Sets nothing."""
        event = event_from_parameters(self, changes)
        rate = changes.get("publish_rate_hz", self.get_parameter("publish_rate_hz").value)
        if event.t_max * rate > 2e6:
            raise ValueError(f"publish_rate_hz = {rate} over {event.t_max:g} s would hold more than "
                             "2e6 samples: lower the rate or event.t_max_s / event.duration_s")
        return event

    def measured_supply(self) -> MeasuredVoltage | None:
        """The measured series (None: not used or none received); RacecarError for one with holes."""
        if not self.get_parameter("use_measured_voltage").value:
            return None
        why = series_refusal(None, self.voltage.missing(), "run on")
        if why:
            raise RacecarError(why)
        return self.voltage.supply()

    def _on_start(self, request, response):
        try:
            result = self.start_run()
        except Exception as e:  # never across the wire
            response.success = False
            response.message = f"{type(e).__name__}: {e}"
            return response
        response.success = True
        response.message = result.summary()
        used, held = self._run_supply
        if held:
            response.message += f" ({held})"
        if used:
            response.message += f" ({self.voltage.describe()})"
        return response

    def start_run(self):
        self._run_supply = (False, "")
        if self._lap is not None:
            return self._start_lap()
        supply = self.measured_supply()
        rate = self.get_parameter("publish_rate_hz").value
        r = simulate(self.car.params, self._event, supply=supply, dt=self.get_parameter("dt_s").value,
                     record_dt=1.0 / rate)
        self.runs += 1
        held = held_after(supply, float(r.t[-1]))
        self._run_supply = (supply is not None, held)
        summary = {"run": self.runs, "car": self.car.name, "event": self._event.describe(),
                   "reached": r.reached, "event_time_s": r.event_time if r.reached else None,
                   "reason": r.reason, "i12": self.car.params.i12,
                   "final_speed_mps": r.final_state["v"], "final_distance_m": r.final_state["s"],
                   "energy_J": r.final_state["E_cons"], "peak_current_A": float(r["I"].max()),
                   "supply": "measured" if supply is not None else "battery model",
                   "supply_covers_run": not held,
                   "samples": int(r.t.size)}
        msg = String()
        msg.data = dumps(summary)
        self._send(self._pub_result, msg)
        self._run = [r, 0, time.monotonic()]
        self._timer.reset()
        self.get_logger().info(f"run {self.runs}: {r.summary()} ({summary['supply']}, {r.t.size} samples)")
        if held:
            self.get_logger().warn(held)
        return r

    def _start_lap(self) -> LapRun:
        """A run of laps (nodes.lap_publishing): the track on its latched topic, then the run."""
        self._send(self._pub_track, track_path(self._lap.track))
        r = run_lap(self.car.params, self._lap, self.get_parameter("dt_s").value,
                    self.get_parameter("publish_rate_hz").value)
        self.runs += 1
        msg = String()
        msg.data = dumps(r.result_dict(self.runs, self.car.name, self.car.params.i12))
        self._send(self._pub_result, msg)
        self._run = [r, 0, time.monotonic()]
        self._timer.reset()
        self.get_logger().info(f"run {self.runs}: {r.summary()} (battery model, {r.t.size} samples)")
        return r

    def _publish_some(self) -> None:
        if self._run is None:
            return
        r, k, wall0 = self._run
        factor = self.get_parameter("real_time_factor").value
        n = r.t.size
        if factor > 0:
            t_now = (time.monotonic() - wall0) * factor
            end = int(min(n, max(k, (r.t <= t_now).sum())))
        else:
            end = min(n, k + 200)
        clock = self.get_parameter("publish_clock").value
        for j in range(k, end):
            self._publish_sample(r, j, clock)
        self._run[1] = end
        if end >= n:
            self._run = None
            self._timer.cancel()
            self._report_delivery(force=True)  # the run's final counts

    def _publish_sample(self, r, j: int, clock: bool) -> None:
        if clock:
            c = Clock()
            seconds_to_stamp(float(r.t[j]), c.clock)
            self._send(self._pub_clock, c)
        if isinstance(r, LapRun):
            msgs = r.messages(j)
        else:
            st = conversions.vehicle_state(r, j)
            msgs = (*conversions.standard_messages(st), st)
        for pub, m in zip(self._pubs, msgs):
            self._send(pub, m)

    def _send(self, pub, msg) -> None:
        """Publish (and record) one message, counted for the delivery report."""
        pub.publish(msg)
        self.delivery.published(pub.topic)

    def _report_delivery(self, force: bool = False, final: bool = False) -> None:
        """The delivery counts on /diagnostics: while a run is published, when they changed (a
        subscriber left, a message was given up) or when ``force``d (``final``: at shutdown)."""
        counts = self.delivery.counts()
        if force or final or self._run is not None or counts != self._reported:
            self._reported = counts
            self.delivery.publish(final)

    @property
    def busy(self) -> bool:
        return self._run is not None

    def close(self):
        """Publish what the present run still has queued (waiting for slow subscribers for 5 s at
        most: a reader that died leaves its DDS match behind for a while), wait until the
        subscribers have it, then finish the recording (which has every sample of the run)."""
        self.rec.publish_deadline = time.monotonic() + 5.0
        while self._run is not None:
            self._run[2] -= 1e9  # no pacing any more
            self._publish_some()
        for pub in self.rec.publishers:
            pub.wait_for_all_acked(max(0.1, self.rec.publish_deadline - time.monotonic()))
        self._report_delivery(final=True)
        self.delivery.wait_for_acked(1.0)
        self.rec.close()


main = node_main(SimNode)


if __name__ == "__main__":
    sys.exit(main())
