"""The published figures a model structure is fitted to or predicts, and how the model gives each.

Every figure has the paper's value (from :mod:`racecar_sim_ros.model.published`), a tolerance
(what counts as reproduced; the normalised residual is (model - paper) / tolerance) and a group
that says what has to run for it:

* ``40``: the exact 0 -> 40 km/h optimum search (:func:`~racecar_sim_ros.analysis.calibration.scan_optimum`);
* ``100``: the 100 m optimum search and the runs at i12 = 3.0 and 5.0 (Figure 5's margins);
* ``screen``: the filtering process on the car as Table 1 gives it (i12 = 4, 0 -> 40 km/h):
  Table A1's ranking against the paper's (Spearman, :func:`~racecar_sim_ros.analysis.sensitivity.compare_published`),
  the kept set, and Figure 6's speed band (the Gaussian propagation of the Table 1 uncertainties,
  relative, over 1..40 km/h; the paper: "5 to 9 %").
* ``screen_t``: the same screen with the time to 40 km/h as the output (not scored; shown because
  the paper's Table A1 magnitudes match the time better than the speed at t*, see below).

How the screen figures follow the paper (Section 4.2, Tables A1/A2): x_i <- 1.05 x_i one at a
time (forward difference), mu_s and mu_c moved together, the car at Table 1's i12 = 4 with its
calibrated battery, A1 = |y_i - y_0| / y_0 in %; y = the speed at the moment the nominal run
reaches 40 km/h (the paper's words, "the simulated maximum vehicle speed (40 km/h)"). The paper
gives no threshold for its kept set: it is its top 8 by A1 (R_r 0.294 % kept, m_b 0.232 % not).
So ``kept`` (scored) is the number of the published kept inputs among our top 8 by A1 -- the
ranking the paper filters by, independent of the A1 magnitudes; ``kept_thr`` is the count in the
screen's own kept set (A1 >= 0.25 %, a threshold that sits between the paper's own values and so
also asks for the paper's magnitudes; shown, not scored). ``a1_ratio`` is the median of our A1
over the paper's: with the speed at t* today's model gives about 0.5, with the time to 40 km/h
about 1.0 for the small resistive inputs (R_s, R_r, R_wire, rolling, drag, i12, m_f).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Iterable, Mapping

import numpy as np

from racecar_sim_ros.analysis.calibration import scan_optimum
from racecar_sim_ros.analysis.model_study.structures import StudyError
from racecar_sim_ros.analysis.sensitivity import compare_published, screen
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.params import Car, CarParams
from racecar_sim_ros.model.published import published_a1_a2, published_figures, published_kept
from racecar_sim_ros.model.sim import DEFAULT_DT, Event, event_times

E40 = Event.speed_kmh(40.0)
E100 = Event.distance(100.0)


@dataclass(frozen=True)
class FigureSpec:
    """One published figure: its key, what it is, the paper's value and what counts as reproduced."""

    key: str
    label: str
    unit: str
    published: float  # nan: the paper gives none (shown, never scored)
    tolerance: float  # residual that counts as one unit of error (the target)
    group: str  # "40", "100", "screen" or "screen_t": what must run to get it
    fittable: bool = True  # a smooth function of the free parameters (ranks and counts are not)
    scored: bool = True  # counts in the prediction error
    paper_text: str = ""  # how the paper states it ("about 0.3 s")


@lru_cache(maxsize=None)
def figure_specs() -> tuple[FigureSpec, ...]:
    """Every figure, in the order of the tables."""
    pub = published_figures()
    a1 = {n: a for n, a, _ in published_a1_a2()}
    rank_ub = 1 + sum(1 for v in a1.values() if v > a1["U_brush"])
    kept = published_kept()
    band = pub.band_pct
    return (
        FigureSpec("opt40", "optimum i12, 0 -> 40 km/h", "-", pub.i12_40kmh, 0.05, "40"),
        FigureSpec("t40", "time at that optimum", "s", pub.t_40kmh, 0.05, "40"),
        FigureSpec("opt100", "optimum i12, 100 m", "-", pub.i12_100m, 0.1, "100"),
        FigureSpec("gap", "100 m optimum minus 40 km/h optimum", "-", pub.i12_100m - pub.i12_40kmh, 0.1, "100",
                   paper_text=f"{pub.i12_100m - pub.i12_40kmh:+.3f} (below)"),
        FigureSpec("loss3", "100 m time lost at i12 = 3.0", "s", pub.dt_100m_3_and_5, 0.1, "100",
                   paper_text=f"about {pub.dt_100m_3_and_5:g} s"),
        FigureSpec("loss5", "100 m time lost at i12 = 5.0", "s", pub.dt_100m_3_and_5, 0.1, "100",
                   paper_text=f"about {pub.dt_100m_3_and_5:g} s"),
        FigureSpec("t100", "100 m time at its optimum", "s", math.nan, math.inf, "100", fittable=False, scored=False,
                   paper_text="about 10 s"),
        FigureSpec("spearman", "Table A1 ranking (Spearman rho)", "-", 1.0, 0.1, "screen", fittable=False,
                   paper_text="1 (the paper's own)"),
        FigureSpec("kept", f"published kept inputs in our top {len(kept)} by A1 (of {len(kept)})", "-",
                   float(len(kept)), 1.0, "screen", fittable=False, paper_text=", ".join(kept)),
        FigureSpec("kept_thr", f"published kept inputs with our A1 >= threshold (of {len(kept)})", "-",
                   float(len(kept)), 1.0, "screen", fittable=False, scored=False),
        FigureSpec("kept_extra", "inputs with our A1 >= threshold that the paper does not keep", "-", 0.0, 1.0,
                   "screen", fittable=False, scored=False),
        FigureSpec("rank_U_brush", "rank of U_brush in Table A1", "-", float(rank_ub), 2.0, "screen", fittable=False,
                   scored=False),
        FigureSpec("a1_ratio", "median of our Table A1 over the paper's", "-", 1.0, 0.2, "screen", fittable=False,
                   scored=False),
        FigureSpec("band_lo", "speed band over 1..40 km/h, lowest (Figure 6)", "%", band[0], 1.0, "screen"),
        FigureSpec("band_hi", "speed band over 1..40 km/h, highest (Figure 6)", "%", band[1], 1.0, "screen"),
        FigureSpec("spearman_t", "Table A1 ranking, output = time to 40 km/h (Spearman rho)", "-", 1.0, 0.1,
                   "screen_t", fittable=False, scored=False),
        FigureSpec("kept_t", f"published kept inputs in our top {len(kept)}, output = time to 40 km/h", "-",
                   float(len(kept)), 1.0, "screen_t", fittable=False, scored=False),
        FigureSpec("kept_thr_t", "published kept inputs with A1 >= threshold, output = time to 40 km/h", "-",
                   float(len(kept)), 1.0, "screen_t", fittable=False, scored=False),
        FigureSpec("a1_ratio_t", "median of our Table A1 over the paper's, output = time to 40 km/h", "-", 1.0, 0.2,
                   "screen_t", fittable=False, scored=False),
    )


def spec(key: str) -> FigureSpec:
    for s in figure_specs():
        if s.key == key:
            return s
    raise StudyError(f"figure {key!r} is unknown; allowed: {', '.join(s.key for s in figure_specs())}")


def parse_fit(text: str | None) -> tuple[str, ...]:
    """``--fit opt40,t40`` as keys ("none" or "": fit nothing, evaluate the car as it is)."""
    if text is None:
        return ("opt40", "t40")
    keys = tuple(s.strip() for s in text.split(",") if s.strip() and s.strip() != "none")
    for k in keys:
        if not spec(k).fittable:
            fit = ", ".join(s.key for s in figure_specs() if s.fittable)
            raise StudyError(f"--fit: figure {k!r} cannot be fitted (a rank or a count); fittable: {fit}")
    if len(set(keys)) != len(keys):
        raise StudyError(f"--fit: {text!r} names a figure twice")
    return keys


@dataclass(frozen=True)
class FigureSettings:
    """How the figures are computed: integration step (s), i12 bounds of the searches and their
    tolerance in i12 (finer than the calibration's 1e-3: the fit differentiates the optimum)."""

    dt: float = DEFAULT_DT
    i12_bounds: tuple[float, float] = (3.0, 5.0)
    tol_i12: float = 2e-4
    threshold_pct: float = 0.25  # the screen's kept threshold (A1 >= this, %)


@dataclass
class Evaluation:
    """The model's figures for one car: ``values`` (key -> value, nan where not computed or not
    reached) and what the screen said (``kept``: A1 >= threshold, ``top``: our top 8 by A1, ``a1``:
    our Table A1 by input)."""

    values: dict[str, float]
    kept: list[str] = dataclasses.field(default_factory=list)  # the screen's kept set (A1 >= threshold)
    top: list[str] = dataclasses.field(default_factory=list)  # our top len(published kept) inputs by A1
    a1: dict[str, float] = dataclasses.field(default_factory=dict)


def _group_40(params: CarParams, s: FigureSettings) -> dict[str, float]:
    x, t = scan_optimum(params, E40, *s.i12_bounds, dt=s.dt, tol=s.tol_i12)
    return {"opt40": x, "t40": t}


def _group_100(params: CarParams, s: FigureSettings) -> dict[str, float]:
    x, t = scan_optimum(params, E100, *s.i12_bounds, dt=s.dt, tol=s.tol_i12)
    t3, t5 = event_times(params, E100, [3.0, 5.0], dt=s.dt)
    return {"opt100": x, "t100": t, "loss3": float(t3) - t, "loss5": float(t5) - t}


def _screen_figures(car: Car, s: FigureSettings, output: str) -> tuple[dict[str, float], list[str], list[str],
                                                                      dict[str, float]]:
    """Spearman, kept (top 8 by A1), kept_thr (A1 >= threshold), kept_extra, U_brush's rank, the A1
    ratio and the band of the screen with ``output``; the kept set, our top 8, our Table A1 by input."""
    res = screen(car, dt=s.dt, threshold_pct=s.threshold_pct, output=output)
    cmp_ = compare_published(res)
    lo, hi = res.band.relative_range() if res.band is not None else (math.nan, math.nan)
    pk = set(cmp_.kept_published)
    pub = {n: a for n, a, _ in published_a1_a2()}
    ratio = [r.a1_pct / pub[r.name] for r in res.rows if pub.get(r.name, 0.0) > 0]
    vals = dict(spearman=cmp_.spearman_rho, kept=float(len(cmp_.top_overlap)), kept_thr=float(cmp_.overlap_count),
                kept_extra=float(sum(1 for n in res.kept if n not in pk)),
                rank_U_brush=float(next(r.rank_ours for r in cmp_.rows if r.name == "U_brush")),
                a1_ratio=float(np.median(ratio)) if ratio else math.nan, band_lo=lo, band_hi=hi)
    top = [r.name for r in res.rows][:len(cmp_.kept_published)]  # rows are in our rank order
    return vals, list(res.kept), top, {r.name: r.a1_pct for r in res.rows}


def _group_screen(car: Car, s: FigureSettings, ev: Evaluation) -> None:
    vals, ev.kept, ev.top, ev.a1 = _screen_figures(car, s, "speed_at_t_star")
    ev.values.update(vals)


def _group_screen_t(car: Car, s: FigureSettings, ev: Evaluation) -> None:
    """The screen on the time to 40 km/h (shown only: a failure leaves these figures nan)."""
    try:
        vals, _, _, _ = _screen_figures(car, s, "event_time")
    except RacecarError:
        return
    ev.values.update(spearman_t=vals["spearman"], kept_t=vals["kept"], kept_thr_t=vals["kept_thr"],
                     a1_ratio_t=vals["a1_ratio"])


def evaluate(car: Car, keys: Iterable[str] | None = None, settings: FigureSettings | None = None) -> Evaluation:
    """The figures ``keys`` (None: all) of ``car`` (params already with the structure and the free values).

    A search that finds no ratio completing the event gives nan (and inf for its time)."""
    s = settings or FigureSettings()
    keys = [f.key for f in figure_specs()] if keys is None else list(keys)
    groups = {spec(k).group for k in keys} | ({"40"} if "gap" in keys else set())
    ev = Evaluation({k: math.nan for k in keys})
    if "40" in groups:
        ev.values.update(_group_40(car.params, s))
    if "100" in groups:
        ev.values.update(_group_100(car.params, s))
        ev.values["gap"] = ev.values["opt100"] - ev.values["opt40"]
    if "screen" in groups:
        _group_screen(car, s, ev)
    if "screen_t" in groups:
        _group_screen_t(car, s, ev)
    ev.values = {k: float(ev.values[k]) for k in keys}
    return ev


def residuals(values: Mapping[str, float], keys: Iterable[str]) -> np.ndarray:
    """(model - paper) / tolerance of ``keys`` (inf where the model gave no value, nan where the
    paper gives none)."""
    out = []
    for k in keys:
        f = spec(k)
        if not (math.isfinite(f.published) and math.isfinite(f.tolerance)):
            out.append(math.nan)
            continue
        r = (values.get(k, math.nan) - f.published) / f.tolerance
        out.append(r if math.isfinite(r) else math.inf)
    return np.array(out, dtype=float)


def rms(r: np.ndarray) -> float:
    """Root mean square of normalised residuals (nan for none)."""
    return float(np.sqrt(np.mean(np.square(r)))) if r.size else math.nan
