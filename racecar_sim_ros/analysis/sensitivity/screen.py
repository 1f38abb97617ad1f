"""The one-at-a-time screen (model.md "The filtering process", steps 1-6; Section 4 of the paper).

For each input x_i: the output change for x_i <- x_i (1 + delta) (Table A1, Figure 7), the
derivative estimates (forward = the paper's, backward and central from the x_i (1 - delta) run),
the allowed input uncertainty for a per-input share b of a total budget (Table A2, Figure 8), the
ranking, the kept set, the Gaussian propagation of the Table 1 uncertainties (Delta y, and the
speed band along the whole run, Figure 6) and a nonlinearity flag (forward against central
difference). 1 + 2k runs in one batch (59 for the 29 inputs).
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from racecar_sim_ros.analysis.sensitivity.compare import compare_published
from racecar_sim_ros.analysis.sensitivity.models import Model, session
from racecar_sim_ros.analysis.sensitivity.results import (field_dict, result_json, rows_csv, table_csv,
                                                          unit_tag)
from racecar_sim_ros.analysis.sensitivity.settings import (Budget, SensitivityError, check_choice, check_delta,
                                                           is_int, is_number)
from racecar_sim_ros.model.encoding import jsonable
from racecar_sim_ros.model.params import Car
from racecar_sim_ros.model.published import published_figures


@dataclass
class InputResult:
    """One row of Tables A1/A2 with the derivative and the Gaussian contribution (SI units)."""

    name: str
    unit: str
    nominal: float  # input unit
    uncertainty: float  # absolute standard uncertainty, input unit
    uncertainty_rel_pct: float  # uncertainty / |nominal| * 100
    y_plus: float  # output at x (1 + delta)
    y_minus: float  # output at x (1 - delta)
    a1_pct: float  # Table A1: |y+ - y0| / |y0| * 100 (from the chosen derivative)
    a1_signed_pct: float  # signed
    derivative: float  # dy/dx used (output unit / input unit)
    derivative_forward: float
    derivative_backward: float
    derivative_central: float
    elasticity: float  # (dy/y) / (dx/x)
    contribution: float  # |dy/dx| * uncertainty (output unit)
    contribution_rel_pct: float  # contribution / |y0| * 100
    a2_pct: float  # Table A2: allowed relative input uncertainty, %
    within_allowed: bool  # uncertainty_rel_pct <= a2_pct
    rank: int  # 1 = most influential (by a1_pct)
    kept: bool
    nonlinearity: float  # |forward - central| / |central| (0 where the response is below the noise floor)
    nonlinear: bool  # nonlinearity > tolerance
    outside_range: str  # "" or which perturbed point ("+", "-", "+-") left the physical range


@dataclass
class Band:
    """Gaussian uncertainty of the band quantity (speed) along the nominal run (Figure 6)."""

    t: np.ndarray  # s
    v: np.ndarray  # nominal speed, m/s
    dv: np.ndarray  # standard uncertainty, m/s (all inputs)
    dv_kept: np.ndarray  # from the kept inputs only, m/s
    name: str = "v"
    unit: str = "m/s"

    @property
    def rel_pct(self) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.v != 0, self.dv / np.abs(self.v) * 100.0, np.nan)

    def relative_range(self, v_lo: float = 1 / 3.6, v_hi: float = 40 / 3.6) -> tuple[float, float]:
        """(min, max) of the relative band (%) where v_lo <= v <= v_hi (m/s; default 1..40 km/h)."""
        sel = (self.v >= v_lo) & (self.v <= v_hi)
        if not sel.any():
            return math.nan, math.nan
        r = self.rel_pct[sel]
        return float(np.nanmin(r)), float(np.nanmax(r))

    def as_dict(self) -> dict:
        lo, hi = self.relative_range()
        return {"t_s": self.t.tolist(), "v_m_s": self.v.tolist(), "dv_m_s": self.dv.tolist(),
                "dv_kept_m_s": self.dv_kept.tolist(), "rel_pct_min_1_40_kmh": lo, "rel_pct_max_1_40_kmh": hi}

    def to_csv(self, path: str | Path | None = None) -> str:
        u = unit_tag(self.unit)
        head = ["t_s", f"{self.name}_{u}", f"d{self.name}_{u}", f"d{self.name}_kept_{u}", f"d{self.name}_rel_pct"]
        return table_csv(head, zip(self.t, self.v, self.dv, self.dv_kept, self.rel_pct), path)


@dataclass
class ScreenResult:
    """Result of :func:`screen`: Tables A1/A2, ranking, kept set, Delta y and the band."""

    output: str
    output_unit: str
    y0: float
    delta: float
    derivative_kind: str  # "forward" (the paper) or "central"
    budget_total: float
    budget_n: int
    budget_per_input: float  # b (fraction)
    threshold_pct: float
    top_k: int | None
    rows: list[InputResult]  # ranked, most influential first
    kept: list[str]
    delta_y: float  # Gaussian, all inputs (output unit)
    delta_y_kept: float  # Gaussian, kept inputs only
    band: Band | None
    nonlinear_tol: float
    flagged_nonlinear: list[str]
    n_runs: int
    wall_time_s: float
    meta: dict = field(default_factory=dict)

    # --- access -------------------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        return [r.name for r in self.rows]

    def row(self, name: str) -> InputResult:
        for r in self.rows:
            if r.name == name:
                return r
        raise SensitivityError(f"input {name!r} not in this screen; screened: {', '.join(self.names)}")

    @property
    def delta_y_rel_pct(self) -> float:
        return self.delta_y / abs(self.y0) * 100.0

    @property
    def delta_y_kept_rel_pct(self) -> float:
        return self.delta_y_kept / abs(self.y0) * 100.0

    @property
    def a1_a2_product(self) -> float:
        """A1 * A2 in %^2 for every input: 1e4 * delta * b (= 10 for delta = 5 %, b = 2 %)."""
        return 1e4 * self.delta * self.budget_per_input

    # --- output -------------------------------------------------------------------------------
    def table(self) -> str:
        """Tables A1/A2 as text, ranked."""
        u = self.output_unit
        head = (f"{'rank':>4} {'input':<11} {'nominal':>11} {'unc %':>8} {'A1 %':>9} {'A2 %':>10} "
                f"{'dy/dx':>12} {'contrib ' + u:>14} {'within':>6} {'kept':>4} {'nonlin':>7}")
        lines = [head, "-" * len(head)]
        for r in self.rows:
            lines.append(f"{r.rank:>4} {r.name:<11} {r.nominal:>11.5g} {r.uncertainty_rel_pct:>8.3g} {r.a1_pct:>9.4g} "
                         f"{r.a2_pct:>10.5g} {r.derivative:>12.4g} {r.contribution:>14.4g} "
                         f"{'yes' if r.within_allowed else 'NO':>6} {'yes' if r.kept else '':>4} "
                         f"{r.nonlinearity:>6.2g}{'!' if r.nonlinear else ' '}")
        return "\n".join(lines)

    def summary(self) -> str:
        m = self.meta
        lines = [f"filtering process: output {self.output} = {self.y0:.6g} {self.output_unit}"
                 + (f" ({m['event']}, t* = {m['t_star_s']:.4f} s, U from {m['voltage_source']}"
                    f" = {m['voltage_v']:.4g} +- {m['voltage_uncertainty_v']:.3g} V)" if "event" in m else ""),
                 f"delta = {self.delta * 100:g} %, {self.derivative_kind} differences, budget {self.budget_total * 100:g} % "
                 f"over n = {self.budget_n} -> b = {self.budget_per_input * 100:.4g} % per input; "
                 f"A1*A2 = {self.a1_a2_product:.4g} %^2",
                 f"Gaussian Delta y = {self.delta_y:.4g} {self.output_unit} ({self.delta_y_rel_pct:.3g} %), "
                 f"kept inputs only {self.delta_y_kept:.4g} ({self.delta_y_kept_rel_pct:.3g} %)",
                 f"kept ({'top ' + str(self.top_k) if self.top_k else 'A1 >= ' + format(self.threshold_pct, 'g') + ' %'}): "
                 + ", ".join(self.kept)]
        out = [r.name for r in self.rows if not r.within_allowed]
        lines.append("present uncertainty above the allowed one (A2): " + (", ".join(out) if out else "none"))
        lines.append(f"nonlinear (|forward - central| / |central| > {self.nonlinear_tol:g}): "
                     + (", ".join(self.flagged_nonlinear) if self.flagged_nonlinear else "none"))
        if self.band is not None:
            lo, hi = self.band.relative_range()
            p_lo, p_hi = published_figures().band_pct
            lines.append(f"speed band over 1..40 km/h: {lo:.3g} .. {hi:.3g} % (published {p_lo:g} .. {p_hi:g} %)")
        lines.append(f"{self.n_runs} runs in {self.wall_time_s:.3g} s")
        for n in self.meta.get("notes", []):
            lines.append("note: " + n)
        return "\n".join(lines)

    CSV_FIELDS = tuple(f.name for f in InputResult.__dataclass_fields__.values())

    def to_csv(self, path: str | Path | None = None) -> str:
        """Per input (ranked) every field of :class:`InputResult`."""
        return rows_csv(self.rows, InputResult, path)

    def to_dict(self) -> dict:
        d = field_dict(self, ("output", "output_unit", "y0", "delta", "derivative_kind", "budget_total", "budget_n",
                              "budget_per_input", "threshold_pct", "top_k", "kept", "delta_y", "delta_y_kept",
                              "nonlinear_tol", "flagged_nonlinear", "n_runs", "wall_time_s", "meta"))
        d["delta_y_rel_pct"] = self.delta_y_rel_pct
        d["delta_y_kept_rel_pct"] = self.delta_y_kept_rel_pct
        d["a1_a2_product_pct2"] = self.a1_a2_product
        d["inputs"] = [asdict(r) for r in self.rows]
        d["band"] = None if self.band is None else self.band.as_dict()
        return jsonable(d)

    def to_json(self, path: str | Path | None = None) -> str:
        return result_json(self.to_dict(), path)

    def to_report_dict(self) -> dict:
        """The fields of the ``SensitivityReport`` message (msg_defs/msg/SensitivityReport.msg)."""
        try:
            rho = compare_published(self).spearman_rho
        except SensitivityError:
            rho = math.nan
        b = self.band
        m = self.meta
        return {
            "output_name": self.output, "output_unit": self.output_unit, "y0": float(self.y0),
            "delta": self.delta, "budget_total": self.budget_total, "budget_per_input": self.budget_per_input,
            "inputs": self.names, "a1_pct": [r.a1_pct for r in self.rows], "a2_pct": [r.a2_pct for r in self.rows],
            "derivative": [r.derivative for r in self.rows], "uncertainty": [r.uncertainty for r in self.rows],
            "contribution": [r.contribution for r in self.rows],
            "within_allowed": [bool(r.within_allowed) for r in self.rows], "kept": list(self.kept),
            "delta_y": float(self.delta_y_kept),
            "band_t": [] if b is None else b.t.tolist(), "band_v": [] if b is None else b.v.tolist(),
            "band_dv": [] if b is None else b.dv.tolist(),
            "voltage_source": m.get("voltage_source", ""), "voltage": float(m.get("voltage_v", math.nan)),
            "voltage_uncertainty": float(m.get("voltage_uncertainty_v", math.nan)),
            "spearman_vs_published": float(rho), "flagged_nonlinear": list(self.flagged_nonlinear),
        }


def screen(model: Car | Model, *, delta: float = 0.05, budget: Budget | None = None, threshold_pct: float = 0.25,
           top_k: int | None = None, derivative: str = "forward", nonlinear_tol: float = 0.05,
           noise_floor_rel: float = 1e-9, out_of_range: str = "evaluate",
           progress: Callable[[int], None] | None = None, **model_kw) -> ScreenResult:
    """The one-at-a-time screen of model.md "The filtering process", steps 1-6 (central part).

    ``model``: a :class:`~.params.Car` (then ``model_kw`` go to :class:`CarModel`: event, output,
    supply, inputs, uncertainty, dt, n_band, executor, ...) or a :class:`Model`.

    delta: relative perturbation (0 < delta < 1). budget: :class:`Budget` (default 10 % over n).
    threshold_pct: keep inputs with A1 >= this (%); top_k: keep the top_k instead.
    derivative: "forward" (the paper: (y(x(1+delta)) - y0) / (delta x)) or "central".
    nonlinear_tol: flag inputs whose forward and central derivatives differ by more than this
    fraction. noise_floor_rel: |y+ - y-| / |y0| below which an input is not judged for linearity.
    out_of_range: what to do when x (1 +- delta) leaves an input's physical range (e.g. eta = 0.97
    -> 1.0185): "evaluate" (default; the model is evaluated there as a mathematical extension and
    the row is marked), "backward" (use the backward difference for that input), "error".
    Runs 1 + 2k model evaluations in one batch.
    """
    t0 = time.perf_counter()
    with session(model, model_kw) as s:
        res = screen_model(s.model, delta=delta, budget=budget, threshold_pct=threshold_pct, top_k=top_k,
                           derivative=derivative, nonlinear_tol=nonlinear_tol, noise_floor_rel=noise_floor_rel,
                           out_of_range=out_of_range, progress=progress)
        res.n_runs = s.runs(res.n_runs)
    res.wall_time_s = time.perf_counter() - t0
    return res


def _check_settings(k: int, delta, budget, threshold_pct, top_k, derivative, nonlinear_tol,
                    out_of_range) -> tuple[float, Budget]:
    """(delta, budget) after checking every setting of the screen of k inputs."""
    delta = check_delta(delta)
    budget = Budget() if budget is None else budget
    if not isinstance(budget, Budget):
        raise SensitivityError(f"budget must be a Budget, got {type(budget).__name__}")
    if not is_number(threshold_pct) or not (math.isfinite(threshold_pct) and threshold_pct >= 0):
        raise SensitivityError(f"threshold_pct = {threshold_pct!r} must be a finite number >= 0 (%)")
    if top_k is not None and (not is_int(top_k) or not 1 <= top_k <= k):
        raise SensitivityError(f"top_k = {top_k!r} must be an integer in [1, {k}] or None")
    check_choice("derivative", derivative, {"forward": "the paper", "central": ""})
    check_choice("out_of_range", out_of_range, ("evaluate", "backward", "error"))
    if not (isinstance(nonlinear_tol, (int, float)) and math.isfinite(nonlinear_tol) and nonlinear_tol > 0):
        raise SensitivityError(f"nonlinear_tol = {nonlinear_tol!r} must be a finite number > 0 (fraction)")
    return delta, budget


def _design(model: Model, delta: float, out_of_range: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 1 + 2k input rows (nominal, each x (1 + delta), each x (1 - delta)) and which perturbed
    points (+, -) leave the physical range."""
    x0 = np.asarray(model.x0, dtype=float)
    zero = [n for n, x in zip(model.names, x0) if x == 0]
    if zero:
        raise SensitivityError(f"input(s) {zero} have nominal value 0: a relative perturbation cannot move them; "
                               "leave them out (inputs=...)")
    k = x0.size
    X = np.repeat(x0[None, :], 1 + 2 * k, axis=0)
    ar = np.arange(k)
    X[1 + ar, ar] = x0 * (1 + delta)
    X[1 + k + ar, ar] = x0 * (1 - delta)
    V = model.valid(X)
    out_p = ~V[1 + ar, ar]
    out_m = ~V[1 + k + ar, ar]
    if out_of_range == "error" and (out_p.any() or out_m.any()):
        bad = [f"{n} ({x0[j]:g} -> {X[1 + j, j] if out_p[j] else X[1 + k + j, j]:g})"
               for j, n in enumerate(model.names) if out_p[j] or out_m[j]]
        raise SensitivityError(f"perturbation by +-{delta * 100:g} % leaves the physical range of {bad}")
    return X, out_p, out_m


def _check_outputs(model: Model, y: np.ndarray) -> float:
    """y0, after checking every run gave an output and y0 != 0."""
    k = len(model.names)
    if not np.all(np.isfinite(y)):
        bad = []
        for i in np.flatnonzero(~np.isfinite(y)):
            bad.append("nominal" if i == 0 else f"{model.names[(i - 1) % k]}{'+' if i <= k else '-'}")
        raise SensitivityError(f"the output {model.output_name} could not be computed for the run(s) {bad} "
                               "(event not completed); choose another output or a smaller delta")
    y0 = float(y[0])
    if y0 == 0:
        raise SensitivityError(f"nominal output {model.output_name} = 0: relative changes (A1) are undefined")
    return y0


def _band(model: Model, Y: np.ndarray, dx: np.ndarray, unc: np.ndarray, derivative: str, out_of_range: str,
          out_p: np.ndarray, kept_mask: np.ndarray) -> Band | None:
    """The Gaussian band of the band quantity from the same runs (None if the model gives none)."""
    if Y.shape[1] <= 1 or model.band_t is None:
        return None
    k = dx.size
    Yb = Y[:, 1:]
    if derivative == "forward":
        D = (Yb[1:k + 1] - Yb[0][None, :]) / dx[:, None]
        if out_of_range == "backward" and out_p.any():
            D[out_p] = ((Yb[0][None, :] - Yb[k + 1:]) / dx[:, None])[out_p]
    else:
        D = (Yb[1:k + 1] - Yb[k + 1:]) / (2 * dx[:, None])
    C2 = (D * unc[:, None]) ** 2
    return Band(model.band_t.copy(), Yb[0].copy(), np.sqrt(C2.sum(axis=0)), np.sqrt(C2[kept_mask].sum(axis=0)),
                model.band_name, model.band_unit)


def screen_model(model: Model, *, delta: float = 0.05, budget: Budget | None = None, threshold_pct: float = 0.25,
                 top_k: int | None = None, derivative: str = "forward", nonlinear_tol: float = 0.05,
                 noise_floor_rel: float = 1e-9, out_of_range: str = "evaluate",
                 progress: Callable[[int], None] | None = None) -> ScreenResult:
    """:func:`screen` of a built :class:`Model` (settings as there; n_runs = the rows of the batch)."""
    t_wall = time.perf_counter()
    k = len(model.names)
    delta, budget = _check_settings(k, delta, budget, threshold_pct, top_k, derivative, nonlinear_tol, out_of_range)
    b = budget.share(k)
    X, out_p, out_m = _design(model, delta, out_of_range)
    Y = model.evaluate(X, with_band=True, progress=progress)
    y0 = _check_outputs(model, Y[:, 0])
    x0 = X[0]
    yp, ym = Y[1:k + 1, 0], Y[k + 1:, 0]
    dx = delta * x0
    d_f = (yp - y0) / dx
    d_b = (y0 - ym) / dx
    d_c = (yp - ym) / (2 * dx)
    one_sided = np.where(out_p, d_b, d_f) if out_of_range == "backward" else d_f
    d = one_sided if derivative == "forward" else d_c
    a1s = d * dx / y0 * 100.0
    a1 = np.abs(a1s)
    with np.errstate(divide="ignore"):
        a2 = np.where(a1 > 0, 1e4 * delta * b / a1, np.inf)
    unc = np.asarray(model.uncertainty, dtype=float)
    unc_rel = unc / np.abs(x0) * 100.0
    contrib = np.abs(d) * unc
    judged = np.abs(yp - ym) > noise_floor_rel * abs(y0)
    with np.errstate(divide="ignore", invalid="ignore"):
        nl = np.where(judged, np.abs(d_f - d_c) / np.abs(d_c), 0.0)
    nl = np.nan_to_num(nl, nan=0.0, posinf=np.inf)
    order = sorted(range(k), key=lambda j: (-a1[j], j))
    rank = np.empty(k, dtype=int)
    rank[order] = np.arange(1, k + 1)
    kept_mask = (rank <= top_k) if top_k is not None else (a1 >= threshold_pct)
    within = unc_rel <= a2 * (1 + 1e-12)
    rows = [InputResult(
        name=model.names[j], unit=model.units[j], nominal=float(x0[j]), uncertainty=float(unc[j]),
        uncertainty_rel_pct=float(unc_rel[j]), y_plus=float(yp[j]), y_minus=float(ym[j]), a1_pct=float(a1[j]),
        a1_signed_pct=float(a1s[j]), derivative=float(d[j]), derivative_forward=float(d_f[j]),
        derivative_backward=float(d_b[j]), derivative_central=float(d_c[j]),
        elasticity=float(d[j] * x0[j] / y0), contribution=float(contrib[j]),
        contribution_rel_pct=float(contrib[j] / abs(y0) * 100), a2_pct=float(a2[j]),
        within_allowed=bool(within[j]), rank=int(rank[j]), kept=bool(kept_mask[j]), nonlinearity=float(nl[j]),
        nonlinear=bool(nl[j] > nonlinear_tol), outside_range=("+" if out_p[j] else "") + ("-" if out_m[j] else ""))
        for j in order]
    meta = dict(model.meta())
    if out_p.any() or out_m.any():
        bad = [model.names[j] for j in range(k) if out_p[j] or out_m[j]]
        meta.setdefault("notes", []).append(
            f"x(1 +- delta) leaves the physical range of {bad}; handled by out_of_range = {out_of_range!r}")
    return ScreenResult(
        output=model.output_name, output_unit=model.output_unit, y0=y0, delta=delta, derivative_kind=derivative,
        budget_total=budget.total, budget_n=budget.n if budget.n is not None else k, budget_per_input=b,
        threshold_pct=float(threshold_pct), top_k=top_k, rows=rows, kept=[r.name for r in rows if r.kept],
        delta_y=float(np.sqrt(np.sum(contrib ** 2))), delta_y_kept=float(np.sqrt(np.sum(contrib[kept_mask] ** 2))),
        band=_band(model, Y, dx, unc, derivative, out_of_range, out_p, kept_mask),
        nonlinear_tol=float(nonlinear_tol), flagged_nonlinear=[r.name for r in rows if r.nonlinear],
        n_runs=int(X.shape[0]), wall_time_s=time.perf_counter() - t_wall, meta=meta)
