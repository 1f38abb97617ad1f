"""Benchmark of the lap (model/laps.py): one lap of the shipped eco loop, and a batch of laps.

1. One lap of config/tracks/eco_loop.yaml with the eco driver (burn 20 -> 30 km/h, coast back),
   the Table 1 car: wall time and the calling thread's CPU time per lap (best of --laps, timed
   a third each at the start, after the batch and at the end: a slow phase of the machine lasts
   seconds; the
   issue's goal: at most 20 ms on one core), against a baseline in the same process: the
   straight-line kernel (kernel.integrate, no outputs) for the lap's simulated time at the same dt,
   which is the powertrain's own cost without track, driver and rows (the ratio lap/baseline).
2. A batch of --batch laps (gear ratios drawn in 3..5) on numba's threads (model/laps.py
   simulate_laps: LANES laps per thread in lockstep, model/laplanes.py), against single laps one
   after the other: the throughput ratio, the median of --repeat timings of the batch each between
   two timings of about as many seconds of single laps (the goal: at least 4x); beside it 0.4's
   batch of one lap per thread (lapkernel.run_laps).
3. The lockstep batch on one thread against one lap, both in the thread's CPU time: a figure that
   other load on the machine moves little (2. depends on the cores the threads get).

Machines here are shared: the load average is printed with the figures; compare the ratios.

    python bench/bench_lap.py [--repeat N (7)] [--laps N (30)] [--batch N (256)]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from racecar_sim_ros.model import kernel as K  # noqa: E402
from racecar_sim_ros.model import load_car, sim  # noqa: E402
from racecar_sim_ros.model import lapkernel as LK  # noqa: E402
from racecar_sim_ros.model.laps import Driver, lap_batch_arguments, simulate_lap, simulate_laps  # noqa: E402
from racecar_sim_ros.model.track import load_track  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_core import paired  # noqa: E402


def best_of(fn, repeat):
    """(best wall time, best thread CPU time) of fn over repeat calls (s)."""
    wall = cpu = np.inf
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.thread_time()
        fn()
        cpu = min(cpu, time.thread_time() - c0)
        wall = min(wall, time.perf_counter() - t0)
    return wall, cpu


def straight_baseline(car, duration_s, repeat):
    """The straight-line kernel for duration_s of simulated time (dt as the lap's): (wall, cpu) in s."""
    e, s, rec = np.zeros(0), np.zeros((0, 4)), np.zeros((1, K.NREC))
    args = (car.as_array(), K.EV_DURATION, duration_s, duration_s + 1.0, sim.DEFAULT_DT, e, e, e, s, 0.0, rec, 0,
            10**8, 10**6, K.M_EXP4)
    K.integrate(*args)
    return best_of(lambda: K.integrate(*args), repeat)


def one_lap_timings(car, track, driver, duration_s, laps, repeat):
    """(wall, CPU) of one lap (best of laps) and of the straight baseline (best of repeat), in s."""
    wall, cpu = best_of(lambda: simulate_lap(car, track, driver), laps)
    return (wall, cpu, *straight_baseline(car, duration_s, repeat))


def step_breakdown(lap) -> str:
    """Where the lap's steps go: at dt, shorter and longer (s of simulated time and steps) with the
    motor on (burns: the lap's energy tolerance) and off (the current's decay after a switch; the
    eco coasts' steps of up to lapdrive.COAST_STEPS dt)."""
    t, duty = lap.rows["t"], lap.rows["duty"][:-1]
    h = np.diff(t)
    short = h < sim.DEFAULT_DT * (1 - 1e-9)
    long = h > sim.DEFAULT_DT * (1 + 1e-9)
    parts = []
    for name, on in (("motor on", duty > 0.5), ("motor off", duty <= 0.5)):
        parts.append(f"{name} {h[on].sum():.1f} s in {on.sum()} steps ({(on & short).sum()} shorter than dt, "
                     f"{(on & long).sum()} longer)")
    return (f"steps: {len(h)} ({(~short & ~long).sum()} at dt = {sim.DEFAULT_DT * 1e3:g} ms; the shortest lap at dt "
            f"would take {int(np.ceil(lap.time / sim.DEFAULT_DT))}); " + ", ".join(parts))


def batch_throughput(car, track, driver, ratios, repeat):
    """The lockstep batch and the one-lap-per-thread batch against single laps (wall time).

    The lockstep batch is timed between two timings of single laps that take about as long as it
    (k laps, k from a first timing of each; at least 8): the machine's speed here moves ~1.8x
    within seconds, and a short timing beside a long one catches a fast moment more often than the
    long one does (8 single laps took ~0.13 s beside a ~0.8 s batch: the best timing of each then
    read 3.6-4.1x where the pairs' median read 5.6x). Each of --repeat triples gives a ratio, with
    the mean of its two single-lap timings (the single laps' speed at the batch's moment, between
    them); the goal is judged on their median, and the best timing of each is printed beside it."""
    simulate_laps(car, track, driver, ratios[:32])  # (compiled / loaded from the cache)
    LK.run_laps(*lap_batch_arguments(car, track, driver, ratios[:4]))
    args = lap_batch_arguments(car, track, driver, ratios)
    res = {}

    def lockstep():
        res.update(simulate_laps(car, track, driver, ratios))
    t_b = best_of(lockstep, 1)[0]
    t_1 = best_of(lambda: simulate_lap(car.replace(i12=float(ratios[0])), track, driver), 3)[0]
    k = int(min(len(ratios), max(8, round(t_b / t_1))))

    def singles():
        for r in ratios[:k]:
            simulate_lap(car.replace(i12=float(r)), track, driver)
    t_one, t_batch, triples = [], [], []
    for _ in range(repeat):
        before = best_of(singles, 1)[0]
        t_batch.append(best_of(lockstep, 1)[0])
        after = best_of(singles, 1)[0]
        t_one += [before, after]
        triples.append(len(ratios) / t_batch[-1] * 0.5 * (before + after) / k)
    ratio = float(np.median(triples))
    best = len(ratios) / min(t_batch) * min(t_one) / k
    thr, _, _, _ = paired(singles, lambda: LK.run_laps(*args), len(ratios) / k,
                          max(1, repeat // 2), best=1)
    print(f"{len(ratios)}-lap batch in lockstep: throughput {ratio:.2f}x single laps (median of {repeat} timings "
          f"each between two of {k} single laps, {min(triples):.2f}..{max(triples):.2f}; best timing of each "
          f"{best:.2f}x; all reached: {bool(np.all(res['reached']))}); goal >= 4x: "
          f"{'PASS' if ratio >= 4.0 else 'FAIL'}; one lap per thread (lapkernel.run_laps): {thr:.2f}x "
          f"({numba.get_num_threads()} threads)")


def per_core(car, track, driver, ratios, repeat):
    """The lockstep batch on one thread against one lap, both in the thread's CPU time (numba's
    single thread runs in the calling one), measured in pairs."""
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        n = min(len(ratios), 64)
        ratio, lo, hi, _ = paired(lambda: simulate_lap(car, track, driver),
                                  lambda: simulate_laps(car, track, driver, ratios[:n]), n, max(1, repeat // 2),
                                  time.thread_time, best=3)
        print(f"  {n} laps, one thread (CPU time): lockstep {ratio:.2f}x one lap ({lo:.2f}..{hi:.2f})")
    finally:
        numba.set_num_threads(threads)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--laps", type=int, default=30,
                    help="single laps timed for the one-lap figure (its best), a third each at the start, after the "
                         "batch and at the end")
    ap.add_argument("--batch", type=int, default=256)
    a = ap.parse_args()
    car = load_car().params
    track = load_track("eco_loop")
    driver = Driver.eco(20, 30)
    lap = simulate_lap(car, track, driver)  # compiled / loaded from the cache
    load = os.getloadavg()[0]
    per_phase = max(a.laps // 3, 1)
    timings = [one_lap_timings(car, track, driver, lap.time, per_phase, a.repeat)]
    print(step_breakdown(lap))
    ratios = np.random.default_rng(0).uniform(3.0, 5.0, a.batch)
    batch_throughput(car, track, driver, ratios, a.repeat)
    timings.append(one_lap_timings(car, track, driver, lap.time, per_phase, a.repeat))
    per_core(car, track, driver, ratios, a.repeat)
    timings.append(one_lap_timings(car, track, driver, lap.time, per_phase, a.repeat))
    wall, cpu, b_wall, b_cpu = np.min(np.array(timings), axis=0)
    print(f"load average {load:.2f} on {os.cpu_count()} cores at the start")
    print(f"one eco-loop lap: {wall * 1e3:.1f} ms wall, {cpu * 1e3:.1f} ms CPU (best of {3 * per_phase}, at the start, "
          f"after the batch and at the end; {lap.summary()}; {len(lap.rows['t'])} steps); goal <= 20 ms on one core: "
          f"{'PASS' if cpu <= 0.020 else 'FAIL'}")
    print(f"baseline, the straight-line kernel for {lap.time:.1f} s: {b_wall * 1e3:.1f} ms wall, {b_cpu * 1e3:.1f} ms "
          f"CPU; the lap costs {cpu / b_cpu:.2f}x its CPU")
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
