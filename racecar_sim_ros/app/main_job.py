"""The main job: the whole pit workflow on one car and one measured-voltage log, in one command.

    racecar_sim main-job [--log data/sample_voltage_log.mcap] [--car my_car.yaml] [--out out/main_job]

1. starts the node suite (sim_node, filter_node, optimizer_node) and a recorder as processes on a
   local ROS graph; everything published goes into ONE MCAP file (``run.mcap``);
2. replays the measured battery-voltage log onto the graph (as the logger bridge would), as fast
   as the nodes take it in (the replay process starts with the nodes and reads the log meanwhile;
   it publishes once its own readers are matched and filter_node reports every reader of the
   estimates matched); then confirms every handoff by counts (app/handoffs.py, docs/handoffs.md):
   filter_node took in every message of the log, and the job, optimizer_node and sim_node each
   hold every estimate filter_node published, without a hole; a handoff that does not complete is
   one line naming it, received and expected (the logs stay in ``logs/``);
3. asks filter_node for the filtering process with the measured voltage (and keeps its start-up
   Table 1 report for comparison);
4. asks optimizer_node for the best gear ratio and the best sprocket pair for 0 -> 40 km/h and
   for 100 m, with the measured voltage and with the Table 1 battery;
5. runs sim_node on the measured voltage;
6. stops everything (the MCAP is finished), reads the MCAP back and writes the report folder:
   ``report.md`` (tables: our Table A1/A2 beside the published ones, optima, times, kept set),
   ``report.json`` and the PNG plots. Offline re-computations with the same inputs (for the
   plots) are checked against what the nodes answered; they run in a thread (app/offline.py)
   from the end of the replay on, while the nodes answer and stop, on the
   estimates the job received live, and are used only when the recording holds the same series.

Each stage is timed (start, replay, filtering, optimizer, sim, stop, report): the ``stages:``
line at the end of the progress output, ``timing_s`` in report.json, one line in report.md.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import Trigger

from racecar_sim_interfaces.srv import OptimizeGearRatio, RunFilter
from racecar_sim_ros.app import handoffs
from racecar_sim_ros.app.handoffs import HandoffWatch, confirm
from racecar_sim_ros.app.offline import QUERIES, OfflineWork, same_supply, warm_up
from racecar_sim_ros.app.offline import offline as run_offline
from racecar_sim_ros.logs import topics
from racecar_sim_ros.logs.stamps import stamp_to_ns
from racecar_sim_ros.model import outputs
from racecar_sim_ros.model.params import Car, load_car
from racecar_sim_ros.model.encoding import write_json
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.published import published_figures
from racecar_sim_ros.nodes.infra import conversions
from racecar_sim_ros.nodes.infra.delivery import use_short_lease
from racecar_sim_ros.nodes.infra.processes import stop_all, stop_process
from racecar_sim_ros.nodes.infra.qos import qos_for
from racecar_sim_ros.nodes.infra.runner import NAME_CHECK_ENV
from racecar_sim_ros.nodes.infra.service_call import call_service_many, spin_until

#: sim_node's start service (private to the node, so under its name)
SIM_START = topics.full("sim_node/" + topics.SIM_START.removeprefix("~/"))
#: recorded topics the report reads
BATTERY_TOPIC = topics.full(topics.BATTERY.name)
ESTIMATE_TOPIC = topics.full(topics.VOLTAGE_ESTIMATE.name)
STATUS_TOPIC = topics.full(topics.FILTER_STATUS.name)


if TYPE_CHECKING:
    from racecar_sim_ros.model import MeasuredVoltage


class MainJobError(RacecarError):
    """A step of the main job failed: names the step and where its log is."""
REPORT_TOPIC = topics.full(topics.SENSITIVITY_REPORT.name)


def default_log() -> Path:
    """The shipped synthetic sample log (data/sample_voltage_log.mcap)."""
    here = Path(__file__).resolve()
    cands = [here.parents[2] / "data" / "sample_voltage_log.mcap"]
    cands += [p / "share" / "racecar_sim_ros" / "data" / "sample_voltage_log.mcap" for p in (Path(sys.prefix), *here.parents)]
    for c in cands:
        if c.is_file():
            return c
    raise FileNotFoundError("data/sample_voltage_log.mcap not found (make it with scripts/make_sample_log.py)")


def _exe(name: str) -> list[str]:
    """The installed executable (where ros2 run looks), else the module in this interpreter."""
    base = os.environ.get("RACECAR_INSTALL_BASE")
    here = Path(__file__).resolve().parents[2]
    for b in ([Path(base)] if base else []) + [here / "install"]:
        p = b / "racecar_sim_ros" / "lib" / "racecar_sim_ros" / name
        if p.is_file():
            return [str(p)]
    mod = {"recorder": "nodes.recorder", "replay": "nodes.replay"}.get(name, f"nodes.{name}")
    return [sys.executable, "-m", f"racecar_sim_ros.{mod}"]


class Step:
    """Prints one numbered step with the time since the start (the command line progress display)
    and keeps how long each stage took: ``timing`` (stage -> s, in order), ``total_s``."""

    def __init__(self, total: int, quiet: bool = False):
        self.total, self.k, self.quiet, self.t0 = total, 0, quiet, time.monotonic()
        self.timing: dict[str, float] = {}
        self._stage: str | None = None
        self._since = self.t0

    def __call__(self, text: str, stage: str | None = None) -> None:
        """Start step ``text``; it belongs to ``stage`` (None: the end, nothing more is timed)."""
        now = time.monotonic()
        if self._stage is not None:
            self.timing[self._stage] = self.timing.get(self._stage, 0.0) + now - self._since
        self._stage, self._since = stage, now
        self.k += 1
        if not self.quiet:
            print(f"[{self.k}/{self.total} {now - self.t0:6.1f} s] {text}", flush=True)

    @property
    def total_s(self) -> float:
        return sum(self.timing.values())

    def line(self) -> str:
        """``stages: start 4.1 s, replay 2.0 s, ...; total 15.2 s``: what bench/bench_main_job.py reads."""
        return ("stages: " + ", ".join(f"{k} {v:.1f} s" for k, v in self.timing.items())
                + f"; total {self.total_s:.1f} s")


class _Job:
    """The running job: the child processes (output in ``logs/``) and one node of its own on a
    private rclpy context, with the waiting and the service calls of the steps."""

    #: stopped in this order (the three nodes together): the recorder last (and the live view before it),
    #: so they have everything the nodes still publish
    STOP_ORDER = ("sim_node", "filter_node", "optimizer_node", "foxglove_bridge", "recorder")

    def __init__(self, logs: Path, env: dict, timeout_s: float):
        self.logs, self.env, self.timeout_s = logs, env, timeout_s
        self.procs: dict[str, subprocess.Popen] = {}
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node("main_job", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def start(self, name: str, *args: str) -> None:
        """Start an executable with its output in logs/<name>.log."""
        with open(self.logs / f"{name}.log", "wb") as f:
            self.procs[name] = subprocess.Popen(_exe(name) + list(args), env=self.env, stdout=f,
                                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)

    def check(self) -> None:
        """RuntimeError if a node (anything but the replay) has exited."""
        for name, p in self.procs.items():
            if p.poll() is not None and name != "replay":
                raise MainJobError(f"main job: {name} exited with {p.returncode}; see {self.logs / (name + '.log')}")

    def wait(self, done, timeout_s: float, what: str) -> None:
        """Spin until done(); ``what`` says what did not happen (e.g. "the replay not finished")."""
        try:
            spin_until(self.executor, done, timeout_s, what, check=self.check)
        except TimeoutError as e:
            raise TimeoutError(f"main job: {e} (logs in {self.logs})") from None

    def call(self, srv_type, name: str, request):
        """The answer of service ``name`` (60 s for it to appear, timeout_s for the answer)."""
        return self.call_many(srv_type, name, [request])[0]

    def call_many(self, srv_type, name: str, requests: list, at_once: int | None = None) -> list:
        """The answers of service ``name`` to ``requests``, ``at_once`` at a time through one client
        (as :meth:`call`)."""
        try:
            return call_service_many(self.node, self.executor, srv_type, name, requests, self.timeout_s,
                                     ready_timeout_s=60.0, check=self.check, at_once=at_once)
        except TimeoutError as e:
            raise TimeoutError(f"main job: {e} (logs in {self.logs})") from None

    def stop(self) -> None:
        """Stop the nodes together (SIGINT, 30 s, then SIGKILL), then the live view, then the
        recorder (so it has everything the nodes still publish); close the node."""
        nodes = [self.procs[n] for n in self.STOP_ORDER[:3] if n in self.procs]
        stop_all(nodes, 30.0)
        for name in self.STOP_ORDER[3:]:
            if name in self.procs:
                stop_process(self.procs[name], 30.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _graph_env() -> dict:
    """This environment on a local graph (a domain of its own unless one is set), for the children
    too. Unless a discovery range or a Fast DDS profile is set, the graph is this host's alone: the
    job and its children use delivery's host-only profile (UDP on 127.0.0.1 + shared memory)."""
    if "ROS_AUTOMATIC_DISCOVERY_RANGE" not in os.environ:
        use_short_lease(host_only=True)  # sets the profile variables (a profile already set is kept)
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 80))
    # the job's nodes are alone on this host-only domain: their duplicate-name window can be short
    # (nodes/infra/runner.py; they defer their statuses until it passed, which the replay's handoff waits on)
    env.setdefault(NAME_CHECK_ENV, "0.5")
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")})
    return env


#: optimizer_node's searches at once in the job (its max_workers): the job's queries go in groups of this
OPTIMIZER_WORKERS = 2
#: who must be matched to filter_node's estimates before the replay starts (they collect the series)
ESTIMATE_READERS = ("optimizer_node", "sim_node", "recorder", "main_job")
#: the collectors whose received series is confirmed before the nodes are asked (the recorder's is in its file)
ESTIMATE_COLLECTORS = ("main_job", "optimizer_node", "sim_node")


def _start_suite(job: _Job, mcap: Path, car_args: list[str], log: Path, rate: float,
                 foxglove_port: int | None = None, others: tuple[str, ...] = (),
                 allow_truncated: bool = False) -> HandoffWatch:
    """Recorder, the three nodes and the replay process (it reads the log while the nodes start,
    and publishes once filter_node and the recorder are matched to its battery publishers and
    filter_node reports every reader of the estimates matched); waits until the nodes are ready.
    ``others``: the log's other topics (and /clock), which only the recorder reads: the replay waits
    for it to be matched to each. Returns the watch the estimates and the handoff counts arrive in."""
    job.start("recorder", str(mcap), "--topics", *topics.RECORDED)
    if foxglove_port is not None:  # --foxglove: the live view (nodes/foxglove_bridge.py), on this machine only
        job.start("foxglove_bridge", "--port", str(foxglove_port))
    job.start("filter_node", "--ros-args", "-p", "auto_rerun:=false", *car_args)
    job.start("optimizer_node", "--ros-args", "-p", f"max_workers:={OPTIMIZER_WORKERS}", *car_args)
    # the replay publishes /clock (the log's time); sim_node's own run time would fight it
    job.start("sim_node", "--ros-args", "-p", "autostart:=false", "-p", "event.kind:=distance",
              "-p", "event.distance_m:=100.0", "-p", "publish_clock:=false", *car_args)
    ready_s = 60 + job.timeout_s  # for the nodes to start (the replay waits longer: the job fails first)
    watch = HandoffWatch(job.node)
    battery = [BATTERY_TOPIC, topics.full(topics.BATTERY_SAMPLES.name)]
    n_readers = len(ESTIMATE_READERS) + (foxglove_port is not None)
    # /clock at 100 Hz of log time (as `ros2 bag play --clock 100`), not before each of the log's 15,000
    # messages: the recording keeps the log's time at 10 ms, the graph carries half the messages
    rp = subprocess.Popen(_exe("replay") + [str(log), "--rate", str(rate), "--clock-hz", "100", "--wait-for", *battery,
                                            "--min-subscribers", "2", "--wait-timeout-s", str(ready_s + 60),
                                            "--wait-for-readers", f"{ESTIMATE_TOPIC}={n_readers}",
                                            *(f"{t}=1" for t in (*others, topics.CLOCK.name)),
                                            "--confirmed-by", *(f"{t}=2" for t in battery)]
                          + (["--allow-truncated"] if allow_truncated else []),
                          env=job.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    job.procs["replay"] = rp
    nodes = {"filter_node", "optimizer_node", "sim_node", "recorder"}
    nodes |= {"foxglove_bridge"} if foxglove_port is not None else set()

    def readers(topic: str) -> set:
        return {i.node_name for i in job.node.get_subscriptions_info_by_topic(topic)}
    job.wait(lambda: nodes <= set(job.node.get_node_names()) and "filter_node" in readers(BATTERY_TOPIC)
             and set(ESTIMATE_READERS) <= readers(ESTIMATE_TOPIC), ready_s, "the nodes not ready")
    return watch


def _replay(job: _Job, watch: HandoffWatch, sent: dict[str, int]) -> tuple[str, dict]:
    """Wait until the replay (started by _start_suite) has published the log (``sent``: absolute
    topic -> messages in it), then confirm the handoffs by counts (app/handoffs.confirm). Returns
    the replay's summary line and the handoffs (sent / received per stream)."""
    rp = job.procs["replay"]
    job.wait(lambda: rp.poll() is not None, job.timeout_s * 4, "the replay not finished")
    replay_out = rp.stdout.read()
    if rp.returncode != 0:
        last = replay_out.strip().splitlines()[-1] if replay_out.strip() else f"exit {rp.returncode}"
        raise MainJobError(f"main job: handoff replay -> filter_node failed: {last} (logs in {job.logs})")
    confirmed = confirm(job, watch, sent, ESTIMATE_COLLECTORS, job.timeout_s)
    return replay_out.strip().splitlines()[-1], confirmed


def _ask_optimizer(job: _Job) -> dict:
    """Every query with the exact and the sprocket search, on the measured and the Table 1 voltage:
    sent OPTIMIZER_WORKERS at a time through one client (optimizer_node runs that many at once and
    refuses a service request beyond them), the answers kept in order."""
    keys, requests = [], []
    for key, task, target in QUERIES:
        for method in ("exact", "sprocket"):
            for measured in (True, False):
                keys.append(f"{key}_{method}_{'measured' if measured else 'table1'}")
                requests.append(OptimizeGearRatio.Request(task=task, target=target, lower=3.0, upper=5.0,
                                                          method=method, use_measured_voltage=measured))
    answers = job.call_many(OptimizeGearRatio, topics.full(topics.OPTIMIZE_GEAR_RATIO), requests,
                            at_once=OPTIMIZER_WORKERS)  # a service request beyond its workers is refused
    return {k: conversions.optimize_answer(r) for k, r in zip(keys, answers)}


def check_inputs(log: str | Path | None, car_file: str | None, rate: float,
                 allow_truncated: bool = False) -> tuple[Path, Car, dict]:
    """The log (a readable ROS 2 MCAP with battery voltage on it, read through once: a damaged one
    is refused unless ``allow_truncated``), the car and the replay rate, validated before the job
    starts anything. Returns (log path, car, topic -> messages in the log)."""
    import math

    from racecar_sim_ros.logs.mcap_io import summarize

    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate >= 0):
        raise MainJobError(f"main job: --rate {rate!r}: allowed a finite number >= 0 (0 = as fast as the nodes take it)")
    car = load_car(car_file) if car_file else load_car()  # ParameterError: file, key, value, range
    path = Path(log).resolve() if log else default_log()
    if not path.is_file():
        raise MainJobError(f"main job: --log {path}: no such file (make one with `racecar_sim import-log`)")
    content = summarize(path, allow_truncated)  # McapFormatError: not a ROS 2 MCAP, or damaged
    voltage = [tp for tp in (BATTERY_TOPIC, topics.full(topics.BATTERY_SAMPLES.name)) if content.get(tp, {}).get("count")]
    if not voltage:
        raise MainJobError(f"main job: --log {path}: no battery voltage on {BATTERY_TOPIC} or "
                           f"{topics.full(topics.BATTERY_SAMPLES.name)} (topics: {', '.join(sorted(content)) or 'none'})")
    return path, car, {tp: int(c["count"]) for tp, c in content.items() if c.get("count")}


def run_main_job(out_dir: str | Path, log: str | Path | None = None, car_file: str | None = None,
                 rate: float = 0.0, quiet: bool = False, timeout_s: float = 120.0,
                 foxglove_port: int | None = None, allow_truncated: bool = False) -> dict:
    """Run the whole job; returns the report dictionary (also written to out_dir/report.json).

    The car file, the log and the options are checked before any process starts: a bad one is a
    one-line RacecarError naming the file, key, value and what is allowed."""
    log, car, in_log = check_inputs(log, car_file, rate, allow_truncated)
    sent = {t: n for t, n in in_log.items() if t in (BATTERY_TOPIC, topics.full(topics.BATTERY_SAMPLES.name))}
    if foxglove_port is not None and not 0 < foxglove_port <= 65535:
        raise MainJobError(f"main job: --foxglove {foxglove_port}: allowed a TCP port 1..65535")
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    mcap = outputs.check_output(out / "run.mcap", [log, *([car_file] if car_file else [])], magic=outputs.MCAP_MAGIC)
    if mcap.exists():  # the previous job's recording (never the log this job replays: checked above)
        mcap.unlink()
    step = Step(8, quiet)
    car_args = ["-p", f"car_file:={Path(car_file).resolve()}"] if car_file else []
    (out / "logs").mkdir(exist_ok=True)
    warm = warm_up()  # the offline work's first-use costs, while the nodes start
    job = _Job(out / "logs", _graph_env(), timeout_s)
    answers: dict = {}
    pre = None
    try:
        step(f"starting recorder ({mcap}), filter_node, optimizer_node, sim_node"
             + (f", foxglove_bridge (ws://127.0.0.1:{foxglove_port})" if foxglove_port is not None else "")
             + ", and the replay", "start")
        watch = _start_suite(job, mcap, car_args, log, rate, foxglove_port,
                             others=tuple(t for t in in_log if t not in sent and t != topics.CLOCK.name),
                             allow_truncated=allow_truncated)
        estimates = watch.estimates
        step(f"replaying {log.name} " + (f"at {rate:g}x" if rate > 0 else "as fast as the nodes take it")
             + " (the logger bridge's battery voltage)", "replay")
        answers["replay"], answers["handoffs"] = _replay(job, watch, sent)
        pre = start_offline(out, estimates, car, warm)  # the figures are drawn while the nodes answer and stop
        step(f"filtering process with the measured voltage ({len(estimates)} estimates)", "filtering")
        f = job.call(RunFilter, topics.full(topics.RUN_FILTER), RunFilter.Request(use_measured_voltage=True))
        if not f.success:
            raise MainJobError(f"main job: the filtering process failed: {f.message}")
        answers["filter_message"] = f.message
        step("gear ratio and sprocket pair for 0 -> 40 km/h and 100 m (measured voltage and Table 1 battery)",
             "optimizer")
        answers["optimizer"] = _ask_optimizer(job)
        step("sim_node: 100 m on the measured voltage", "sim")
        answers["sim"] = _run_sim(job)
    finally:
        step("stopping the nodes and finishing the recording", "stop")
        job.stop()
    step("reading the recording back and writing the report", "report")
    report = write_report(out, mcap, car, answers, offline=pre)
    step(f"done: {out / 'report.md'}")
    report["timing_s"] = dict(step.timing, total=step.total_s)  # with the report stage's own time
    write_json(out / "report.json", report)
    outputs.write_text(out / "report.md", _markdown(report))
    if not quiet:
        print(step.line(), flush=True)
    return report


def _run_sim(job: _Job) -> str:
    """Start sim_node's run and wait until it has published it (its latched run_result)."""
    from std_msgs.msg import String

    results: list = []
    sub = job.node.create_subscription(String, topics.full(topics.RUN_RESULT.name), results.append,
                                       qos_for(topics.RUN_RESULT))
    try:
        message = job.call(Trigger, SIM_START, Trigger.Request()).message
        job.wait(lambda: bool(results), job.timeout_s, "sim_node's run result not published")
    finally:
        job.node.destroy_subscription(sub)
    return message


def _series_from_mcap(mcap: Path):
    """(messages of the estimate, status and report topics of the recording, grouped by topic, as
    (log time ns, message); the battery samples as (stamp ns, V) arrays read straight from their CDR
    bytes, no decoding; the message count of every topic). One pass with the package's streaming
    reader (logs/mcap_reader.py) and rclpy's C deserializer: ~5x faster than two passes through
    the mcap package's reader and its Python CDR decoder."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from racecar_sim_interfaces.msg import SensitivityReport, VoltageEstimate
    from racecar_sim_ros.logs.mcap_reader import FileReader
    from racecar_sim_ros.nodes.filter_node import battery_cdr

    decoded = {ESTIMATE_TOPIC: VoltageEstimate, STATUS_TOPIC: DiagnosticArray, REPORT_TOPIC: SensitivityReport}
    by_topic: dict[str, list] = {}
    samples = []
    reader = FileReader(mcap)
    for m in reader.messages(order="log", wanted={*decoded, BATTERY_TOPIC}):
        if m.channel.topic == BATTERY_TOPIC:
            samples.append(battery_cdr(m.data))
        else:
            by_topic.setdefault(m.channel.topic, []).append(
                (m.log_time_ns, deserialize_message(m.data, decoded[m.channel.topic])))
    counts: dict[str, int] = {}
    for ch in reader.channels.values():
        if ch.count:
            counts[ch.topic] = counts.get(ch.topic, 0) + int(ch.count)
    battery = tuple(np.array(x, dtype=float) for x in zip(*samples)) if samples else None
    return by_topic, battery, counts


COUNTER_KEYS = ("accepted", "rejected_nan", "rejected_range", "rejected_order", "rejected_duplicate", "missing")


def _final_counters(statuses: list, source: str) -> dict:
    """The sample counters of ``source`` from filter_node's final status (published at shutdown,
    ``final = True``; else its last status): every sample the node took in, not only those before
    its last estimate."""
    if not statuses:
        raise MainJobError(f"main job: no {STATUS_TOPIC} in the recording: filter_node's counters are unknown")
    final = [m for _, m in statuses if m.status and any(kv.key == "final" and kv.value == "True" for kv in m.status[0].values)]
    msg = final[-1] if final else statuses[-1][1]
    values = {kv.key: kv.value for kv in msg.status[0].values}
    return {k: int(values[f"{source}.{k}"]) for k in COUNTER_KEYS if f"{source}.{k}" in values}


def _recording_check(mcap: Path) -> dict:
    """What the recorder says of its own file (MCAP metadata racecar_sim_ros.recording): complete or
    not, and per topic what it missed."""
    from racecar_sim_ros.logs.mcap_io import read_metadata

    meta = read_metadata(mcap).get("racecar_sim_ros.recording", {})
    missed = {k.rsplit(".", 1)[0]: int(v) for k, v in meta.items() if k.endswith(".missed") and v not in ("", "0")}
    unknown = [k.rsplit(".", 1)[0] for k, v in meta.items() if k.endswith(".complete") and v == "unknown"]
    return {"complete": {"true": True, "false": False}.get(meta.get("complete")),
            "missed_total": int(meta.get("missed_total", 0) or 0), "missed": missed, "unknown": unknown}


def _collect(estimates):
    """filter_node's VoltageEstimate messages in the nodes' collector: (collector, last message per source)."""
    from racecar_sim_ros.measured import EstimateCollector, VoltageSeriesError

    collector, last_msg = EstimateCollector(), {}
    for m in estimates:
        try:
            collector.add(m.source, stamp_to_ns(m.header.stamp), m.voltage, m.uncertainty)
        except VoltageSeriesError:
            continue  # the nodes ignore it too
        last_msg[m.source] = m
    return collector, last_msg


def start_offline(out: Path, estimates: list, car: Car, warm=None) -> OfflineWork | None:
    """The offline re-computation (app/offline.py) on the estimates the job received live (None
    without estimates): it runs while the nodes answer and stop; write_report uses it only when
    the recording's voltage is the same series."""
    series = _collect(estimates)[0].series()
    return OfflineWork(out, car, series.supply, after=warm) if series is not None else None


def write_report(out: Path, mcap: Path, car: Car, answers: dict, offline=None) -> dict:
    """Report folder from the recording (and the service answers, which are not on a topic).
    ``offline``: the :func:`start_offline` work, used when its voltage is the recording's."""
    topics, battery, counts = _series_from_mcap(mcap)
    # the measured voltage as the nodes used it: filter_node's estimates in the nodes' collector
    collector, last_msg = _collect([m for _, m in topics.get(ESTIMATE_TOPIC, [])])
    series = collector.series()
    if series is None:
        raise MainJobError(f"main job: no voltage estimates in {mcap}")
    src, est, supply = series.source, collector.samples, series.supply  # t = 0 at the launch, as the nodes do
    t_launch_ns = est[-1][0] - int(round(supply.t[-1] * 1e9))
    last = last_msg[src]
    counters = _final_counters(topics.get(STATUS_TOPIC, []), src)
    reports = [m for _, m in topics.get(REPORT_TOPIC, [])]
    measured_rep = [r for r in reports if r.voltage_source == "measured"][-1]
    table1_rep = [r for r in reports if r.voltage_source == "table1"]
    # offline with the same inputs (the recorded voltage): for the figures; checked against the node's report
    if offline is not None and same_supply(offline.supply, supply):
        _, res, cmp, figs, offline = offline.result()
    else:
        _, res, cmp, figs, offline = run_offline(out, car, supply)
    figs["voltage"] = _plot_voltage(battery, supply, t_launch_ns, out / "voltage.png")
    rep = {
        "car": car.name, "log": answers.get("replay", ""), "mcap": str(mcap), "mcap_counts": counts,
        "recording": _recording_check(mcap),
        "handoffs": handoffs.with_recording(answers.get("handoffs", {}), counts),
        "measured_voltage": {"source": src, "estimates": len(est), "mean_v": float(np.mean(supply.u)),
                             "min_v": float(supply.u.min()), "max_v": float(supply.u.max()),
                             "uncertainty_v": float(last.uncertainty), "duration_s": float(supply.t[-1]),
                             "counters": counters},
        "filtering": _filtering(res, cmp, measured_rep, table1_rep[-1] if table1_rep else None),
        "optimizer": answers.get("optimizer", {}), "optimizer_offline_check": offline, "sim": answers.get("sim", ""),
        "figures": {k: str(Path(v).name) for k, v in figs.items()},
    }
    write_json(out / "report.json", rep)
    outputs.write_text(out / "report.md", _markdown(rep))
    return rep


def _filtering(res, cmp, measured, table1) -> dict:
    """The filtering part of the report: the node's measured-voltage report (``measured``), the
    kept set of its Table 1 report (``table1``, may be None), the comparison with the published
    tables (``cmp``) and the largest A1 difference of the offline screen ``res``."""
    a1_node = dict(zip(measured.inputs, measured.a1_pct))
    rows = [{"input": r.name, "a1_ours_pct": r.a1_ours_pct, "a1_other_pct": r.a1_other_pct,
             "a1_published_pct": r.a1_published_pct,
             "a2_ours_pct": r.a2_ours_pct, "a2_published_pct": r.a2_published_pct,
             "rank_ours": r.rank_ours, "rank_published": r.rank_published,
             "kept_ours": r.kept_ours, "kept_published": r.kept_published} for r in cmp.rows]
    return {"voltage_source": measured.voltage_source, "voltage_v": measured.voltage,
            "voltage_uncertainty_v": measured.voltage_uncertainty, "y0": measured.y0,
            "output": measured.output_name, "kept": list(measured.kept),
            "kept_table1": list(table1.kept) if table1 is not None else [],
            "delta_y": measured.delta_y, "spearman_vs_published": cmp.spearman_rho,
            "comparison_output": cmp.output, "other_output": cmp.other_output,
            "spearman_other_vs_published": cmp.other_spearman_rho,
            "kept_overlap_with_published": cmp.overlap,
            "offline_max_a1_deviation_pct": max(abs(r.a1_pct - a1_node[r.name]) for r in res.rows),
            "flagged_nonlinear": list(measured.flagged_nonlinear), "table": rows}


def _plot_voltage(battery, supply: MeasuredVoltage, t_launch_ns: int, path: Path) -> Path:
    """voltage.png: the recorded battery samples ((stamp ns, V) arrays, or None) against the supply
    the answers were computed with."""
    from racecar_sim_ros.plots.voltage import plot_voltage

    t = (battery[0] - t_launch_ns) * 1e-9 if battery is not None else None
    return plot_voltage(t, battery[1] if battery is not None else None, supply, path)


def _md_recording(rec: dict) -> str:
    """One line: whether the recording holds every message the publishers reported."""
    if rec["complete"] is None:
        if rec.get("unknown"):
            return ("Recording: completeness unknown (no final count from the publisher of "
                    + ", ".join(rec["unknown"]) + "); nothing missed that the counts show.")
        return "Recording: the recorder wrote no completeness record."
    if rec["complete"]:
        return "Recording: complete (every message the publishers reported is in run.mcap)."
    return (f"Recording: INCOMPLETE, {rec['missed_total']} message(s) missed: "
            + ", ".join(f"{k} {v}" for k, v in rec["missed"].items()) + ".")


def _markdown(rep: dict) -> str:
    """report.md: the voltage, the gear ratio, the filtering process and the run, with the figures."""
    mv = rep["measured_voltage"]
    L = [f"# Main job report: {rep['car']}", "",
         f"Recording: `{Path(rep['mcap']).name}` ({sum(rep['mcap_counts'].values())} messages on "
         f"{len(rep['mcap_counts'])} topics). Replay: {rep['log']}", "",
         "## Measured battery voltage", "",
         f"Source `{mv['source']}`: {mv['estimates']} estimates, {mv['duration_s']:.2f} s from the launch, mean "
         f"{mv['mean_v']:.2f} V (min {mv['min_v']:.2f}, max {mv['max_v']:.2f}), uncertainty "
         f"{mv['uncertainty_v']:.3f} V (1 sigma: noise after the low-pass + logger calibration).",
         "Samples (filter_node's final status): " + ", ".join(f"{k} {v}" for k, v in mv["counters"].items()) + ".",
         "", _md_recording(rep["recording"]), "", handoffs.line(rep.get("handoffs", {})) + ".", "",
         "![voltage](voltage.png)", ""]
    if rep.get("timing_s"):
        L[2] += " Time per stage: " + ", ".join(f"{k} {v:.1f} s" for k, v in rep["timing_s"].items()) + "."
    L += _md_optimizer(rep["optimizer"]) + _md_filtering(rep["filtering"])
    L += ["## Simulation on the measured voltage", "", rep["sim"], "", "![run](run_100m_measured_voltage.png)", "",
          "## What the numbers mean", "",
          "- *optimum i12*: the chain ratio z2/z1 that minimises the event time; *gain*: time saved against the car's "
          "present ratio.",
          "- *A1*: change of the output (speed at the moment the nominal run reaches 40 km/h) for a 5 % change of "
          "one input; *A2*: the input uncertainty that keeps that input's share of a 10 % total budget.",
          "- *kept*: inputs worth measuring precisely for this task (A1 above the threshold).",
          f"- consistency: the figures were recomputed offline from the recorded voltage; largest A1 difference "
          f"to the node's report {rep['filtering']['offline_max_a1_deviation_pct']:.2e} %.", ""]
    return "\n".join(L)


def _md_optimizer(o: dict) -> list[str]:
    """The gear-ratio table of report.md (every answer of the optimiser) and the published optima."""
    p = published_figures()
    L = ["## Gear ratio (bounds 3..5)", "",
         "| task | voltage | method | optimum i12 | z1/z2 | time at optimum [s] | at present i12 [s] | gain [s] |",
         "|---|---|---|---|---|---|---|---|"]
    for key, label in (("40kmh", "0 -> 40 km/h"), ("100m", "100 m")):
        for volt in ("measured", "table1"):
            for method in ("exact", "sprocket"):
                q = o.get(f"{key}_{method}_{volt}")
                if not q:
                    continue
                if not q["success"]:
                    L.append(f"| {label} | {volt} | {method} | failed: {q['message']} | | | | |")
                    continue
                zz = f"{q['z1']}/{q['z2']}" if method == "sprocket" else ""
                L.append(f"| {label} | {volt} | {method} | {q['optimum_ratio']:.4f} | {zz} | "
                         f"{q['objective_at_optimum']:.4f} | {q['objective_at_present']:.4f} | {q['gain']:+.4f} |")
    return L + ["", f"Published (Table 1 battery, MATLAB simulannealbnd): {p.i12_40kmh:g} with {p.t_40kmh:g} s for "
                f"0 -> 40 km/h; {p.i12_100m:g} for 100 m.", "",
                "![t(i12)](objective_40kmh.png) ![t(i12)](objective_100m.png)", "",
                "![Figure 5](fig5_distance_time.png)", ""]


def _md_filtering(f: dict) -> list[str]:
    """The filtering-process part of report.md: kept inputs, rank correlation, the A1/A2 table."""
    L = ["## Filtering process (measured voltage)", "",
         f"Output {f['output']} = {f['y0']:.4f}; U = {f['voltage_v']:.3f} +- {f['voltage_uncertainty_v']:.3f} V "
         f"({f['voltage_source']}). Kept inputs: **{', '.join(f['kept'])}** (with the Table 1 battery: "
         f"{', '.join(f['kept_table1'])}). Gaussian Delta y of the kept inputs: {f['delta_y']:.4f}.",
         f"Against the published Table A1 (compared on {f['comparison_output']}, the output its magnitudes are "
         f"of: docs/table_a1.md): Spearman rank correlation {f['spearman_vs_published']:.3f} "
         f"({f['spearman_other_vs_published']:.3f} on {f['other_output']}); inputs kept on it that the paper "
         f"keeps: {', '.join(f['kept_overlap_with_published'])}. Inputs flagged as nonlinear: "
         f"{', '.join(f['flagged_nonlinear']) or 'none'}.", "",
         f"| input | A1 {f['comparison_output']} [%] | A1 {f['other_output']} [%] | A1 published [%] | A2 ours [%] | "
         "A2 published [%] | rank ours | rank publ. | kept |",
         "|---|---|---|---|---|---|---|---|---|"]
    for r in f["table"]:
        a2o = r["a2_ours_pct"]
        L.append(f"| {r['input']} | {r['a1_ours_pct']:.4g} | {r['a1_other_pct']:.4g} | {r['a1_published_pct']:.4g} | "
                 f"{a2o:.4g} | {r['a2_published_pct']:.4g} | {r['rank_ours']} | {r['rank_published']} | "
                 f"{'yes' if r['kept_ours'] else ''} |")
    return L + ["", "![Figure 6](fig6_speed_band.png)", "", "![Figure 7](fig7_a1.png) ![Figure 8](fig8_a2.png)", "",
                "![comparison](compare_published.png)", ""]

