"""``racecar_sim optimize``: gear-ratio / sprocket / multi-parameter optimisation from the shell.

Examples::

    racecar_sim optimize --task time_to_speed --target 40km/h --bounds 3 5
    racecar_sim optimize --task time_over_distance --target 100m --method annealing --seed 1
    racecar_sim optimize --method sprocket --z1 10 16 --z2 36 72 --pitch 12.7 --centre 400 440
    racecar_sim optimize --params kept_40kmh --method differential_evolution --out results/
    racecar_sim optimize --compare-published
    python -m racecar_sim_ros.analysis.optimize --compare-published     (the same, without the CLI)

Progress is a tqdm bar on stderr fed by the optimiser's progress callback. Exit code 0 on
success, 1 when the search has no answer (success=false, reason printed), 2 for bad input.
"""
from __future__ import annotations

import argparse
import re
import sys

_UNITS = {  # unit -> (kind, factor to SI)
    "km/h": ("speed", 1 / 3.6), "kmh": ("speed", 1 / 3.6), "kph": ("speed", 1 / 3.6), "m/s": ("speed", 1.0),
    "m": ("distance", 1.0), "km": ("distance", 1000.0),
    "s": ("time", 1.0), "ms": ("time", 1e-3),
}
_TASK_KIND = {"time_to_speed": "speed", "time_over_distance": "distance", "speed_at_distance": "distance",
              "speed_at_time": "time"}


def parse_target(text: str | None, task: str) -> float | None:
    """'40km/h', '100m', '5s' or a bare number (SI unit of the task's target) -> SI value."""
    if text is None:
        return None
    m = re.fullmatch(r"\s*([-+0-9.eE]+)\s*([a-zA-Z/]*)\s*", str(text))
    if not m:
        raise ValueError(f"--target {text!r}: give a number with an optional unit (km/h, m/s, m, km, s, ms)")
    try:
        v = float(m.group(1))
    except ValueError:
        raise ValueError(f"--target {text!r}: {m.group(1)!r} is not a number") from None
    unit = m.group(2)
    if not unit:
        return v
    if unit not in _UNITS:
        raise ValueError(f"--target {text!r}: unit {unit!r} unknown; allowed: {', '.join(_UNITS)}")
    kind, k = _UNITS[unit]
    want = _TASK_KIND.get(task)
    if want and kind != want:
        raise ValueError(f"--target {text!r}: task {task} needs a {want}, not a {kind}")
    return v * k


def add_arguments(p: argparse.ArgumentParser) -> None:
    from racecar_sim_ros.analysis.optimize import TASKS

    p.add_argument("--car", metavar="YAML", help="car YAML (default: the shipped calibrated Table 1 car)")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   help="override a car parameter in SI units, e.g. --set m0=250 (repeatable)")
    p.add_argument("--config", help="optimiser YAML (default: config/optimization.yaml)")
    p.add_argument("--task", default="time_to_speed", choices=list(TASKS), help="objective (default time_to_speed)")
    p.add_argument("--target", help="target with unit, e.g. 40km/h, 100m, 5s (default 40 km/h / 100 m / 5 s)")
    p.add_argument("--bounds", nargs=2, type=float, metavar=("LOWER", "UPPER"),
                   help="gear-ratio bounds (default from the config: 3 5)")
    p.add_argument("--method", default="exact",
                   choices=["exact", "annealing", "sprocket", "differential_evolution"],
                   help="exact (default), annealing, sprocket; with --params also differential_evolution")
    p.add_argument("--tol", type=float, help="tolerance in i12 of the exact search (default 1e-4)")
    p.add_argument("--grid", type=int, help="grid points of the exact search (default 21)")
    p.add_argument("--seed", type=int, default=0, help="random seed (annealing, differential evolution)")
    p.add_argument("--x0", type=float, help="annealing start (default 3.5)")
    p.add_argument("--maxiter", type=int, help="annealing / differential evolution iterations")
    p.add_argument("--stall", type=int, help="annealing: stop after this many evaluations without improvement")
    p.add_argument("--z1", nargs=2, type=int, metavar=("MIN", "MAX"), help="pinion tooth range (sprocket)")
    p.add_argument("--z2", nargs=2, type=int, metavar=("MIN", "MAX"), help="wheel sprocket tooth range (sprocket)")
    p.add_argument("--pitch", type=float, help="chain pitch in mm (enables the chain constraint)")
    p.add_argument("--centre", nargs="+", type=float, metavar="MM",
                   help="centre distance in mm, or MIN MAX of the adjustment range (with --pitch)")
    p.add_argument("--links", type=int, help="fixed chain length in links (with --pitch)")
    p.add_argument("--odd-links", action="store_true", help="allow odd link counts (offset link)")
    p.add_argument("--params", nargs="+", metavar="NAME",
                   help="multi-parameter search: parameter names or a set of the config (e.g. kept_40kmh)")
    p.add_argument("--voltage-csv", help="measured terminal voltage: CSV with columns t [s], U [V] (header allowed)")
    p.add_argument("--dt", "--dt-s", dest="dt", type=float, help="integrator step in s (default 5e-4)")
    p.add_argument("--out", help="folder for PNG + CSV + JSON of the result")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--compare-published", action="store_true",
                   help="optimum of the default (or --car) car against the published 4.03 / 4.64 s and 3.871")


class _Bar:
    """tqdm display fed by the optimiser's progress callback."""

    def __init__(self, enabled: bool, desc: str) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=1000, desc=desc, unit="", file=sys.stderr, leave=True,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {postfix}")

    last = 0

    def __call__(self, pr) -> bool:
        if self.bar is None:
            return False
        if pr.evaluations < self.last:  # a new search (e.g. --compare-published runs several)
            self.bar.reset(total=1000)
        self.last = pr.evaluations
        n = int(round(pr.fraction * 1000))
        if n > self.bar.n:
            self.bar.update(n - self.bar.n)

        def fx(x):
            return f"{x:.4f}" if isinstance(x, float) else "(" + ", ".join(f"{v:.4g}" for v in x) + ")"
        self.bar.set_postfix_str(f"{pr.phase} n={pr.evaluations} x={fx(pr.current_x)} f={pr.current_f:.4f}"
                                 f" best x={fx(pr.best_x)} f={pr.best_f:.4f}", refresh=False)
        return False

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run(args: argparse.Namespace) -> int:
    import dataclasses

    import numpy as np

    from racecar_sim_ros.analysis import optimize as O
    from racecar_sim_ros.model.params import ParameterError, load_car
    from racecar_sim_ros.model.sim import DEFAULT_DT, MeasuredVoltage, SimulationError

    try:
        car = load_car(args.car)
        changes = {}
        for item in args.set:
            name, sep, value = item.partition("=")
            try:
                changes[name.strip()] = float(value) if sep else None
            except ValueError:
                raise ValueError(f"--set {item!r}: value {value!r} is not a number") from None
            if not sep:
                raise ValueError(f"--set {item!r}: expected NAME=VALUE")
        if changes:
            car = car.with_params(**changes)
        cfg = O.load_optimization_config(args.config)
        dt = DEFAULT_DT if args.dt is None else args.dt
        supply = None
        if args.voltage_csv:
            try:
                data = np.genfromtxt(args.voltage_csv, delimiter=",", skip_header=0, dtype=float)
            except OSError as e:
                raise ValueError(f"--voltage-csv {args.voltage_csv}: {e}") from None
            data = data[~np.all(np.isnan(data), axis=1)] if data.ndim == 2 else data
            if data.ndim != 2 or data.shape[1] < 2:
                raise ValueError(f"--voltage-csv {args.voltage_csv}: need two columns t [s], U [V]")
            supply = MeasuredVoltage(data[:, 0], data[:, 1])
        if args.compare_published:
            bar = _Bar(not args.no_progress, "compare")
            try:
                res = O.compare_published(car.params, seed=args.seed, dt=dt, progress=bar)
            finally:
                bar.close()
            print(O.format_comparison(res))
            if args.out:
                from racecar_sim_ros.plots.optimize import save_outputs
                for key in ("r40", "r100", "r40_annealing"):
                    if key in res:
                        for pth in save_outputs(res[key], car.params, args.out, prefix=f"published_{key}",
                                                dt=dt):
                            print(f"wrote {pth}")
            return 0
        target = parse_target(args.target, args.task)
        bounds = tuple(args.bounds) if args.bounds else cfg.bounds_i12
        tol = cfg.tolerance if args.tol is None else args.tol
        n_grid = cfg.grid_points if args.grid is None else args.grid
        ann = cfg.annealing
        changes = {"seed": args.seed}
        if args.x0 is not None:
            changes["x0"] = args.x0
        if args.maxiter is not None:
            changes["maxiter"] = args.maxiter
        if args.stall is not None:
            changes["stall_evaluations"] = args.stall
        ann = dataclasses.replace(ann, **changes)
        chain = cfg.chain
        if args.pitch is not None:
            if not args.centre or len(args.centre) > 2:
                raise ValueError("--pitch needs --centre MM (or --centre MIN MAX)")
            cmin, cmax = (args.centre[0], args.centre[-1])
            chain = O.ChainConstraint(pitch=args.pitch * 1e-3, centre_min=cmin * 1e-3, centre_max=cmax * 1e-3,
                                      links=args.links, even_links=not args.odd_links)
        elif args.centre or args.links:
            raise ValueError("--centre / --links need --pitch MM")
        method = args.method
        if args.params:
            names = args.params[0] if len(args.params) == 1 and args.params[0] in cfg.parameter_sets else args.params
            if method == "exact" and not (isinstance(names, list) and len(names) == 1):
                method = "differential_evolution"  # exact searches one parameter
        bar = _Bar(not args.no_progress, method)
        try:
            if args.params:
                if method == "sprocket":
                    raise ValueError("--params: the sprocket method searches the tooth pair only")
                if method == "annealing" and args.x0 is None:
                    ann = dataclasses.replace(ann, x0=None)
                kw = {} if args.maxiter is None else {"maxiter": args.maxiter}
                result = O.optimize_parameters(car.params, names, args.task, target, method=method, config=cfg,
                                               seed=args.seed, annealing=ann, tol=tol, supply=supply, dt=dt,
                                               progress=bar, **kw)
            elif args.method == "sprocket":
                result = O.optimize_sprockets(car.params, args.task, target,
                                              z1_range=tuple(args.z1) if args.z1 else cfg.z1_range,
                                              z2_range=tuple(args.z2) if args.z2 else cfg.z2_range,
                                              bounds=tuple(args.bounds) if args.bounds else None, chain=chain,
                                              tol=tol, supply=supply, dt=dt, progress=bar, n_grid=n_grid,
                                              candidates=cfg.candidates)
            elif args.method == "differential_evolution":
                raise ValueError("--method differential_evolution needs --params (a multi-parameter search)")
            else:
                result = O.optimize_gear_ratio(car.params, args.task, target, bounds, args.method, tol=tol,
                                               supply=supply, dt=dt, progress=bar, n_grid=n_grid,
                                               candidates=cfg.candidates, annealing=ann)
        finally:
            bar.close()
    except (O.OptimizationError, ParameterError, SimulationError, ValueError) as e:
        print(f"racecar_sim optimize: error: {e}", file=sys.stderr)
        return 2
    print(result.message if result.message else result.summary())
    if isinstance(result, O.SprocketResult) and result.pairs:
        print(f"{'z1':>4} {'z2':>4} {'ratio':>8} {'objective':>10} {'loss':>8}" + ("  links centre_mm" if chain else ""))
        for pr in result.pairs:
            line = f"{pr.z1:4d} {pr.z2:4d} {pr.ratio:8.4f} {pr.objective:10.4f} {pr.loss:8.4f}"
            if pr.links is not None:
                line += f"  {pr.links:5d} {pr.centre_distance * 1e3:9.1f}"
            print(line)
    if args.json:
        print(result.to_json(with_history=False))
    if args.out:
        from racecar_sim_ros.plots.optimize import save_outputs
        for pth in save_outputs(result, car.params, args.out, supply=supply, dt=dt):
            print(f"wrote {pth}")
    return 0 if result.success else 1


def register(sub) -> argparse.ArgumentParser:
    """Add the ``optimize`` subcommand to a subparsers object (racecar_sim_ros/cli/main.py)."""
    p = sub.add_parser("optimize", help="gear ratio / sprocket pair / parameter optimisation",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=run)
    return p

