"""Benchmark of the compiled core, every figure a ratio against a baseline run in the same process.

1. One run (100 m and 0 -> 40 km/h): the default integrator (exponential RK4 on the motor
   current, longest step 20 ms) against the 0.2 integrator (classical RK4, 2 ms, steps inside its
   stability limit for the current: ``method="rk4"``) and against an independent solve_ivp
   implementation (bench/reference_ivp.py, rtol 1e-10): time per run, speed-up, steps, and the
   event times' distance to the solve_ivp reference (the accuracy goal: within 1e-4 s).
2. Batch throughput (100 m, i12 drawn in 3..5) for 64 and 1024 parameter sets: the lockstep
   batch (``simulate_batch``, model/lanes.py) and 0.3.0's one-run-per-thread batch
   (``kernel.integrate_batch``), against one run of the same kernel (``simulate_batch`` of one
   set) and against one ``simulate`` call (what a loop of single runs costs a user: it also
   records every output).
3. The same lockstep batches on one thread against one kernel run, in the thread's CPU time: a
   figure that other load on the machine moves little (2. depends on the cores the threads get).

Machines here are noisy: compare the ratios, not the absolute times (best of --repeat). The batch
ratios are measured in pairs (each batch timing beside a timing of one run just before it; the
median pair is printed with the range): this machine's speed moves ~1.8x within seconds, which a
best-of-N of each taken minutes apart turned into ratios off by as much.

    python bench/bench_core.py [--repeat N]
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
sys.path.insert(0, str(Path(__file__).resolve().parent))

from racecar_sim_ros.model import Event, load_car, simulate, simulate_batch  # noqa: E402
from racecar_sim_ros.model import kernel as K  # noqa: E402
from racecar_sim_ros.model.params import IDX  # noqa: E402
from racecar_sim_ros.model.sim import batch_arguments  # noqa: E402
from reference_ivp import ReferenceModel  # noqa: E402


def best_of(fn, repeat, clock=time.perf_counter):
    best = np.inf
    out = None
    for _ in range(repeat):
        t0 = clock()
        out = fn()
        best = min(best, clock() - t0)
    return best, out


def single_runs(car, ref, repeat):
    print(f"{'run':10s} {'integrator':26s} {'ms/run':>8s} {'speed-up':>9s} {'steps':>6s} {'event t [s]':>12s} "
          f"{'|t - ivp| [s]':>14s}")
    for name, ev, kind in (("100 m", Event.distance(100), "distance"), ("0-40 km/h", Event.speed_kmh(40), "speed")):
        t_ivp, (te, nfev, _) = best_of(lambda: ref.run(kind, ev.target, rtol=1e-10, atol=1e-12), 1)
        t_old, r_old = best_of(lambda: simulate(car, ev, dt=2e-3, method="rk4"), repeat)
        t_new, r_new = best_of(lambda: simulate(car, ev), repeat)
        t_kernel, b = best_of(lambda: simulate_batch(car, ev), repeat)
        rows = (("solve_ivp rtol 1e-10", t_ivp, nfev, te),
                ("rk4 2 ms (0.2, baseline)", t_old, r_old.n_steps, r_old.event_time),
                ("exp4 20 ms (default)", t_new, r_new.n_steps, r_new.event_time),
                ("exp4, no outputs (batch 1)", t_kernel, r_new.n_steps, float(b.event_time[0])))
        for label, t, steps, tev in rows:
            print(f"{name:10s} {label:26s} {t * 1e3:8.2f} {t_old / t:8.1f}x {steps:6d} {tev:12.6f} {abs(tev - te):14.2e}")
        ok = abs(r_new.event_time - te) <= 1e-4 and t_old / t_new >= 3.0
        print(f"{name:10s} default vs 0.2: {t_old / t_new:.1f}x faster, |dt_event| {abs(r_new.event_time - te):.1e} s "
              f"(goal >= 3x within 1e-4 s: {'PASS' if ok else 'FAIL'})\n")


def paired(one, batch, n, repeat, clock=time.perf_counter, best=5):
    """Throughput ratios of batch (n runs) against one run, measured in pairs: each batch timing
    beside a best-of-``best`` timing of one run taken just before it, so that a change in the machine's
    speed between the two (here it moves ~1.8x within seconds) enters both. Returns (median ratio,
    lowest, highest, batch runs/s of the median pair)."""
    ratios, rates = [], []
    for _ in range(repeat):
        t_one, _ = best_of(one, best, clock)
        t_b, _ = best_of(batch, 1, clock)
        ratios.append(n / t_b * t_one)
        rates.append(n / t_b)
    k = int(np.argsort(ratios)[len(ratios) // 2])
    return ratios[k], min(ratios), max(ratios), rates[k]


def batches(car, repeat):
    e100 = Event.distance(100)
    t_sim, _ = best_of(lambda: simulate(car, e100), repeat)
    t_one, _ = best_of(lambda: simulate_batch(car, e100), repeat)
    print(f"batch throughput (100 m), against one run of the same kernel ({1 / t_one:.0f} runs/s) and one "
          f"simulate call ({1 / t_sim:.0f} runs/s), measured in pairs (median of {repeat}, range); "
          f"load average {os.getloadavg()[0]:.2f}:")
    rng = np.random.default_rng(1)
    for n in (64, 1024):
        P = np.repeat(car.as_array()[None, :], n, axis=0)
        P[:, IDX["i12"]] = rng.uniform(3.0, 5.0, n)
        # 0.3.0's batch, one scalar run per thread (kernel.integrate_batch), beside the lockstep one
        thr, _, _, _ = paired(lambda: simulate_batch(car, e100), lambda: K.integrate_batch(*batch_arguments(P, e100)),
                              n, max(1, repeat // 2))
        simulate_batch(P, e100)  # (the first batch of a size starts numba's threads: not a pair)
        ratio, lo, hi, rate = paired(lambda: simulate_batch(car, e100), lambda: simulate_batch(P, e100), n, repeat)
        print(f"  {n:5d} sets: lockstep {rate:8.0f} runs/s = {ratio:5.2f} x one kernel run ({lo:.2f}..{hi:.2f}), "
              f"{rate * t_sim:5.2f} x one simulate call; one run per thread {thr:4.2f} x; "
              f"goal >= 4x one kernel run: {'PASS' if ratio >= 4.0 else 'FAIL'}")


def per_core(car, repeat):
    """The lockstep batch on one thread against one kernel run, both in the thread's CPU time
    (numba's single thread runs in the calling one), measured in pairs as :func:`batches`."""
    e100 = Event.distance(100)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        rng = np.random.default_rng(1)
        for n in (64, 1024):
            P = np.repeat(car.as_array()[None, :], n, axis=0)
            P[:, IDX["i12"]] = rng.uniform(3.0, 5.0, n)
            ratio, lo, hi, rate = paired(lambda: simulate_batch(car, e100), lambda: simulate_batch(P, e100), n,
                                         repeat, time.thread_time)
            print(f"  {n:5d} sets, one thread (CPU time): lockstep {rate:8.0f} runs/s = {ratio:5.2f} x one kernel "
                  f"run ({lo:.2f}..{hi:.2f})")
    finally:
        numba.set_num_threads(threads)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="repetitions per measurement (best is kept)")
    args = ap.parse_args(argv)
    car = load_car().params
    ref = ReferenceModel(car)
    for ev in (Event.distance(100), Event.speed_kmh(40)):  # load the compiled kernels (disk cache)
        simulate(car, ev)
        simulate(car, ev, dt=2e-3, method="rk4")
        simulate_batch([car] * 8, ev)
        simulate_batch(car, ev)
    single_runs(car, ref, args.repeat)
    batches(car, args.repeat)
    per_core(car, args.repeat)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
