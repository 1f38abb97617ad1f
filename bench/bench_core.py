"""Benchmark: the compiled core against a straightforward solve_ivp implementation, in one process.

Prints the speed ratio for one 100 m run (and 0->40 km/h), the event-time differences, and the
batch throughput (runs per second for 64 and 1024 parameter sets) relative to single runs.
Machines here are noisy: compare the ratios, not the absolute times.

    python bench/bench_core.py [--repeat N]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from racecar_sim_ros.model import Event, load_car, simulate, simulate_batch  # noqa: E402
from reference_ivp import ReferenceModel  # noqa: E402


def best_of(fn, repeat):
    best = np.inf
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="repetitions per measurement (best is kept)")
    args = ap.parse_args(argv)
    car = load_car().params
    ref = ReferenceModel(car)
    e40, e100 = Event.speed_kmh(40), Event.distance(100)
    simulate(car, e100)  # compile (cached on disk after the first process)
    simulate_batch([car, car], e100)
    print(f"{'run':12s} {'core [ms]':>10s} {'solve_ivp [ms]':>15s} {'ratio':>8s} {'t core [s]':>12s} {'t ivp [s]':>12s} {'|dt| [ms]':>10s}")
    for name, ev, kind in (("100 m", e100, "distance"), ("0-40 km/h", e40, "speed")):
        t_core, r = best_of(lambda: simulate(car, ev), args.repeat)
        t_ivp, (te, nfev, _) = best_of(lambda: ref.run(kind, ev.target, rtol=1e-8), max(1, args.repeat // 2))
        print(f"{name:12s} {t_core * 1e3:10.2f} {t_ivp * 1e3:15.1f} {t_ivp / t_core:8.1f} {r.event_time:12.6f} {te:12.6f} "
              f"{abs(r.event_time - te) * 1e3:10.5f}")
    t_one, _ = best_of(lambda: simulate_batch(car, e100), args.repeat)
    print(f"\nbatch throughput (100 m), relative to one run ({1 / t_one:.0f} runs/s):")
    rng = np.random.default_rng(1)
    for n in (64, 1024):
        P = np.repeat(car.as_array()[None, :], n, axis=0)
        P[:, 9] = rng.uniform(3.0, 5.0, n)  # i12 column
        t_b, _ = best_of(lambda: simulate_batch(P, e100), max(1, args.repeat // 2))
        print(f"  {n:5d} sets: {n / t_b:8.0f} runs/s = {n / t_b * t_one:5.2f} x single-run throughput")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
