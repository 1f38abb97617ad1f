"""Benchmark: exact gear-ratio search against annealing, in one process, on the default car.

For 0 -> 40 km/h and the 100 m drag race (bounds 3..5) it prints, side by side:
  * the single-run time (the baseline: ``simulate()`` of one run, and one objective evaluation);
  * the exact search: evaluations, wall time, and the wall time in single-run times;
  * annealing (scipy dual_annealing, seed, start 3.5 like the published simulannealbnd run):
    evaluations and wall time in total, and when its best point first came within 1e-3 of the
    exact optimum; also with simulannealbnd's stall rule (500 evaluations, 1e-6);
  * the sprocket search over the configured tooth ranges.
Goals (issue 5): exact needs >= 20x fewer simulations than annealing; a gear-ratio answer takes
under 50 single-run times. The machine is shared and noisy: compare ratios, not absolute times.

    python bench/bench_optimize.py [--repeat N] [--seed S]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from racecar_sim_ros.model import Event, load_car, simulate  # noqa: E402
from racecar_sim_ros.analysis import optimize as O  # noqa: E402


def timed(fn, repeat):
    ts, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), statistics.median(ts), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="repetitions of the fast measurements (best and median kept)")
    ap.add_argument("--seed", type=int, default=0, help="annealing seed")
    args = ap.parse_args(argv)
    car = load_car().params
    cfg = O.load_optimization_config()
    print(f"default car: R_batt = {car.R_batt:g} ohm, I_max = {car.I_max:g} A; bounds 3..5; tol 1e-4;"
          f" dt = {O.DEFAULT_DT:g} s")
    # compile / warm caches
    for task in ("time_to_speed", "time_over_distance"):
        O.optimize_gear_ratio(car, task, n_grid=5, tol=1e-2)
    ok_all = True
    for task, ev in (("time_to_speed", Event.speed_kmh(40)), ("time_over_distance", Event.distance(100))):
        tk = O.make_task(task)
        print(f"\n=== {tk.describe()} ===")
        q = car.replace(i12=3.9)
        single_b, single_m, _ = timed(lambda: simulate(q, ev), max(10, 2 * args.repeat))
        obj = O.Objective(car, tk)
        xs = iter(3.5 + 1e-7 * np.arange(1000))
        eval_b, eval_m, _ = timed(lambda: obj([next(xs)]), max(10, 2 * args.repeat))
        print(f"single run: simulate() best {single_b * 1e3:.2f} ms, median {single_m * 1e3:.2f} ms;"
              f" one objective evaluation best {eval_b * 1e3:.2f} ms, median {eval_m * 1e3:.2f} ms")
        ex_b, ex_m, ex = timed(lambda: O.optimize_gear_ratio(car, task), args.repeat)
        print(f"exact:      i12 = {ex.optimum:.5f}, {ex.objective:.5f} s, {ex.evaluations} evaluations"
              f" ({ex.details['rounds']} refinement rounds), wall best {ex_b:.3f} s / median {ex_m:.3f} s"
              f" = {ex_b / single_b:.1f} / {ex_m / single_m:.1f} single-run times")
        rows = []
        for label, opts in (("annealing (scipy maxiter 1000)", O.AnnealingOptions(seed=args.seed, x0=3.5)),
                            ("annealing + stall rule 500/1e-6",
                             O.AnnealingOptions(seed=args.seed, x0=3.5, stall_evaluations=500))):
            stamps = []
            t0 = time.perf_counter()
            an = O.optimize_gear_ratio(car, task, method="annealing", annealing=opts,
                                       progress=lambda pr: stamps.append((pr.evaluations, pr.best_x, pr.elapsed)))
            wall = time.perf_counter() - t0
            hit = next(((n, el) for n, bx, el in stamps if abs(bx - ex.optimum) <= 1e-3), None)
            rows.append((label, an, wall, hit))
        for label, an, wall, hit in rows:
            s = (f"{label}: i12 = {an.optimum:.5f} (|d| = {abs(an.optimum - ex.optimum):.1e}), {an.objective:.5f} s,"
                 f" {an.evaluations} evaluations, {wall:.2f} s = {wall / single_m:.0f} single-run times"
                 f" (stop: {an.details['stop_reason']})")
            print(s)
            if hit:
                print(f"    first within 1e-3 of the exact optimum after {hit[0]} evaluations, {hit[1]:.2f} s")
            else:
                print("    never within 1e-3 of the exact optimum")
        an, wall, hit = rows[0][1], rows[0][2], rows[0][3]
        r_evals = an.evaluations / ex.evaluations
        r_hit = (hit[0] / ex.evaluations) if hit else float("nan")
        r_wall = wall / ex_m
        print(f"ratios annealing / exact: evaluations {r_evals:.0f}x (to first reach 1e-3: {r_hit:.1f}x),"
              f" wall time {r_wall:.0f}x")
        g1 = r_evals >= 20
        g2 = ex_m / single_m < 50
        ok_all &= g1 and g2
        print(f"goal >= 20x fewer simulations than annealing: {'met' if g1 else 'NOT met'} ({r_evals:.0f}x);"
              f" goal answer < 50 single-run times: {'met' if g2 else 'NOT met'} ({ex_m / single_m:.1f}, median/median)")
    print("\n=== sprocket search (configured ranges, 100 m) ===")
    sb, sm, sp = timed(lambda: O.optimize_sprockets(car, "time_over_distance", z1_range=cfg.z1_range,
                                                     z2_range=cfg.z2_range), max(1, args.repeat // 2))
    print(f"z1 {cfg.z1_range}, z2 {cfg.z2_range}: {sp.pairs_evaluated} pairs, {sp.ratios_evaluated} unique ratios,"
          f" {sp.evaluations} evaluations, wall {sm:.2f} s; best {sp.z1}/{sp.z2} = {sp.optimum:.4f}"
          f" (loss {sp.loss * 1e3:.2f} ms against {sp.continuous_optimum:.4f})")
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
