"""Benchmark: does filter_node ingest measured battery voltage at full rate with zero loss?

Three processes on a private ROS graph (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a ROS_DOMAIN_ID
in 150..200 unless --domain-id is given; the ambient ROS_DOMAIN_ID is not used, so a bench never
talks to a car or to another engineer's graph):

* the filter node under test: the installed executable ``install/racecar_sim_ros/lib/
  racecar_sim_ros/filter_node`` (``python -m racecar_sim_ros.nodes.filter_node`` if it is not
  installed), started with ``auto_rerun:=false report_on_start:=false`` (``--auto-rerun``: true,
  then the filtering process, ~0.5 s of CPU, reruns whenever the measured voltage moves);
* a logger-bridge stand-in (this script with ``--publisher``), paced by the wall clock, reliable
  QoS, publishing for ``--duration`` s either
  ``battery``: one sensor_msgs/BatteryState per sample on /racecar/battery (``--rate``, 1 kHz), or
  ``samples``: racecar_sim_interfaces/VoltageSamples batches on /racecar/battery_samples
  (``--sample-rate`` 50 kS/s in batches of ``--batch`` 500 = 100 batches/s; float32, unit "V",
  header.stamp = time of the first sample, sequence 1, 2, ...);
  a discharge ramp (48 V -> 44 V over the run) with 20 mV of noise, stamps = the schedule;
* this process: reads the node's own counters from /racecar/filter/status (DiagnosticArray, 1 Hz,
  status[0] "racecar_sim: filter_node voltage stream": ``battery.accepted``,
  ``samples:<channel>.accepted``, ``*.rejected_*``, ``*.missing``, ``batches_lost``); with
  ``--screen-every S`` it also asks for the filtering process (RunFilter, Table 1) every S s while
  the stream runs, so the ingestion and the status are measured while screens run (the screen
  runs in the node's worker process; ``--screen-dt-s`` makes each screen longer).

Printed per mode: samples (and messages) sent, accepted, rejected, lost batches, loss; the
achieved rates (publisher and node side, samples/s and msgs/s); the largest backlog seen at a
status tick (what the publisher had published by the tick's stamp, interpolated between its
progress lines 0.1 s apart, minus what the node had counted: how far the node fell behind live;
the publisher's own lateness against its schedule, from stalls of a shared machine, is printed
apart); CPU share of the filter process and of the publisher (from /proc/<pid>/stat, % of one
core); with screens: how many ran, the wall time they took, the status ticks seen during them and
the longest interval between two status ticks. ``--best-effort``: the publisher uses the
sensor-data QoS (best effort) and the node ``input_reliability:=best_effort``. Zero loss = every
sample sent was accepted, none rejected, none missing, no lost batch. The machine is shared: the
rates and shares are of this run only.

    source scripts/env.sh && python bench/bench_voltage_ingest.py --duration 60
    python bench/bench_voltage_ingest.py --mode battery --duration 10 --auto-rerun
    python bench/bench_voltage_ingest.py --mode battery --duration 20 --screen-every 3 --screen-dt-s 0.0002

Exit code 0 when every mode run had zero loss, 1 otherwise.
"""
from __future__ import annotations

import argparse
import array
import json
import math
import os
import queue
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from racecar_sim_ros.nodes.infra.processes import stop_process  # noqa: E402
from ros_graph import private_graph_node  # noqa: E402  (bench/ros_graph.py)

EXE = REPO / "install" / "racecar_sim_ros" / "lib" / "racecar_sim_ros" / "filter_node"
CHANNEL = "ai0"
CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process (all its threads) in s, from /proc/<pid>/stat; nan if gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / CLK_TCK
    except (OSError, IndexError, ValueError):
        return math.nan


def voltage(t_s, duration):
    """The stand-in signal: a discharge ramp 48 V -> 44 V over the run (noise added by the caller)."""
    return 48.0 - 4.0 * t_s / max(duration, 1e-9)


# ------------------------------------------------------------------------------------------------
# the publisher process (logger-bridge stand-in)
# ------------------------------------------------------------------------------------------------

def run_publisher(args) -> int:
    import numpy as np
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("bench_logger_bridge")
    qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    if args.best_effort:
        from rclpy.qos import qos_profile_sensor_data
        qos = qos_profile_sensor_data
    rng = np.random.default_rng(1)

    def say(**kw):
        print(json.dumps(kw), flush=True)

    if args.publisher == "battery":
        from sensor_msgs.msg import BatteryState
        pub = node.create_publisher(BatteryState, "/racecar/battery", qos)
        rate = float(args.rate)
        per_msg = 1
        msg = BatteryState()
        msg.header.frame_id = "bench_logger"
        noise = rng.normal(0.0, 0.02, 65536)

        def fill(k, stamp_ns):
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            msg.voltage = float(voltage(k / rate, args.duration) + noise[k & 65535])
    else:
        from racecar_sim_interfaces.msg import VoltageSamples
        pub = node.create_publisher(VoltageSamples, "/racecar/battery_samples", qos)
        per_msg = int(args.batch)
        rate = float(args.sample_rate) / per_msg  # batches/s
        msg = VoltageSamples()
        msg.header.frame_id = "bench_logger"
        msg.channel = CHANNEL
        msg.unit = "V"
        msg.sample_period = 1.0 / float(args.sample_rate)
        offsets = np.arange(per_msg) / float(args.sample_rate)

        def fill(k, stamp_ns):
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            msg.sequence = k + 1
            u = voltage(k / rate + offsets, args.duration) + rng.normal(0.0, 0.02, per_msg)
            msg.samples = array.array("f", u.astype(np.float32).tobytes())

    n_total = int(round(args.duration * rate))
    period_ns = 1e9 / rate
    # wait until the filter node's subscription is matched (discovery), then a little longer
    deadline = time.monotonic() + 60.0
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline and not stop.is_set():
        time.sleep(0.05)
    if pub.get_subscription_count() < 1:
        say(error="no subscriber on the topic within 60 s")
        return 2
    time.sleep(0.5)
    cpu0 = cpu_seconds(os.getpid())
    stamp0 = time.time_ns()
    mono0 = time.monotonic_ns()
    say(start=True, stamp0_ns=stamp0, rate=rate, per_msg=per_msg, n_total=n_total)
    k = 0
    max_late = 0.0
    next_report = mono0 + 100_000_000
    while k < n_total and not stop.is_set():
        due = mono0 + int(k * period_ns)
        now = time.monotonic_ns()
        if due > now:
            time.sleep((due - now) * 1e-9)
        else:
            max_late = max(max_late, (now - due) * 1e-9)
        fill(k, stamp0 + int(k * period_ns))
        pub.publish(msg)
        k += 1
        if now >= next_report:  # progress for the backlog: messages out by this wall time
            say(sent=k, ns=time.time_ns())
            next_report += 100_000_000
    wall = (time.monotonic_ns() - mono0) * 1e-9
    cpu = cpu_seconds(os.getpid()) - cpu0
    acked = pub.wait_for_all_acked(Duration(seconds=30))
    say(done=True, msgs=k, samples=k * per_msg, wall_s=wall, max_late_s=max_late, cpu_s=cpu, acked=bool(acked),
        interrupted=stop.is_set())
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# ------------------------------------------------------------------------------------------------
# the orchestrating process
# ------------------------------------------------------------------------------------------------

def _stop(proc: subprocess.Popen) -> str:
    """SIGINT, 15 s, then SIGKILL; how it ended (e.g. "exited 0 after SIGINT")."""
    return str(stop_process(proc, 15.0))


class Monitor:
    """Subscribes to /racecar/filter/status; keeps every tick as (stamp ns, {key: value})."""

    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self.ticks: list[tuple[int, dict]] = []
        self.arrivals: list[float] = []  # monotonic arrival of each tick
        self.sub = node.create_subscription(DiagnosticArray, "/racecar/filter/status", self._on,
                                            QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))

    def _on(self, msg) -> None:
        for ds in msg.status[:1]:  # status[0]: the stream counters (status[1] is the input QoS)
            vals = {}
            for kv in ds.values:
                try:
                    vals[kv.key] = int(kv.value)
                except ValueError:
                    try:
                        vals[kv.key] = float(kv.value)
                    except ValueError:
                        vals[kv.key] = kv.value
            self.ticks.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, vals))
            self.arrivals.append(time.monotonic())

    @property
    def last(self) -> dict:
        return self.ticks[-1][1] if self.ticks else {}


class Screens:
    """Asks for the filtering process every ``every`` s (one at a time) and keeps when each ran."""

    def __init__(self, node, every: float):
        from racecar_sim_interfaces.srv import RunFilter
        self.every = every
        self.client = node.create_client(RunFilter, "/racecar/run_filter") if every > 0 else None
        self.request = RunFilter.Request() if every > 0 else None
        self.node = node
        self.pending = None  # (future, monotonic start)
        self.done: list[tuple[float, float, bool]] = []  # (start, end, success)
        self._next = time.monotonic() + every

    def poll(self, start_new: bool = True) -> None:
        if self.client is None:
            return
        now = time.monotonic()
        if self.pending is not None and self.pending[0].done():
            fut, t0 = self.pending
            self.done.append((t0, now, bool(fut.result().success)))
            self.pending = None
            self._next = now + self.every
        if start_new and self.pending is None and now >= self._next and self.client.service_is_ready():
            self.pending = (self.client.call_async(self.request), now)

    def summary(self, arrivals: list[float]) -> dict:
        ticks = sum(1 for t in arrivals for a, b, _ in self.done if a <= t <= b)
        wall = sum(b - a for a, b, _ in self.done)
        gaps = [b - a for a, b in zip(arrivals, arrivals[1:])]
        return {"n": len(self.done), "ok": sum(ok for *_, ok in self.done), "wall_s": wall, "ticks": ticks,
                "tick_rate": ticks / wall if wall > 0 else math.nan, "max_tick_gap_s": max(gaps, default=math.nan)}

    def close(self) -> None:
        if self.client is not None:
            self.node.destroy_client(self.client)


def read_lines(stream, q: queue.Queue) -> None:
    for line in stream:
        q.put(line)
    q.put(None)


def run_mode(mode: str, args, node, executor, logdir: Path) -> dict:
    source = "battery" if mode == "battery" else f"samples:{CHANNEL}"
    mon = Monitor(node)
    cmd = [str(EXE)] if EXE.is_file() else [sys.executable, "-m", "racecar_sim_ros.nodes.filter_node"]
    auto = "true" if args.auto_rerun else "false"
    cmd += ["--ros-args", "-p", f"auto_rerun:={auto}", "-p", f"report_on_start:={auto}"]
    if args.best_effort:
        cmd += ["-p", "input_reliability:=best_effort"]
    if args.screen_dt_s:
        cmd += ["-p", f"screen_dt_s:={args.screen_dt_s!r}"]
    screens = Screens(node, args.screen_every)
    flog_path = logdir / f"filter_node-{mode}.log"
    flog = open(flog_path, "wb")
    filt = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=flog, stderr=subprocess.STDOUT)
    pub = None
    res: dict = {"mode": mode, "source": source}
    try:
        t_wait = time.monotonic()
        while not mon.ticks and time.monotonic() - t_wait < 90 and filt.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        if not mon.ticks:
            raise RuntimeError(f"filter node gave no status within 90 s (log: {flog_path}):\n"
                               + flog_path.read_text(errors="replace")[-2000:])
        res["startup_s"] = time.monotonic() - t_wait
        pcmd = [sys.executable, str(Path(__file__).resolve()), "--publisher", mode, "--duration", str(args.duration),
                "--rate", str(args.rate), "--sample-rate", str(args.sample_rate), "--batch", str(args.batch)]
        pcmd += ["--best-effort"] if args.best_effort else []
        pub = subprocess.Popen(pcmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                               stderr=open(logdir / f"publisher-{mode}.log", "wb"), text=True)
        lines: queue.Queue = queue.Queue()
        threading.Thread(target=read_lines, args=(pub.stdout, lines), daemon=True).start()
        start = done = None
        progress: list[tuple[int, int]] = []  # (publisher wall ns, messages published by then)
        cpu_f0 = cpu_f1 = math.nan
        t_start_mono = t_done_mono = math.nan
        eof = False
        hard_deadline = time.monotonic() + args.duration + 180
        while time.monotonic() < hard_deadline:
            executor.spin_once(timeout_sec=0.05)
            if start is not None and done is None:
                screens.poll()
            while not eof:
                try:
                    line = lines.get_nowait()
                except queue.Empty:
                    break
                if line is None:
                    eof = True
                    break
                try:
                    d = json.loads(line)
                except ValueError:
                    continue
                if d.get("error"):
                    raise RuntimeError(f"publisher: {d['error']}")
                if "sent" in d:
                    progress.append((d["ns"], d["sent"]))
                if d.get("start"):
                    start, cpu_f0, t_start_mono = d, cpu_seconds(filt.pid), time.monotonic()
                if d.get("done"):
                    done, cpu_f1, t_done_mono = d, cpu_seconds(filt.pid), time.monotonic()
            if filt.poll() is not None:
                raise RuntimeError(f"filter node exited ({filt.returncode}) during the run:\n"
                                   + flog_path.read_text(errors="replace")[-2000:])
            if eof and done is None:
                raise RuntimeError("publisher ended without a result: see " + str(logdir / f"publisher-{mode}.log"))
            if done is not None:
                st = mon.last
                counted = st.get(f"{source}.accepted", 0) + sum(
                    v for k, v in st.items() if k.startswith(f"{source}.rejected_") and isinstance(v, int))
                drained = counted >= done["samples"]
                if (drained and mon.ticks[-1][0] > time.time_ns() - 2e9) or time.monotonic() - t_done_mono > args.drain:
                    # one more tick after the drain, so the last counters are settled
                    n = len(mon.ticks)
                    t1 = time.monotonic()
                    while len(mon.ticks) == n and time.monotonic() - t1 < 3:
                        executor.spin_once(timeout_sec=0.05)
                    res["drain_s"] = time.monotonic() - t_done_mono
                    break
        else:
            raise RuntimeError("run did not finish in time")
        res["publisher_exit"] = _stop(pub)
        t1 = time.monotonic()
        while screens.pending is not None and time.monotonic() - t1 < 120:
            executor.spin_once(timeout_sec=0.05)
            screens.poll(start_new=False)
    finally:
        if pub is not None and pub.poll() is None:
            res["publisher_exit"] = _stop(pub)
        res["filter_exit"] = _stop(filt)
        flog.close()
        node.destroy_subscription(mon.sub)
        screens.close()

    st = mon.last
    per_msg = start["per_msg"]
    rate = start["rate"]
    stamp0 = start["stamp0_ns"]
    acc = st.get(f"{source}.accepted", 0)
    rej = {k.split(".", 1)[1]: v for k, v in st.items() if k.startswith(f"{source}.rejected_")}
    wall = done["wall_s"]
    # node-side rate: accepted-counter increase between the first and the last status tick that
    # fell inside the publishing interval (schedule stamps stamp0 .. stamp0 + wall)
    inside = [(ts, v.get(f"{source}.accepted", 0)) for ts, v in mon.ticks
              if stamp0 <= ts <= stamp0 + done["wall_s"] * 1e9]
    node_rate = math.nan
    if len(inside) >= 2 and inside[-1][0] > inside[0][0]:
        node_rate = (inside[-1][1] - inside[0][1]) / ((inside[-1][0] - inside[0][0]) * 1e-9)
    # backlog at each status tick: samples the publisher had published by the tick's stamp (linear
    # between its progress lines, 0.1 s apart) minus samples the node had counted (publisher stalls
    # are not node backlog: printed apart as "behind schedule")
    backlog = 0
    for ts, v in mon.ticks:
        i = next((j for j, (ns, _) in enumerate(progress) if ns > ts), None)
        if i is None or i == 0:
            continue  # before the first or after the last progress line
        (ns_a, n_a), (ns_b, n_b) = progress[i - 1], progress[i]
        published = n_a + (n_b - n_a) * (ts - ns_a) / (ns_b - ns_a)
        counted = v.get(f"{source}.accepted", 0) + sum(x for k, x in v.items()
                                                        if k.startswith(f"{source}.rejected_") and isinstance(x, int))
        backlog = max(backlog, int(published * per_msg) - counted)
    res.update(
        sent_samples=done["samples"], sent_msgs=done["msgs"], accepted=acc, rejected=sum(rej.values()),
        rejected_by=rej, batches_lost=st.get("batches_lost", 0), batches_rejected=st.get("batches_rejected", 0),
        estimates=st.get(f"{source}.estimates", 0), reports=st.get("reports", 0),
        reruns_failed=st.get("reruns_failed", "n/a"),
        publish_wall_s=wall, pub_rate_samples=done["samples"] / wall, pub_rate_msgs=done["msgs"] / wall,
        node_rate_samples=node_rate, node_rate_msgs=node_rate / per_msg, max_backlog_samples=backlog,
        max_backlog_s=backlog / (rate * per_msg), publisher_max_late_s=done["max_late_s"], acked=done["acked"],
        filter_cpu_share=(cpu_f1 - cpu_f0) / (t_done_mono - t_start_mono),
        publisher_cpu_share=done["cpu_s"] / wall, per_msg=per_msg, target_rate_msgs=rate)
    res["lost"] = res["sent_samples"] - res["accepted"] - res["rejected"]
    res["missing"] = st.get(f"{source}.missing", "n/a")
    res["zero_loss"] = (res["lost"] == 0 and res["rejected"] == 0 and res["batches_lost"] == 0
                        and res["batches_rejected"] == 0 and res["accepted"] == res["sent_samples"]
                        and res["missing"] in (0, "n/a"))
    res["screens"] = screens.summary(mon.arrivals)
    return res


def report(r: dict, args) -> None:
    unit = "BatteryState msgs" if r["mode"] == "battery" else f"VoltageSamples batches of {r['per_msg']}"
    print(f"\n=== {r['mode']}: {r['source']}, {unit}, target {r['target_rate_msgs'] * r['per_msg']:.0f} samples/s "
          f"= {r['target_rate_msgs']:.0f} msgs/s, {args.duration:g} s, auto_rerun={str(args.auto_rerun).lower()} ===")
    print(f"  samples sent        {r['sent_samples']:>10d}   ({r['sent_msgs']} msgs; all acked by the reader: {r['acked']})")
    print(f"  samples accepted    {r['accepted']:>10d}   (node counter {r['source']}.accepted)")
    rej = ", ".join(f"{k} {v}" for k, v in r["rejected_by"].items())
    print(f"  samples rejected    {r['rejected']:>10d}   ({rej})")
    print(f"  samples lost        {r['lost']:>10d}   (sent - accepted - rejected; the node counted "
          f"{r['missing']} missing against the nominal rate)")
    print(f"  batches lost        {r['batches_lost']:>10d}   (batches_lost; batches_rejected {r['batches_rejected']})")
    print(f"  estimates published {r['estimates']:>10d}   (reports of the filtering process: {r['reports']}, "
          f"automatic reruns failed: {r['reruns_failed']})")
    print(f"  rate, publisher     {r['pub_rate_samples']:>10.0f} samples/s  {r['pub_rate_msgs']:8.1f} msgs/s "
          f"(over {r['publish_wall_s']:.2f} s; latest behind schedule {r['publisher_max_late_s'] * 1e3:.1f} ms)")
    print(f"  rate, node          {r['node_rate_samples']:>10.0f} samples/s  {r['node_rate_msgs']:8.1f} msgs/s "
          f"(accepted counter between the status ticks within the run)")
    print(f"  largest backlog     {r['max_backlog_samples']:>10d}   samples at a status tick "
          f"(= {r['max_backlog_s'] * 1e3:.0f} ms of data); complete count seen {r['drain_s']:.2f} s after the last "
          f"publish (status is 1 Hz)")
    print(f"  CPU, filter process {100 * r['filter_cpu_share']:>9.1f} %  of one core "
          f"(publisher {100 * r['publisher_cpu_share']:.1f} %)")
    print(f"  processes: filter node {r['filter_exit']}, publisher {r['publisher_exit']}; start-up of the node "
          f"{r['startup_s']:.1f} s")
    sc = r["screens"]
    if sc["n"]:
        print(f"  screens during it   {sc['n']:>10d}   ({sc['ok']} answered success, {sc['wall_s']:.1f} s of screens; "
              f"{sc['ticks']} status ticks during them = {sc['tick_rate']:.2f} /s; longest interval between two "
              f"status ticks {sc['max_tick_gap_s']:.2f} s)")
    print(f"  ZERO LOSS: {'yes' if r['zero_loss'] else 'NO'}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--duration", type=float, default=60.0, help="publishing time per mode [s] (default 60)")
    ap.add_argument("--mode", choices=("battery", "samples", "both"), default="both")
    ap.add_argument("--rate", type=float, default=1000.0, help="BatteryState messages per s (default 1000)")
    ap.add_argument("--sample-rate", type=float, default=50000.0, help="VoltageSamples samples per s (default 50000)")
    ap.add_argument("--batch", type=int, default=500, help="samples per VoltageSamples batch (default 500)")
    ap.add_argument("--auto-rerun", action="store_true",
                    help="run the node with auto_rerun:=true report_on_start:=true (default: both false)")
    ap.add_argument("--repeat", type=int, default=1, help="runs per mode (default 1)")
    ap.add_argument("--drain", type=float, default=30.0, help="wait at most this long after the last publish [s]")
    ap.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: random in 150..200)")
    ap.add_argument("--screen-every", type=float, default=0.0,
                    help="ask for the filtering process (RunFilter) every this many s while publishing [s] (0 = never)")
    ap.add_argument("--screen-dt-s", type=float, default=0.0,
                    help="the node's screen_dt_s (a smaller step: a longer screen) [s] (0 = the node's default)")
    ap.add_argument("--best-effort", action="store_true",
                    help="publisher with the sensor-data QoS (best effort), node with input_reliability:=best_effort")
    ap.add_argument("--publisher", choices=("battery", "samples"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.publisher:
        return run_publisher(args)

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id if args.domain_id is not None else random.randint(150, 200))
    import rclpy

    node, executor, others = private_graph_node("bench_ingest_monitor")
    print(f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} (LOCALHOST); filter node: "
          f"{EXE if EXE.is_file() else 'python -m racecar_sim_ros.nodes.filter_node'}; "
          f"{os.cpu_count()} CPUs, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if others:
        print(f"error: the domain is not private, nodes already there: {others}; pass another --domain-id",
              file=sys.stderr)
        return 2
    modes = ("battery", "samples") if args.mode == "both" else (args.mode,)
    ok = True
    logdir = Path(tempfile.mkdtemp(prefix="bench_ingest_"))
    try:
        for _ in range(args.repeat):
            for mode in modes:
                r = run_mode(mode, args, node, executor, logdir)
                report(r, args)
                ok &= r["zero_loss"]
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        ok = False
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    print(f"\nload average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; node logs in {logdir}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
