"""The work of one sensitivity request: the limits on what it may ask for (issue 25).

Each method allocates in proportion to a number its caller gives (Monte Carlo draws, the runs of
a Sobol design, Morris trajectories, band points, the start points and evaluations of a
model-structure fit); ``screen --monte-carlo 1000000000`` was a
MemoryError traceback after the screen had run. A request over a limit is refused at once, before
any draw or run, with :class:`SensitivityError` naming the option, the value and the limit. The
limits are the module constants below; ``limits:`` in config/sensitivity.yaml overrides them
(:func:`screen_limits`; the same shape as the optimiser's ``limits`` in config/optimization.yaml).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping

from racecar_sim_ros.analysis.sensitivity.settings import SensitivityError, is_int
from racecar_sim_ros.model.params import config_path, read_config_yaml

#: Monte Carlo draws: the default is 10,000 (JCGM 101's usual 1e4..1e6 for two significant digits)
MAX_MONTE_CARLO_SAMPLES = 100_000
#: runs of one Sobol design (N (k + 2)): the default budget is 20,000
MAX_SOBOL_RUNS = 100_000
#: Morris trajectories (r (k + 1) runs; 29 inputs: 2,000 trajectories are 60,000 runs)
MAX_MORRIS_TRAJECTORIES = 2_000
#: points of the speed band (default 200)
MAX_BAND_POINTS = 2_000
#: values one evaluation holds in memory: runs x (1 + band points), 8 bytes each (200 MB)
MAX_OUTPUT_VALUES = 25_000_000
#: start points of a model-structure fit (each a filtering-process evaluation; default 6)
MAX_STUDY_STARTS = 1_000
#: evaluations of the fitted figures per structure (default 200)
MAX_STUDY_EVALUATIONS = 20_000
#: where the limits are configured (named in every refusal)
CONFIG_NAME = "config/sensitivity.yaml"


@dataclass(frozen=True)
class ScreenLimits:
    """Limits on the work of one sensitivity request (the module constants are the defaults)."""

    monte_carlo_samples: int = MAX_MONTE_CARLO_SAMPLES
    sobol_runs: int = MAX_SOBOL_RUNS
    morris_trajectories: int = MAX_MORRIS_TRAJECTORIES
    band_points: int = MAX_BAND_POINTS
    output_values: int = MAX_OUTPUT_VALUES
    study_starts: int = MAX_STUDY_STARTS
    study_evaluations: int = MAX_STUDY_EVALUATIONS

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not is_int(v) or v < 1:
                raise SensitivityError(f"limits.{f.name} = {v!r}: allowed integer >= 1")

    def check(self, limit: str, option: str, value: Any, what: str = "") -> None:
        """Refuse ``option`` = ``value`` over the limit ``limit`` (a field name); ``what``
        says how the value was counted (e.g. "runs of N (k + 2)")."""
        cap = getattr(self, limit)
        if is_int(value) and value > cap:
            raise SensitivityError(f"{option} = {value:,}{f' ({what})' if what else ''}: over the limit of {cap:,}"
                                   f" (limits.{limit} in {CONFIG_NAME}); ask for less or raise the limit there")


def limits_from_dict(data: Mapping[str, Any] | None, source: str = "<dict>") -> ScreenLimits:
    """:class:`ScreenLimits` from the YAML structure ``{limits: {...}}`` (each key optional)."""
    if data is None:
        return ScreenLimits()
    if not isinstance(data, Mapping) or set(data) - {"limits"}:
        raise SensitivityError(f"{source}: top level must be a mapping with the one key 'limits'")
    lm = data.get("limits") or {}
    allowed = {f.name for f in fields(ScreenLimits)}
    if not isinstance(lm, Mapping) or set(lm) - allowed:
        bad = sorted(set(lm) - allowed) if isinstance(lm, Mapping) else lm
        raise SensitivityError(f"{source}: limits: unknown key(s) {bad}; allowed: {sorted(allowed)}")
    out = {}
    for k, v in lm.items():
        ok = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and 1 <= v <= 1e12 \
            and float(v).is_integer()
        if not ok:
            raise SensitivityError(f"{source}: limits.{k} = {v!r}: allowed integer in [1, 1e+12]")
        out[k] = int(v)
    return ScreenLimits(**out)


def load_screen_limits(path: str | Path | None = None) -> ScreenLimits:
    """The limits of ``path`` (default: the shipped config/sensitivity.yaml)."""
    p = Path(path) if path is not None else config_path("sensitivity.yaml")
    return limits_from_dict(read_config_yaml(p, SensitivityError, "the sensitivity limits"), str(p))


@functools.lru_cache(maxsize=1)
def _shipped() -> ScreenLimits:
    return load_screen_limits()


def screen_limits(limits: ScreenLimits | None = None) -> ScreenLimits:
    """``limits``, or the shipped config/sensitivity.yaml's (read once per process)."""
    return limits if limits is not None else _shipped()
