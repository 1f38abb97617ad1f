"""Benchmark: latency of a gear-ratio query to a running optimizer_node, as a ratio to the core call.

A real optimizer_node runs as a separate process on a private ROS graph
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a ROS_DOMAIN_ID in 150..200 unless --domain-id is
given; the ambient ROS_DOMAIN_ID is not used): the installed executable
``install/racecar_sim_ros/lib/racecar_sim_ros/optimizer_node`` (``python -m
racecar_sim_ros.nodes.optimizer_node`` if it is not installed), default car, default
config/optimization.yaml. This process sends racecar_sim_interfaces/srv/OptimizeGearRatio requests
to /racecar/optimize_gear_ratio (bounds 3..5, target 0 = the task default, tolerance 0 = the
configured one) and, interleaved with them (alternating which goes first), calls the core
``racecar_sim_ros.analysis.optimize.optimize_gear_ratio`` here with the same arguments (the ones the
node's ``run_request`` passes: same bounds, configured tolerance, grid points, candidates, tooth
ranges and chain; the node also publishes progress, which is part of what the service costs).

Per case, after ``--warmup`` calls of both: the median (and min) of ``--repeat`` service round
trips (call_async to response, from this process) and of ``--repeat`` core calls, their ratio, the
median in-callback time the node reports (response.wall_time) and what is left for ROS (transport,
executor, serialization: service median - wall_time median). The optimum of both is compared (they
must agree). The machine is shared and noisy: read the ratios, not absolute times.

Cases (``--cases``): ``tts-exact`` (time_to_speed, exact; the main one), ``tts-sprocket``,
``tod-exact`` (time_over_distance), ``tod-sprocket``; default: the first three and ``busy``; ``all``.

``busy`` (issue 11: responsive while computing): the round trip of ``list_parameters`` and of the
tts-exact request (minus the node's computing time, response.wall_time: what it waited) while an
annealing request (default budget) runs on the node, against the same calls on the idle node in
this run: the RATIO busy / idle (before the worker pool, list_parameters waited for the whole
annealing search: 56-104 s). Then a burst of 20 concurrent requests from 20 clients during the
search: every one must be answered (an answer or success=false "busy"), none may vanish.

    source scripts/env.sh && python bench/bench_service_latency.py --repeat 15
"""
from __future__ import annotations

import argparse
import math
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

from racecar_sim_ros.nodes.infra.processes import stop_process  # noqa: E402
from ros_graph import private_graph_node  # noqa: E402  (bench/ros_graph.py)

EXE = REPO / "install" / "racecar_sim_ros" / "lib" / "racecar_sim_ros" / "optimizer_node"
TOPIC = "/racecar/optimize_gear_ratio"
CASES = {
    "tts-exact": ("time_to_speed", "exact"),
    "tts-sprocket": ("time_to_speed", "sprocket"),
    "tod-exact": ("time_over_distance", "exact"),
    "tod-sprocket": ("time_over_distance", "sprocket"),
}
LOWER, UPPER = 3.0, 5.0
PARAMS = "/racecar/optimizer_node/list_parameters"


def _stop(proc: subprocess.Popen) -> str:
    """SIGINT, 15 s, then SIGKILL; how it ended (e.g. "exited 0 after SIGINT")."""
    return str(stop_process(proc, 15.0))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--repeat", type=int, default=15, help="timed calls of each kind per case (default 15)")
    ap.add_argument("--warmup", type=int, default=3, help="untimed calls of each kind per case first (default 3)")
    ap.add_argument("--cases", default="tts-exact,tts-sprocket,tod-exact,busy",
                    help=f"comma-separated, from {', '.join(CASES)}, busy; or all")
    ap.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: random in 150..200)")
    ap.add_argument("--timeout", type=float, default=120.0, help="per service call [s]")
    args = ap.parse_args(argv)
    cases = [*CASES, "busy"] if args.cases == "all" else [c.strip() for c in args.cases.split(",") if c.strip()]
    for c in cases:
        if c not in CASES and c != "busy":
            ap.error(f"unknown case {c!r}; allowed: {', '.join(CASES)}, busy, all")
    busy_case = "busy" in cases
    cases = [c for c in cases if c != "busy"]

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id if args.domain_id is not None else random.randint(150, 200))
    import rclpy

    from racecar_sim_interfaces.srv import OptimizeGearRatio
    from racecar_sim_ros.model import load_car
    from racecar_sim_ros.analysis import optimize as O

    car = load_car().params
    cfg = O.load_optimization_config()

    def core_call(task, method):
        extra = dict(z1_range=cfg.z1_range, z2_range=cfg.z2_range, chain=cfg.chain) if method == "sprocket" else {}
        return O.optimize_gear_ratio(car, task, None, (LOWER, UPPER), method, tol=cfg.tolerance,
                                     n_grid=cfg.grid_points, candidates=cfg.candidates, **extra)

    node, executor, others = private_graph_node("bench_service_client")
    print(f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} (LOCALHOST); optimizer node: "
          f"{EXE if EXE.is_file() else 'python -m racecar_sim_ros.nodes.optimizer_node'}; "
          f"{os.cpu_count()} CPUs, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"default car; bounds {LOWER:g}..{UPPER:g}; tol {cfg.tolerance:g}, grid {cfg.grid_points}, "
          f"candidates {cfg.candidates}; sprocket z1 {cfg.z1_range}, z2 {cfg.z2_range}, chain {cfg.chain}; "
          f"warm-up {args.warmup}, repeat {args.repeat} (interleaved)")
    if others:
        print(f"error: the domain is not private, nodes already there: {others}; pass another --domain-id",
              file=sys.stderr)
        return 2
    logdir = Path(tempfile.mkdtemp(prefix="bench_service_"))
    log_path = logdir / "optimizer_node.log"
    log = open(log_path, "wb")
    cmd = [str(EXE)] if EXE.is_file() else [sys.executable, "-m", "racecar_sim_ros.nodes.optimizer_node"]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
    client = node.create_client(OptimizeGearRatio, TOPIC)
    ok = True
    try:
        t = time.monotonic()
        while not client.service_is_ready() and time.monotonic() - t < 90 and proc.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        if not client.service_is_ready():
            raise RuntimeError(f"{TOPIC} not available within 90 s:\n" + log_path.read_text(errors="replace")[-2000:])
        print(f"service ready {time.monotonic() - t:.1f} s after the start of the node")

        def service_call(task, method):
            req = OptimizeGearRatio.Request(task=task, lower=LOWER, upper=UPPER, method=method)
            t0 = time.perf_counter()
            fut = client.call_async(req)
            executor.spin_until_future_complete(fut, timeout_sec=args.timeout)
            dt = time.perf_counter() - t0
            if not fut.done():
                raise RuntimeError(f"no answer to {task}/{method} within {args.timeout:g} s")
            return dt, fut.result()

        rows = []
        for case in cases:
            task, method = CASES[case]
            for _ in range(args.warmup):
                core_call(task, method)
                service_call(task, method)
            t_core, t_srv, t_cb = [], [], []
            r_core = r_srv = None
            for i in range(args.repeat):
                order = (0, 1) if i % 2 == 0 else (1, 0)
                for which in order:
                    if which == 0:
                        t0 = time.perf_counter()
                        r_core = core_call(task, method)
                        t_core.append(time.perf_counter() - t0)
                    else:
                        dt, r_srv = service_call(task, method)
                        t_srv.append(dt)
                        t_cb.append(r_srv.wall_time)
            agree = (r_srv.success and r_core.success and math.isclose(r_srv.optimum_ratio, r_core.optimum, rel_tol=1e-9)
                     and (method != "sprocket" or (r_srv.z1, r_srv.z2) == (r_core.z1, r_core.z2)))
            ok &= agree
            m_core, m_srv, m_cb = (statistics.median(x) for x in (t_core, t_srv, t_cb))
            paired = statistics.median(a / b for a, b in zip(t_srv, t_core))  # each call with its neighbour
            rows.append((case, task, method, m_core, min(t_core), m_srv, min(t_srv), m_cb, m_srv / m_core, paired))
            teeth = f" (z1 {r_srv.z1}, z2 {r_srv.z2})" if method == "sprocket" else ""
            print(f"\n=== {case}: {task}, {method}, target default, bounds {LOWER:g}..{UPPER:g} ===")
            print(f"  core call (this process)   median {m_core * 1e3:8.1f} ms   min {min(t_core) * 1e3:8.1f} ms")
            print(f"  service round trip         median {m_srv * 1e3:8.1f} ms   min {min(t_srv) * 1e3:8.1f} ms")
            print(f"  node's in-callback time    median {m_cb * 1e3:8.1f} ms   (response.wall_time)")
            print(f"  left for ROS (median diff)        {(m_srv - m_cb) * 1e3:8.1f} ms   (transport, executor, "
                  f"(de)serialization)")
            print(f"  RATIO service / core              {m_srv / m_core:8.3f}   (of the medians; median of the "
                  f"{len(t_srv)} paired ratios {paired:.3f})")
            print(f"  optimum: service {r_srv.optimum_ratio:.6f}{teeth}, core {r_core.optimum:.6f}; "
                  f"{r_srv.evaluations} evaluations; agree: {'yes' if agree else 'NO'}")
        if busy_case:
            ok &= responsiveness(node, executor, client, args)
        print("\nsummary (medians):")
        print(f"  {'case':14s} {'core ms':>9s} {'service ms':>11s} {'ratio':>7s} {'paired':>7s}")
        for row in rows:
            print(f"  {row[0]:14s} {row[3] * 1e3:9.1f} {row[5] * 1e3:11.1f} {row[8]:7.3f} {row[9]:7.3f}")
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        ok = False
    finally:
        how = _stop(proc)
        log.close()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    print(f"optimizer node {how}; load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; "
          f"node log {log_path}")
    return 0 if ok else 1


def _round_trip(executor, client, request, timeout):
    t0 = time.perf_counter()
    fut = client.call_async(request)
    executor.spin_until_future_complete(fut, timeout_sec=timeout)
    if not fut.done():
        raise RuntimeError(f"no answer from {client.srv_name} within {timeout:g} s")
    return time.perf_counter() - t0, fut.result()


def responsiveness(node, executor, client, args) -> bool:
    """The ``busy`` case (module docstring); True when every call was answered and the burst too."""
    from rcl_interfaces.srv import ListParameters

    from racecar_sim_interfaces.srv import OptimizeGearRatio

    lister = node.create_client(ListParameters, PARAMS)
    t = time.monotonic()
    while not lister.service_is_ready() and time.monotonic() - t < 30:
        executor.spin_once(timeout_sec=0.1)
    exact = OptimizeGearRatio.Request(task="time_to_speed", lower=LOWER, upper=UPPER, method="exact")

    def sample():
        lp, ex = [], []
        for _ in range(args.repeat):
            lp.append(_round_trip(executor, lister, ListParameters.Request(), args.timeout)[0])
            dt, r = _round_trip(executor, client, exact, args.timeout)
            ex.append(dt - r.wall_time)  # what the request waited (transport + queue), not its computing
        return statistics.median(lp), statistics.median(ex)

    idle_lp, idle_ex = sample()
    long = client.call_async(OptimizeGearRatio.Request(task="time_to_speed", lower=LOWER, upper=UPPER,
                                                       method="annealing"))
    t = time.monotonic()
    while time.monotonic() - t < 1.0:  # the search is on its worker
        executor.spin_once(timeout_sec=0.05)
    busy_lp, busy_ex = sample()
    overlapped = not long.done()
    clients = [node.create_client(OptimizeGearRatio, TOPIC) for _ in range(20)]
    t = time.monotonic()
    while not all(c.service_is_ready() for c in clients) and time.monotonic() - t < 30:
        executor.spin_once(timeout_sec=0.1)
    t0 = time.perf_counter()
    futs = [c.call_async(exact) for c in clients]
    while not all(f.done() for f in futs) and time.perf_counter() - t0 < args.timeout:
        executor.spin_once(timeout_sec=0.05)
    t_burst = time.perf_counter() - t0
    answers = [f.result() for f in futs if f.done()]
    n_busy = sum(1 for a in answers if not a.success and a.message.startswith("busy:"))
    n_ok = sum(1 for a in answers if a.success)
    print(f"\n=== busy: an annealing request running on the node ({'still running' if overlapped else 'ENDED'} "
          f"after the timed calls) ===")
    print(f"  list_parameters            idle median {idle_lp * 1e3:8.2f} ms   busy median {busy_lp * 1e3:8.2f} ms"
          f"   RATIO busy / idle {busy_lp / idle_lp:8.2f}")
    print(f"  exact request, waiting     idle median {idle_ex * 1e3:8.2f} ms   busy median {busy_ex * 1e3:8.2f} ms"
          f"   RATIO busy / idle {busy_ex / max(idle_ex, 1e-6):8.2f}")
    print(f"  burst of 20 exact requests: {len(answers)} of 20 answered in {t_burst:.2f} s ({n_ok} answers, "
          f"{n_busy} refused busy)")
    t = time.monotonic()
    while not long.done() and time.monotonic() - t < args.timeout:
        executor.spin_once(timeout_sec=0.1)
    return overlapped and len(answers) == 20


if __name__ == "__main__":
    sys.exit(main())
