"""The optimum on a car against the published figures of the 2025 paper (model.published)."""
from __future__ import annotations

import math
from typing import Any, Mapping

from racecar_sim_ros.analysis.optimize.annealing import AnnealingOptions
from racecar_sim_ros.analysis.optimize.checks import as_params
from racecar_sim_ros.analysis.optimize.gear_ratio import optimize_gear_ratio
from racecar_sim_ros.analysis.optimize.objective import Objective
from racecar_sim_ros.analysis.optimize.results import ProgressCallback
from racecar_sim_ros.analysis.optimize.task import make_task
from racecar_sim_ros.model.params import Car, CarParams, load_car
from racecar_sim_ros.model.published import published_figures
from racecar_sim_ros.model.sim import DEFAULT_DT


def compare_published(params: CarParams | Car | None = None, *, annealing: bool = True, seed: int = 0,
                      dt: float = DEFAULT_DT, progress: ProgressCallback | None = None) -> dict[str, Any]:
    """Optimum on a car (default: the calibrated default car) against the published figures.

    0 -> 40 km/h and 100 m, bounds 3..5 (exact; annealing from 3.5 with ``seed`` as the
    published simulannealbnd run), plus the 100 m times at 3.0 and 5.0. Returns the rows.
    """
    p = as_params(params) if params is not None else load_car().params
    pub = published_figures()
    r40 = optimize_gear_ratio(p, "time_to_speed", 40 / 3.6, (3.0, 5.0), "exact", dt=dt, progress=progress)
    r100 = optimize_gear_ratio(p, "time_over_distance", 100.0, (3.0, 5.0), "exact", dt=dt, progress=progress)
    obj = Objective(p, make_task("time_over_distance", 100.0), dt=dt)
    t3, t5 = obj([3.0, 5.0])
    rows = [
        ("optimal i12, 0 -> 40 km/h (exact)", pub.i12_40kmh, r40.optimum, "-"),
        ("minimum time 0 -> 40 km/h", pub.t_40kmh, r40.objective, "s"),
        ("optimal i12, 100 m (exact)", pub.i12_100m, r100.optimum, "-"),
        ("100 m time at the optimum", math.nan, r100.objective, "s"),
        ("100 m: t(3.0) - t(optimum)", pub.dt_100m_3_and_5, t3 - r100.objective, "s"),
        ("100 m: t(5.0) - t(optimum)", pub.dt_100m_3_and_5, t5 - r100.objective, "s"),
    ]
    res = {"r40": r40, "r100": r100, "t100_3": float(t3), "t100_5": float(t5)}
    if annealing:
        ra = optimize_gear_ratio(p, "time_to_speed", 40 / 3.6, (3.0, 5.0), "annealing", dt=dt, progress=progress,
                                 annealing=AnnealingOptions(seed=seed, x0=3.5))
        rows.insert(2, ("optimal i12, 0 -> 40 km/h (annealing, x0 3.5)", pub.i12_40kmh, ra.optimum, "-"))
        res["r40_annealing"] = ra
    res["rows"] = rows
    res["params"] = p
    return res


def format_comparison(res: Mapping[str, Any]) -> str:
    """The rows of :func:`compare_published` as a table (published, ours, residual) and the summaries."""
    p = res["params"]
    lines = [f"car: R_batt = {p.R_batt:g} ohm, I_max = {p.I_max:g} A (from the car file), bounds 3..5",
             f"{'quantity':<48} {'published':>10} {'ours':>10} {'residual':>10}"]
    for name, pub, ours, unit in res["rows"]:
        resid = ours - pub if math.isfinite(pub) else math.nan
        pubs = f"{pub:10.3f}" if math.isfinite(pub) else f"{'-':>10}"
        rs = f"{resid:+10.3f}" if math.isfinite(resid) else f"{'-':>10}"
        lines.append(f"{name + ' [' + unit + ']':<48} {pubs} {ours:10.4f} {rs}")
    for key in ("r40", "r100", "r40_annealing"):
        if key in res:
            lines.append(f"  {res[key].summary()}")
    return "\n".join(lines)
