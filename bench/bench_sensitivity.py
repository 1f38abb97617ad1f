"""Benchmark of the filtering process: ratios measured side by side in one process.

    python bench/bench_sensitivity.py [--mc 10000] [--repeat 5]

1. The full 29-input screen (1 nominal event run + 59 batched runs) against one single run
   (``simulate`` of the nominal 0 -> 40 km/h event): target <= 40 single-run times.
2. A 10,000-sample Monte Carlo against 10,000 single runs, and the speed-up of the same Monte
   Carlo batch on all cores against one numba thread (both cores used: ~2 on this machine).

Times are minima over repeats (least disturbed by other load); the load average is printed
because a shared machine distorts parallel ratios more than serial ones.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numba  # noqa: E402
import numpy as np  # noqa: E402

from racecar_sim_ros.model import Event, load_car, simulate  # noqa: E402
from racecar_sim_ros.analysis.sensitivity import CarModel, monte_carlo, screen  # noqa: E402


def best(f, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return min(ts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mc", type=int, default=10000, help="Monte Carlo samples (default 10000)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--threads-subset", type=int, default=1000, help="rows for the 1-thread vs all-threads ratio")
    a = ap.parse_args(argv)

    car = load_car()
    ev = Event.speed_kmh(40)
    cores = numba.get_num_threads()
    print(f"cores (numba threads): {cores}; load average before: {os.getloadavg()[0]:.2f}")
    # warm up: compile / load the numba cache
    simulate(car.params, ev)
    screen(car)

    single = best(lambda: simulate(car.params, ev), a.repeat * 2)
    scr = best(lambda: screen(car), a.repeat)
    ratio = scr / single
    print(f"single run (simulate, 0->40 km/h):        {single * 1e3:8.2f} ms")
    print(f"full screen (1 + 59 runs, one batch):      {scr * 1e3:8.2f} ms")
    print(f"RATIO screen / single run = {ratio:.1f}   (target <= 40: {'PASS' if ratio <= 40 else 'FAIL'})")

    # measured-voltage screen: the U rows are separate batch calls (one supply per call)
    r = simulate(car.params, ev, record_dt=1e-3)
    from racecar_sim_ros.measured import VoltageSeries

    t = np.arange(0, r.event_time + 1.0, 1e-3)
    ms = VoltageSeries.from_samples(t, car.params.U - car.params.R_batt * np.interp(t, r.t, r["I"]), lowpass=False,
                                    align="start", uncertainty_v=0.1)
    scr_m = best(lambda: screen(car, supply=ms.supply), a.repeat)
    print(f"measured-voltage screen (3 batch calls):   {scr_m * 1e3:8.2f} ms  ratio {scr_m / single:.1f}")

    # threads: the same batch of Monte Carlo rows with 1 numba thread and with all of them
    model = CarModel(car, n_band=50)
    rng = np.random.default_rng(0)
    X = model.x0 + rng.standard_normal((a.threads_subset, len(model.names))) * model.uncertainty
    X = np.where(model.valid(X), X, model.x0)
    numba.set_num_threads(1)
    t1 = best(lambda: model.evaluate(X), 2)
    numba.set_num_threads(cores)
    tn = best(lambda: model.evaluate(X), 2)
    print(f"{a.threads_subset} MC rows: 1 thread {t1:.2f} s, {cores} threads {tn:.2f} s -> "
          f"RATIO speed-up = {t1 / tn:.2f} (ideal {cores})")

    t0 = time.perf_counter()
    mc = monte_carlo(car, n_samples=a.mc, seed=0, n_band=50)
    tmc = time.perf_counter() - t0
    per = tmc / mc.n_runs
    print(f"Monte Carlo M = {a.mc} ({mc.n_runs} runs incl. its linear reference): {tmc:.1f} s, "
          f"{per * 1e3:.2f} ms per run")
    print(f"RATIO Monte Carlo / ({mc.n_runs} single runs) = {tmc / (mc.n_runs * single):.3f} "
          f"(1/{cores} = {1 / cores:.3f} would be perfect use of {cores} cores)")
    print(f"  std {mc.std:.4g} m/s vs linear {mc.linear_delta_y:.4g} m/s; flagged inputs: {mc.flagged_inputs}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
