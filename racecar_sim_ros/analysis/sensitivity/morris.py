"""Morris elementary effects with SALib: a global screen over uniform ranges whose sigma shows the
nonlinearity and interactions the one-at-a-time screen cannot see."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from racecar_sim_ros.analysis.sensitivity.limits import ScreenLimits, screen_limits
from racecar_sim_ros.analysis.sensitivity.models import Model, output_values, session, span_bounds
from racecar_sim_ros.analysis.sensitivity.results import RankedResult
from racecar_sim_ros.analysis.sensitivity.settings import SensitivityError, check_seed, is_int
from racecar_sim_ros.model.params import Car


@dataclass
class MorrisResult(RankedResult):
    """Morris elementary effects (SALib): mu* ranks the inputs, sigma shows nonlinearity/interaction."""

    output: str
    output_unit: str
    y0: float
    names: list[str]
    mu: np.ndarray  # mean elementary effect, output unit per full input range
    mu_star: np.ndarray  # mean |elementary effect|
    sigma: np.ndarray  # standard deviation of the elementary effects
    mu_star_conf: np.ndarray
    lower: np.ndarray  # bounds used (input units)
    upper: np.ndarray
    trajectories: int
    levels: int
    span: str
    seed: int
    n_runs: int
    wall_time_s: float
    notes: list[str] = field(default_factory=list)

    RANK_BY = "mu_star"
    JSON_FIELDS = ("output", "output_unit", "y0", "names", "mu", "mu_star", "sigma", "mu_star_conf", "lower", "upper",
                   "trajectories", "levels", "span", "seed", "n_runs", "wall_time_s", "notes")

    @property
    def mu_star_rel_pct(self) -> np.ndarray:
        return self.mu_star / abs(self.y0) * 100.0

    @property
    def interacting(self) -> list[str]:
        """Inputs with sigma > mu* / 2 and a non-negligible mu* (> 1 % of the largest): nonlinear or interacting."""
        big = self.mu_star > 0.01 * self.mu_star.max() if self.mu_star.size else []
        return [n for n, s, m, b in zip(self.names, self.sigma, self.mu_star, big) if b and s > 0.5 * m]

    def text_columns(self):
        return [("mu* %", self.mu_star_rel_pct, "9.4g"), ("mu", self.mu, "11.4g"), ("mu*", self.mu_star, "11.4g"),
                ("sigma", self.sigma, "11.4g"), ("conf", self.mu_star_conf, "10.3g")]

    def csv_columns(self):
        return {"mu_star_rel_pct": self.mu_star_rel_pct, "mu": self.mu, "mu_star": self.mu_star, "sigma": self.sigma,
                "mu_star_conf": self.mu_star_conf, "lower": self.lower, "upper": self.upper}

    def json_extra(self):
        return {"mu_star_rel_pct": self.mu_star_rel_pct, "ranking": self.ranking, "interacting": self.interacting}


def morris_screen(model: Car | Model, *, trajectories: int = 20, levels: int = 4, span: str = "uncertainty",
                  delta: float = 0.05, seed: int = 0, optimal_trajectories: int | None = None,
                  progress: Callable[[int], None] | None = None, limits: ScreenLimits | None = None,
                  **model_kw) -> MorrisResult:
    """Morris elementary effects with SALib over uniform ranges (see ``span``): trajectories x (k + 1)
    runs; ``limits`` (default: config/sensitivity.yaml) caps ``trajectories``."""
    t0 = time.perf_counter()
    if not is_int(trajectories) or trajectories < 2:
        raise SensitivityError(f"trajectories = {trajectories!r} must be an integer >= 2")
    screen_limits(limits).check("morris_trajectories", "trajectories", trajectories)
    if not is_int(levels) or levels < 2 or levels % 2:
        raise SensitivityError(f"levels = {levels!r} must be an even integer >= 2")
    check_seed(seed)
    from SALib.analyze import morris as morris_analyze
    from SALib.sample import morris as morris_sample

    with session(model, model_kw) as s:
        model = s.model
        lo, hi, notes = span_bounds(model, span, delta)
        problem = {"num_vars": len(model.names), "names": list(model.names), "bounds": np.c_[lo, hi].tolist()}
        X = morris_sample.sample(problem, trajectories, num_levels=levels, optimal_trajectories=optimal_trajectories,
                                 seed=seed)
        Xall = np.vstack([np.asarray(model.x0, float)[None, :], X])
        Y = output_values(model, Xall, progress, "Morris")
        Si = morris_analyze.analyze(problem, X, Y[1:], num_levels=levels, seed=seed)
        n_runs = s.runs(Xall.shape[0])
    return MorrisResult(model.output_name, model.output_unit, float(Y[0]), list(model.names), np.asarray(Si["mu"]),
                        np.asarray(Si["mu_star"]), np.asarray(Si["sigma"]), np.asarray(Si["mu_star_conf"]), lo, hi,
                        trajectories, levels, span, seed, n_runs, time.perf_counter() - t0, notes)
