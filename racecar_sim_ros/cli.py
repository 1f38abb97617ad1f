"""racecar_sim: command line tool (works without a ROS graph).

Subcommands (simulate, optimize, screen, replay, ...) are added as the core lands; each one
is a function registered in ``build_parser()`` that returns a process exit code.
"""
import argparse
import sys

from racecar_sim_ros import __version__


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


def build_parser():
    parser = argparse.ArgumentParser(
        prog='racecar_sim',
        description='Race-car longitudinal simulation, sensitivity screening and gear-ratio '
                    'optimisation (offline, no ROS graph needed).')
    parser.add_argument('--version', action='version', version=f'racecar_sim {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    p = sub.add_parser('info', help='show version and environment')
    p.set_defaults(func=_cmd_info)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, 'func', None):
        parser.print_help(sys.stderr)
        return 2
    return args.func(args)


if __name__ == '__main__':
    sys.exit(main())
