"""Calibration of one structure's free parameters to a chosen subset of the published figures.

Bounded and robust: the free parameters are scaled to their ranges (the unit box), a few
space-filling start points (Latin hypercube, plus the parameters' defaults) are evaluated, and
the best of them are refined by bounded least squares (:func:`scipy.optimize.least_squares`,
``trf``) on the normalised residuals (model - paper) / tolerance. Every evaluation is counted
against a budget; the best point seen is the answer. Table 1 is never changed.

Why not :func:`racecar_sim_ros.analysis.calibration.calibrate`: it fits R_batt / I_max only; a
structure adds its own free parameters (model.structure), and the figures here include the
screen's. The searches and runs underneath are the same (:mod:`.figures`).
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy import optimize as sopt
from scipy.stats import qmc

from racecar_sim_ros.analysis.model_study.figures import FigureSettings, evaluate, residuals, rms
from racecar_sim_ros.analysis.model_study.structures import Structure, StudyError
from racecar_sim_ros.analysis.sensitivity.limits import screen_limits
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.params import Car

#: residual standing in for "event not completed" inside least squares (it needs finite values)
NOT_REACHED = 1e3
#: normalised RMS residual at which a fit counts as exact (no further start is refined)
EXACT = 0.02
#: normalised RMS residual at which the refinement stops at once
STOP = 1e-3


@dataclass(frozen=True)
class FitSettings:
    """starts: space-filling start points (besides the defaults); local: how many of the best are
    refined; max_evals: evaluations of the fitted figures per structure; diff_step: finite-difference
    step in the unit box (larger than the searches' noise); seed: of the start points."""

    starts: int = 6
    local: int = 2
    max_evals: int = 200
    diff_step: float = 0.03
    seed: int = 0

    def __post_init__(self) -> None:
        for name, lo in (("starts", 0), ("local", 1), ("max_evals", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise StudyError(f"fit setting {name} = {v!r} must be an integer >= {lo}")
        lim = screen_limits()
        lim.check("study_starts", "starts", self.starts, "fit start points")
        lim.check("study_evaluations", "max_evals", self.max_evals, "evaluations per structure")
        if not (0 < self.diff_step < 0.5):
            raise StudyError(f"fit setting diff_step = {self.diff_step!r} must be in (0, 0.5) (unit box)")


@dataclass
class FitResult:
    values: dict[str, float]  # the free parameters (SI)
    converged: bool  # the fitted figures are within their tolerances (normalised RMS <= 1)
    message: str
    evaluations: int
    cost: float  # normalised RMS residual of the fitted figures (inf: failed; nan: nothing fitted)
    wall_time_s: float

    @property
    def failed(self) -> bool:
        return self.cost == math.inf


class _Stop(Exception):
    """The evaluation budget is spent or the fit is exact (the best point seen stands)."""


class _Objective:
    """The normalised residuals of the fitted figures at a point of the unit box, with the best seen."""

    def __init__(self, car: Car, structure: Structure, keys: Sequence[str], fs: FigureSettings, budget: int,
                 progress: Callable[[int, dict, float], None] | None) -> None:
        self.car, self.structure, self.keys, self.fs = car, structure, tuple(keys), fs
        self.lo = np.array([f.lo for f in structure.free], float)
        self.hi = np.array([f.hi for f in structure.free], float)
        self.budget, self.progress = budget, progress
        self.n = 0
        self.best = (math.inf, None, "")  # (cost, u, reason of the last failure)

    def values(self, u: np.ndarray) -> dict[str, float]:
        x = self.lo + (self.hi - self.lo) * np.clip(u, 0.0, 1.0)
        return {f.name: float(v) for f, v in zip(self.structure.free, x)}

    def __call__(self, u: np.ndarray) -> np.ndarray:
        if self.n >= self.budget or self.best[0] <= STOP:
            raise _Stop
        vals = self.values(u)
        self.n += 1
        try:
            car = dataclasses.replace(self.car, params=self.structure.car_params(self.car.params, vals))
            r = residuals(evaluate(car, self.keys, self.fs).values, self.keys)
        except RacecarError as e:  # a combination the model refuses: as far off as not reaching
            r = np.full(len(self.keys), math.inf)
            self.best = (*self.best[:2], str(e))
        c = rms(r)
        if c < self.best[0]:
            self.best = (c, np.array(u, float), self.best[2])
        if self.progress is not None:
            self.progress(self.n, vals, c)
        return np.where(np.isfinite(r), r, NOT_REACHED)


def _starts(obj: _Objective, structure: Structure, settings: FitSettings) -> list[np.ndarray]:
    k = structure.n_free
    span = np.where(obj.hi > obj.lo, obj.hi - obj.lo, 1.0)
    default = np.clip((np.array([f.default for f in structure.free]) - obj.lo) / span, 0.0, 1.0)
    pts = [default]
    if settings.starts:
        pts += list(qmc.LatinHypercube(d=k, seed=settings.seed).random(settings.starts))
    return pts


def fit_structure(car: Car, structure: Structure, keys: Sequence[str], figure_settings: FigureSettings | None = None,
                  settings: FitSettings | None = None,
                  progress: Callable[[int, dict, float], None] | None = None) -> FitResult:
    """Fit ``structure``'s free parameters so that the figures ``keys`` match the paper.

    No keys (or no free parameters): nothing is fitted, the car's own values are used.
    ``progress(evaluations, values, cost)`` after every evaluation."""
    t0 = time.perf_counter()
    fs, st = figure_settings or FigureSettings(), settings or FitSettings()
    if not keys or not structure.free:
        vals = structure.current_values(car.params)
        return FitResult(vals, True, "not fitted: the car's own values", 0, math.nan, time.perf_counter() - t0)
    obj = _Objective(car, structure, keys, fs, st.max_evals, progress)
    try:
        scored = [(rms(obj(u)), i, u) for i, u in enumerate(_starts(obj, structure, st))]
        scored.sort(key=lambda t: (t[0], t[1]))
        for c, _, u0 in scored[:st.local]:
            if not math.isfinite(c) or obj.best[0] <= EXACT:
                break
            sopt.least_squares(obj, u0, bounds=(0.0, 1.0), method="trf", diff_step=st.diff_step,
                               x_scale=1.0, ftol=1e-4, xtol=1e-4, max_nfev=st.max_evals)
    except _Stop:
        pass
    cost, u, reason = obj.best
    wall = time.perf_counter() - t0
    if u is None:
        why = reason or "no ratio in the bounds completes the fitted events"
        return FitResult({}, False, f"fit failed after {obj.n} evaluations: {why}", obj.n, math.inf, wall)
    ok = cost <= 1.0
    msg = (f"fitted within tolerance (normalised RMS {cost:.3g})" if ok
           else f"best fit leaves normalised RMS {cost:.3g} (> 1: the fitted figures are not all met)")
    if obj.n >= st.max_evals:
        msg += f"; evaluation budget ({st.max_evals}) spent"
    return FitResult(obj.values(u), ok, msg, obj.n, cost, wall)
