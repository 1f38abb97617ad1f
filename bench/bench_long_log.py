"""Benchmark: a season-long log in constant memory. Builds a long 1 kHz log (default 2 hours,
7.2 M samples: the shipped sample CSV's 14 s repeated end to end, its NaNs, spikes and gap
included), then, each in its own process, measured for peak RSS (``os.wait4``'s ru_maxrss) and
throughput:

1. import-log CSV -> MCAP (``--voltage-column ai0 --voltage-scale 10 --keep-bad``, as the sample
   MCAP was made; ``import_log`` in a child process, as the command calls it);
2. ``replay --rate 0`` of that MCAP into filter_node and a recorder (bench_replay's graph: the
   replay waits for both), with the loss check: filter_node's final status counts every battery
   sample, the recording holds every message of the log and says it is complete;
3. compare-log ``--supply measured`` of the MCAP against the model (``compare_log_file``, as the
   command calls it, + the figure, in a child process), over the run the sample log holds (the
   window detected in the sample, given as --t-launch / --t-end for the long log: its first run).

Each stage runs on the sample log first (the baseline) and then on the long one; printed per
stage: peak RSS of each process, the time of the work (the replay's publishing time from its own
line; for import and compare the child's time without the interpreter's start-up) per message
(per row for the import) and its ratio long / sample. Targets (issue 25): peak RSS <= 500 MB in every process, time per
message within 20 % of the sample log's, zero loss.

    source scripts/env.sh && ROS_DOMAIN_ID=124 python bench/bench_long_log.py [--hours 2] [--keep DIR] [--no-replay]

Exit code 0 when every target is met, 1 otherwise. The machine is shared: the times are of this
run only; the ratios compare runs made minutes apart on it.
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

from bench_replay import BATTERY, STATUS, exe, final_status, samples_counted  # noqa: E402


SAMPLE_CSV = REPO / "data" / "sample_voltage_log.csv"
RSS_LIMIT_MB = 500.0
RATIO_LIMIT = 1.2
IMPORT_ARGS = ["--voltage-column", "ai0", "--voltage-scale", "10", "--keep-bad"]


def build_csv(out: Path, hours: float) -> int:
    """The sample CSV's data rows repeated (time shifted by its 14 s span) for ``hours``; returns rows."""
    lines = SAMPLE_CSV.read_text().splitlines()
    header = [ln for ln in lines if ln.startswith("#") or not ln[:1].isdigit()]
    body = [ln.split(",", 1) for ln in lines if ln[:1].isdigit()]
    t = [float(a) for a, _ in body]
    rest = [b for _, b in body]
    period = round(t[-1] - t[0] + (t[1] - t[0]), 6)
    reps = int(round(hours * 3600.0 / period))
    n = 0
    with open(out, "w") as fh:
        fh.write("\n".join(header) + "\n")
        for r in range(reps):
            off = r * period
            fh.write("".join(f"{x + off:.3f},{b}\n" for x, b in zip(t, rest)))
            n += len(t)
    return n


def run_measured(cmd: list[str], log: Path, env=None) -> tuple[int, float, float, str]:
    """Run ``cmd`` to the end; (exit code, wall s, peak RSS MB, output)."""
    with open(log, "w") as out:
        t0 = time.monotonic()
        p = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.monotonic() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    return p.returncode, wall, ru.ru_maxrss / 1024.0, log.read_text()


def reap(p: subprocess.Popen, timeout_s: float = 120.0) -> float:
    """Peak RSS [MB] of a child that was asked to stop (SIGINT); killed after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        pid, status, ru = os.wait4(p.pid, os.WNOHANG)
        if pid:
            p.returncode = os.waitstatus_to_exitcode(status)
            return ru.ru_maxrss / 1024.0
        if time.monotonic() > deadline:
            p.kill()
        time.sleep(0.1)


def replay_stage(mcap: Path, tmp: Path, tag: str, node, executor) -> dict:
    """replay --rate 0 into filter_node and a recorder; peak RSS of the three, rate, loss check."""
    from diagnostic_msgs.msg import DiagnosticArray

    from racecar_sim_ros.logs.mcap_io import read_metadata, summarize
    from racecar_sim_ros.logs.topics import Delivery
    from racecar_sim_ros.nodes.infra.qos import qos
    from racecar_sim_ros.nodes.recorder import METADATA_NAME

    log_counts = {t: d["count"] for t, d in summarize(mcap).items()}
    statuses: list = []
    sub = node.create_subscription(DiagnosticArray, STATUS, statuses.append, qos(Delivery(reliable=True, depth=100)))
    out = tmp / f"rec-{tag}.mcap"
    logs = {n: open(tmp / f"{n}-{tag}.log", "wb") for n in ("recorder", "filter_node")}
    rec = subprocess.Popen(exe("recorder") + [str(out), "--topics", *log_counts, "/clock", STATUS],
                           stdout=logs["recorder"], stderr=subprocess.STDOUT)
    filt = subprocess.Popen(exe("filter_node") + ["--ros-args", "-p", "auto_rerun:=false", "-p",
                                                  "report_on_start:=false"],
                            stdout=logs["filter_node"], stderr=subprocess.STDOUT)
    rss = {}
    try:
        rp = subprocess.Popen(exe("replay") + [str(mcap), "--rate", "0", "--wait-for", BATTERY, "--min-subscribers",
                                               "2", "--wait-timeout-s", "300"],
                              stdout=open(tmp / f"replay-{tag}.log", "w"), stderr=subprocess.STDOUT)
        t0 = time.monotonic()
        while True:
            pid, status, ru = os.wait4(rp.pid, os.WNOHANG)
            if pid:
                break
            executor.spin_once(timeout_sec=0.05)
        wall = time.monotonic() - t0
        rp.returncode = os.waitstatus_to_exitcode(status)
        rss["replay"] = ru.ru_maxrss / 1024.0
        text = (tmp / f"replay-{tag}.log").read_text()
        if rp.returncode != 0:
            raise RuntimeError(f"replay exited {rp.returncode}: {text[-2000:]}")
        filt.send_signal(signal.SIGINT)  # its final status counts every sample it took in
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            pid, status, ru = os.wait4(filt.pid, os.WNOHANG)
            if pid:
                filt.returncode, rss["filter_node"] = os.waitstatus_to_exitcode(status), ru.ru_maxrss / 1024.0
                break
        executor.spin_once(timeout_sec=0.2)
    finally:
        for name, p in (("filter_node", filt), ("recorder", rec)):
            if p.returncode is None:
                p.send_signal(signal.SIGINT)
                rss[name] = reap(p)
        for f in logs.values():
            f.close()
        node.destroy_subscription(sub)
    st = final_status(statuses)
    counted = samples_counted(st)
    rec_counts = {t: d["count"] for t, d in summarize(out).items()}
    meta = read_metadata(out).get(METADATA_NAME, {})
    m = re.search(r"; (\d+) messages/s, ([\d.]+) x the log's real time \(([\d.]+) s of log in ([\d.]+) s\)", text)
    n_log = sum(log_counts.values())
    lost = {t: n - rec_counts.get(t, 0) for t, n in log_counts.items() if rec_counts.get(t, 0) != n}
    ok = counted == log_counts.get(BATTERY, 0) and not lost and meta.get("complete") == "true"
    return {"n": n_log, "wall": float(m.group(4)) if m else float("nan"), "total": wall, "rss": rss,
            "counted": counted, "battery": log_counts.get(BATTERY, 0), "lost": lost, "complete": meta.get("complete"),
            "recorded": sum(rec_counts.get(t, 0) for t in log_counts), "ok": ok}


def stage_line(name: str, unit: str, base: dict, long: dict) -> tuple[str, bool]:
    per_b, per_l = base["wall"] / base["n"] * 1e6, long["wall"] / long["n"] * 1e6
    ratio = per_l / per_b
    rss_ok = all(v <= RSS_LIMIT_MB for v in long["rss"].values())
    ok = rss_ok and ratio <= RATIO_LIMIT and long.get("ok", True)
    rss = ", ".join(f"{k} {v:.0f} MB" for k, v in long["rss"].items())
    rss_b = ", ".join(f"{k} {v:.0f} MB" for k, v in base["rss"].items())
    return (f"{name}: long {long['n']} {unit}s in {long['wall']:.1f} s ({per_l:.1f} us/{unit}, "
            f"{long['n'] / long['wall']:.0f} {unit}s/s), sample {base['n']} in {base['wall']:.2f} s "
            f"({per_b:.1f} us/{unit}): ratio {ratio:.2f} (target <= {RATIO_LIMIT}); peak RSS long: {rss} "
            f"(sample: {rss_b}; target <= {RSS_LIMIT_MB:.0f} MB)" + ("  -> ok" if ok else "  -> MISSED"), ok)


#: the stages' work in a child process, as the CLI commands do it, timed without the interpreter's start
IMPORT_CODE = """
import sys, time
from racecar_sim_ros.logs.logimport import ImportOptions, LogMapping, import_log
t = time.monotonic()
s = import_log(sys.argv[1], sys.argv[2], mapping=LogMapping(voltage="ai0", voltage_scale=10.0),
               options=ImportOptions(bad_samples="keep"))
print(f"work_s {time.monotonic() - t:.3f}")
print(s.summary())
"""
COMPARE_CODE = """
import sys, time
from racecar_sim_ros.analysis.logcompare import compare_log_file
from racecar_sim_ros.model.params import load_car
from racecar_sim_ros.plots.logcompare import write_comparison
car = load_car()
window = dict(t_launch=float(sys.argv[3]), t_end=float(sys.argv[4])) if len(sys.argv) > 3 else {}
t = time.monotonic()
cmp = compare_log_file(sys.argv[1], car.params, car_name=car.name, supply="measured", **window)
write_comparison(cmp, sys.argv[2])
print(f"work_s {time.monotonic() - t:.3f}")
print(cmp.table())
"""


def _work(code: str, args: list[str], log: Path, n: int, name: str) -> dict:
    rc, wall, rss, text = run_measured([sys.executable, "-c", code, *args], log)
    if rc != 0:
        raise RuntimeError(f"{name} exited {rc}: {text[-2000:]}")
    work = float(re.search(r"work_s ([\d.]+)", text).group(1))
    return {"n": n, "wall": work, "total": wall, "rss": {name: rss}}


def import_stage(csv: Path, mcap: Path, tmp: Path, rows: int) -> dict:
    """import-log of ``csv`` (as ``racecar_sim import-log FILE --out MCAP --voltage-column ai0
    --voltage-scale 10 --keep-bad`` does it)."""
    return _work(IMPORT_CODE, [str(csv), str(mcap)], tmp / f"import-{mcap.stem}.log", rows, "import-log")


def compare_stage(mcap: Path, tmp: Path, n: int, window: tuple[float, float] | None = None) -> dict:
    """compare-log --supply measured of ``mcap`` (as the CLI command does it), over ``window``
    (--t-launch, --t-end) or the detected one; the result has the window compared."""
    out = _work(COMPARE_CODE, [str(mcap), str(tmp / f"compare-{mcap.stem}"), *map(str, window or ())],
                tmp / f"compare-{mcap.stem}.log", n, "compare-log")
    text = (tmp / f"compare-{mcap.stem}.log").read_text()
    m = re.search(r"launch at t = ([\d.]+) s.*?compared until ([\d.]+) s", text, re.S)
    out["window"] = (float(m.group(1)), float(m.group(2)))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=2.0, help="length of the long log, h (default 2: 7.2 M samples)")
    ap.add_argument("--keep", metavar="DIR", help="build and keep the files here (default: a temporary folder)")
    ap.add_argument("--no-replay", action="store_true", help="import and compare only (no ROS graph: the long "
                    "import's and compare's figures while the machine's ROS domain is busy)")
    args = ap.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
    from ros_graph import private_graph_node

    from racecar_sim_ros.logs.mcap_io import summarize

    with tempfile.TemporaryDirectory(prefix="bench_long_log-") as scratch:
        tmp = Path(args.keep).resolve() if args.keep else Path(scratch)
        tmp.mkdir(parents=True, exist_ok=True)
        t0 = time.monotonic()
        long_csv = tmp / "long.csv"
        rows = build_csv(long_csv, args.hours)
        sample_rows = sum(1 for ln in SAMPLE_CSV.read_text().splitlines() if ln[:1].isdigit())
        print(f"built {long_csv}: {rows} rows ({args.hours:g} h at 1 kHz), {long_csv.stat().st_size / 1e6:.0f} MB, "
              f"in {time.monotonic() - t0:.0f} s", flush=True)
        results, ok = {}, True
        for tag, csv, n in (("sample", SAMPLE_CSV, sample_rows), ("long", long_csv, rows)):
            results[tag] = {"import": import_stage(csv, tmp / f"{tag}.mcap", tmp, n)}
            print(f"{tag}: import-log {results[tag]['import']['total']:.1f} s, "
                  f"{(tmp / f'{tag}.mcap').stat().st_size / 1e6:.1f} MB MCAP", flush=True)
        node, executor = None, None
        if not args.no_replay:
            node, executor, others = private_graph_node("bench_long_log")
            if others:
                print(f"warning: ROS_DOMAIN_ID {os.environ['ROS_DOMAIN_ID']} is not private: {others}")
        for tag in ("sample", "long"):
            n = sum(d["count"] for d in summarize(tmp / f"{tag}.mcap").values())
            if not args.no_replay:
                results[tag]["replay"] = r = replay_stage(tmp / f"{tag}.mcap", tmp, tag, node, executor)
                print(f"{tag}: replay {r['n']} messages in {r['total']:.1f} s (publishing {r['wall']:.1f} s); "
                      f"filter_node counted {r['counted']}/{r['battery']} battery samples; recording "
                      f"{r['recorded']}/{r['n']} messages, complete={r['complete']}"
                      + (f"; MISSING {r['lost']}" if r["lost"] else "") + ("  -> no loss" if r["ok"] else "  -> LOSS"),
                      flush=True)
            window = results["sample"]["compare"]["window"] if tag == "long" else None
            results[tag]["compare"] = c = compare_stage(tmp / f"{tag}.mcap", tmp, n, window)
            print(f"{tag}: compare-log {c['total']:.1f} s, window {c['window'][0]:g} .. {c['window'][1]:g} s",
                  flush=True)
        stages = (("import", "row"), ("compare", "message")) if args.no_replay else \
            (("import", "row"), ("replay", "message"), ("compare", "message"))
        for stage, unit in stages:
            line, good = stage_line(stage, unit, results["sample"][stage], results["long"][stage])
            print(line)
            ok &= good
    print(f"load average: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
