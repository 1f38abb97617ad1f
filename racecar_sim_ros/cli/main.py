"""racecar_sim: the one command line entry (works without a ROS graph, except service-call / main-job).

Every subcommand lives in its own module ``cli/<name>.py`` exposing ``COMMANDS`` (a list of
:class:`racecar_sim_ros.cli.common.Command`); :func:`build_parser` adds them in the order of
:data:`MODULES`. Bad input (any :class:`RacecarError`, or an OSError such as a missing file) is
reported as one line ``racecar_sim <cmd>: error: <message>`` with exit code 2.
"""
import argparse
import sys

from racecar_sim_ros import __version__
from racecar_sim_ros.cli import (calibrate, common, explain_a1, import_log, info, lap, main_job, model_study,
                                 optimize, screen, service_call, pit_env, simulate)
from racecar_sim_ros.model import outputs

#: the subcommand modules, in the order ``racecar_sim --help`` lists them
MODULES = (info, simulate, lap, calibrate, optimize, screen, explain_a1, model_study, import_log, service_call, main_job,
           pit_env)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='racecar_sim',
        description='Race-car longitudinal simulation, sensitivity screening and gear-ratio '
                    'optimisation (offline, no ROS graph needed).')
    parser.add_argument('--version', action='version', version=f'racecar_sim {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for module in MODULES:
        for c in module.COMMANDS:
            p = sub.add_parser(c.name, help=c.help, description=c.description or c.help,
                               formatter_class=argparse.RawDescriptionHelpFormatter)
            c.add_arguments(p)
            p.set_defaults(func=c.run, **c.defaults)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, 'func', None):
        parser.print_help(sys.stderr)
        return 2
    try:
        inputs = common.input_paths(args)
        common.check_outputs(args, inputs)
        with outputs.reading(inputs):
            return args.func(args)
    except common.ERRORS as exc:  # bad input: one line, no traceback
        print(common.error_line(args.command, exc), file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: the runs stop between slices; say so in one line
        print(f'racecar_sim {args.command}: interrupted', file=sys.stderr)
        return 130
