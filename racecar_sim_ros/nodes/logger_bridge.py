"""logger_bridge: the car's logger into the graph, as a managed (lifecycle) node.

    logger_bridge --ros-args -p source:=can -p can.dbc_file:=bms.dbc ...
    ros2 lifecycle set /racecar/logger_bridge configure    # opens the source (bad parameter: fails, says why)
    ros2 lifecycle set /racecar/logger_bridge activate     # starts reading and publishing
    ros2 lifecycle set /racecar/logger_bridge deactivate   # stops reading (the source stays open)
    ros2 lifecycle set /racecar/logger_bridge cleanup      # releases the device / bus / file

(without the ros2 CLI: ``racecar_sim service-call /racecar/logger_bridge/change_state
lifecycle_msgs/srv/ChangeState "{transition: {label: configure}}"``; ``autostart:=true``
configures and activates at start-up, once the start-up name check passed: a refused duplicate
publishes no status and reads no sample; runner.when_name_checked.)

Sources (parameter ``source``; the block / sample-clock logic is in racecar_sim_ros.logs.sources):
``nidaqmx`` (NI-DAQmx, one analog input, hardware-timed), ``can`` (python-can + cantools, the
team's DBC), ``file`` (a CSV / TDMS file a logger is still writing, import-log's mapping).

Publishes what filter_node consumes (relative names: the node lives in the suite's namespace):
  battery          sensor_msgs/BatteryState, one per sample: header.stamp = the sample's time on
                   the source's clock, voltage [V], current [A, negative when discharging; NaN
                   when the source has none], location = the source's channel
  battery_samples  racecar_sim_interfaces/VoltageSamples batches when the sample rate is above
                   high_rate_hz (then battery carries one BatteryState per batch with the means
                   of voltage and current, if the source has a current); the rule is
                   import-log's (logs.stream_contract.LiveStream): a batch spans reads, the partial
                   one goes out when reading stops (deactivate, shutdown)
  logger_bridge/status and /diagnostics  diagnostic_msgs/DiagnosticArray every status_period_s
                   and after every transition: lifecycle state, source, counters, last error
Stamps come from the source's sample clock (start + k / rate, or the file's time column), never
from the time of receipt. Nothing is published into the void: before its first message on a topic
after each activate, the bridge waits until ``min_subscribers`` readers are matched to that
publisher (the sending side's count; default 1: filter_node), so an autostarted bridge whose
readers are still starting delivers every sample (docs/handoffs.md). Its delivery report on
/diagnostics (nodes.infra.delivery) is marked final at shutdown. The source is read in a thread (never on the executor); parameters
change only while unconfigured (they are read at configure).
"""
from __future__ import annotations

import math
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import State
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from sensor_msgs.msg import BatteryState

from racecar_sim_interfaces.msg import VoltageSamples
from racecar_sim_ros import __version__
from racecar_sim_ros.logs import topics
from racecar_sim_ros.logs.logimport import LogMapping
from racecar_sim_ros.logs.sources import (BAD_KINDS, SOURCES, Block, CanConfig, CanSource, FileConfig, FileSource,
                                          NidaqmxConfig, NidaqmxSource, NiTask, Source, SourceError, frame_summary)
from racecar_sim_ros.logs.stream_contract import TOPIC_SAMPLES, LiveStream
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.nodes.infra import conversions
from racecar_sim_ros.nodes.infra.delivery import DeliveryReport
from racecar_sim_ros.nodes.infra.params import parameter_rules
from racecar_sim_ros.nodes.infra.qos import qos_for
from racecar_sim_ros.nodes.infra.runner import node_main, when_name_checked

#: lifecycle state label -> lifecycle_msgs/State id (as `ros2 lifecycle get` shows them)
STATE_IDS = {"unconfigured": State.PRIMARY_STATE_UNCONFIGURED, "inactive": State.PRIMARY_STATE_INACTIVE,
             "active": State.PRIMARY_STATE_ACTIVE, "finalized": State.PRIMARY_STATE_FINALIZED}
NUMBER = dict(dynamic_typing=True)  # 50000 and 50000.0 both accepted; checked at configure
#: name -> (default, description, numeric); read at configure
PARAMETERS = {
    "source": ("file", f"where the samples come from: {' | '.join(SOURCES)}", False),
    "frame_id": ("logger", "header.frame_id of every message", False),
    "high_rate_hz": (2000.0, "above this sample rate [Hz] the voltage goes out as VoltageSamples batches", True),
    "batch_s": (0.1, "length of a VoltageSamples batch [s]", True),
    "voltage_scale": (1.0, "battery voltage = voltage_scale x reading + voltage_offset_v [1] (1:10 divider: 10)",
                      True),
    "voltage_offset_v": (0.0, "offset added after the scale [V]", True),
    "current_sign": (1.0, "+1: the source gives discharge current as positive; -1: as negative [1]", True),
    "nidaqmx.device": ("cDAQ1Mod1", "NI-DAQmx device name (NI MAX), e.g. cDAQ1Mod1 or Dev1", False),
    "nidaqmx.channel": ("ai0", "analog input channel of the device, e.g. ai0", False),
    "nidaqmx.rate_hz": (50000.0, "sample clock [Hz], up to 50000 (the device may coerce it; status shows "
                        "the rate used)", True),
    "nidaqmx.min_v": (-10.0, "input range of the reading, low end [V] (before the divider)", True),
    "nidaqmx.max_v": (10.0, "input range of the reading, high end [V]", True),
    "nidaqmx.terminal_config": ("DEFAULT", "DEFAULT | RSE | NRSE | DIFF | PSEUDO_DIFF", False),
    "nidaqmx.block_s": (0.1, "samples per read [s of samples]", True),
    "nidaqmx.buffer_s": (10.0, "host buffer [s of samples] the reader may fall behind by", True),
    "can.interface": ("socketcan", "python-can interface (socketcan, pcan, kvaser, vector, virtual, ...)", False),
    "can.channel": ("can0", "python-can channel, e.g. can0", False),
    "can.bitrate": (0, "bit rate [bit/s]; 0 = as the interface is configured (socketcan: ip link)", True),
    "can.dbc_file": ("", "the team's DBC file", False),
    "can.message": ("", "DBC message with the pack voltage: name or frame id (0x...)", False),
    "can.voltage_signal": ("", "signal of can.message with the pack voltage [V after the DBC scaling]", False),
    "can.current_signal": ("", "signal of can.message with the pack current [A]; '' = none", False),
    "can.rate_hz": (0.0, "rate of can.message [Hz]; 0 = 1000 / its GenMsgCycleTime [ms] in the DBC", True),
    "can.mux_value": (-1, "multiplexer value of can.message's frames with the voltage; -1 = every one", True),
    "file.path": ("", "the CSV or TDMS file the logger writes", False),
    "file.format": ("", "csv | tdms; '' = from the extension", False),
    "file.time_column": ("", "time column / TDMS channel ('' = recognised by name; TDMS: waveform "
                         "properties)", False),
    "file.voltage_column": ("", "voltage column / channel ('' = recognised by name)", False),
    "file.current_column": ("", "current column / channel ('' = recognised by name, or none)", False),
    "file.time_unit": ("", "s | ms | us | ns | datetime ('' = from the header, else s)", False),
    "file.voltage_unit": ("", "V | mV ('' = from the header, else V)", False),
    "file.current_unit": ("", "A | mA ('' = from the header, else A)", False),
    "file.tdms_group": ("", "TDMS group ('' = the only one / the one with the voltage channel)", False),
    "file.delimiter": ("", "CSV cell separator ('' = detected among , ; tab)", False),
    "file.decimal": (".", "CSV decimal separator: . or ,", False),
    "file.start_time": ("", "epoch s or ISO 8601 (UTC) of t = 0 of a relative time column; '' = 0", False),
    "file.poll_period_s": (0.05, "how often the file is checked for new rows [s]", True),
}
#: text parameters that also take a number (file.start_time: epoch seconds, -p file.start_time:=1766540000)
ANY_TYPE = ("file.start_time",)
READ_TIMEOUT_S = 0.1  # [s] one read of the source: how quickly the reader thread sees a stop
PUBLISH_RETRY_S = 5.0  # [s] a lossless publisher that cannot deliver retries this long, then counts a drop


class LoggerBridge(LifecycleNode):
    """The lifecycle node; ``nidaqmx_task`` replaces the NI task (tests: a sample generator)."""

    def __init__(self, nidaqmx_task=NiTask, **kwargs):
        kwargs.setdefault("namespace", topics.NAMESPACE)  # /racecar, as every node of the suite; __ns wins
        super().__init__("logger_bridge", **kwargs)
        for name, (default, desc, numeric) in PARAMETERS.items():
            dynamic = numeric or name in ANY_TYPE
            self.declare_parameter(name, default, ParameterDescriptor(description=desc, **(NUMBER if dynamic else {})))
        self.declare_parameter("status_period_s", 1.0, ParameterDescriptor(
            description="status every this many seconds [s]", read_only=True, **NUMBER))
        self.declare_parameter("autostart", False, ParameterDescriptor(
            description="configure and activate at start-up (as `ros2 lifecycle set` would)", read_only=True))
        self.declare_parameter("min_subscribers", 1, ParameterDescriptor(
            description="readers matched to a topic before its first message after activate [1] (0 = publish at "
                        "once: what is sent before a reader matches is lost to it)", read_only=True,
            integer_range=[IntegerRange(from_value=0, to_value=1000, step=1)]))
        self._nidaqmx_task = nidaqmx_task
        self.state = "unconfigured"
        self.source: Source | None = None
        self.counts = {"published": 0, "battery_messages": 0, "samples_messages": 0, "dropped": 0, "read_errors": 0}
        self.last_error = ""
        self.last_stamp_ns = 0
        self.stamp_lag_s = math.nan  # receipt (host) time - stamp of the last sample published
        self._sequence = 0  # the next VoltageSamples.sequence (counts on over activates)
        self._live: LiveStream | None = None  # the message stream of the present activation (its partial batch)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._matched: set[str] = set()  # topics whose readers were matched since the last activate
        self.pub_battery = self.pub_samples = None
        self._pub_status = self.create_publisher(DiagnosticArray, topics.BRIDGE_STATUS.name,
                                                 qos_for(topics.BRIDGE_STATUS))
        self._pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name, qos_for(topics.DIAGNOSTICS))
        period = self._num("status_period_s")
        if not (isinstance(period, float) and math.isfinite(period) and period > 0):
            self.get_logger().warning(f"status_period_s = {period!r}: must be a number > 0 s; using 1 s")
            period = 1.0
        # what was published per topic, for the recorder to check it got everything (nodes.infra.delivery)
        self.delivery = DeliveryReport(self)
        for topic, attr, counter in ((topics.BATTERY, "pub_battery", "battery_messages"),
                                     (topics.BATTERY_SAMPLES, "pub_samples", "samples_messages")):
            self.delivery.track(self.resolve_topic_name(topic.name), _Current(self, attr),
                                lambda c=counter: self.counts[c])
        self._status_period_s = period
        parameter_rules(self).check(self._check_unconfigured, names=PARAMETERS)
        self.get_logger().info(f"logger_bridge {__version__}: {self.state}, source {self._p('source')!r}; "
                               "drive it with `ros2 lifecycle set <node> configure|activate|deactivate|cleanup`")
        when_name_checked(self._begin)  # a refused duplicate publishes no status and reads no sample

    def _begin(self) -> None:
        """Once the name is known to be this node's own: the status timer, then the autostart."""
        self.create_timer(self._status_period_s, self.publish_status)
        if self.get_parameter("autostart").value:
            if self.trigger_configure() == TransitionCallbackReturn.SUCCESS:
                self.trigger_activate()

    # ------------------------------------------------------------------------------ parameters

    def _p(self, name: str):
        return self.get_parameter(name).value

    def _num(self, name: str):
        v = self._p(name)
        return float(v) if isinstance(v, int) and not isinstance(v, bool) else v

    def _check_unconfigured(self, _changes) -> None:
        """On-set: the source's parameters change only while unconfigured (they are read at configure)."""
        if self.state != "unconfigured":
            raise RacecarError(f"logger_bridge is {self.state}: parameters are read at configure; cleanup first "
                               "(ros2 lifecycle set <node> cleanup), set them, then configure again")

    def make_source(self) -> Source:
        """The source the parameters describe (validated: :class:`SourceError` names the parameter)."""
        kind = str(self._p("source")).strip()
        if kind not in SOURCES:
            raise SourceError(f"parameter source = {kind!r}: allowed: {', '.join(SOURCES)}")
        common = dict(voltage_scale=self._num("voltage_scale"), voltage_offset_v=self._num("voltage_offset_v"))
        for name in ("high_rate_hz", "batch_s"):
            v = self._num(name)
            if not (isinstance(v, float) and math.isfinite(v) and v > 0):
                raise SourceError(f"parameter {name} = {v!r}: must be a finite number > 0")
        if kind == "nidaqmx":
            n = {f: (self._num(f"nidaqmx.{f}")) for f in ("device", "channel", "rate_hz", "min_v", "max_v",
                                                         "terminal_config", "block_s", "buffer_s")}
            return NidaqmxSource(NidaqmxConfig(**n, **common), self._nidaqmx_task)
        if kind == "can":
            c = {f: self._num(f"can.{f}") for f in ("interface", "channel", "dbc_file", "message", "voltage_signal",
                                                   "current_signal", "rate_hz")}
            bitrate = self._p("can.bitrate")
            integral = isinstance(bitrate, (int, float)) and math.isfinite(bitrate) and float(bitrate).is_integer()
            c["bitrate"] = int(bitrate) if integral else bitrate
            mux = self._p("can.mux_value")
            c["mux_value"] = int(mux) if isinstance(mux, (int, float)) and float(mux).is_integer() else mux
            return CanSource(CanConfig(**c, current_sign=self._num("current_sign"), **common))
        return FileSource(self._file_config())

    def _file_config(self) -> FileConfig:
        g = lambda f: (str(self._p(f"file.{f}")).strip() or None)  # noqa: E731
        mapping = LogMapping(time=g("time_column"), voltage=g("voltage_column"), current=g("current_column"),
                             time_unit=g("time_unit"), voltage_unit=g("voltage_unit"), current_unit=g("current_unit"),
                             voltage_scale=self._num("voltage_scale"), voltage_offset_v=self._num("voltage_offset_v"),
                             current_sign=self._num("current_sign"), tdms_group=g("tdms_group"),
                             delimiter=g("delimiter"), decimal=g("decimal") or ".")
        return FileConfig(path=str(self._p("file.path")), format=g("format") or "", mapping=mapping,
                          start_time=g("start_time") or "", poll_period_s=self._num("file.poll_period_s"))

    # ------------------------------------------------------------------------------ lifecycle

    def on_configure(self, state) -> TransitionCallbackReturn:
        source = None
        try:
            source = self.make_source()
            source.open()
        except RacecarError as e:  # SourceError, LogImportError: one line naming the parameter
            return self._failed("configure", e, source)
        except Exception as e:  # a driver or library failing in a way not foreseen: still one line
            return self._failed("configure", f"{type(e).__name__}: {e}", source)
        self.source = source
        self.pub_battery = self.create_lifecycle_publisher(BatteryState, topics.BATTERY.name, qos_for(topics.BATTERY))
        self.pub_samples = self.create_lifecycle_publisher(VoltageSamples, topics.BATTERY_SAMPLES.name,
                                                            qos_for(topics.BATTERY_SAMPLES))
        self.last_error = ""
        return self._entered("inactive", f"configured: {self._describe()}")

    def on_activate(self, state) -> TransitionCallbackReturn:
        super().on_activate(state)  # enables the lifecycle publishers
        try:
            self.source.start()
        except Exception as e:
            super().on_deactivate(state)
            return self._failed("activate", e)
        self._stop.clear()
        self._matched.clear()
        self._thread = threading.Thread(target=self._read_loop, name="logger_bridge_reader", daemon=True)
        self._thread.start()
        return self._entered("active", f"active: reading {self._describe()}")

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self._stop_reading()
        super().on_deactivate(state)
        return self._entered("inactive", "deactivated: the source stays open")

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._release()
        return self._entered("unconfigured", "cleaned up: the source is released")

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self._stop_reading()
        self._release()
        return self._entered("finalized", "shut down")

    def on_error(self, state) -> TransitionCallbackReturn:
        self._stop_reading()
        self._release()
        return self._entered("unconfigured", "error: the source is released")

    def _failed(self, what: str, e, source: Source | None = None) -> TransitionCallbackReturn:
        self.last_error = f"{what} failed: {' '.join(str(e).split())}"
        self.get_logger().error(self.last_error)
        if source is not None:
            try:
                source.close()
            except Exception:
                pass
        self.publish_status()
        return TransitionCallbackReturn.FAILURE

    def _entered(self, state: str, note: str) -> TransitionCallbackReturn:
        self.state = state
        self.get_logger().info(note)
        self.publish_status()
        return TransitionCallbackReturn.SUCCESS

    def _describe(self) -> str:
        s = self.source
        rate = f", {s.rate_hz:g} Hz" if s is not None and s.rate_hz else ""
        return f"source {s.kind} {s.channel}{rate}" if s is not None else "no source"

    def _stop_reading(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=PUBLISH_RETRY_S + 30.0)  # a read returns within its block time + timeout
            if self._thread.is_alive():
                self.get_logger().error("the reader thread did not stop (a source read that hangs): left behind")
            self._thread = None
        if self.source is not None:
            self.source.stop()

    def _release(self) -> None:
        if self.source is not None:
            src, self.source = self.source, None
            src.close()
        for pub in (self.pub_battery, self.pub_samples):
            if pub is not None:
                self.destroy_lifecycle_publisher(pub)
        self.pub_battery = self.pub_samples = None

    def destroy_node(self):
        """rclpy's LifecycleNode leaves its state machine, which keeps the node on the graph."""
        super().destroy_node()
        self._state_machine.destroy_when_not_in_use()

    def close(self) -> None:
        """On process shutdown (runner.run_node): stop reading, send the final delivery report,
        release the source."""
        self._stop_reading()
        try:
            self.delivery.publish(final=True)
            self.delivery.wait_for_acked(1.0)
        except Exception as e:  # the context is already shut down: the counts are in the log
            self.get_logger().warning(f"final delivery report not sent ({e}): {self.counts}")
        self._release()

    def _wait_for_readers(self, pub) -> bool:
        """Until ``min_subscribers`` readers are matched to ``pub`` (once per activate); False on stop."""
        want = int(self._p("min_subscribers"))
        if pub.topic_name in self._matched or want <= 0:
            return True
        if pub.get_subscription_count() < want:
            self.get_logger().info(f"{pub.topic_name}: waiting for {want} matched reader(s) before the first sample")
        while pub.get_subscription_count() < want:
            if self._stop.wait(0.02):
                return False
        self._matched.add(pub.topic_name)
        return True

    # ------------------------------------------------------------------------------ reading, publishing

    def _read_loop(self) -> None:
        src = self.source
        while not self._stop.is_set():
            try:
                block = src.read(READ_TIMEOUT_S)
            except Exception as e:  # SourceError: counted, logged, the loop goes on
                self.counts["read_errors"] += 1
                self.last_error = f"read: {' '.join(str(e).split())}"
                self.get_logger().warning(self.last_error, throttle_duration_sec=10.0)
                self._stop.wait(READ_TIMEOUT_S)
                continue
            if block is not None and len(block):
                try:
                    self.publish_block(block)
                except Exception as e:  # a message that cannot be built: counted, the bridge stays up
                    self.counts["dropped"] += len(block)
                    self.last_error = f"publish: {type(e).__name__}: {' '.join(str(e).split())}"
                    self.get_logger().error(self.last_error, throttle_duration_sec=10.0)
        try:
            self._flush()  # stopped (deactivate, shutdown): the partial batch goes out too
        except Exception as e:
            self.last_error = f"publish: {type(e).__name__}: {' '.join(str(e).split())}"
            self.get_logger().error(self.last_error)

    def publish_block(self, block: Block) -> None:
        """The messages of ``block`` by the measured-log contract (logs.stream_contract.LiveStream): one
        BatteryState per sample up to high_rate_hz, else VoltageSamples batches (with a BatteryState
        of the means per batch when there is a current); a batch spans reads."""
        live = self._live
        if live is None or live.period != block.period_s or live.current != (block.current_a is not None):
            self._flush()
            live = self._live = LiveStream(block.period_s, self._num("high_rate_hz"), self._num("batch_s"),
                                           str(self._p("frame_id")), self.source.channel if self.source else "",
                                           block.current_a is not None, self._sequence)
        self._publish(live.push(block.stamps_ns, block.voltage_v, block.current_a), live.batched)
        self.last_stamp_ns = int(block.stamps_ns[-1])
        self.stamp_lag_s = (time.time_ns() - self.last_stamp_ns) * 1e-9

    def _flush(self) -> None:
        """Publish the partial batch held (nothing accepted is dropped) and end the stream."""
        if self._live is not None:
            live, self._live = self._live, None
            self._publish(live.flush(), True)
            self._sequence = live.sequence

    def _publish(self, stream, batched: bool) -> None:
        """Each (stamp, order, topic, message dict) of ``stream`` as its ROS message; ``published``
        counts the samples (a batch summary counts none)."""
        for ns, _, topic, d in stream:
            if topic == TOPIC_SAMPLES:
                pub, msg, counter, samples = self.pub_samples, VoltageSamples(), "samples_messages", len(d["samples"])
            else:
                pub, msg, counter, samples = self.pub_battery, BatteryState(), "battery_messages", int(not batched)
            try:
                conversions.filled(msg, d)
            except (AssertionError, ValueError, TypeError, OverflowError) as e:  # e.g. beyond float32
                self.counts["dropped"] += max(samples, 1)
                self.last_error = f"sample {ns} ns not publishable: {e}"
                continue
            self._send(pub, msg, counter, samples)

    def _send(self, pub, msg, counter: str, samples: int) -> None:
        """Publish; a lossless publisher whose reader fell behind is retried (PUBLISH_RETRY_S), then the
        samples are counted as dropped."""
        first = None
        if not self._wait_for_readers(pub):
            self.counts["dropped"] += max(samples, 1)  # stopped while no reader was there: counted, not sent
            self.delivery.not_delivered(pub.topic_name)
            return
        while True:
            try:
                pub.publish(msg)
                self.counts[counter] += 1
                self.counts["published"] += samples
                return
            except Exception as e:  # rclpy RCLError "cannot publish data"
                now = time.monotonic()
                first = first or now
                if now - first > (0.5 if self._stop.is_set() else PUBLISH_RETRY_S):
                    self.counts["dropped"] += max(samples, 1)
                    self.delivery.not_delivered(pub.topic_name)
                    self.last_error = f"publish: {e}"
                    self.get_logger().error(f"a subscriber took nothing for {PUBLISH_RETRY_S} s: "
                                            f"{max(samples, 1)} sample(s) dropped ({e})", throttle_duration_sec=10.0)
                    return
                time.sleep(0.002)

    # ------------------------------------------------------------------------------ status

    def status(self) -> dict:
        """State, source details and every counter (what the status topic shows)."""
        d = {"state": self.state, "state_id": STATE_IDS[self.state], "source": str(self._p("source"))}
        if self.source is not None:
            d.update(self.source.status())
        d.update(self.counts)
        d.update(last_stamp_ns=self.last_stamp_ns, stamp_lag_s=self.stamp_lag_s, last_error=self.last_error)
        return d

    def publish_status(self) -> None:
        d = self.status()
        bad = self.counts["dropped"] + self.counts["read_errors"] + sum(int(d.get(k, 0)) for k in BAD_KINDS)
        ok = bad == 0 and not self.last_error and not d.get("problem")
        msg = f"{self.state}: {self._describe()}; {self.counts['published']} samples published"
        if "unknown" in d:
            msg += f", {frame_summary(d)}"
        elif "malformed" in d:
            msg += f", {d['malformed']} malformed rows"
        msg += f", {self.counts['dropped']} dropped, {self.counts['read_errors']} read errors"
        if d.get("problem"):
            msg += f"; {d['problem']}"
        if self.last_error:
            msg += f"; last error: {self.last_error}"
        arr = conversions.diagnostic_array(d, name="racecar_sim: logger_bridge", hardware_id=d.get("channel", "logger"),
                                           ok=ok, message=msg, stamp=self.get_clock().now().to_msg())
        self._pub_status.publish(arr)
        self._pub_diag.publish(arr)
        self.delivery.publish()


class _Current:
    """The bridge's present lifecycle publisher ``attr`` (a new one per configure), for DeliveryReport."""

    def __init__(self, node, attr: str):
        self.node, self.attr = node, attr

    def get_subscription_count(self) -> int:
        pub = getattr(self.node, self.attr)
        return pub.get_subscription_count() if pub is not None else 0


main = node_main(LoggerBridge)


if __name__ == "__main__":
    sys.exit(main())
