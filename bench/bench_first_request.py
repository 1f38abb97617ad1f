"""Benchmark: the first gear-ratio request after a fresh start of optimizer_node, as a ratio to later ones.

Each round starts a new optimizer_node process (the installed executable
``install/racecar_sim_ros/lib/racecar_sim_ros/optimizer_node``, else ``python -m
racecar_sim_ros.nodes.optimizer_node``) on a private graph (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
a ROS_DOMAIN_ID in 150..200 unless --domain-id), waits for /racecar/optimize_gear_ratio, then sends
the same OptimizeGearRatio request ``1 + --repeat`` times (time_to_speed, bounds 3..5, --method)
and reports the round trip of the first one, the median of the later ones and their RATIO.

Side by side in one run (``--rounds``, default both):
  ``cache``  numba's on-disk cache as it is (scripts/setup.sh fills it): the node loads the
             machine code (and numba sets itself up, ~1 s) before it offers its service;
  ``cold``   NUMBA_CACHE_DIR pointed at an empty directory: the node compiles the kernels before
             it offers its service (see "service ready": what a start without the set-up's cache
             costs; before the nodes loaded the kernels at start-up, this was the first request's
             cost, ~20-30 s here, and with the cache the first request paid ~1 s of numba set-up).
The issue's target: the ``cache`` ratio within 2. The machine is shared: read the ratios.

    source scripts/env.sh && python bench/bench_first_request.py --repeat 5
"""
from __future__ import annotations

import argparse
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from racecar_sim_ros.logs import topics  # noqa: E402
from racecar_sim_ros.nodes.infra.processes import stop_process  # noqa: E402
from ros_graph import private_graph_node  # noqa: E402  (bench/ros_graph.py)

EXE = REPO / "install" / "racecar_sim_ros" / "lib" / "racecar_sim_ros" / "optimizer_node"
SERVICE = topics.full(topics.OPTIMIZE_GEAR_RATIO)
LOWER, UPPER = 3.0, 5.0


def one_round(node, executor, client, label: str, env: dict, method: str, repeat: int, timeout: float) -> dict:
    """Start a fresh node, time its first and later answers, stop it."""
    from racecar_sim_interfaces.srv import OptimizeGearRatio

    logdir = Path(tempfile.mkdtemp(prefix=f"bench_first_{label}_"))
    log_path = logdir / "optimizer_node.log"
    cmd = [str(EXE)] if EXE.is_file() else [sys.executable, "-m", "racecar_sim_ros.nodes.optimizer_node"]
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
        try:
            t = time.monotonic()
            while not client.service_is_ready() and time.monotonic() - t < 120 and proc.poll() is None:
                executor.spin_once(timeout_sec=0.05)
            if not client.service_is_ready():
                raise RuntimeError(f"{SERVICE} not available:\n" + log_path.read_text(errors="replace")[-2000:])
            ready_s = time.monotonic() - t
            times, answers = [], []
            for _ in range(1 + repeat):
                req = OptimizeGearRatio.Request(task="time_to_speed", lower=LOWER, upper=UPPER, method=method)
                t0 = time.perf_counter()
                fut = client.call_async(req)
                executor.spin_until_future_complete(fut, timeout_sec=timeout)
                if not fut.done():
                    raise RuntimeError(f"no answer within {timeout:g} s")
                times.append(time.perf_counter() - t0)
                answers.append(fut.result())
        finally:
            how = stop_process(proc, 15.0)
        # the node must be gone from the graph before the next round's node starts (same name)
        t = time.monotonic()
        while client.service_is_ready() and time.monotonic() - t < 10:
            executor.spin_once(timeout_sec=0.05)
    later = statistics.median(times[1:])
    ok = all(a.success for a in answers) and len({round(a.optimum_ratio, 9) for a in answers}) == 1
    return dict(label=label, ready_s=ready_s, first=times[0], later=later, ratio=times[0] / later,
                first_cb=answers[0].wall_time, later_cb=statistics.median(a.wall_time for a in answers[1:]),
                optimum=answers[0].optimum_ratio, ok=ok, how=str(how), log=log_path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--repeat", type=int, default=5, help="later calls after the first (default 5)")
    ap.add_argument("--method", default="exact", help="exact | annealing | sprocket (default exact)")
    ap.add_argument("--rounds", default="cache,cold", help="comma-separated: cache, cold (default both)")
    ap.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: random in 150..200)")
    ap.add_argument("--timeout", type=float, default=300.0, help="per service call [s]")
    args = ap.parse_args(argv)
    rounds = [r.strip() for r in args.rounds.split(",") if r.strip()]
    if not rounds or any(r not in ("cache", "cold") for r in rounds) or args.repeat < 1:
        ap.error("--rounds: cache and/or cold; --repeat >= 1")

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id if args.domain_id is not None else random.randint(150, 200))
    import rclpy

    from racecar_sim_interfaces.srv import OptimizeGearRatio

    node, executor, others = private_graph_node("bench_first_request")
    if others:
        print(f"error: the domain is not private, nodes already there: {others}; pass another --domain-id",
              file=sys.stderr)
        return 2
    print(f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} (LOCALHOST); {os.cpu_count()} CPUs, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}; request time_to_speed {args.method} "
          f"{LOWER:g}..{UPPER:g}; 1 first + {args.repeat} later calls per fresh node")
    client = node.create_client(OptimizeGearRatio, SERVICE)
    results = []
    try:
        for label in rounds:
            env = dict(os.environ)
            if label == "cold":
                env["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="bench_first_numba_")
            r = one_round(node, executor, client, label, env, args.method, args.repeat, args.timeout)
            results.append(r)
            print(f"\n=== {label}: {'numba cache as set up' if label == 'cache' else 'empty numba cache'} ===")
            print(f"  service ready {r['ready_s']:.1f} s after the start; node {r['how']}")
            print(f"  first request   {r['first'] * 1e3:9.1f} ms  (in the callback {r['first_cb'] * 1e3:9.1f} ms)")
            print(f"  later (median)  {r['later'] * 1e3:9.1f} ms  (in the callback {r['later_cb'] * 1e3:9.1f} ms)")
            print(f"  RATIO first / later  {r['ratio']:.2f}   optimum {r['optimum']:.6f}, "
                  f"same answer every time: {'yes' if r['ok'] else 'NO'}")
    finally:
        client.destroy()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    print("\nsummary: " + "; ".join(f"{r['label']} first/later {r['ratio']:.2f}" for r in results)
          + " (target: cache within 2)")
    return 0 if all(r["ok"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
