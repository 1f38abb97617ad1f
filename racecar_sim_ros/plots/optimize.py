"""Pictures of the gear-ratio optimisation (PNG, matplotlib's Agg canvas; no display needed).

* :func:`plot_objective` -- the "graphical method" of the 2023 paper: the objective t(i12) (or a
  speed) over the bounds on a fine batched grid, the evaluated points of the search and the
  optimum marked (for a sprocket result also every tooth pair's ratio).
* :func:`plot_distance_time` -- Figure 5 of the 2025 paper: distance-time curves of the optimum
  against two other ratios (default 3.0 and 5.0) over the drag-race distance.
* :func:`plot_history` -- the paper's Figure 4 as a convergence plot: current and best value and
  x over the evaluations.
* :func:`save_outputs` -- all of the above plus CSV/JSON of a result into a folder.

Figures come from :mod:`racecar_sim_ros.plots.figure` (``Figure`` on ``FigureCanvasAgg``), so
importing this module does not change the process-wide matplotlib backend.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from racecar_sim_ros.analysis.optimize import MultiParamResult, Objective, OptimizationResult, SprocketResult, make_task
from racecar_sim_ros.model import outputs
from racecar_sim_ros.model.params import Car, CarParams
from racecar_sim_ros.model.sim import DEFAULT_DT, Event, MeasuredVoltage, simulate
from racecar_sim_ros.plots.figure import DPI, new_figure, save_figure


def _p(params: CarParams | Car) -> CarParams:
    return params.params if isinstance(params, Car) else params


def objective_curve(params: CarParams | Car, task: str = "time_to_speed", target: float | None = None,
                    bounds: tuple[float, float] = (3.0, 5.0), n: int = 201, parameter: str = "i12",
                    supply: MeasuredVoltage | None = None, dt: float = DEFAULT_DT) -> tuple[np.ndarray, np.ndarray]:
    """(x, objective in the task unit) on ``n`` points over the bounds, in one batch."""
    tk = make_task(task, target)
    obj = Objective(_p(params), tk, (parameter,), supply, dt)
    x = np.linspace(bounds[0], bounds[1], int(n))
    return x, np.asarray(tk.natural(obj(x)), dtype=float)


def plot_objective(result: OptimizationResult, params: CarParams | Car, path: str | Path, *, n: int = 201,
                   curve: tuple[np.ndarray, np.ndarray] | None = None, supply: MeasuredVoltage | None = None,
                   dt: float = DEFAULT_DT) -> Path:
    """t(i12) (or the speed) over the result's bounds with the evaluated points and the optimum."""
    if isinstance(result, MultiParamResult):
        raise ValueError("plot_objective: a multi-parameter result has no single curve; use plot_history")
    lo, hi = result.bounds
    if isinstance(result, SprocketResult) and result.pairs:
        r = [pr.ratio for pr in result.pairs] + [result.continuous_optimum]
        lo, hi = min(lo, min(r)), max(hi, max(r))
    if curve is None:
        curve = objective_curve(params, result.task, result.target, (lo, hi), n, result.parameter, supply, dt)
    x, f = curve
    tk = make_task(result.task, result.target)
    fig = new_figure(8.0, 5.0, DPI)
    ax = fig.add_subplot(1, 1, 1)
    ok = np.isfinite(f)
    ax.plot(x[ok], f[ok], "-", color="0.35", lw=1.2, label=f"{tk.describe()} ({len(x)} simulations)")
    if np.any(~ok):
        ax.plot(x[~ok], np.full(np.sum(~ok), np.nanmax(f[ok]) if np.any(ok) else 0), "x", color="tab:red",
                ms=4, label="target not reached")
    h = result.history
    hx = np.asarray(h.x, dtype=float).reshape(-1)
    hf = np.asarray(h.f, dtype=float)
    good = np.isfinite(hf) & (hx >= lo) & (hx <= hi)
    if isinstance(result, SprocketResult):
        ax.plot(hx[good], hf[good], ".", color="tab:blue", ms=4, label=f"evaluated ratios ({len(hx)})")
        if result.pairs:
            pr = result.pairs[0]
            ax.plot([pr.ratio], [pr.objective], "s", color="tab:green", ms=9,
                    label=f"best pair {pr.z1}/{pr.z2} = {pr.ratio:.4f}: {pr.objective:.4f} {result.objective_unit}")
        if math.isfinite(result.continuous_optimum):
            ax.plot([result.continuous_optimum], [result.continuous_objective], "*", color="tab:red", ms=14,
                    label=f"continuous optimum {result.continuous_optimum:.4f}")
    else:
        ax.plot(hx[good], hf[good], ".", color="tab:blue", ms=5, label=f"{result.method} search ({result.evaluations} evaluations)")
        if result.success:
            ax.plot([result.optimum], [result.objective], "*", color="tab:red", ms=15,
                    label=f"optimum {result.parameter} = {result.optimum:.4f}: {result.objective:.4f} {result.objective_unit}")
            ax.axvline(result.optimum, color="tab:red", lw=0.8, ls=":")
    if math.isfinite(result.objective_at_present) and lo <= result.present <= hi:
        ax.plot([result.present], [result.objective_at_present], "o", mfc="none", color="k", ms=8,
                label=f"present {result.present:.4g}: {result.objective_at_present:.4f} {result.objective_unit}")
    ax.set_xlabel(f"{result.parameter} [-]" if result.parameter == "i12" else result.parameter)
    ax.set_ylabel(f"{'time' if result.objective_unit == 's' else 'speed'} [{result.objective_unit}]")
    ax.set_title(f"Graphical method: {tk.describe()} over {result.parameter} in [{lo:g}, {hi:g}]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return save_figure(fig, path)


def distance_time_curves(params: CarParams | Car, ratios: Iterable[float], distance: float = 100.0,
                         supply: MeasuredVoltage | None = None, dt: float = DEFAULT_DT
                         ) -> list[tuple[float, np.ndarray, np.ndarray, float]]:
    """[(ratio, t, s, finish time or nan)] of a ``distance`` run for each ratio."""
    p = _p(params)
    out = []
    for r in ratios:
        res = simulate(p.replace(i12=float(r)), Event.distance(distance), supply, dt, record_dt=0.01)
        out.append((float(r), res.t, res["s"], res.event_time if res.reached else math.nan))
    return out


def plot_distance_time(params: CarParams | Car, optimum: float, path: str | Path, *,
                       others: Sequence[float] = (3.0, 5.0), distance: float = 100.0,
                       supply: MeasuredVoltage | None = None, dt: float = DEFAULT_DT) -> Path:
    """Figure 5 of the 2025 paper: distance over time for the optimum and two other ratios."""
    curves = distance_time_curves(params, [optimum, *others], distance, supply, dt)
    fig = new_figure(11, 4.8, DPI)
    ax = fig.add_subplot(1, 2, 1)
    az = fig.add_subplot(1, 2, 2)
    t_opt = curves[0][3]
    colors = ["tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange"]
    for k, (r, t, s, te) in enumerate(curves):
        lab = f"i12 = {r:.4g}" + (" (optimum)" if k == 0 else "")
        if math.isfinite(te):
            lab += f": {te:.3f} s" + (f" ({te - t_opt:+.3f} s)" if k and math.isfinite(t_opt) else "")
        else:
            lab += ": not reached"
        for a in (ax, az):
            a.plot(t, s, "-", color=colors[k % len(colors)], lw=1.6 if k == 0 else 1.2, label=lab)
    for a in (ax, az):
        a.axhline(distance, color="k", lw=0.8, ls="--")
        a.set_xlabel("time [s]")
        a.set_ylabel("distance [m]")
        a.grid(True, alpha=0.3)
    finite = [c[3] for c in curves if math.isfinite(c[3])]
    if finite:
        az.set_xlim(min(finite) - 0.6, max(finite) + 0.3)
        az.set_ylim(distance * 0.9, distance * 1.02)
    ax.set_title(f"{distance:g} m: distance-time curves (Figure 5 of the 2025 paper)")
    az.set_title("near the finish")
    ax.legend(fontsize=8, loc="upper left")
    return save_figure(fig, path)


def plot_history(result: OptimizationResult, path: str | Path) -> Path:
    """Current and best objective and x over the evaluations (the paper's Figure 4 as a plot)."""
    h = result.history
    n = np.arange(1, len(h) + 1)
    fig = new_figure(9, 6, DPI)
    a1 = fig.add_subplot(2, 1, 1)
    a2 = fig.add_subplot(2, 1, 2, sharex=a1)
    f = np.where(np.isfinite(h.f), h.f, np.nan)
    a1.plot(n, f, ".", ms=3, color="tab:blue", label="current f")
    a1.plot(n, h.best_f, "-", color="tab:red", label="best f")
    a1.set_ylabel(f"objective [{result.objective_unit}]")
    a1.legend(fontsize=8)
    a1.grid(True, alpha=0.3)
    X = np.asarray(h.x, dtype=float).reshape(len(h), -1)
    B = np.asarray(h.best_x, dtype=float).reshape(len(h), -1)
    for j, name in enumerate(h.names):
        a2.plot(n, X[:, j], ".", ms=3, label=f"current {name}")
        a2.plot(n, B[:, j], "-", label=f"best {name}")
    a2.set_xlabel("evaluation")
    a2.set_ylabel("x")
    a2.legend(fontsize=8, ncol=2)
    a2.grid(True, alpha=0.3)
    a1.set_title(f"{result.method}: {result.evaluations} evaluations, {result.wall_time:.2f} s")
    return save_figure(fig, path)


def save_outputs(result: OptimizationResult, params: CarParams | Car, folder: str | Path, *,
                 prefix: str = "optimize", plots: bool = True, supply: MeasuredVoltage | None = None,
                 dt: float = DEFAULT_DT, n_curve: int = 201) -> list[Path]:
    """Write ``<prefix>.json`` (result + history), ``<prefix>_history.csv``, for sprockets
    ``<prefix>_pairs.csv``, and the PNGs (objective curve, history, and for the distance tasks
    the distance-time curves of the optimum against 3.0 and 5.0)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    p = folder / f"{prefix}.json"
    outputs.write_text(p, result.to_json(with_history=True))
    out.append(p)
    p = folder / f"{prefix}_history.csv"
    outputs.write_text(p, result.history.to_csv())
    out.append(p)
    if isinstance(result, SprocketResult):
        p = folder / f"{prefix}_pairs.csv"
        outputs.write_text(p, result.pairs_csv())
        out.append(p)
    if plots and len(result.history):
        out.append(plot_history(result, folder / f"{prefix}_history.png"))
        if not isinstance(result, MultiParamResult):
            out.append(plot_objective(result, params, folder / f"{prefix}_curve.png", n=n_curve, supply=supply, dt=dt))
            if result.success and result.parameter == "i12" and result.task in ("time_over_distance", "speed_at_distance"):
                out.append(plot_distance_time(params, result.optimum, folder / f"{prefix}_distance_time.png",
                                              distance=result.target, supply=supply, dt=dt))
    return out
