"""Calibration of the parameters Table 1 does not give (R_batt, optionally the current limit I_max).

A team gives targets: measured event times at a known gear ratio, a measured speed trace, or
(by default) the published results of the 2025 paper (optimum ratio and time for 0->40 km/h,
the 100 m optimum and the time lost at i12 = 3.0 and 5.0). :func:`calibrate` fits the chosen free
parameters by weighted least squares and reports every residual. Table 1 values are never changed.
"""
from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from scipy import optimize as sopt

from racecar_sim_ros.analysis.optimize.search import minimize_1d
from racecar_sim_ros.model.params import CarParams, ParameterError
from racecar_sim_ros.model.published import published_figures
from racecar_sim_ros.model.sim import DEFAULT_DT, Event, MeasuredVoltage, event_times, simulate_batch

FITTABLE = ("R_batt", "I_max")
DEFAULT_BOUNDS = {"R_batt": (0.0, 0.15), "I_max": (100.0, 600.0)}  # ohm, A


@dataclass(frozen=True)
class Target:
    """One calibration target.

    kind:
      - ``event_time``: the event time at gear ratio ``i12`` (None: the car's own) is ``value`` s;
      - ``optimum_ratio``: the ratio minimising the event time within ``bounds`` is ``value``;
      - ``optimum_time``: the minimum event time within ``bounds`` is ``value`` s;
      - ``time_loss``: event time at ``i12`` minus the minimum within ``bounds`` is ``value`` s;
      - ``speed_trace``: measured speed ``trace_v`` (m/s) at times ``trace_t`` (s) of a run of ``event``
        at ratio ``i12``; the residual is the RMS speed error (m/s), target 0.
    ``scale`` turns the residual into a dimensionless number (what counts as a good fit).
    """

    kind: str
    event: Event
    value: float = 0.0
    i12: float | None = None
    bounds: tuple[float, float] = (3.0, 5.0)
    scale: float = 0.05
    label: str = ""
    trace_t: tuple[float, ...] = ()
    trace_v: tuple[float, ...] = ()

    KINDS = ("event_time", "optimum_ratio", "optimum_time", "time_loss", "speed_trace")

    def __post_init__(self) -> None:
        if self.kind not in self.KINDS:
            raise ParameterError(f"target kind {self.kind!r} unknown; allowed: {', '.join(self.KINDS)}")
        if not (math.isfinite(self.value)):
            raise ParameterError(f"target {self.label or self.kind}: value {self.value!r} must be finite")
        if not (self.scale > 0 and math.isfinite(self.scale)):
            raise ParameterError(f"target {self.label or self.kind}: scale {self.scale!r} must be > 0")
        lo, hi = self.bounds
        if not (0 < lo < hi):
            raise ParameterError(f"target {self.label or self.kind}: bounds {self.bounds!r} must satisfy 0 < lower < upper")
        if self.kind == "speed_trace":
            if len(self.trace_t) < 2 or len(self.trace_t) != len(self.trace_v):
                raise ParameterError("speed_trace target: trace_t and trace_v must be equal-length with >= 2 points")
            if np.any(np.diff(self.trace_t) <= 0):
                raise ParameterError("speed_trace target: trace_t must be strictly increasing")


_EVENT_KEYS = {"speed_kmh": lambda x: Event.speed_kmh(x), "speed_mps": lambda x: Event("speed", x),
               "distance_m": lambda x: Event.distance(x), "duration_s": lambda x: Event.duration(x)}


def targets_from_dict(data, source: str = "<targets>", base_dir=None) -> list[Target]:
    """Targets from YAML-like data: ``{targets: [{kind, speed_kmh|distance_m|duration_s, value, i12,
    scale, label, csv}]}``. A ``speed_trace`` names a CSV file with columns ``t_s,v_mps`` (or
    ``t_s,v_kmh``)."""
    if not isinstance(data, dict) or not isinstance(data.get("targets"), list) or not data["targets"]:
        raise ParameterError(f"{source}: expected a mapping with a non-empty list 'targets'")
    out = []
    for k, d in enumerate(data["targets"]):
        where = f"{source}: targets[{k}]"
        if not isinstance(d, dict):
            raise ParameterError(f"{where}: must be a mapping")
        allowed = {"kind", "value", "i12", "scale", "label", "csv", "bounds", *_EVENT_KEYS}
        bad = set(d) - allowed
        if bad:
            raise ParameterError(f"{where}: unknown key(s) {sorted(bad)}; allowed: {sorted(allowed)}")
        ev_keys = [e for e in _EVENT_KEYS if e in d]
        if len(ev_keys) != 1:
            raise ParameterError(f"{where}: give exactly one of {', '.join(_EVENT_KEYS)}")
        try:
            ev = _EVENT_KEYS[ev_keys[0]](float(d[ev_keys[0]]))
        except (TypeError, ValueError) as e:
            raise ParameterError(f"{where}: {ev_keys[0]}: {e}") from None
        kw = {"kind": d.get("kind", ""), "event": ev, "value": float(d.get("value", 0.0)),
              "label": str(d.get("label", f"{d.get('kind')} {ev.describe()}"))}
        if "i12" in d:
            kw["i12"] = float(d["i12"])
        if "scale" in d:
            kw["scale"] = float(d["scale"])
        if "bounds" in d:
            kw["bounds"] = tuple(float(x) for x in d["bounds"])
        if kw["kind"] == "speed_trace":
            if "csv" not in d:
                raise ParameterError(f"{where}: speed_trace needs 'csv' (columns t_s, v_mps or v_kmh)")
            path = Path(d["csv"]) if base_dir is None or Path(d["csv"]).is_absolute() else Path(base_dir) / d["csv"]
            tv = _read_trace(path, where)
            kw["trace_t"], kw["trace_v"] = tuple(tv[0]), tuple(tv[1])
        out.append(Target(**kw))
    return out


def _read_trace(path, where):
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as e:
        raise ParameterError(f"{where}: cannot read {path}: {e.strerror}") from None
    if not rows:
        raise ParameterError(f"{where}: {path} has no data rows")
    cols = rows[0].keys()
    if "t_s" not in cols or not ({"v_mps", "v_kmh"} & set(cols)):
        raise ParameterError(f"{where}: {path} must have columns t_s and v_mps (or v_kmh); found {list(cols)}")
    scale = 1.0 if "v_mps" in cols else 1 / 3.6
    vcol = "v_mps" if "v_mps" in cols else "v_kmh"
    try:
        t = np.array([float(r["t_s"]) for r in rows])
        v = np.array([float(r[vcol]) for r in rows]) * scale
    except ValueError as e:
        raise ParameterError(f"{where}: {path}: {e}") from None
    return t, v


def published_targets() -> list[Target]:
    """The published figures of the 2025 paper (model.published: config/reference/published_results.csv)."""
    pub = published_figures()
    e40, e100 = Event.speed_kmh(40), Event.distance(100)
    return [
        Target("optimum_ratio", e40, pub.i12_40kmh, label="i12 optimum 0->40 km/h", scale=0.05),
        Target("optimum_time", e40, pub.t_40kmh, label="t at optimum 0->40 km/h (s)", scale=0.05),
        Target("optimum_ratio", e100, pub.i12_100m, label="i12 optimum 100 m", scale=0.05),
        Target("time_loss", e100, pub.dt_100m_3_and_5, i12=3.0, label="100 m loss at i12=3.0 (s)", scale=0.1),
        Target("time_loss", e100, pub.dt_100m_3_and_5, i12=5.0, label="100 m loss at i12=5.0 (s)", scale=0.1),
    ]


def scan_optimum(params: CarParams, event: Event, lower: float, upper: float, supply: MeasuredVoltage | None = None,
                 dt: float = DEFAULT_DT, tol: float = 1e-3) -> tuple[float, float]:
    """(ratio, time) minimising the event time on [lower, upper]: the optimiser's exact batched
    search (:func:`optimize.search.minimize_1d`), to ``tol`` in i12 (coarser than the optimiser's
    default: the fit evaluates it hundreds of times)."""
    r = minimize_1d(lambda x: event_times(params, event, x, supply, dt), lower, upper, tol=tol)
    return (float(r.x), float(r.f)) if math.isfinite(r.f) else (math.nan, math.inf)


@dataclass
class CalibrationResult:
    values: dict[str, float]  # fitted parameters (SI)
    params: CarParams  # the car with the fitted values
    rows: list[dict]  # per target: label, target, model, residual, unit
    cost: float  # sum of squared scaled residuals
    evaluations: int
    wall_time: float
    success: bool
    message: str

    def table(self) -> str:
        lines = [f"{'target':34s} {'published/measured':>18s} {'model':>10s} {'residual':>10s}"]
        for r in self.rows:
            lines.append(f"{r['label']:34s} {r['target']:18.4f} {r['model']:10.4f} {r['residual']:+10.4f}")
        vals = ", ".join(f"{k} = {v:.5g}" for k, v in self.values.items())
        lines.append(f"fitted: {vals}; cost {self.cost:.4g} ({self.evaluations} evaluations, {self.wall_time:.1f} s)")
        return "\n".join(lines)


def evaluate_targets(params: CarParams, targets: Sequence[Target], supply: MeasuredVoltage | None = None,
                     dt: float = DEFAULT_DT) -> list[dict]:
    """Model value and residual for each target (optimum scans are shared between targets)."""
    cache: dict[tuple, tuple[float, float]] = {}

    def opt(t: Target) -> tuple[float, float]:
        key = (t.event, t.bounds)
        if key not in cache:
            cache[key] = scan_optimum(params, t.event, t.bounds[0], t.bounds[1], supply, dt)
        return cache[key]

    rows = []
    for tg in targets:
        if tg.kind == "event_time":
            r = tg.i12 if tg.i12 is not None else params.i12
            model = float(event_times(params, tg.event, [r], supply, dt)[0])
        elif tg.kind == "optimum_ratio":
            model = opt(tg)[0]
        elif tg.kind == "optimum_time":
            model = opt(tg)[1]
        elif tg.kind == "time_loss":
            model = float(event_times(params, tg.event, [tg.i12], supply, dt)[0]) - opt(tg)[1]
        else:  # speed_trace
            q = params if tg.i12 is None else params.replace(i12=tg.i12)
            ev = Event("duration", float(tg.trace_t[-1]))
            b = simulate_batch(q, ev, supply, dt, sample_t=np.asarray(tg.trace_t))
            model = float(np.sqrt(np.mean((b.sample("v")[0] - np.asarray(tg.trace_v)) ** 2)))
        res = model - tg.value
        rows.append({"label": tg.label or tg.kind, "kind": tg.kind, "target": tg.value, "model": model,
                     "residual": res if math.isfinite(res) else math.inf, "scale": tg.scale})
    return rows


def calibrate(params: CarParams, targets: Sequence[Target] | None = None, fit: Sequence[str] = ("R_batt", "I_max"),
              bounds: dict[str, tuple[float, float]] | None = None, supply: MeasuredVoltage | None = None,
              dt: float = DEFAULT_DT, grid: int = 9,
              progress: Callable[[int, dict[str, float], float], None] | None = None) -> CalibrationResult:
    """Fit ``fit`` (subset of R_batt, I_max) to ``targets`` (default: the published results).

    Global start on a ``grid``^k grid inside the bounds, then Nelder-Mead in scaled coordinates.
    ``progress(evaluations, values, cost)`` is called after every evaluation.
    """
    targets = list(targets) if targets is not None else published_targets()
    if not targets:
        raise ParameterError("calibrate: no targets given")
    fit = tuple(fit)
    bad = [f for f in fit if f not in FITTABLE]
    if bad or not fit:
        raise ParameterError(f"calibrate: cannot fit {bad or fit!r}; fittable: {', '.join(FITTABLE)} (Table 1 values are never tuned)")
    b = dict(DEFAULT_BOUNDS)
    b.update(bounds or {})
    for k in fit:
        lo, hi = b[k]
        if not (0 <= lo < hi):
            raise ParameterError(f"calibrate: bounds of {k} {b[k]!r} must satisfy 0 <= lower < upper")
    t0 = time.perf_counter()
    n_eval = 0

    def values_of(u: np.ndarray) -> dict[str, float]:
        return {k: b[k][0] + (b[k][1] - b[k][0]) * float(np.clip(ui, 0.0, 1.0)) for k, ui in zip(fit, u)}

    def cost(u: np.ndarray) -> float:
        nonlocal n_eval
        vals = values_of(u)
        rows = evaluate_targets(params.replace(**vals), targets, supply, dt)
        c = sum((r["residual"] / r["scale"]) ** 2 for r in rows)
        # leaving the unit box is penalised so that Nelder-Mead stays inside the bounds
        c += 1e3 * float(np.sum(np.clip(-u, 0, None) ** 2 + np.clip(u - 1, 0, None) ** 2))
        n_eval += 1
        if progress is not None:
            progress(n_eval, vals, c)
        return c if math.isfinite(c) else 1e12

    axes = [np.linspace(0.0, 1.0, grid) for _ in fit]
    pts = np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(fit), -1).T
    costs = np.array([cost(u) for u in pts])
    u0 = pts[int(np.argmin(costs))]
    res = sopt.minimize(cost, u0, method="Nelder-Mead",
                        options={"xatol": 1e-4, "fatol": 1e-6, "maxfev": 200, "initial_simplex":
                                 np.vstack([u0] + [u0 + np.eye(len(fit))[i] * (0.5 / (grid - 1)) for i in range(len(fit))])})
    vals = values_of(res.x)
    fitted = params.replace(**vals)
    rows = evaluate_targets(fitted, targets, supply, dt)
    c = sum((r["residual"] / r["scale"]) ** 2 for r in rows)
    ok = bool(math.isfinite(c))
    msg = "fit converged" if res.success else f"fit stopped: {res.message}"
    return CalibrationResult(vals, fitted, rows, c, n_eval, time.perf_counter() - t0, ok, msg)
