"""``racecar_sim optimize``: gear-ratio / sprocket / multi-parameter optimisation from the shell.

Examples::

    racecar_sim optimize --speed-kmh 40 --bounds 3 5
    racecar_sim optimize --distance-m 100 --method annealing --seed 1
    racecar_sim optimize --task speed_at_distance --distance-m 100
    racecar_sim optimize --task time_to_speed --target 40km/h      # the same as --speed-kmh 40
    racecar_sim optimize --method sprocket --z1 10 16 --z2 36 72 --pitch 12.7 --centre 400 440
    racecar_sim optimize --params kept_40kmh --method differential_evolution --out results/
    racecar_sim optimize --compare-published

The event is given as in every command (--speed-kmh / --distance-m / --duration-s; default
40 km/h); it is optimised for its time, or for the speed at its end (--duration-s). --task picks
the other objective of the event (speed_at_distance with --distance-m). --task with --target
(``40km/h``, ``100m``, ``5s``) is the older spelling of the same request, mapped by
racecar_sim_ros.model.events as the service's task/target are.

Progress is a tqdm bar on stderr fed by the optimiser's progress callback. Exit code 0 on
success, 1 when the search has no answer (success=false, reason printed), 2 for bad input.
"""
from __future__ import annotations

import argparse
import dataclasses
import re

from racecar_sim_ros.cli.common import Command, Progress, add_voltage_args, voltage_series_from_args, \
    add_car_args, add_event_args, add_progress_arg, add_step_arg, event_from_args, event_given, load_car_args
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.units import UnitError, normalize, to_si

#: SI unit of each task's target, and the units a --target may be written in (factors: model.units)
_TASK_SI = {"time_to_speed": "m/s", "time_over_distance": "m", "speed_at_distance": "m", "speed_at_time": "s"}
_TARGET_UNITS = {"m/s": ("km/h", "m/s"), "m": ("m", "km"), "s": ("s", "ms")}
_KIND = {"m/s": "speed", "m": "distance", "s": "time"}


def _target_si(text: str, unit: str) -> str:
    """The SI unit of a --target unit (km/h, kmh, kph, m/s, m, km, s, ms)."""
    for si, allowed in _TARGET_UNITS.items():
        try:
            if normalize(unit, si) in allowed:
                return si
        except UnitError:
            continue
    raise UnitError(f"--target {text!r}: unit {unit!r} unknown; allowed: km/h (kmh, kph), m/s, m, km, s, ms")


def parse_target(text: str | None, task: str) -> float | None:
    """'40km/h', '100m', '5s' or a bare number (SI unit of the task's target) -> SI value."""
    if text is None:
        return None
    m = re.fullmatch(r"\s*([-+0-9.eE]+)\s*([a-zA-Z/]*)\s*", str(text))
    if not m:
        raise UnitError(f"--target {text!r}: give a number with an optional unit (km/h, m/s, m, km, s, ms)")
    try:
        v = float(m.group(1))
    except ValueError:
        raise UnitError(f"--target {text!r}: {m.group(1)!r} is not a number") from None
    unit = m.group(2)
    if not unit:
        return v
    si = _target_si(text, unit)
    want = _TASK_SI.get(task)
    if want and si != want:
        raise UnitError(f"--target {text!r}: task {task} needs a {_KIND[want]}, not a {_KIND[si]}")
    return to_si(v, unit, si, where="--target")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of the optimize command."""
    from racecar_sim_ros.analysis.optimize import TASKS

    add_car_args(p)
    p.add_argument("--config", help="optimiser YAML (default: config/optimization.yaml)")
    add_event_args(p, required=False, default_kmh=40.0, t_max=False)
    p.add_argument("--task", choices=list(TASKS),
                   help="objective of the event (default: its time; the speed at the end of --duration-s)")
    p.add_argument("--target", help="with --task, instead of the event options: target with unit, e.g. 40km/h, "
                                    "100m, 5s (default 40 km/h / 100 m / 5 s)")
    p.add_argument("--bounds", nargs=2, type=float, metavar=("LOWER", "UPPER"),
                   help="gear-ratio bounds (default from the config: 3 5)")
    p.add_argument("--method", default="exact",
                   choices=["exact", "annealing", "sprocket", "differential_evolution"],
                   help="exact (default), annealing, sprocket; with --params also differential_evolution")
    p.add_argument("--tol", type=float, help="tolerance in i12 of the exact search (default 1e-4)")
    p.add_argument("--grid", type=int, help="grid points of the exact search (default 21)")
    p.add_argument("--seed", type=int, default=0, help="random seed (annealing, differential evolution)")
    p.add_argument("--x0", type=float,
                   help="annealing start (default: the config's 3.5, the bounds' midpoint when outside them)")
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
    add_voltage_args(p)
    add_step_arg(p)
    p.add_argument("--out", help="folder for PNG + CSV + JSON of the result")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_progress_arg(p)
    p.add_argument("--compare-published", action="store_true",
                   help="optimum of the default (or --car) car against the published 4.03 / 4.64 s and 3.871")


def request_from_args(args, cfg):
    """The :class:`~racecar_sim_ros.analysis.optimize.OptimizeRequest` of the options (the one the
    ROS service builds from its fields; unset options are the configuration's defaults)."""
    from racecar_sim_ros.analysis import optimize as O

    lower, upper = args.bounds if args.bounds else (0.0, 0.0)
    z1 = args.z1 or (0, 0)
    z2 = args.z2 or (0, 0)
    task, target = task_target(args)
    return O.OptimizeRequest(task=task, target=target, lower=lower,
                             upper=upper, method=args.method, z1_min=z1[0], z1_max=z1[1], z2_min=z2[0], z2_max=z2[1],
                             seed=args.seed, tolerance=args.tol or 0.0, chain=_chain(args, cfg),
                             grid_points=args.grid or 0, x0=args.x0, maxiter=args.maxiter, stall_evaluations=args.stall)


def task_target(args) -> tuple[str, float]:
    """(task, SI target; 0 = the task's default) of the event options or of --task/--target,
    both through model.events (the map the service's task/target go through)."""
    from racecar_sim_ros.model.events import event_task, task_event

    if event_given(args):
        if args.target is not None:
            raise RacecarError(f"--target {args.target!r}: the event is given twice; give --speed-kmh / "
                               "--distance-m / --duration-s or --target, not both")
        return event_task(event_from_args(args), args.task, error=RacecarError)
    if args.task is None and args.target is None:
        return event_task(event_from_args(args, default_kmh=40.0))
    task = args.task or "time_to_speed"
    target = parse_target(args.target, task)
    return (task, 0.0) if target is None else event_task(task_event(task, target, error=RacecarError), task)


def _chain(args, cfg):
    """The chain constraint of --pitch / --centre / --links (default: the config's)."""
    from racecar_sim_ros.analysis import optimize as O

    if args.pitch is not None:
        if not args.centre or len(args.centre) > 2:
            raise RacecarError("--pitch needs --centre MM (or --centre MIN MAX)")
        cmin, cmax = (args.centre[0], args.centre[-1])
        return O.ChainConstraint(pitch=args.pitch * 1e-3, centre_min=cmin * 1e-3, centre_max=cmax * 1e-3,
                                 links=args.links, even_links=not args.odd_links)
    if args.centre or args.links:
        raise RacecarError("--centre / --links need --pitch MM")
    return cfg.chain


def _multi(args, cfg, req, params, ctx, bar: Progress):
    """--params: the multi-parameter search (the command line only)."""
    from racecar_sim_ros.analysis import optimize as O

    names = args.params[0] if len(args.params) == 1 and args.params[0] in cfg.parameter_sets else args.params
    method = req.method
    if method == "exact" and not (isinstance(names, list) and len(names) == 1):
        method = "differential_evolution"  # exact searches one parameter
    if method == "sprocket":
        raise RacecarError("--params: the sprocket method searches the tooth pair only")
    ann = O.annealing_options(req, cfg)
    if method == "annealing" and req.x0 is None:
        ann = dataclasses.replace(ann, x0=None)
    kw = {} if req.maxiter is None else {"maxiter": req.maxiter}
    bar.desc = method
    return O.optimize_parameters(params, names, req.task, req.target or None, method=method, config=cfg,
                                 seed=req.seed, annealing=ann, tol=req.tolerance or cfg.tolerance, supply=ctx.supply,
                                 dt=ctx.dt, progress=ctx.progress, **kw)


def _search(args, cfg, params, supply, dt: float, bar: Progress):
    """The search the options ask for; returns (its result, the chain constraint)."""
    from racecar_sim_ros.analysis import optimize as O

    req = request_from_args(args, cfg)
    ctx = O.SearchContext(supply=supply, dt=dt, progress=bar.search, limits=cfg.limits)
    if args.params:
        return _multi(args, cfg, req, params, ctx, bar), req.chain
    if req.method == "differential_evolution":
        raise RacecarError("--method differential_evolution needs --params (a multi-parameter search)")
    bar.desc = req.method
    resolved = O.resolve_request(req, cfg)
    return O.solve(resolved, params, ctx), resolved.chain


def _print_published(args, res, car, dt: float) -> int:
    """--compare-published: the side-by-side, and its plots with --out."""
    from racecar_sim_ros.analysis import optimize as O

    print(O.format_comparison(res))
    if args.out:
        from racecar_sim_ros.plots.optimize import save_outputs
        for key in ("r40", "r100", "r40_annealing"):
            if key in res:
                for pth in save_outputs(res[key], car.params, args.out, prefix=f"published_{key}", dt=dt):
                    print(f"wrote {pth}")
    return 0


def _print_result(args, result, car, supply, dt: float, chain) -> int:
    """The answer (sprocket table, --json, --out files); 0 found, 1 no answer."""
    from racecar_sim_ros.analysis import optimize as O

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


def run(args: argparse.Namespace) -> int:
    """The optimize command (see the module doc): read the inputs, search, print; the exit code."""
    from racecar_sim_ros.analysis import optimize as O

    car = load_car_args(args)
    cfg = O.load_optimization_config(args.config)
    dt = args.dt_s
    with Progress(enabled=not args.no_progress) as bar:
        measured = voltage_series_from_args(args)
        supply = measured.supply if measured is not None else None
        if args.compare_published:
            bar.desc = "compare"
            res = O.compare_published(car.params, seed=args.seed, dt=dt, progress=bar.search)
        else:
            result, chain = _search(args, cfg, car.params, supply, dt, bar)
    if args.compare_published:
        return _print_published(args, res, car, dt)
    return _print_result(args, result, car, supply, dt, chain)


COMMANDS = [Command("optimize", "gear ratio / sprocket pair / parameter optimisation", add_arguments, run,
                    description=__doc__)]
