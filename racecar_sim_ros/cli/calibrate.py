"""``racecar_sim calibrate``: fit R_batt / I_max to the published results or to your own targets.

Exit codes: 0 fitted, 1 the fit did not converge (printed), 2 bad input.
"""
from __future__ import annotations

from racecar_sim_ros.cli.common import Command, Progress, add_car_args, add_progress_arg, load_car_args
from racecar_sim_ros.model.outputs import write_text


def add_arguments(p) -> None:
    add_car_args(p)
    p.add_argument('--targets', metavar='YAML', help='your own targets (default: the published '
                   'results of the 2025 paper); see README "Calibration"')
    p.add_argument('--fit', default='R_batt,I_max', help='comma-separated subset of R_batt,I_max')
    p.add_argument('--write', metavar='YAML', help='write the car with the fitted values here')
    add_progress_arg(p)


def run(args) -> int:
    from pathlib import Path

    import yaml

    from racecar_sim_ros.analysis.calibration import calibrate, targets_from_dict
    from racecar_sim_ros.model.params import dump_car
    from racecar_sim_ros.model.params import ParameterError

    car = load_car_args(args)
    targets = None
    if args.targets:
        path = Path(args.targets)
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as e:
            raise ParameterError(f"--targets {path}: not valid YAML: {e}") from None
        targets = targets_from_dict(data, source=str(path), base_dir=path.parent)
    fit = tuple(f.strip() for f in args.fit.split(',') if f.strip())
    with Progress('calibrating', unit='eval', enabled=not args.no_progress) as bar:
        res = calibrate(car.params, targets, fit=fit, progress=bar.evals)
    print(res.table())
    if args.write:
        write_text(args.write, dump_car(car.with_params(**res.values)))
        print(f'wrote the calibrated car to {args.write}')
    return 0 if res.success else 1


COMMANDS = [Command('calibrate', 'fit R_batt / I_max to published or measured results', add_arguments, run,
                    description=__doc__)]
