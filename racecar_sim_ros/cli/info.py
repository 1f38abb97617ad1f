"""``racecar_sim info``: the version and where the package and (if importable) ROS come from."""
from __future__ import annotations

import sys

from racecar_sim_ros import __version__
from racecar_sim_ros.cli.common import Command


def add_arguments(_p) -> None:
    """No options."""


def run(_args) -> int:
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


COMMANDS = [Command('info', 'show version and environment', add_arguments, run)]
