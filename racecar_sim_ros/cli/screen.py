"""``racecar_sim screen`` and ``racecar_sim compare-published``: the filtering process from the shell."""
from __future__ import annotations

import json
import math
from pathlib import Path

from racecar_sim_ros.analysis.executor import get_executor
from racecar_sim_ros.analysis.sensitivity import (OUTPUT_UNITS, Budget, CarModel, OutputSpec, SensitivityError,
                                                   _jsonable, compare_published, default_published_path,
                                                   monte_carlo, morris_screen, screen, sobol_indices)
from racecar_sim_ros.model import DEFAULT_DT, Event


def add_arguments(p) -> None:
    """Options of the screen command (argparse parser or subparser)."""
    g = p.add_argument_group("car and task")
    g.add_argument("--car", help="car YAML (default: the shipped Table 1 car)")
    ev = g.add_mutually_exclusive_group()
    ev.add_argument("--speed-kmh", type=float, help="event: reach this speed from standstill, km/h (default 40)")
    ev.add_argument("--distance-m", type=float, help="event: cover this distance, m")
    ev.add_argument("--duration-s", type=float, help="event: run for this time, s")
    g.add_argument("--output", default="speed_at_t_star", choices=sorted(OUTPUT_UNITS),
                   help="output y (default: speed at the nominal event time t*, the paper's)")
    g.add_argument("--output-distance-m", type=float, help="distance for --output speed_at_distance, m")
    g.add_argument("--inputs", help="comma-separated inputs to screen (default: all 29)")
    g.add_argument("--dt", type=float, default=DEFAULT_DT, help=f"integration step, s (default {DEFAULT_DT:g})")
    s = p.add_argument_group("screen")
    s.add_argument("--delta", type=float, default=0.05, help="relative perturbation (default 0.05 = 5 %%)")
    s.add_argument("--budget", type=float, default=0.10, help="total output uncertainty budget, fraction (default 0.10)")
    s.add_argument("--budget-n", type=int, help="number of inputs sharing the budget (default: number screened)")
    s.add_argument("--paper-rounding", action="store_true", help="round b to one digit like the paper (1.857 %% -> 2 %%)")
    s.add_argument("--threshold-pct", type=float, default=0.25, help="keep inputs with A1 >= this, %% (default 0.25)")
    s.add_argument("--top-k", type=int, help="keep the top K inputs instead of a threshold")
    s.add_argument("--derivative", choices=("forward", "central"), default="forward")
    s.add_argument("--nonlinear-tol", type=float, default=0.05, help="forward vs central tolerance (default 0.05)")
    v = p.add_argument_group("measured voltage")
    v.add_argument("--voltage-csv", help="measured terminal voltage, CSV 't [s], u [V]' (replaces the U estimate)")
    v.add_argument("--voltage-repair", action="store_true", help="drop bad samples and bridge gaps (counted) instead of failing")
    v.add_argument("--voltage-min-v", type=float, default=0.0)
    v.add_argument("--voltage-max-v", type=float, default=1000.0)
    v.add_argument("--voltage-gain-rel", type=float, default=0.002, help="calibration gain uncertainty (default 0.002)")
    v.add_argument("--voltage-offset-v", type=float, default=0.01, help="calibration offset uncertainty, V (default 0.01)")
    v.add_argument("--voltage-uncertainty-v", type=float, help="use this standard uncertainty of U instead of the estimate")
    m = p.add_argument_group("nonlinear check and global screens")
    m.add_argument("--monte-carlo", type=int, default=0, metavar="N", help="Monte Carlo samples (0 = off)")
    m.add_argument("--distribution", choices=("normal", "uniform"), default="normal")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--mc-tolerance", type=float, default=0.1, help="relative tolerance of the MC vs linear flags")
    m.add_argument("--morris", type=int, default=0, metavar="R", help="Morris trajectories (0 = off)")
    m.add_argument("--sobol-max-runs", type=int, default=0, metavar="N", help="run budget for Sobol indices (0 = off)")
    m.add_argument("--sobol-n", type=int, help="Sobol base sample count (power of 2; default: fit the budget)")
    x = p.add_argument_group("execution and output")
    x.add_argument("--scheduler", help="Dask scheduler address (tcp://host:port); default: this machine")
    x.add_argument("--processes", type=int, default=0, help="local worker processes (0 = this process, numba threads)")
    x.add_argument("--out", help="folder for CSV/JSON/PNG results (default: print only)")
    x.add_argument("--no-plots", action="store_true")
    x.add_argument("--no-progress", action="store_true")
    x.add_argument("--compare-published", action="store_true", help="print the side-by-side with Table A1/A2")
    x.add_argument("--published", help="published table CSV (default: shared/reference/tableA1_A2.csv or the embedded copy)")


def _progress_bar(total: int, desc: str, disable: bool):
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit="run", disable=disable, dynamic_ncols=True)
    return bar, (lambda n: bar.update(n))


def run(args) -> int:
    """Run the command described by parsed ``args`` (see :func:`add_arguments`). Returns the exit code."""
    from racecar_sim_ros.model.params import ParameterError, load_car
    from racecar_sim_ros.measured.series import VoltageSeriesError, load_voltage_csv, to_measured_voltage

    try:
        car = load_car(args.car)
        if args.distance_m is not None:
            event = Event.distance(args.distance_m)
        elif args.duration_s is not None:
            event = Event.duration(args.duration_s)
        else:
            event = Event.speed_kmh(args.speed_kmh if args.speed_kmh is not None else 40.0)
        output = OutputSpec(args.output, args.output_distance_m)
        inputs = [s.strip() for s in args.inputs.split(",") if s.strip()] if args.inputs else None
        supply = None
        measured = None
        if args.voltage_csv:
            t, u = load_voltage_csv(args.voltage_csv)
            measured = to_measured_voltage(t, u, repair=args.voltage_repair, u_min_v=args.voltage_min_v,
                                           u_max_v=args.voltage_max_v, gain_rel=args.voltage_gain_rel,
                                           offset_v=args.voltage_offset_v, uncertainty_v=args.voltage_uncertainty_v)
            supply = measured.supply
            print(f"measured voltage {args.voltage_csv}: {measured.report.summary()}; "
                  f"U = {measured.uncertainty.mean_v:.4g} V +- {supply.uncertainty:.3g} V "
                  f"(calibration {measured.uncertainty.calibration_v:.3g} V, noise sigma "
                  f"{measured.uncertainty.noise_sigma_v:.3g} V per sample)")
        if args.scheduler:
            executor = get_executor(args.scheduler)
        else:
            executor = get_executor(f"processes:{args.processes}" if args.processes else None)
        model = CarModel(car, event, output, supply=supply, inputs=inputs, dt=args.dt, executor=executor)
        budget = Budget(args.budget, args.budget_n, args.paper_rounding)
        res = screen(model, delta=args.delta, budget=budget, threshold_pct=args.threshold_pct, top_k=args.top_k,
                     derivative=args.derivative, nonlinear_tol=args.nonlinear_tol)
        print(res.summary())
        print()
        print(res.table())
        cmp_ = None
        if args.compare_published:
            pub = args.published or default_published_path()
            cmp_ = compare_published(res, pub)
            print()
            print(f"comparison with the published Table A1/A2 ({pub if pub else 'embedded copy'}):")
            print(cmp_.text())
        mc = mo = so = None
        if args.monte_carlo:
            bar, cb = _progress_bar(args.monte_carlo, "Monte Carlo", args.no_progress)
            try:
                mc = monte_carlo(model, n_samples=args.monte_carlo, seed=args.seed, distribution=args.distribution,
                                 reference=res, tolerance=args.mc_tolerance, progress=cb)
            finally:
                bar.close()
            print()
            print(mc.summary())
        if args.morris:
            k = len(model.names)
            bar, cb = _progress_bar(args.morris * (k + 1) + 1, "Morris", args.no_progress)
            try:
                mo = morris_screen(model, trajectories=args.morris, seed=args.seed, delta=args.delta, progress=cb)
            finally:
                bar.close()
            print()
            print("Morris elementary effects (mu* % = output change over the input's range, % of y0):")
            print(mo.table())
            if mo.interacting:
                print("sigma > mu*/2 (nonlinear or interacting): " + ", ".join(mo.interacting))
        if args.sobol_max_runs:
            k = len(model.names)
            n_base = args.sobol_n or 2 ** int(math.floor(math.log2(max(1, args.sobol_max_runs // (k + 2)))))
            bar, cb = _progress_bar(n_base * (k + 2), "Sobol", args.no_progress)
            try:
                so = sobol_indices(model, n_base=args.sobol_n, max_runs=args.sobol_max_runs, seed=args.seed,
                                   delta=args.delta, progress=cb)
            finally:
                bar.close()
            print()
            print("Sobol indices:")
            print(so.table())
        if args.out:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            res.to_csv(out / "screen.csv")
            res.to_json(out / "screen.json")
            if res.band is not None:
                res.band.to_csv(out / "band.csv")
            if measured is not None:
                (out / "measured_voltage.json").write_text(json.dumps(_jsonable(measured.as_dict()), indent=1))
            if cmp_ is not None:
                cmp_.to_csv(out / "compare_published.csv")
                cmp_.to_json(out / "compare_published.json")
                (out / "compare_published.txt").write_text(cmp_.text() + "\n")
            if mc is not None:
                mc.to_csv(out / "monte_carlo_inputs.csv")
                mc.to_json(out / "monte_carlo.json")
                mc.samples_to_csv(out / "monte_carlo_samples.csv", model.names)
            if mo is not None:
                mo.to_csv(out / "morris.csv")
                mo.to_json(out / "morris.json")
            if so is not None:
                so.to_csv(out / "sobol.csv")
                so.to_json(out / "sobol.json")
            if not args.no_plots:
                from racecar_sim_ros.plots.sensitivity import save_all

                save_all(out, res, cmp_, mc, mo, so)
            print(f"\nresults written to {out}/")
        model.close()
        return 0
    except (SensitivityError, ParameterError, VoltageSeriesError, ValueError) as e:
        print(f"error: {e}", file=__import__("sys").stderr)
        return 2


def register(sub) -> None:
    """Add ``screen`` and ``compare-published`` to the ``racecar_sim`` subcommands (argparse subparsers)."""
    p = sub.add_parser("screen", help="the filtering process: Table A1/A2, kept set, speed band, Monte Carlo, "
                                      "Morris/Sobol (CSV/JSON/PNG with --out)")
    add_arguments(p)
    p.set_defaults(func=run)
    p = sub.add_parser("compare-published", help="screen and print the side-by-side with the published Table A1/A2")
    add_arguments(p)
    p.set_defaults(func=run, compare_published=True)
