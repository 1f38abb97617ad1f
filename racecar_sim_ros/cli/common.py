"""What every subcommand shares: its registration shape, the car (--car, --set), the event flags,
the integration step, the progress bar, and the one-line error report.

A subcommand module ``cli/<name>.py`` exposes ``COMMANDS``: a list of :class:`Command`;
``cli/main.py`` builds the one ``racecar_sim`` parser from the list of those modules.
Old flag spellings stay accepted as hidden aliases: ``--dt`` (for ``--dt-s``) and ``--quiet``
(for ``--no-progress``).
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from racecar_sim_ros.model import outputs
from racecar_sim_ros.model.errors import RacecarError

#: what the command line reports as bad input (one line, exit code 2) instead of a traceback
ERRORS = (RacecarError, OSError)


@dataclass(frozen=True)
class Command:
    """One subcommand: ``racecar_sim <name>``; ``run(args)`` returns the exit code."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    description: str | None = None  # --help text above the options (default: help)
    defaults: dict[str, Any] = field(default_factory=dict)  # preset option values (compare-published)


#: options that name what a command writes (the rest that name existing files are its inputs)
OUTPUT_OPTIONS = ("out", "write", "write_table", "json")


def _paths(value) -> list[str]:
    items = value if isinstance(value, (list, tuple)) else [value]
    return [str(v) for v in items if isinstance(v, (str, Path)) and v not in ("", "-")]


def input_paths(args: argparse.Namespace) -> list[str]:
    """The existing files and folders the options of ``args`` name, except the outputs
    (:data:`OUTPUT_OPTIONS`): what the command reads and must never write over."""
    return [p for k, v in vars(args).items() if k not in OUTPUT_OPTIONS and k != "func"
            for p in _paths(v) if Path(p).exists()]


def check_outputs(args: argparse.Namespace, inputs: list[str]) -> None:
    """Refuse, before any work, an output option that names one of the input files ``inputs``
    (an output folder is checked file by file as it is written)."""
    for k in OUTPUT_OPTIONS:
        for p in _paths(getattr(args, k, None)):
            if not Path(p).is_dir():
                outputs.check_output(p, inputs)


def error_line(command: str | None, exc: BaseException) -> str:
    """``racecar_sim <command>: error: <message>`` on one line (a multi-line message joined by '; ')."""
    msg = "; ".join(s.strip() for s in str(exc).splitlines() if s.strip()) or type(exc).__name__
    return f"racecar_sim {command}: error: {msg}" if command else f"racecar_sim: error: {msg}"


# ------------------------------------------------------------------------------------- the car

def add_car_args(p, overrides: bool = True) -> None:
    """--car YAML and (with ``overrides``) the repeatable --set NAME=VALUE."""
    p.add_argument("--car", metavar="YAML", help="car file (default: the shipped Table 1 car, "
                   "config/default_car.yaml)")
    if overrides:
        p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                       help="override a parameter in SI units, e.g. --set i12=3.8 --set m0=250 (repeatable)")


def parse_overrides(items) -> dict[str, float]:
    """The --set items ``NAME=VALUE`` as {name: value}; a bad item is a ParameterError naming it."""
    from racecar_sim_ros.model.params import ParameterError

    changes = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ParameterError(f"--set {item!r}: expected NAME=VALUE")
        try:
            changes[name.strip()] = float(value)
        except ValueError:
            raise ParameterError(f"--set {item!r}: value {value!r} is not a number") from None
    return changes


def load_car_args(args):
    """The car of --car (default: the shipped one) with the --set overrides applied."""
    from racecar_sim_ros.model import load_car

    car = load_car(args.car)
    changes = parse_overrides(getattr(args, "set", None))
    return car.with_params(**changes) if changes else car


# ----------------------------------------------------------------------------------- the event

def add_event_args(p, required: bool = True, default_kmh: float | None = None, t_max: bool = True) -> None:
    """One of --speed-kmh / --distance-m / --duration-s (model.events.SPELLED), and --t-max-s
    (``p`` may be an argument group)."""
    default = f" (default {default_kmh:g})" if default_kmh is not None else ""
    g = p.add_mutually_exclusive_group(required=required)
    g.add_argument("--speed-kmh", type=float, metavar="KMH",
                   help=f"event: reach this speed from standstill, km/h{default}")
    g.add_argument("--distance-m", type=float, metavar="M", help="event: cover this distance, m")
    g.add_argument("--duration-s", type=float, metavar="S", help="event: run for this time, s")
    if t_max:
        p.add_argument("--t-max-s", type=float, default=120.0, metavar="S",
                       help="give up after this simulated time, s (default 120)")


def event_given(args) -> bool:
    """Whether one of the event options was given."""
    return any(getattr(args, k, None) is not None for k in ("speed_kmh", "distance_m", "duration_s"))


def event_from_args(args, default_kmh: float | None = None):
    """The Event of the event options (``default_kmh`` when none is given)."""
    from racecar_sim_ros.model.events import DEFAULT_T_MAX_S, spelled_event

    kmh = args.speed_kmh if args.speed_kmh is not None or event_given(args) else default_kmh
    return spelled_event(kmh, args.distance_m, args.duration_s, getattr(args, "t_max_s", DEFAULT_T_MAX_S), prefix="--")


def add_step_arg(p, default: float | None = None) -> None:
    """--dt-s (the integration step; hidden alias --dt); ``default`` None: the model's DEFAULT_DT."""
    from racecar_sim_ros.model import DEFAULT_DT

    dt = DEFAULT_DT if default is None else default
    p.add_argument("--dt-s", type=float, default=dt, metavar="S", help=f"longest integration step, s (default {dt:g})")
    p.add_argument("--dt", dest="dt_s", type=float, default=argparse.SUPPRESS, help=argparse.SUPPRESS)


# -------------------------------------------------------------------------------- the progress

def add_progress_arg(p, help: str = "no progress bar") -> None:
    """--no-progress (hidden alias --quiet)."""
    p.add_argument("--no-progress", action="store_true", help=help)
    p.add_argument("--quiet", dest="no_progress", action="store_true", help=argparse.SUPPRESS)


class Progress:
    """The one progress bar of the command line (tqdm on stderr), fed by the layers' callbacks.

    Pass the method that matches the callback: ``runs(n)`` (n more model runs: screen),
    ``evals(n, values, cost)`` (one more evaluation: calibrate, compare-log) or ``search(pr)``
    (an optimiser's Progress report, shown as its fraction done: optimize). The bar opens at the
    first report and closes at the end of the ``with`` block; ``enabled=False`` shows nothing;
    ``delay_s``: shown only once the work has lasted this long (progress on long inputs only).
    """

    _FRACTION = 1000  # bar steps of a search (its fraction done x 1000)

    def __init__(self, desc: str = "", total: int | None = None, unit: str = "it", enabled: bool = True,
                 delay_s: float = 0.0) -> None:
        self.desc, self.total, self.unit, self.enabled, self.delay_s = desc, total, unit, enabled, delay_s
        self._bar = None
        self._last = 0

    def _open(self, **kw):
        if self._bar is None:
            from tqdm import tqdm

            opts = dict(total=self.total, desc=self.desc, unit=self.unit, file=sys.stderr, dynamic_ncols=True,
                        delay=self.delay_s)
            self._bar = tqdm(**{**opts, **kw})
        return self._bar

    def runs(self, n: int) -> None:
        if self.enabled:
            self._open().update(n)

    def evals(self, n: int, values: dict, cost: float) -> None:
        if self.enabled:
            bar = self._open()
            bar.update(1)
            bar.set_postfix({**{k: f"{v:.4g}" for k, v in values.items()}, "cost": f"{cost:.3g}"})

    def search(self, pr) -> bool:
        """An optimiser's report; returns False (never asks it to stop)."""
        if not self.enabled:
            return False
        bar = self._open(total=self._FRACTION, unit="", bar_format="{desc}: {percentage:3.0f}%|{bar}| {postfix}")
        if pr.evaluations < self._last:  # a new search (e.g. --compare-published runs several)
            bar.reset(total=self._FRACTION)
        self._last = pr.evaluations
        n = int(round(pr.fraction * self._FRACTION))
        if n > bar.n:
            bar.update(n - bar.n)

        def fx(x):
            return f"{x:.4f}" if isinstance(x, float) else "(" + ", ".join(f"{v:.4g}" for v in x) + ")"
        bar.set_postfix_str(f"{pr.phase} n={pr.evaluations} x={fx(pr.current_x)} f={pr.current_f:.4f}"
                            f" best x={fx(pr.best_x)} f={pr.best_f:.4f}", refresh=False)
        return False

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def add_voltage_args(p: argparse.ArgumentParser) -> None:
    """The measured-voltage options (optimize, screen): one series type, one meaning (measured.series)."""
    from racecar_sim_ros.measured import GAIN_REL, OFFSET_V, U_MAX_V, U_MIN_V

    v = p.add_argument_group("measured voltage (the series as filter_node makes it: validated, low-passed, "
                             "t = 0 at the launch)")
    v.add_argument("--voltage-csv", help="measured terminal voltage, CSV 't [s], u [V]' (header allowed; replaces "
                   "the battery model / the U estimate)")
    v.add_argument("--voltage-repair", action="store_true", help="drop bad samples and bridge gaps (counted) instead of failing")
    v.add_argument("--voltage-min-v", type=float, default=U_MIN_V, help=f"lowest plausible sample, V (default {U_MIN_V:g})")
    v.add_argument("--voltage-max-v", type=float, default=U_MAX_V, help=f"highest plausible sample, V (default {U_MAX_V:g})")
    v.add_argument("--voltage-gain-rel", type=float, default=GAIN_REL,
                   help=f"logger gain uncertainty, relative (default {GAIN_REL:g})")
    v.add_argument("--voltage-offset-error-v", type=float, default=OFFSET_V,
                   help=f"logger offset error, 1 sigma, V (default {OFFSET_V:g}; filter_node: logger_offset_error_v)")
    v.add_argument("--voltage-uncertainty-v", type=float, help="use this standard uncertainty of U instead of the estimate's")


def voltage_series_from_args(args: argparse.Namespace):
    """The measured VoltageSeries of --voltage-csv (None without it); prints what validation found."""
    if not getattr(args, "voltage_csv", None):
        return None
    from racecar_sim_ros.measured import VoltageSeries

    series = VoltageSeries.from_csv(args.voltage_csv, repair=args.voltage_repair, u_min_v=args.voltage_min_v,
                                    u_max_v=args.voltage_max_v, gain_rel=args.voltage_gain_rel,
                                    offset_v=args.voltage_offset_error_v, uncertainty_v=args.voltage_uncertainty_v)
    print(f"measured voltage {args.voltage_csv}: {series.summary()}", file=sys.stderr if getattr(args, "json", False) else sys.stdout)
    return series
