"""``racecar_sim model-study``: which model structure reproduces the paper's figures.

For every combination of the chosen model options (or the structures of a YAML file), the free
parameters Table 1 does not give are fitted on --fit (default: the 0 -> 40 km/h optimum and its
time), every other figure is predicted, and the structures are ranked by prediction error. Writes
model_study.csv / .md / .json, comparison_best.md (docs/model_study.md's comparison table for the best structure) and
ranking.png, residuals.png, figures.png into --out.

``--table`` prints the comparison table of the car as it is (its structure and calibration values,
nothing fitted); with ``--write-table`` it replaces the generated block in docs/model_study.md.

Exit codes: 0 done (at least one structure worked), 1 every structure failed, 2 bad input.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from racecar_sim_ros.cli.common import (Command, Progress, add_car_args, add_progress_arg, add_step_arg,
                                        load_car_args)

DEFAULT_OUT = "out/model_study"
#: the page that holds the generated comparison table (relative to the working directory, the repository)
TABLE_FILE = "docs/model_study.md"


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("structures and figures")
    add_car_args(g)
    s = g.add_mutually_exclusive_group()
    s.add_argument("--options", metavar="KEYS", help="model options to combine, comma-separated (default: all; "
                   "'none': today's model only); the others stay at their first choice")
    s.add_argument("--structures", metavar="YAML", help="the structures to study: 'structures: [{name, <option>: "
                   "<choice>, bounds: {P: [lo, hi]}, fixed: {P: value}}]'")
    g.add_argument("--fit", default="opt40,t40", help="figures to fit the free parameters on (default opt40,t40; "
                   "'none': the car's own values)")
    g.add_argument("--predict", metavar="KEYS", help="figures to predict (default: every figure not fitted)")
    f = p.add_argument_group("calibration")
    f.add_argument("--starts", type=int, default=6, help="space-filling start points per structure (default 6)")
    f.add_argument("--local-fits", type=int, default=2, help="least-squares refinements from the best starts (default 2)")
    f.add_argument("--max-evals", type=int, default=200, help="evaluations of the fitted figures per structure (default 200)")
    f.add_argument("--seed", type=int, default=0, help="seed of the start points")
    f.add_argument("--tol-i12", type=float, default=2e-4, help="tolerance of the optimum searches in i12 (default 2e-4)")
    add_step_arg(f)
    x = p.add_argument_group("execution and output")
    x.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local: this machine (default); dask: a Dask cluster (--scheduler, or a local one)")
    x.add_argument("--workers", type=int, default=0, help="local: worker processes (0 = this process); dask without "
                   "--scheduler: workers of the local cluster (default 2)")
    x.add_argument("--scheduler", metavar="ADDR", help="Dask scheduler address (tcp://host:8786), with --executor dask")
    x.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    x.add_argument("--no-plots", action="store_true")
    add_progress_arg(x)
    r = p.add_argument_group("comparison table (docs/model_study.md)")
    r.add_argument("--table", action="store_true", help="print the comparison table of the car as it is (nothing "
                   "fitted) instead of a study")
    r.add_argument("--write-table", nargs="?", const=TABLE_FILE, metavar="FILE",
                   help=f"with --table: replace the generated block in FILE (default {TABLE_FILE})")


class StudyProgress(Progress):
    """The command line's bar, one step per structure; in-process fits show their evaluations."""

    def structure(self, i: int, name: str) -> None:
        if self.enabled:
            self.runs(1)
            self._open().set_postfix_str(f"done: {name}", refresh=False)

    def evaluation(self, name: str, n: int, cost: float) -> None:
        if self.enabled:
            self._open().set_postfix_str(f"{name}: evaluation {n}, cost {cost:.3g}")


def _executor(args):
    from racecar_sim_ros.analysis.executor import DaskExecutor, ExecutorError, get_executor

    if args.workers < 0:
        raise ExecutorError(f"--workers {args.workers} must be >= 0")
    if args.executor == "local":
        if args.scheduler:
            raise ExecutorError("--scheduler needs --executor dask")
        return get_executor(f"processes:{args.workers}" if args.workers else None), None
    if args.scheduler:
        return get_executor(args.scheduler), None
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=args.workers or 2, threads_per_worker=1, dashboard_address=None)
    return DaskExecutor(Client(cluster)), cluster


def _settings(args):
    from racecar_sim_ros.analysis.model_study import FigureSettings, FitSettings, StudyError

    if not (args.tol_i12 > 0 and args.tol_i12 < 0.5):
        raise StudyError(f"--tol-i12 {args.tol_i12!r} must be in (0, 0.5)")
    return (FigureSettings(dt=args.dt_s, tol_i12=args.tol_i12),
            FitSettings(starts=args.starts, local=args.local_fits, max_evals=args.max_evals, seed=args.seed))


def _table(args, car, fs) -> int:
    from racecar_sim_ros.analysis.model_study import (StudyError, car_structure, comparison_table, replace_block,
                                                      run_study)

    if args.options or args.structures or args.fit != "opt40,t40" or args.predict:
        raise StudyError("--table renders the car as it is: it takes no --options, --structures, --fit, --predict")
    res = run_study(car, [car_structure(car.params)], (), figure_settings=fs)
    table = comparison_table(res.rows[0])
    print(table)
    if args.write_table:
        changed = replace_block(args.write_table, table)
        print(f"{args.write_table}: {'comparison table updated' if changed else 'comparison table unchanged'}")
    return 0


def _write(out: Path, res, args) -> None:
    from racecar_sim_ros.analysis.model_study import comparison_table
    from racecar_sim_ros.model.outputs import write_text

    out.mkdir(parents=True, exist_ok=True)
    res.to_csv(out / "model_study.csv")
    write_text(out / "model_study.md", res.to_markdown())
    res.to_json(out / "model_study.json")
    if res.best is not None:
        write_text(out / "comparison_best.md", comparison_table(res.best, res.fit_keys) + "\n")
    if not args.no_plots:
        from racecar_sim_ros.plots.model_study import save_all

        save_all(res, out)
    print(f"\nresults written to {out}/")


def run(args) -> int:
    from racecar_sim_ros.analysis.model_study import (StudyError, enumerate_structures, parse_fit, parse_options,
                                                      run_study, structures_from_file)

    car = load_car_args(args)
    fs, st = _settings(args)
    if args.table:
        return _table(args, car, fs)
    if args.write_table:
        raise StudyError("--write-table needs --table")
    structures = structures_from_file(args.structures) if args.structures else enumerate_structures(parse_options(args.options))
    fit = parse_fit(args.fit)
    predict = [s.strip() for s in args.predict.split(",") if s.strip()] if args.predict else None
    ex, cluster = _executor(args)
    try:
        with StudyProgress("model study", total=len(structures), unit="structure", enabled=not args.no_progress) as bar:
            res = run_study(car, structures, fit, predict, figure_settings=fs, fit_settings=st, executor=ex,
                            on_done=bar.structure, on_eval=bar.evaluation)
    finally:
        ex.close()
        if cluster is not None:
            cluster.close()
    print(res.to_markdown())
    best = res.best
    if best is not None:
        print(f"best prediction: {best.name} ({best.description}), prediction error {best.predicted_error:.3g}")
    _write(Path(args.out), res, args)
    failed = [r for r in res.rows if r.failed]
    if failed:
        print(f"{len(failed)} of {len(res.rows)} structures failed (their rows say why)", file=sys.stderr)
    return 1 if best is None else 0


COMMANDS = [Command("model-study", "fit every model structure on some published figures, predict the others, "
                    "rank them (CSV/Markdown/PNG)", add_arguments, run, description=__doc__)]
