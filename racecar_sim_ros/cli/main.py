"""racecar_sim: command line tool (works without a ROS graph).

Subcommands (simulate, optimize, screen, replay, ...) are added as the core lands; each one
is a function registered in ``build_parser()`` that returns a process exit code.
"""
import argparse
import sys

from racecar_sim_ros import __version__
from racecar_sim_ros.cli.common import add_car_args, add_event_args, event_from_args, load_car_args


def _cmd_info(_args):
    """Print the version and where the package and (if importable) ROS come from."""
    import racecar_sim_ros
    print(f'racecar_sim {__version__}')
    print(f'python     {sys.version.split()[0]} ({sys.executable})')
    print(f'package    {racecar_sim_ros.__path__[0]}')
    for mod in ('rclpy', 'racecar_sim_interfaces'):
        try:
            m = __import__(mod)
            print(f'{mod:<10} {getattr(m, "__path__", [getattr(m, "__file__", "?")])[0]}')
        except ImportError as exc:
            print(f'{mod:<10} not importable ({exc})')
    return 0


def _cmd_simulate(args):
    """One run: summary, every signal as CSV, a PNG of speed/distance/current/torque/voltage/energy."""
    from pathlib import Path
    from racecar_sim_ros.model import energy_balance, simulate
    from racecar_sim_ros.plots.run import plot_run
    car = load_car_args(args)
    r = simulate(car.params, event_from_args(args), dt=args.dt_s, record_dt=args.record_dt_s)
    print(r.summary())
    b = energy_balance(r, car.params)
    print('energy [kJ]: supply {:.2f} = kinetic {:.2f} + rotational {:.2f} + losses {:.2f} '
          '(ohmic {:.2f}, brush {:.2f}, rotor friction {:.2f}, chain {:.2f}, rolling {:.2f}, '
          'bearing {:.3f}, air {:.2f}, slip {:.2f}); balance error {:.1e}'.format(
              b['supply'] / 1e3, b['kinetic'] / 1e3, b['rotational'] / 1e3,
              (b['sum'] - b['kinetic'] - b['rotational'] - b['magnetic']) / 1e3, b['E_ohmic'] / 1e3,
              b['E_brush'] / 1e3, b['E_res'] / 1e3, b['E_chain'] / 1e3, b['E_roll'] / 1e3,
              b['E_bear'] / 1e3, b['E_air'] / 1e3, b['E_slip'] / 1e3, b['relative_error']))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        r.to_csv(out / 'run.csv')
        plot_run(r, out / 'run.png', title=f'{car.name}, i12 = {car.params.i12:g}: {r.summary().split(";")[0]}')
        print(f'wrote {out / "run.csv"} and {out / "run.png"}')
    return 0 if r.reached else 3


def _cmd_calibrate(args):
    """Fit R_batt (and I_max) to the published results or to the team's own targets."""
    from pathlib import Path
    import yaml
    from tqdm import tqdm
    from racecar_sim_ros.model import car_to_dict
    from racecar_sim_ros.analysis.calibration import calibrate, targets_from_dict
    car = load_car_args(args)
    targets = None
    if args.targets:
        path = Path(args.targets)
        targets = targets_from_dict(yaml.safe_load(path.read_text()), source=str(path), base_dir=path.parent)
    fit = tuple(f.strip() for f in args.fit.split(',') if f.strip())
    bar = tqdm(total=None, unit='eval', desc='calibrating', disable=args.quiet)

    def progress(n, values, cost):
        bar.update(1)
        bar.set_postfix({**{k: f'{v:.4g}' for k, v in values.items()}, 'cost': f'{cost:.3g}'})

    res = calibrate(car.params, targets, fit=fit, progress=progress)
    bar.close()
    print(res.table())
    if args.write:
        d = car_to_dict(car.with_params(**res.values))
        Path(args.write).write_text(yaml.safe_dump(d, sort_keys=False))
        print(f'wrote the calibrated car to {args.write}')
    return 0 if res.success else 1


def build_parser():
    parser = argparse.ArgumentParser(
        prog='racecar_sim',
        description='Race-car longitudinal simulation, sensitivity screening and gear-ratio '
                    'optimisation (offline, no ROS graph needed).')
    parser.add_argument('--version', action='version', version=f'racecar_sim {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    p = sub.add_parser('info', help='show version and environment')
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser('simulate', help='simulate one run of an event (CSV + PNG with --out)')
    add_car_args(p)
    add_event_args(p)
    p.add_argument('--dt-s', type=float, default=2e-3, help='integration step (s)')
    p.add_argument('--record-dt-s', type=float, default=0.01, help='output interval (s)')
    p.add_argument('--out', metavar='DIR', help='write run.csv and run.png here')
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser('calibrate', help='fit R_batt / I_max to published or measured results')
    add_car_args(p)
    p.add_argument('--targets', metavar='YAML', help='your own targets (default: the published '
                   'results of the 2025 paper); see README "Calibration"')
    p.add_argument('--fit', default='R_batt,I_max', help='comma-separated subset of R_batt,I_max')
    p.add_argument('--write', metavar='YAML', help='write the car with the fitted values here')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.set_defaults(func=_cmd_calibrate)

    from racecar_sim_ros.cli.optimize import register as _register_optimize  # racecar_sim optimize
    _register_optimize(sub)
    from racecar_sim_ros.cli.screen import register as _register_screen  # screen, compare-published
    _register_screen(sub)
    from racecar_sim_ros.cli.import_log import register as _register_logimport  # import-log, compare-log
    _register_logimport(sub)

    p = sub.add_parser('service-call', help='call a ROS service like `ros2 service call` (no ros2 CLI needed)')
    from racecar_sim_ros.cli import service_call
    service_call.add_arguments(p)
    p.set_defaults(func=service_call.run)

    from racecar_sim_ros.cli import main_job
    p = sub.add_parser('main-job', help='the whole pit workflow: node suite, log replay, filtering process, '
                       'gear ratio and sprockets, one MCAP, a report folder')
    main_job.add_arguments(p)
    p.set_defaults(func=main_job.run)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, 'func', None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return args.func(args)
    except (ValueError, OSError) as exc:  # bad input: one clear line, no traceback
        print(f'racecar_sim {args.command}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
