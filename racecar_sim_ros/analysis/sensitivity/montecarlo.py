"""Monte Carlo propagation of the input uncertainties (JCGM 101 style) and its comparison with the
linear result of the screen: output standard deviation, coverage-interval endpoints (JCGM 101
section 8 validation of the GUM framework), the band, and per input the regression slope of the
sample against the finite-difference derivative; disagreements beyond a tolerance are flagged."""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from racecar_sim_ros.analysis.sensitivity.models import Model, session
from racecar_sim_ros.analysis.sensitivity.results import field_dict, result_json, rows_csv, table_csv
from racecar_sim_ros.analysis.sensitivity.screen import ScreenResult, screen_model
from racecar_sim_ros.analysis.sensitivity.limits import ScreenLimits, screen_limits
from racecar_sim_ros.analysis.sensitivity.settings import SensitivityError, check_choice, check_seed, is_int
from racecar_sim_ros.model.encoding import jsonable
from racecar_sim_ros.model.params import Car


def jcgm_numerical_tolerance(u: float, n_dig: int = 2) -> float:
    """JCGM 101 (7.9.2): write u as c x 10^l with c an n_dig-digit integer; tolerance = 10^l / 2."""
    if not (math.isfinite(u) and u > 0):
        return math.nan
    ell = math.floor(math.log10(u)) - n_dig + 1
    return 0.5 * 10.0 ** ell


@dataclass
class MonteCarloInput:
    """Per input: the Monte Carlo regression slope against the finite-difference derivative."""

    name: str
    unit: str
    uncertainty: float
    derivative_linear: float  # from the screen (output unit / input unit)
    slope_mc: float  # least-squares slope of y on x_i in the Monte Carlo sample
    slope_se: float  # its standard error
    contribution_linear: float  # |derivative_linear| * uncertainty
    contribution_mc: float  # |slope_mc| * uncertainty
    disagreement: float  # |slope_mc - derivative_linear| * uncertainty (output unit)
    flagged: bool  # disagreement beyond the tolerance and beyond z_flag standard errors
    truncated: int  # draws outside the physical range that were redrawn


@dataclass
class MonteCarloResult:
    """Result of :func:`monte_carlo`: statistics of y, the JCGM 101 check of the linear result, the band."""

    output: str
    output_unit: str
    n_samples: int
    seed: int
    distribution: str
    coverage: float
    y0: float
    mean: float
    std: float
    ci_low: float  # probabilistically symmetric coverage interval
    ci_high: float
    linear_delta_y: float
    linear_ci_low: float  # y0 -+ k_p * linear_delta_y
    linear_ci_high: float
    std_rel_diff: float  # |std - linear_delta_y| / linear_delta_y
    d_low: float  # JCGM 101 8.2: |linear_ci_low - ci_low|
    d_high: float
    jcgm_tolerance: float  # numerical tolerance from n_dig significant digits of std
    jcgm_validated: bool  # d_low and d_high <= jcgm_tolerance
    tolerance: float  # relative tolerance for the flags below
    output_flagged: bool  # std_rel_diff > tolerance or an endpoint off by > tolerance * half width
    r_squared: float  # of the linear regression of y on the inputs (1 = linear)
    inputs: list[MonteCarloInput]
    flagged_inputs: list[str]
    band_t: np.ndarray | None  # s
    band_mean: np.ndarray | None
    band_std: np.ndarray | None  # Monte Carlo standard deviation of the band quantity
    band_linear: np.ndarray | None  # the screen's Gaussian band at the same times
    n_truncated: int  # draws redrawn because outside the physical range (all inputs)
    n_runs: int
    wall_time_s: float
    y: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))  # the sample of y
    X: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0)))  # the input draws
    meta: dict = field(default_factory=dict)

    @property
    def band_rel_diff(self) -> np.ndarray | None:
        if self.band_std is None:
            return None
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.abs(self.band_std - self.band_linear) / self.band_linear

    def band_max_rel_diff(self, v_lo: float = 1 / 3.6, v_hi: float = 40 / 3.6) -> float:
        """Largest |MC - linear| / linear of the band where v_lo <= nominal speed <= v_hi (m/s)."""
        if self.band_std is None or self.meta.get("band_v") is None:
            return math.nan
        v = np.asarray(self.meta["band_v"])
        sel = (v >= v_lo) & (v <= v_hi)
        r = self.band_rel_diff[sel]
        return float(np.nanmax(r)) if r.size else math.nan

    def summary(self) -> str:
        u = self.output_unit
        lines = [f"Monte Carlo ({self.distribution}, M = {self.n_samples}, seed {self.seed}): {self.output} "
                 f"mean {self.mean:.6g} {u}, std {self.std:.4g} {u} (linear {self.linear_delta_y:.4g}, "
                 f"rel. diff {self.std_rel_diff * 100:.2f} %), R^2 of the linear fit {self.r_squared:.5f}",
                 f"{self.coverage * 100:g} % interval MC [{self.ci_low:.6g}, {self.ci_high:.6g}] vs linear "
                 f"[{self.linear_ci_low:.6g}, {self.linear_ci_high:.6g}]: d_low {self.d_low:.3g}, d_high {self.d_high:.3g}, "
                 f"JCGM 101 tolerance {self.jcgm_tolerance:.3g} -> {'validated' if self.jcgm_validated else 'NOT validated'}",
                 f"output {'FLAGGED' if self.output_flagged else 'agrees'} (tolerance {self.tolerance * 100:g} %); "
                 "inputs flagged: " + (", ".join(self.flagged_inputs) if self.flagged_inputs else "none")]
        if self.band_std is not None:
            lines.append(f"band: max |MC - linear| / linear over 1..40 km/h = {self.band_max_rel_diff() * 100:.2f} %")
        if self.n_truncated:
            tr = {i.name: i.truncated for i in self.inputs if i.truncated}
            lines.append(f"{self.n_truncated} draws outside the physical range redrawn (truncated distributions): {tr}")
        lines.append(f"{self.n_runs} runs in {self.wall_time_s:.3g} s")
        return "\n".join(lines)

    def to_csv(self, path: str | Path | None = None) -> str:
        """Per input: linear derivative against the Monte Carlo slope."""
        return rows_csv(self.inputs, MonteCarloInput, path)

    def samples_to_csv(self, path: str | Path, names: Sequence[str]) -> None:
        """The input draws and the output sample, one row per run."""
        table_csv(list(names) + [self.output], (list(x) + [y] for x, y in zip(self.X, self.y)), path, digits=12)

    def to_dict(self) -> dict:
        d = field_dict(self, ("output", "output_unit", "n_samples", "seed", "distribution", "coverage", "y0", "mean",
                              "std", "ci_low", "ci_high", "linear_delta_y", "linear_ci_low", "linear_ci_high",
                              "std_rel_diff", "d_low", "d_high", "jcgm_tolerance", "jcgm_validated", "tolerance",
                              "output_flagged", "r_squared", "flagged_inputs", "n_truncated", "n_runs",
                              "wall_time_s", "meta"))
        d["inputs"] = [asdict(i) for i in self.inputs]
        d["band"] = None if self.band_std is None else {
            "t_s": self.band_t, "mean": self.band_mean, "std_mc": self.band_std, "std_linear": self.band_linear,
            "max_rel_diff_1_40_kmh": self.band_max_rel_diff()}
        return jsonable(d)

    def to_json(self, path: str | Path | None = None) -> str:
        return result_json(self.to_dict(), path)


def _std_levels(kind: str, K_: int) -> np.ndarray:
    """K stratified levels of a zero-mean, unit-variance distribution (quantile midpoints, rescaled)."""
    from scipy import stats

    q = (np.arange(K_) + 0.5) / K_
    z = stats.norm.ppf(q) if kind == "normal" else (q - 0.5) * 2 * math.sqrt(3.0)
    return (z - z.mean()) / z.std()


def _draw(rng: np.random.Generator, kind: str, shape) -> np.ndarray:
    if kind == "normal":
        return rng.standard_normal(shape)
    return rng.uniform(-math.sqrt(3.0), math.sqrt(3.0), shape)


def _check_settings(n_samples, seed, distribution, tolerance, coverage, z_flag) -> None:
    if not is_int(n_samples) or n_samples < 10:
        raise SensitivityError(f"n_samples = {n_samples!r} must be an integer >= 10 (JCGM 101 suggests >= 1e4 "
                               "for a 95 % interval)")
    check_seed(seed)
    check_choice("distribution", distribution, ("normal", "uniform"))
    for nm, v, ok in (("tolerance", tolerance, isinstance(tolerance, (int, float)) and 0 < tolerance < 10),
                      ("coverage", coverage, isinstance(coverage, (int, float)) and 0.5 <= coverage < 1),
                      ("z_flag", z_flag, isinstance(z_flag, (int, float)) and z_flag >= 0)):
        if not ok:
            raise SensitivityError(f"{nm} = {v!r} is not allowed (tolerance in (0, 10), coverage in [0.5, 1), z_flag >= 0)")


def _draw_inputs(model: Model, rng: np.random.Generator, distribution: str,
                 n_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """(X, truncated): n_samples independent input draws inside the physical ranges (draws outside
    are redrawn and counted per input); discrete inputs from their stratified levels."""
    names = list(model.names)
    k = len(names)
    x0 = np.asarray(model.x0, float)
    unc = np.asarray(model.uncertainty, float)
    Z = _draw(rng, distribution, (n_samples, k))
    disc = {names.index(n): L for n, L in model.discrete_levels.items() if n in names}
    for j, L in disc.items():
        Z[:, j] = rng.permutation(np.resize(_std_levels(distribution, L), n_samples))
    X = x0[None, :] + Z * unc[None, :]
    truncated = np.zeros(k, dtype=int)
    for _ in range(200):
        bad = ~model.valid(X)
        if not bad.any():
            return X, truncated
        truncated += bad.sum(axis=0)
        rows, cols = np.nonzero(bad)
        Znew = _draw(rng, distribution, rows.size)
        for j, L in disc.items():
            sel = cols == j
            Znew[sel] = rng.choice(_std_levels(distribution, L), sel.sum())
        X[rows, cols] = x0[cols] + Znew * unc[cols]
    bad = ~model.valid(X)
    raise SensitivityError(f"could not draw valid inputs for {[names[j] for j in np.unique(np.nonzero(bad)[1])]}: "
                           "their uncertainty reaches far outside the physical range")


def _output_statistics(y: np.ndarray, reference: ScreenResult, coverage: float, tolerance: float,
                       jcgm_digits: int) -> dict:
    """Mean, std, coverage interval of y against the linear result (JCGM 101 section 8)."""
    from scipy import stats

    y0, dy = reference.y0, reference.delta_y
    std = float(y.std(ddof=1))
    a = (1 - coverage) / 2
    lo, hi = (float(v) for v in np.quantile(y, [a, 1 - a]))
    kp = float(stats.norm.ppf(1 - a))
    llo, lhi = y0 - kp * dy, y0 + kp * dy
    d_low, d_high = abs(llo - lo), abs(lhi - hi)
    tol_j = jcgm_numerical_tolerance(std, jcgm_digits)
    std_rel = abs(std - dy) / dy if dy > 0 else math.inf
    return dict(y0=y0, mean=float(y.mean()), std=std, ci_low=lo, ci_high=hi, linear_delta_y=dy, linear_ci_low=llo,
                linear_ci_high=lhi, std_rel_diff=std_rel, d_low=d_low, d_high=d_high, jcgm_tolerance=tol_j,
                jcgm_validated=bool(d_low <= tol_j and d_high <= tol_j),
                output_flagged=bool(std_rel > tolerance or max(d_low, d_high) > tolerance * kp * dy))


def _regression(X: np.ndarray, y: np.ndarray, unc: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(slope, slope_se, R^2) of y ~ 1 + X (standardised columns); slopes in output unit / input
    unit, NaN for inputs without uncertainty."""
    n, k = X.shape
    var = unc > 0
    A = np.ones((n, 1 + int(var.sum())))
    sx = X[:, var].std(axis=0)
    sx[sx == 0] = 1.0
    A[:, 1:] = (X[:, var] - X[:, var].mean(axis=0)) / sx
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ coef
    dof = max(1, n - A.shape[1])
    s2 = float(res @ res) / dof
    cov = s2 * np.linalg.pinv(A.T @ A)
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    slope = np.full(k, np.nan)
    slope_se = np.full(k, np.nan)
    slope[var] = coef[1:] / sx
    slope_se[var] = se[1:] / sx
    sst = float(((y - float(y.mean())) ** 2).sum())
    r2 = 1 - float(res @ res) / sst if sst > 0 else 1.0
    return slope, slope_se, r2


def _input_rows(model: Model, reference: ScreenResult, slope: np.ndarray, slope_se: np.ndarray,
                truncated: np.ndarray, tolerance: float, contribution_floor: float,
                z_flag: float) -> list[MonteCarloInput]:
    """Per input the MC slope against the screen's derivative, flagged beyond the tolerances."""
    unc = np.asarray(model.uncertainty, float)
    lin = {r.name: r for r in reference.rows}
    dy = reference.delta_y
    out = []
    for j, n in enumerate(model.names):
        var = unc[j] > 0
        d = lin[n].derivative
        c = abs(d) * unc[j]
        dis = abs(slope[j] - d) * unc[j] if var else 0.0
        flag = bool(var and dis > tolerance * max(c, contribution_floor * dy) and dis > z_flag * slope_se[j] * unc[j])
        out.append(MonteCarloInput(n, model.units[j], float(unc[j]), float(d), float(slope[j]), float(slope_se[j]),
                                   float(c), float(abs(slope[j]) * unc[j]) if var else 0.0, float(dis), flag,
                                   int(truncated[j])))
    return out


def monte_carlo(model: Car | Model, *, n_samples: int = 10000, seed: int = 0, distribution: str = "normal",
                reference: ScreenResult | None = None, tolerance: float = 0.1, coverage: float = 0.95,
                z_flag: float = 3.0, contribution_floor: float = 0.02, jcgm_digits: int = 2, with_band: bool = True,
                delta: float = 0.05, progress: Callable[[int], None] | None = None, limits: ScreenLimits | None = None,
                **model_kw) -> MonteCarloResult:
    """Propagate the input uncertainties by Monte Carlo (JCGM 101) and compare with the linear result.

    Inputs are drawn independently: ``distribution`` "normal" (standard uncertainty = Table 1
    value) or "uniform" (rectangular with the same standard deviation). Draws outside an input's
    physical range (e.g. eta > 1) are redrawn (the distribution is truncated; counted). In the
    measured-voltage case U's scale is drawn from ``u_levels`` stratified levels (one batch per
    level, since a batch shares one supply).

    ``reference``: the linear screen to compare with (computed with ``delta`` if None).
    Flags: the output, when the MC standard deviation differs from the linear Delta y by more
    than ``tolerance`` (relative), or a coverage-interval endpoint by more than ``tolerance`` x
    the half-width; an input, when its MC regression slope differs from the finite-difference
    derivative by more than ``tolerance`` x max(its contribution, ``contribution_floor`` x
    Delta y) and by more than ``z_flag`` standard errors. ``limits`` (default: config/sensitivity.yaml)
    caps ``n_samples`` and the values held (draws x band points): over them, refused at once.
    """
    t0 = time.perf_counter()
    _check_settings(n_samples, seed, distribution, tolerance, coverage, z_flag)
    lim = screen_limits(limits)
    lim.check("monte_carlo_samples", "n_samples", n_samples, "Monte Carlo draws")
    with session(model, model_kw) as s:
        model = s.model
        band = getattr(model, "band_t", None)
        columns = 1 + (len(band) if with_band and band is not None else 0)
        lim.check("output_values", "n_samples x (1 + band points)", n_samples * columns,
                  f"{n_samples:,} draws x {columns} values")
        if reference is None:
            reference = screen_model(model, delta=delta)
        elif list(sorted(reference.names)) != list(sorted(model.names)):
            raise SensitivityError("reference screen was made for other inputs: "
                                   f"{sorted(reference.names)} vs {sorted(model.names)}")
        X, truncated = _draw_inputs(model, np.random.default_rng(seed), distribution, n_samples)
        Y = model.evaluate(X, with_band=with_band, progress=progress)
        y = Y[:, 0]
        nbad = int((~np.isfinite(y)).sum())
        if nbad:
            raise SensitivityError(f"{nbad} of {n_samples} Monte Carlo runs could not compute {model.output_name} "
                                   "(event not completed); the uncertainties reach where the event fails")
        stats = _output_statistics(y, reference, coverage, tolerance, jcgm_digits)
        slope, slope_se, r2 = _regression(X, y, np.asarray(model.uncertainty, float))
        mins = _input_rows(model, reference, slope, slope_se, truncated, tolerance, contribution_floor, z_flag)
        band_t = band_mean = band_std = band_lin = None
        meta = dict(model.meta())
        if with_band and Y.shape[1] > 1 and reference.band is not None:
            band_t = reference.band.t.copy()
            band_mean = Y[:, 1:].mean(axis=0)
            band_std = Y[:, 1:].std(axis=0, ddof=1)
            band_lin = reference.band.dv.copy()
            meta["band_v"] = reference.band.v.tolist()
        n_runs = s.runs(n_samples)
    return MonteCarloResult(
        output=model.output_name, output_unit=model.output_unit, n_samples=n_samples, seed=seed,
        distribution=distribution, coverage=coverage, **stats, tolerance=float(tolerance), r_squared=r2,
        inputs=mins, flagged_inputs=[i.name for i in mins if i.flagged], band_t=band_t, band_mean=band_mean,
        band_std=band_std, band_linear=band_lin, n_truncated=int(truncated.sum()), n_runs=n_runs,
        wall_time_s=time.perf_counter() - t0, y=y, X=X, meta=meta)
