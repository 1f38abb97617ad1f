"""Soak: the handoffs of the main job, the pit path and the logger bridge, run again and again.

    source scripts/env.sh
    python bench/soak_main_job.py --runs 50                  # 50 main jobs in a row
    python bench/soak_main_job.py --runs 50 --busy 2         # beside two busy loops (like scripts/test.sh --busy 2)
    python bench/soak_main_job.py --runs 10 --sigstop 2.5    # the job's process stopped 2.5 s at ``[2/8``
    python bench/soak_main_job.py --runs 0 --pit 20          # replay at rate 0 into filter_node, then optimizer_node
    python bench/soak_main_job.py --runs 0 --bridge 5        # logger_bridge autostart, 5000 rows into filter_node

Main job (``--runs N``): ``racecar_sim main-job`` N times; per run its stages (the job's own
``stages:`` line), the handoffs it confirmed (received/sent per stream) and, on a failure, its
one-line error and the folder with its logs (kept; successful runs' folders are removed). Then
"N of N succeeded" and the median and maximum total time.

Pit path (``--pit N``): filter_node and optimizer_node as processes, the sample log replayed at
rate 0 into them (``replay --wait-for /racecar/battery --wait-for-readers
/racecar/voltage_estimate=1``), the handoff confirmed as the main job does (app/handoffs.confirm),
then one measured-voltage query; per run the series length of the answer ("R of P estimates
received") beside the log's (the estimates the same filter makes of the log offline).

Logger bridge (``--bridge N``): filter_node started and ready, then ``logger_bridge`` with
``autostart:=true`` on a 5000-row CSV; per run how many rows filter_node took in of 5000.

Everything runs on a private graph (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, --domain-id).
Exit code 0 when every run of every mode succeeded. Timings are of this machine and this load.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BIN = REPO / "install" / "racecar_sim_ros" / "lib" / "racecar_sim_ros"
LOG = REPO / "data" / "sample_voltage_log.mcap"
BRIDGE_ROWS = 5000


def exe(name: str) -> list[str]:
    p = BIN / name
    return [str(p)] if p.is_file() else [sys.executable, "-m", f"racecar_sim_ros.nodes.{name}"]


def busy_loops(n: int) -> list[subprocess.Popen]:
    """``n`` CPU-burning processes (stopped by :func:`stop_busy`)."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def stop_busy(procs) -> None:
    for p in procs:
        p.kill()
        p.wait()


def main_job_run(out: Path, sigstop_s: float, timeout_s: float) -> dict:
    """One ``racecar_sim main-job``; the SIGSTOP (if any) when ``[2/8`` is printed."""
    cmd = exe("racecar_sim") if (BIN / "racecar_sim").is_file() else [sys.executable, "-m", "racecar_sim_ros.cli.main"]
    t0 = time.monotonic()
    p = subprocess.Popen(cmd + ["main-job", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True)
    lines, stopped, killed = [], False, threading.Event()

    def kill() -> None:
        killed.set()
        p.kill()
    killer = threading.Timer(timeout_s, kill)
    killer.start()
    try:
        for line in p.stdout:
            lines.append(line.rstrip("\n"))
            if sigstop_s and not stopped and line.startswith("[2/8"):
                os.kill(p.pid, signal.SIGSTOP)
                time.sleep(sigstop_s)  # the stop itself is what is measured
                os.kill(p.pid, signal.SIGCONT)
                stopped = True
        rc = p.wait()
    finally:
        killer.cancel()
    wall = time.monotonic() - t0
    stages = next((x for x in lines if x.startswith("stages: ")), "")
    total = re.search(r"total ([\d.]+) s", stages)
    report = out / "report.md"
    handoffs = ""
    if report.is_file():
        handoffs = next((x for x in report.read_text().splitlines() if x.startswith("Handoffs")), "")
    return {"ok": rc == 0, "rc": rc, "wall_s": wall, "total_s": float(total.group(1)) if total else wall,
            "stages": stages, "handoffs": handoffs, "stopped": stopped,
            "error": (f"killed by the soak after --timeout-s {timeout_s:g} s; the job's last line: " if killed.is_set()
                      else "") + (lines[-1] if lines and rc else "")}


def soak_main_job(args, root: Path) -> bool:
    results = []
    for k in range(1, args.runs + 1):
        out = root / f"main_job_{k}"
        r = main_job_run(out, args.sigstop, args.timeout_s)
        results.append(r)
        head = f"main job run {k}/{args.runs}: " + ("ok" if r["ok"] else f"FAILED (exit {r['rc']})")
        head += f", {r['total_s']:.1f} s" + (f" (stopped {args.sigstop:g} s at [2/8)" if r["stopped"] else "")
        print(head, flush=True)
        print(f"  {r['stages'] or '(no stages line)'}")
        if r["handoffs"]:
            print(f"  {r['handoffs']}")
        if r["ok"]:
            shutil.rmtree(out, ignore_errors=True)
        else:
            print(f"  error: {r['error']}\n  logs kept in {out / 'logs'}")
    ok = [r for r in results if r["ok"]]
    times = [r["total_s"] for r in ok]
    print(f"main job: {len(ok)} of {len(results)} succeeded" + (
        f"; total time median {statistics.median(times):.1f} s, max {max(times):.1f} s" if times else ""), flush=True)
    return len(ok) == len(results)


def log_series_length() -> tuple[int, dict]:
    """The estimates filter_node's default filter makes of the sample log (offline), and the log's
    message count per battery topic."""
    import numpy as np
    from mcap.reader import make_reader

    from racecar_sim_ros.logs import topics
    from racecar_sim_ros.measured import VoltageFilter
    from racecar_sim_ros.nodes.filter_node import battery_cdr

    battery = topics.full(topics.BATTERY.name)
    with open(LOG, "rb") as f:
        samples = [battery_cdr(m.data) for _, _, m in make_reader(f).iter_messages(topics=[battery])]
    t, u = zip(*samples)
    flt = VoltageFilter()
    n = len(flt.add(np.array(t, dtype=np.int64), np.array(u, dtype=np.float64)))
    return n, {battery: len(samples)}


class Graph:
    """This script's own node on the soak's graph, with the main job's handoff watch."""

    def __init__(self, logs: Path):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions

        from racecar_sim_ros.app.handoffs import HandoffWatch

        self.logs, self.procs = logs, {}
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node("soak", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.watch = HandoffWatch(self.node)

    def start(self, name: str, *args: str) -> subprocess.Popen:
        with open(self.logs / f"{name}.log", "wb") as f:
            p = subprocess.Popen(exe(name) + list(args), stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        self.procs[name] = p
        return p

    def check(self) -> None:
        for name, p in self.procs.items():
            if p.poll() is not None:
                raise RuntimeError(f"{name} exited with {p.returncode}; see {self.logs / (name + '.log')}")

    def spin_until(self, done, timeout_s: float, what: str) -> None:
        from racecar_sim_ros.nodes.infra.service_call import spin_until

        spin_until(self.executor, done, timeout_s, what, check=self.check)

    def close(self) -> None:
        import rclpy

        from racecar_sim_ros.nodes.infra.processes import stop_all

        stop_all(list(self.procs.values()), 30.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def pit_run(root: Path, k: int, n_log: int, sent: dict, timeout_s: float) -> dict:
    """filter_node + optimizer_node, the log at rate 0, the handoff confirmed, one measured query."""
    from racecar_sim_interfaces.srv import OptimizeGearRatio
    from racecar_sim_ros.app.handoffs import ESTIMATE_TOPIC, confirm
    from racecar_sim_ros.logs import topics
    from racecar_sim_ros.nodes.infra.service_call import call_service

    logs = root / f"pit_{k}"
    logs.mkdir(parents=True, exist_ok=True)
    g = Graph(logs)
    try:
        g.start("filter_node", "--ros-args", "-p", "auto_rerun:=false", "-p", "report_on_start:=false")
        g.start("optimizer_node")
        with open(logs / "replay.log", "wb") as f:  # the optimizer and this node read the estimates
            rp = subprocess.Popen(exe("replay") + [str(LOG), "--rate", "0", "--wait-for", *sent, "--wait-timeout-s",
                                                   str(timeout_s), "--wait-for-readers", f"{ESTIMATE_TOPIC}=2",
                                                   "--confirmed-by", *(f"{t}=1" for t in sent)],
                                  stdout=f, stderr=subprocess.STDOUT)
        g.spin_until(lambda: rp.poll() is not None, 4 * timeout_s, "the replay not finished")
        if rp.returncode != 0:
            return {"ok": False, "error": f"replay exit {rp.returncode}; see {logs / 'replay.log'}", "logs": logs}
        confirmed = confirm(g, g.watch, sent, ("optimizer_node",), timeout_s)
        r = call_service(g.node, g.executor, OptimizeGearRatio, topics.full(topics.OPTIMIZE_GEAR_RATIO),
                         OptimizeGearRatio.Request(task="time_to_speed", target=40 / 3.6, lower=3.0, upper=5.0,
                                                   method="exact", use_measured_voltage=True),
                         timeout_s, ready_timeout_s=timeout_s, check=g.check)
        used = re.search(r"measured voltage: (\d+) of (\S+) estimates received", r.message)
        n_used = int(used.group(1)) if used else -1
        return {"ok": r.success and n_used == n_log, "used": n_used, "message": r.message, "logs": logs,
                "handoffs": confirmed, "error": "" if r.success else r.message}
    except (RuntimeError, TimeoutError) as e:
        return {"ok": False, "error": str(e), "logs": logs}
    finally:
        g.close()


def soak_pit(args, root: Path) -> bool:
    n_log, sent = log_series_length()
    good = 0
    for k in range(1, args.pit + 1):
        r = pit_run(root, k, n_log, sent, args.timeout_s)
        good += r["ok"]
        used = r.get("used")
        print(f"pit path run {k}/{args.pit}: " + ("ok" if r["ok"] else "FAILED") +
              (f"; answer's series {used} estimates, the log's {n_log}" if used is not None else ""), flush=True)
        if r["ok"]:
            shutil.rmtree(r["logs"], ignore_errors=True)
        else:
            print(f"  error: {r['error']}\n  logs kept in {r['logs']}")
    print(f"pit path: {good} of {args.pit} answers used the whole series ({n_log} estimates)", flush=True)
    return good == args.pit


def bridge_run(root: Path, k: int, csv: Path, timeout_s: float) -> dict:
    """filter_node ready, then logger_bridge autostart on the CSV: rows filter_node took in."""
    logs = root / f"bridge_{k}"
    logs.mkdir(parents=True, exist_ok=True)
    g = Graph(logs)
    try:
        g.start("filter_node", "--ros-args", "-p", "auto_rerun:=false", "-p", "report_on_start:=false")
        g.spin_until(lambda: bool(g.watch.filter_status), timeout_s, "filter_node's status not seen")
        g.start("logger_bridge", "--ros-args", "-r", "__ns:=/racecar", "-p", "source:=file",
                "-p", f"file.path:={csv}", "-p", "file.start_time:=2025-06-14T10:00:00", "-p", "autostart:=true")
        try:
            g.spin_until(lambda: g.watch.filter_received("battery") >= BRIDGE_ROWS, timeout_s,
                         "filter_node did not take in every row")
        except TimeoutError:
            pass
        got = g.watch.filter_received("battery")
        return {"ok": got == BRIDGE_ROWS, "got": got, "logs": logs}
    except (RuntimeError, TimeoutError) as e:
        return {"ok": False, "got": g.watch.filter_received("battery"), "error": str(e), "logs": logs}
    finally:
        g.close()


def soak_bridge(args, root: Path) -> bool:
    csv = root / "bridge_log.csv"
    csv.write_text("time [s],voltage [V]\n" + "".join(f"{k * 0.001:.3f},{48.0 - k * 1e-4:.4f}\n"
                                                      for k in range(BRIDGE_ROWS)))
    good = 0
    for k in range(1, args.bridge + 1):
        r = bridge_run(root, k, csv, args.timeout_s)
        good += r["ok"]
        print(f"logger bridge autostart run {k}/{args.bridge}: filter_node took in {r['got']} of {BRIDGE_ROWS} rows"
              + ("" if r["ok"] else f" FAILED {r.get('error', '')}; logs kept in {r['logs']}"), flush=True)
        if r["ok"]:
            shutil.rmtree(r["logs"], ignore_errors=True)
    print(f"logger bridge autostart: {good} of {args.bridge} runs delivered {BRIDGE_ROWS} of {BRIDGE_ROWS}", flush=True)
    return good == args.bridge


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10, help="main jobs in a row (0: none)")
    ap.add_argument("--busy", type=int, default=0, help="CPU-burning loops beside the soak")
    ap.add_argument("--sigstop", type=float, default=0.0, help="stop the main job's process this long at [2/8 [s]")
    ap.add_argument("--pit", type=int, default=0, help="pit-path runs (replay at rate 0, optimizer answer)")
    ap.add_argument("--bridge", type=int, default=0, help="logger-bridge autostart runs (5000 rows)")
    ap.add_argument("--timeout-s", type=float, default=600.0, help="per run (a main job is killed after it; a "
                    "loaded machine needs minutes: only a bound)")
    ap.add_argument("--out", default=None, help="folder for the runs (default: a temporary one; failures kept)")
    ap.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", 150 + os.getpid() % 50)))
    args = ap.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="soak_main_job-"))
    root.mkdir(parents=True, exist_ok=True)
    print(f"soak: {args.runs} main jobs, {args.pit} pit-path runs, {args.bridge} bridge runs; busy loops {args.busy}; "
          f"sigstop {args.sigstop:g} s; domain {args.domain_id}; load average {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} cores; runs in {root}", flush=True)
    busy = busy_loops(args.busy)
    try:
        ok = [soak_main_job(args, root) if args.runs else True, soak_pit(args, root) if args.pit else True,
              soak_bridge(args, root) if args.bridge else True]
    finally:
        stop_busy(busy)
    print(f"load average after: {os.getloadavg()[0]:.1f}; " + ("every run succeeded" if all(ok) else "FAILURES above"))
    return 0 if all(ok) else 1


if __name__ == "__main__":
    sys.exit(main())
