"""First-order and total Sobol indices with SALib (Saltelli / Sobol' sequence sampling) within a
run budget: ST - S1 is the share of an input's effect that comes from interactions."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from racecar_sim_ros.analysis.sensitivity.limits import ScreenLimits, screen_limits
from racecar_sim_ros.analysis.sensitivity.models import Model, output_values, session, span_bounds
from racecar_sim_ros.analysis.sensitivity.results import RankedResult
from racecar_sim_ros.analysis.sensitivity.settings import SensitivityError, check_choice, check_seed, is_int
from racecar_sim_ros.model.params import Car


@dataclass
class SobolResult(RankedResult):
    """First-order and total Sobol indices (SALib, Saltelli sampling); ST - S1 = interaction share."""

    output: str
    output_unit: str
    names: list[str]
    S1: np.ndarray
    S1_conf: np.ndarray
    ST: np.ndarray
    ST_conf: np.ndarray
    S2: np.ndarray | None
    n_base: int
    n_runs: int
    distribution: str
    seed: int
    wall_time_s: float
    notes: list[str] = field(default_factory=list)

    @property
    def interaction(self) -> np.ndarray:
        return self.ST - self.S1

    RANK_BY = "ST"
    JSON_FIELDS = ("output", "output_unit", "names", "S1", "S1_conf", "ST", "ST_conf", "S2", "n_base", "n_runs",
                   "distribution", "seed", "wall_time_s", "notes")

    def text_columns(self):
        return [("S1", self.S1, "8.4f"), ("+-", self.S1_conf, "7.4f"), ("ST", self.ST, "8.4f"),
                ("+-", self.ST_conf, "7.4f"), ("ST-S1", self.interaction, "8.4f")]

    def csv_columns(self):
        return {"S1": self.S1, "S1_conf": self.S1_conf, "ST": self.ST, "ST_conf": self.ST_conf,
                "ST_minus_S1": self.interaction}

    def table(self) -> str:
        return "\n".join(self.table_lines() + [
            f"sum S1 = {float(np.sum(self.S1)):.4f} (1 - sum S1 = interaction share); N = {self.n_base}, "
            f"{self.n_runs} runs"])


def sobol_runs(n_base: int, k: int, calc_second_order: bool = False) -> int:
    """Model runs of a Saltelli design: N (k + 2), or N (2k + 2) with second-order indices."""
    return n_base * (2 * k + 2 if calc_second_order else k + 2)


def _base_samples(n_base: int | None, max_runs: int, k: int, calc_second_order: bool) -> int:
    """N: the given power of 2 if it fits max_runs, else (None) the largest power of 2 that does."""
    per = sobol_runs(1, k, calc_second_order)
    if n_base is None:
        n_base = 2 ** int(math.floor(math.log2(max(1, max_runs // per))))
        if n_base < 8:
            raise SensitivityError(f"max_runs = {max_runs} allows only {max_runs // per} base samples for {k} inputs "
                                   f"({per} runs each); Sobol indices need >= 8 (>= {8 * per} runs)")
    elif not is_int(n_base) or n_base < 2 or n_base & (n_base - 1):
        raise SensitivityError(f"n_base = {n_base!r} must be a power of 2 >= 2 (Sobol' sequence)")
    elif n_base * per > max_runs:
        raise SensitivityError(f"n_base = {n_base} needs {n_base * per} runs, more than max_runs = {max_runs}")
    return n_base


def _problem(model: Model, distribution: str, delta: float) -> tuple[dict, list[str]]:
    """The SALib problem (bounds and distributions per input) and notes on truncated ranges."""
    k = len(model.names)
    if distribution == "normal":
        x0 = np.asarray(model.x0, float)
        unc = np.asarray(model.uncertainty, float)
        sd = np.where(unc > 0, unc, delta * np.abs(x0) / math.sqrt(3.0))
        inner_lo, inner_hi = model.inner_limits()
        lo = np.maximum(x0 - 8 * sd, inner_lo)
        hi = np.minimum(x0 + 8 * sd, inner_hi)
        bounds = [[float(a), float(b), float(m), float(s)] for a, b, m, s in zip(lo, hi, x0, sd)]
        dists = ["truncnorm"] * k
        notes = [f"{n}: normal truncated to [{a:.6g}, {b:.6g}]" for n, a, b, m, s in
                 zip(model.names, lo, hi, x0, sd) if a > m - 4 * s or b < m + 4 * s]
    else:
        lo, hi, notes = span_bounds(model, "uncertainty" if distribution == "uniform" else "delta", delta)
        bounds = np.c_[lo, hi].tolist()
        dists = ["unif"] * k
    return {"num_vars": k, "names": list(model.names), "bounds": bounds, "dists": dists}, notes


def sobol_indices(model: Car | Model, *, n_base: int | None = None, max_runs: int = 20000,
                  distribution: str = "normal", delta: float = 0.05, seed: int = 0, calc_second_order: bool = False,
                  num_resamples: int = 100, progress: Callable[[int], None] | None = None,
                  limits: ScreenLimits | None = None, **model_kw) -> SobolResult:
    """Sobol indices with SALib (Saltelli/Sobol' sequence sampling) within a run budget.

    ``distribution``: "normal" (Table 1 standard uncertainties, truncated to the physical range,
    as in the Monte Carlo), "uniform" (x0 +- sqrt(3) u) or "delta" (uniform x0 (1 +- delta)).
    ``n_base`` (a power of 2) defaults to the largest that fits ``max_runs``; a budget below 8 base
    samples is refused, and so is a ``max_runs`` over ``limits`` (default: config/sensitivity.yaml).
    """
    t0 = time.perf_counter()
    check_choice("distribution", distribution, ("normal", "uniform", "delta"))
    check_seed(seed)
    if not is_int(max_runs) or max_runs < 1:
        raise SensitivityError(f"max_runs = {max_runs!r} must be an integer >= 1")
    screen_limits(limits).check("sobol_runs", "max_runs", max_runs, "runs of the Sobol design")
    from SALib.analyze import sobol as sobol_analyze
    from SALib.sample import sobol as sobol_sample

    with session(model, model_kw) as s:
        model = s.model
        n_base = _base_samples(n_base, max_runs, len(model.names), calc_second_order)
        problem, notes = _problem(model, distribution, delta)
        X = sobol_sample.sample(problem, n_base, calc_second_order=calc_second_order, seed=seed)
        Y = output_values(model, X, progress, "Sobol")
        Si = sobol_analyze.analyze(problem, Y, calc_second_order=calc_second_order, num_resamples=num_resamples,
                                   seed=seed)
        n_runs = s.runs(X.shape[0])
    return SobolResult(model.output_name, model.output_unit, list(model.names), np.asarray(Si["S1"]),
                       np.asarray(Si["S1_conf"]), np.asarray(Si["ST"]), np.asarray(Si["ST_conf"]),
                       np.asarray(Si["S2"]) if calc_second_order else None, int(n_base), n_runs, distribution, seed,
                       time.perf_counter() - t0, notes)
