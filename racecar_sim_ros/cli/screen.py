"""``racecar_sim screen`` and ``racecar_sim compare-published``: the filtering process from the shell.

The analysis (numba kernels, scipy) is imported when a command runs, not when ``racecar_sim`` builds
its argument parser: every other subcommand starts ~0.7 s sooner."""
from __future__ import annotations

import math
from pathlib import Path

from racecar_sim_ros.analysis.sensitivity.settings import OUTPUT_UNITS
from racecar_sim_ros.cli.common import Command, Progress, add_voltage_args, voltage_series_from_args, \
    add_car_args, add_event_args, add_progress_arg, \
    add_step_arg, event_from_args, load_car_args

DEFAULT_KMH = 40.0  # the event without an event flag: 0 -> 40 km/h (the paper's)
#: compare-published's default output (analysis.sensitivity.compare.DEFAULT_OUTPUT, not imported here: see above)
COMPARE_OUTPUT = "event_time"
#: the outputs compare-published always shows side by side
SIDE_BY_SIDE = ("event_time", "speed_at_t_star")


def add_arguments(p) -> None:
    """Options of the screen command (argparse parser or subparser)."""
    g = p.add_argument_group("car and task")
    add_car_args(g)
    add_event_args(g, required=False, default_kmh=DEFAULT_KMH)
    g.add_argument("--output", default="speed_at_t_star", choices=sorted(OUTPUT_UNITS),
                   help="output y (screen default: speed_at_t_star, the speed at the nominal event time t*, as the "
                   f"paper's text names it; compare-published default: {COMPARE_OUTPUT}, whose magnitudes the "
                   "published Table A1 has, docs/table_a1.md)")
    g.add_argument("--output-distance-m", type=float, help="distance for --output speed_at_distance, m")
    g.add_argument("--inputs", help="comma-separated inputs to screen (default: all 29)")
    add_step_arg(g)
    s = p.add_argument_group("screen")
    s.add_argument("--delta", type=float, default=0.05, help="relative perturbation (default 0.05 = 5 %%)")
    s.add_argument("--budget", type=float, default=0.10, help="total output uncertainty budget, fraction (default 0.10)")
    s.add_argument("--budget-n", type=int, help="number of inputs sharing the budget (default: number screened)")
    s.add_argument("--paper-rounding", action="store_true", help="round b to one digit like the paper (1.857 %% -> 2 %%)")
    s.add_argument("--threshold-pct", type=float, default=0.25, help="keep inputs with A1 >= this, %% (default 0.25)")
    s.add_argument("--top-k", type=int, help="keep the top K inputs instead of a threshold")
    s.add_argument("--derivative", choices=("forward", "central"), default="forward")
    s.add_argument("--nonlinear-tol", type=float, default=0.05, help="forward vs central tolerance (default 0.05)")
    add_voltage_args(p)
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
    add_progress_arg(x)
    x.add_argument("--compare-published", action="store_true", help="print the side-by-side with Table A1/A2")
    x.add_argument("--published", help="published table CSV (default: the shipped config/reference/tableA1_A2.csv)")


def _executor(args):
    """The executor of --scheduler / --processes (a context manager: closed at the end)."""
    from racecar_sim_ros.analysis.executor import get_executor

    if args.scheduler:
        return get_executor(args.scheduler)
    return get_executor(f"processes:{args.processes}" if args.processes else None)


def other_output(output: str) -> str:
    """The output shown beside ``output`` in the comparison: the other of :data:`SIDE_BY_SIDE`
    (the default comparison's output beside any third one)."""
    return next(o for o in SIDE_BY_SIDE if o != output) if output in SIDE_BY_SIDE else COMPARE_OUTPUT


def _screen(model, args, other_model=None):
    """The screen itself (Tables A1/A2, kept set) and, with --compare-published, the side-by-side
    (``other_model``: the same screen with the other output, its A1 shown beside)."""
    from racecar_sim_ros.analysis.sensitivity import Budget, compare_published, default_published_path, screen

    budget = Budget(args.budget, args.budget_n, args.paper_rounding)
    res = screen(model, delta=args.delta, budget=budget, threshold_pct=args.threshold_pct, top_k=args.top_k,
                 derivative=args.derivative, nonlinear_tol=args.nonlinear_tol)
    print(res.summary())
    print()
    print(res.table())
    cmp_ = None
    if args.compare_published:
        pub = args.published or default_published_path()
        other = None
        if other_model is not None:
            other = screen(other_model, delta=args.delta, budget=budget, threshold_pct=args.threshold_pct,
                           top_k=args.top_k, derivative=args.derivative, nonlinear_tol=args.nonlinear_tol)
        cmp_ = compare_published(res, pub, other=other)
        print()
        print(f"comparison with the published Table A1/A2 ({pub if pub else 'config/reference/tableA1_A2.csv'}):")
        print(cmp_.text())
    return res, cmp_


def _check_work(args, k: int, band_points: int) -> None:
    """Refuse, before the screen runs, a --monte-carlo / --morris / --sobol-* over the work limits
    (config/sensitivity.yaml), by the option's name."""
    from racecar_sim_ros.analysis.sensitivity import screen_limits, sobol_runs

    lim = screen_limits()
    lim.check("monte_carlo_samples", "--monte-carlo", args.monte_carlo, "Monte Carlo draws")
    lim.check("output_values", f"--monte-carlo {args.monte_carlo}: values held", args.monte_carlo * (1 + band_points),
              f"draws x (1 + {band_points} band points)")
    lim.check("morris_trajectories", "--morris", args.morris, f"trajectories of {k + 1} runs")
    lim.check("sobol_runs", "--sobol-max-runs", args.sobol_max_runs)
    if args.sobol_n:
        lim.check("sobol_runs", f"--sobol-n {args.sobol_n}: runs N (k + 2)", sobol_runs(args.sobol_n, k))


def _monte_carlo(model, res, args):
    """--monte-carlo N: the nonlinear check against the linear screen ``res`` (None when off)."""
    from racecar_sim_ros.analysis.sensitivity import monte_carlo

    if not args.monte_carlo:
        return None
    with Progress("Monte Carlo", total=args.monte_carlo, unit="run", enabled=not args.no_progress) as bar:
        mc = monte_carlo(model, n_samples=args.monte_carlo, seed=args.seed, distribution=args.distribution,
                         reference=res, tolerance=args.mc_tolerance, progress=bar.runs)
    print()
    print(mc.summary())
    return mc


def _morris(model, args):
    """--morris R: Morris elementary effects (None when off)."""
    from racecar_sim_ros.analysis.sensitivity import morris_screen

    if not args.morris:
        return None
    total = args.morris * (len(model.names) + 1) + 1
    with Progress("Morris", total=total, unit="run", enabled=not args.no_progress) as bar:
        mo = morris_screen(model, trajectories=args.morris, seed=args.seed, delta=args.delta, progress=bar.runs)
    print()
    print("Morris elementary effects (mu* % = output change over the input's range, % of y0):")
    print(mo.table())
    if mo.interacting:
        print("sigma > mu*/2 (nonlinear or interacting): " + ", ".join(mo.interacting))
    return mo


def _sobol(model, args):
    """--sobol-max-runs N: Sobol indices within that run budget (None when off)."""
    from racecar_sim_ros.analysis.sensitivity import sobol_indices

    if not args.sobol_max_runs:
        return None
    k = len(model.names)
    n_base = args.sobol_n or 2 ** int(math.floor(math.log2(max(1, args.sobol_max_runs // (k + 2)))))
    with Progress("Sobol", total=n_base * (k + 2), unit="run", enabled=not args.no_progress) as bar:
        so = sobol_indices(model, n_base=args.sobol_n, max_runs=args.sobol_max_runs, seed=args.seed,
                           delta=args.delta, progress=bar.runs)
    print()
    print("Sobol indices:")
    print(so.table())
    return so


def _write(out: Path, args, names, res, measured, cmp_, mc, mo, so) -> None:
    """--out: every result as CSV / JSON (and PNG unless --no-plots)."""
    from racecar_sim_ros.model.encoding import write_json
    from racecar_sim_ros.model.outputs import write_text

    out.mkdir(parents=True, exist_ok=True)
    res.to_csv(out / "screen.csv")
    res.to_json(out / "screen.json")
    if res.band is not None:
        res.band.to_csv(out / "band.csv")
    if measured is not None:
        write_json(out / "measured_voltage.json", measured.as_dict(), indent=1)
    if cmp_ is not None:
        cmp_.to_csv(out / "compare_published.csv")
        cmp_.to_json(out / "compare_published.json")
        write_text(out / "compare_published.txt", cmp_.text() + "\n")
    if mc is not None:
        mc.to_csv(out / "monte_carlo_inputs.csv")
        mc.to_json(out / "monte_carlo.json")
        mc.samples_to_csv(out / "monte_carlo_samples.csv", names)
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


def run(args) -> int:
    """Run the command described by parsed ``args`` (see :func:`add_arguments`). Returns the exit code."""
    from racecar_sim_ros.analysis.sensitivity import CarModel, OutputSpec

    car = load_car_args(args)
    event = event_from_args(args, default_kmh=DEFAULT_KMH)
    output = OutputSpec(args.output, args.output_distance_m)
    inputs = [s.strip() for s in args.inputs.split(",") if s.strip()] if args.inputs else None
    with _executor(args) as executor:
        measured = voltage_series_from_args(args)
        supply = measured.supply if measured is not None else None
        model = CarModel(car, event, output, supply=supply, inputs=inputs, dt=args.dt_s, executor=executor)
        other = CarModel(car, event, other_output(args.output), supply=supply, inputs=inputs, dt=args.dt_s,
                         executor=executor) if args.compare_published else None
        _check_work(args, len(model.names), len(model.band_t))
        res, cmp_ = _screen(model, args, other)
        mc, mo, so = _monte_carlo(model, res, args), _morris(model, args), _sobol(model, args)
        if args.out:
            _write(Path(args.out), args, model.names, res, measured, cmp_, mc, mo, so)
        model.close()
        if other is not None:
            other.close()
    return 0


COMMANDS = [
    Command("screen", "the filtering process: Table A1/A2, kept set, speed band, Monte Carlo, "
            "Morris/Sobol (CSV/JSON/PNG with --out)", add_arguments, run),
    Command("compare-published", "screen and print the side-by-side with the published Table A1/A2 (output "
            f"{COMPARE_OUTPUT} by default; both outputs' A1 shown)", add_arguments, run,
            defaults={"compare_published": True, "output": COMPARE_OUTPUT}),
]
