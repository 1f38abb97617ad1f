"""Benchmark of the lap (model/laps.py): one lap of the shipped eco loop, and a batch of laps.

1. One lap of config/tracks/eco_loop.yaml with the eco driver (burn 20 -> 30 km/h, coast back),
   the Table 1 car: time per lap (best of --repeat; the issue's goal: at most 20 ms on one core).
2. A batch of --batch laps (gear ratios drawn in 3..5) on numba's threads (model/laps.py
   simulate_laps: one lap per thread at a time, the GIL released), against --batch single laps one
   after the other: the throughput ratio (the goal: at least 4x).

Machines here are shared: the load average is printed with the figures; compare the ratios.

    python bench/bench_lap.py [--repeat N] [--batch N]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from racecar_sim_ros.model import load_car  # noqa: E402
from racecar_sim_ros.model.laps import Driver, simulate_lap, simulate_laps  # noqa: E402
from racecar_sim_ros.model.track import load_track  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--batch", type=int, default=256)
    a = ap.parse_args()
    car = load_car().params
    track = load_track("eco_loop")
    driver = Driver.eco(20, 30)
    simulate_lap(car, track, driver)  # compiled / loaded from the cache
    best = np.inf
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        lap = simulate_lap(car, track, driver)
        best = min(best, time.perf_counter() - t0)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"one eco-loop lap: {best * 1e3:.1f} ms ({lap.summary()}; {len(lap.rows['t'])} steps)")
    ratios = np.random.default_rng(0).uniform(3.0, 5.0, a.batch)
    n_single = min(a.batch, 16)
    t0 = time.perf_counter()
    for r in ratios[:n_single]:
        simulate_lap(car.replace(i12=float(r)), track, driver)
    single = (time.perf_counter() - t0) / n_single
    simulate_laps(car, track, driver, ratios[:4])
    t0 = time.perf_counter()
    res = simulate_laps(car, track, driver, ratios)
    batch = (time.perf_counter() - t0) / a.batch
    print(f"{a.batch}-lap batch: {batch * 1e3:.2f} ms per lap against {single * 1e3:.2f} ms per single lap: "
          f"throughput {single / batch:.2f}x (all reached: {bool(np.all(res['reached']))})")
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
