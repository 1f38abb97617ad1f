"""Benchmark: how fast does ``replay --rate 0`` get a log into filter_node and a recorder, and is
anything lost?

Three processes on a private ROS graph (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a ROS_DOMAIN_ID
in 150..199 unless --domain-id is given): filter_node (``auto_rerun:=false report_on_start:=false``),
a recorder of the log's topics, /clock and filter_node's outputs, and ``replay LOG --rate 0
--wait-for /racecar/battery --min-subscribers 2`` (the main job's replay). Printed:

* the baseline, in this process: the log's own real time (its log-time span) and message count;
* the replay: its publishing time, messages/s and times the log's real time (the replay's own
  line), and the wall time of the replay process (start-up, reading the log, waiting for the
  readers, the final acknowledgements);
* the loss check: filter_node's final status (published at shutdown) must count every battery
  sample of the log as accepted or rejected, and the recording (read back with the ``mcap``
  reader) must hold every message of the log and one /clock per message, and say it is complete;
* CPU seconds of filter_node and the recorder while the replay ran (from /proc/<pid>/stat).

    source scripts/env.sh && python bench/bench_replay.py [--log data/sample_voltage_log.mcap] [--runs 1]

Exit code 0 when every run lost nothing, 1 otherwise. The machine is shared: the rates are of
this run only (the baseline is the log's real time, which does not depend on the machine).
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_voltage_ingest import cpu_seconds  # noqa: E402
from racecar_sim_ros.nodes.infra.processes import stop_process  # noqa: E402

LIB = REPO / "install" / "racecar_sim_ros" / "lib" / "racecar_sim_ros"
BATTERY = "/racecar/battery"
STATUS = "/racecar/filter/status"
STATUS_NAME = "racecar_sim: filter_node voltage stream"


def exe(name: str) -> list[str]:
    p = LIB / name
    if p.is_file():
        return [str(p)]
    mod = {"recorder": "nodes.recorder", "replay": "nodes.replay"}.get(name, f"nodes.{name}")
    return [sys.executable, "-m", f"racecar_sim_ros.{mod}"]


def log_content(path: Path) -> tuple[dict[str, int], float]:
    """(messages per topic, log-time span [s]) of the log."""
    from mcap.reader import make_reader

    counts: dict[str, int] = {}
    lo = hi = None
    with open(path, "rb") as f:
        for _, ch, m in make_reader(f).iter_messages():
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
            lo = m.log_time if lo is None else min(lo, m.log_time)
            hi = m.log_time if hi is None else max(hi, m.log_time)
    return counts, (hi - lo) * 1e-9


def samples_counted(status: dict) -> int:
    """Battery samples filter_node's final status accounts for (accepted + every rejected kind)."""
    return sum(int(status.get(f"battery.{r}", 0)) for r in ("accepted", "rejected_nan", "rejected_range",
                                                            "rejected_order", "rejected_duplicate"))


def recording_content(path: Path) -> tuple[dict[str, int], dict]:
    """(messages per topic, the recorder's accounting metadata) of a finished recording."""
    from mcap.reader import make_reader

    from racecar_sim_ros.logs.mcap_io import read_metadata
    from racecar_sim_ros.nodes.recorder import METADATA_NAME

    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        for _, ch, _ in make_reader(f).iter_messages():
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
    return counts, read_metadata(path).get(METADATA_NAME, {})


def final_status(statuses: list) -> dict:
    """status[0] of the last filter/status with final = True (else the last one), as a dict."""
    def values(msg):
        s = next((x for x in msg.status if x.name == STATUS_NAME), None)
        return {kv.key: kv.value for kv in s.values} if s is not None else {}
    final = [v for v in map(values, statuses) if v.get("final") == "True"]
    return final[-1] if final else (values(statuses[-1]) if statuses else {})


def one_run(log: Path, node, executor, tmp: Path, k: int, log_counts: dict, span_s: float) -> bool:
    from diagnostic_msgs.msg import DiagnosticArray

    from racecar_sim_ros.logs.topics import Delivery
    from racecar_sim_ros.nodes.infra.qos import qos

    statuses: list = []
    sub = node.create_subscription(DiagnosticArray, STATUS, statuses.append, qos(Delivery(reliable=True, depth=100)))
    out = tmp / f"replay-{k}.mcap"
    logs = {n: open(tmp / f"{n}-{k}.log", "wb") for n in ("recorder", "filter_node")}
    rec = subprocess.Popen(exe("recorder") + [str(out), "--topics", *log_counts, "/clock", "/racecar/voltage_estimate",
                                              STATUS], stdout=logs["recorder"], stderr=subprocess.STDOUT)
    filt = subprocess.Popen(exe("filter_node") + ["--ros-args", "-p", "auto_rerun:=false", "-p",
                                                  "report_on_start:=false"],
                            stdout=logs["filter_node"], stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 180
        while not ({"recorder", "filter_node"} <= set(node.get_node_names()) and node.count_subscribers(BATTERY) >= 1):
            if time.monotonic() > deadline or filt.poll() is not None or rec.poll() is not None:
                raise RuntimeError(f"filter_node / recorder not ready (logs in {tmp})")
            executor.spin_once(timeout_sec=0.1)
        cpu0 = {n: cpu_seconds(p.pid) for n, p in (("filter_node", filt), ("recorder", rec))}
        t0 = time.monotonic()
        rp = subprocess.Popen(exe("replay") + [str(log), "--rate", "0", "--wait-for", BATTERY, "--min-subscribers",
                                               "2", "--wait-timeout-s", "120"],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        while rp.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        wall = time.monotonic() - t0
        cpu = {n: cpu_seconds(p.pid) - cpu0[n] for n, p in (("filter_node", filt), ("recorder", rec))}
        text = rp.stdout.read().strip()
        if rp.returncode != 0:
            raise RuntimeError(f"replay exited {rp.returncode}: {text}")
        filt.send_signal(signal.SIGINT)  # its final status: every sample it took in
        deadline = time.monotonic() + 60
        while filt.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        executor.spin_once(timeout_sec=0.2)
    finally:
        for p in (filt, rec):
            stop_process(p, 30.0)
        for f in logs.values():
            f.close()
        node.destroy_subscription(sub)
    st = final_status(statuses)
    counted = samples_counted(st)
    rec_counts, meta = recording_content(out)
    m = re.search(r"; (\d+) messages/s, ([\d.]+) x the log's real time \(([\d.]+) s of log in ([\d.]+) s\)", text)
    rate, xrt, _, pub_s = (float(g) for g in m.groups()) if m else (float("nan"),) * 4
    n_log = sum(log_counts.values())
    print(f"run {k}: replay --rate 0: {pub_s:.2f} s publishing, {rate:.0f} messages/s, {xrt:.2f} x real time; "
          f"replay process {wall:.2f} s wall ({span_s / wall:.2f} x real time end to end)")
    lost_rec = {t: n - rec_counts.get(t, 0) for t, n in log_counts.items() if rec_counts.get(t, 0) != n}
    clocks = rec_counts.get("/clock", 0)
    ok = counted == log_counts.get(BATTERY, 0) and not lost_rec and clocks == n_log and meta.get("complete") == "true"
    print(f"run {k}: loss: filter_node counted {counted}/{log_counts.get(BATTERY, 0)} battery samples (accepted "
          f"{st.get('battery.accepted', '?')}, rejected {int(st.get('rejected', 0))}, final={st.get('final', '?')}); "
          f"recording {sum(rec_counts.get(t, 0) for t in log_counts)}/{n_log} log messages + {clocks}/{n_log} /clock, "
          f"complete={meta.get('complete', '?')}" + (f"; MISSING {lost_rec}" if lost_rec else "")
          + ("  -> no loss" if ok else "  -> LOSS"))
    print(f"run {k}: cpu while replaying: filter_node {cpu['filter_node']:.2f} s, recorder {cpu['recorder']:.2f} s")
    return ok


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", default=str(REPO / "data" / "sample_voltage_log.mcap"))
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--domain-id", type=int, default=150 + os.getpid() % 50)
    args = ap.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    from ros_graph import private_graph_node

    log = Path(args.log).resolve()
    log_counts, span_s = log_content(log)
    print(f"baseline: the log's real time {span_s:.2f} s, {sum(log_counts.values())} messages "
          f"({sum(log_counts.values()) / span_s:.0f} messages/s at --rate 1): "
          + ", ".join(f"{t} {n}" for t, n in log_counts.items()))
    node, executor, others = private_graph_node("bench_replay")
    if others:
        print(f"warning: ROS_DOMAIN_ID {args.domain_id} is not private: {others}")
    ok = True
    with tempfile.TemporaryDirectory(prefix="bench_replay-") as tmp:
        for k in range(1, args.runs + 1):
            ok &= one_run(log, node, executor, Path(tmp), k, log_counts, span_s)
    print(f"load average: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
