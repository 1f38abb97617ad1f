"""Benchmark: where the main job's time goes (``racecar_sim main-job`` after set-up).

Runs ``racecar_sim main-job --out DIR`` (the shipped sample log, the default car, replay at
--rate 0) on a private ROS graph (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a ROS_DOMAIN_ID in
150..199 unless --domain-id is given) and prints its stages from its progress lines (so an older
main job can be measured the same way; the job's own ``stages: ...`` line, also in report.json
``timing_s``, is printed beside them): start (the nodes, the recorder and the
replay process start; the job waits until the nodes are ready), replay (the log published and
every handoff confirmed by counts), filtering (the filtering process with the measured voltage),
optimizer (8 gear-ratio queries), sim (sim_node's 100 m run), stop (the nodes, then the recorder
finishing run.mcap), report (run.mcap read back, offline checks, 9 PNG plots), and the total;
plus the wall time of the whole command (Python start-up and the input checks too).

Baseline, in this process: the time a bare ``python -c "import rclpy, racecar_sim_ros.model"``
takes to start (what each of the job's five processes pays before doing anything), and the
load average: the machine is shared, so the stages are of this run only.

    source scripts/env.sh && python bench/bench_main_job.py [--runs 1] [--out /tmp/bench_main_job]

Exit code 0 when every run finished within --limit-s (default 30 s, the job's budget after set-up).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CLI = REPO / "install" / "racecar_sim_ros" / "lib" / "racecar_sim_ros" / "racecar_sim"


def python_start_s() -> float:
    t = time.monotonic()
    subprocess.run([sys.executable, "-c", "import rclpy, racecar_sim_ros.model"], check=True)
    return time.monotonic() - t


#: the progress lines' texts -> stage names (the same for a main job without its own stage timing)
STAGE_WORDS = (("starting", "start"), ("replaying", "replay"), ("filtering process", "filtering"),
               ("gear ratio", "optimizer"), ("sim_node", "sim"), ("stopping", "stop"), ("reading", "report"),
               ("done", None))


def stages_from_progress(stdout: str) -> dict[str, float]:
    """Stage -> s from the ``[k/8  12.3 s] text`` progress lines (time since the job's start)."""
    marks = []
    for t, text in re.findall(r"^\[\d+/\d+\s+([\d.]+) s\] (.*)$", stdout, re.M):
        name = next((n for w, n in STAGE_WORDS if text.startswith(w)), "other")
        marks.append((float(t), name))
    out: dict[str, float] = {}
    for (t0, name), (t1, _) in zip(marks, marks[1:]):
        if name is not None:
            out[name] = out.get(name, 0.0) + t1 - t0
    return out


def one_run(out: Path, k: int) -> float:
    cmd = [str(CLI)] if CLI.is_file() else [sys.executable, "-m", "racecar_sim_ros.cli.main"]
    t = time.monotonic()
    p = subprocess.run(cmd + ["main-job", "--out", str(out)], capture_output=True, text=True)
    wall = time.monotonic() - t
    if p.returncode != 0:
        raise RuntimeError(f"main-job exited {p.returncode}:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
    stages = stages_from_progress(p.stdout)
    total = sum(stages.values())
    own = next((x for x in p.stdout.splitlines() if x.startswith("stages: ")), None)
    replay = json.loads((out / "report.json").read_text())["log"]
    width = max(map(len, stages), default=5)
    print(f"run {k}:")
    for name, s in stages.items():
        print(f"  {name:<{width}} {s:6.1f} s  {100 * s / total:5.1f} %")
    print(f"  {'total':<{width}} {total:6.1f} s  (first step to done); command wall time {wall:.1f} s")
    print(f"  the job's own line: {own or '(none: a main job without stage timing)'}")
    print(f"  replay: {replay.split('; ')[-1] if '; ' in replay else replay}")
    return wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--out", default=None, help="report folder (default: a temporary one)")
    ap.add_argument("--domain-id", type=int, default=150 + os.getpid() % 50)
    ap.add_argument("--limit-s", type=float, default=30.0)
    args = ap.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    print(f"baseline: one bare process start (python -c 'import rclpy, racecar_sim_ros.model') "
          f"{python_start_s():.2f} s; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    walls = []
    with tempfile.TemporaryDirectory(prefix="bench_main_job-") as tmp:
        for k in range(1, args.runs + 1):
            walls.append(one_run(Path(args.out or tmp) / f"run{k}", k))
    print(f"load average after: {os.getloadavg()[0]:.1f}; within {args.limit_s:g} s: "
          f"{sum(w <= args.limit_s for w in walls)}/{len(walls)} runs")
    return 0 if all(w <= args.limit_s for w in walls) else 1


if __name__ == "__main__":
    sys.exit(main())
