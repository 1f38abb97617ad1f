"""Benchmark of the global screens end to end, each against its single-run equivalent in one process.

    python bench/bench_screens.py [--sobol-n 1024] [--mc 10000] [--repeat 3]

1. Sobol indices, 29 inputs, N = 1024 base samples with second-order indices (SALib's
   Saltelli/Sobol' scheme: N (2k + 2) = 61,440 runs), the default output of the screen
   (0 -> 40 km/h): wall time (goal <= 60 s on 2 cores).
2. Monte Carlo, 10,000 draws (JCGM 101, with the speed band): wall time (goal <= 10 s).
3. Each against its single-run equivalent: the same number of runs as one ``simulate_batch``
   call of one set each (the kernel alone, measured here), and as ``simulate`` calls.

Times are the best of --repeat (least disturbed by other load); the load average is printed.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numba

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from racecar_sim_ros.analysis.sensitivity import monte_carlo, sobol_indices  # noqa: E402
from racecar_sim_ros.analysis.sensitivity.sobol import sobol_runs  # noqa: E402
from racecar_sim_ros.model import Event, load_car, simulate, simulate_batch  # noqa: E402


def best(f, repeat: int) -> tuple[float, object]:
    out, ts = None, []
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t)
    return min(ts), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sobol-n", type=int, default=1024, help="Sobol base samples N (power of 2; default 1024)")
    ap.add_argument("--mc", type=int, default=10000, help="Monte Carlo draws (default 10000)")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    car = load_car()
    ev = Event.speed_kmh(40)
    k = 29
    print(f"cores (numba threads): {numba.get_num_threads()}; load average before: {os.getloadavg()[0]:.2f}")
    simulate(car.params, ev)  # load the compiled kernels
    simulate_batch([car.params] * 8, ev)
    sobol_indices(car, n_base=8, calc_second_order=True, max_runs=sobol_runs(8, k, calc_second_order=True))
    monte_carlo(car, n_samples=64)

    t_kernel, _ = best(lambda: simulate_batch(car.params, ev, sample_t=[1.0, 2.0, 3.0]), 10)
    t_sim, _ = best(lambda: simulate(car.params, ev), 10)
    print(f"single run (0 -> 40 km/h): kernel {t_kernel * 1e3:.3f} ms, simulate {t_sim * 1e3:.3f} ms\n")

    runs = sobol_runs(a.sobol_n, k, calc_second_order=True)
    t_sobol, res = best(lambda: sobol_indices(car, n_base=a.sobol_n, calc_second_order=True, max_runs=runs),
                        max(1, a.repeat - 1))
    print(f"Sobol, {k} inputs, N = {a.sobol_n} (second order): {runs} runs in {t_sobol:.1f} s "
          f"({runs / t_sobol:.0f} runs/s; goal <= 60 s: {'PASS' if t_sobol <= 60 else 'FAIL'})")
    print(f"  single-run equivalent: {runs * t_kernel:.1f} s of kernel runs -> {runs * t_kernel / t_sobol:.2f}x, "
          f"{runs * t_sim:.1f} s of simulate calls -> {runs * t_sim / t_sobol:.2f}x")

    t_mc, mc = best(lambda: monte_carlo(car, n_samples=a.mc), a.repeat)
    print(f"Monte Carlo, {a.mc} draws (with the band): {t_mc:.2f} s ({a.mc / t_mc:.0f} runs/s; "
          f"goal <= 10 s: {'PASS' if t_mc <= 10 else 'FAIL'})")
    print(f"  single-run equivalent: {a.mc * t_kernel:.1f} s of kernel runs -> {a.mc * t_kernel / t_mc:.2f}x, "
          f"{a.mc * t_sim:.1f} s of simulate calls -> {a.mc * t_sim / t_mc:.2f}x")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
