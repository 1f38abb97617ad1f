"""PNG figures of the filtering process (Agg backend; no display, no pyplot global state).

* :func:`plot_band`       -- Figure 6: nominal speed with the Gaussian uncertainty band, and the
  relative band against speed with the published band over 1..40 km/h (the paper's "5 to 9 %",
  from :func:`~racecar_sim_ros.model.published.published_figures`; optionally the Monte Carlo
  band on top);
* :func:`plot_a1`         -- Figure 7: Table A1 bars (output change for a delta input change);
* :func:`plot_a2`         -- Figure 8: Table A2 bars (allowed input uncertainty) with the present one;
* :func:`plot_comparison` -- ours against the published A1/A2, rank scatter, rho and kept overlap;
* :func:`plot_monte_carlo`, :func:`plot_morris`, :func:`plot_sobol`;
* :func:`save_all`        -- every figure that applies into a folder.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from racecar_sim_ros.model.published import published_figures
from racecar_sim_ros.plots.figure import log_axis, save_figure

if TYPE_CHECKING:  # pragma: no cover
    from racecar_sim_ros.analysis.sensitivity import (MonteCarloResult, MorrisResult, PublishedComparison,
                                                      ScreenResult, SobolResult)

KMH = 3.6
PAPER = "paper"  # plot_band's published_pct: the paper's band (published_figures().band_pct)


def _save(fig: Figure, path: str | Path) -> Path:
    FigureCanvasAgg(fig)
    return save_figure(fig, path, dpi=110, tight=False)


def _finish(fig: Figure, ax, path: str | Path, title: str, grid_axis: str | None = "y",
            grid_which: str = "major", legend: bool = True) -> Path:
    """Title (9 pt), grid, legend (8 pt), tight layout; saved as PNG to ``path``."""
    ax.set_title(title, fontsize=9)
    if grid_axis is not None:
        ax.grid(axis=grid_axis, alpha=0.3, which=grid_which)
    if legend:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_band(result: "ScreenResult", path: str | Path, mc: "MonteCarloResult | None" = None,
              published_pct: tuple[float, float] | str | None = PAPER) -> Path:
    """Figure 6 to ``path``; ``published_pct``: the published band (%) to shade over 1..40 km/h,
    ``PAPER`` for the paper's, None for none."""
    if published_pct == PAPER:
        published_pct = published_figures().band_pct
    b = result.band
    if b is None:
        raise ValueError("plot_band: this screen has no band (the model gives none)")
    fig = Figure(figsize=(11, 4.4))
    ax1, ax2 = fig.subplots(1, 2)
    t = np.concatenate(([0.0], b.t))
    v = np.concatenate(([0.0], b.v)) * KMH
    dv = np.concatenate(([0.0], b.dv)) * KMH
    ax1.plot(t, v, color="k", lw=1.5, label="nominal")
    ax1.fill_between(t, v - dv, v + dv, color="tab:blue", alpha=0.3, label="± Δv (Gaussian, all inputs)")
    if mc is not None and mc.band_std is not None:
        s = np.concatenate(([0.0], mc.band_std)) * KMH
        ax1.plot(t, v - s, "--", color="tab:red", lw=1, label="± σ Monte Carlo")
        ax1.plot(t, v + s, "--", color="tab:red", lw=1)
    ax1.set_xlabel("time t [s]")
    ax1.set_ylabel("speed v [km/h]")
    ax1.set_title("Figure 6: simulated speed with its uncertainty")
    ax1.grid(alpha=0.3)
    ax1.legend(loc="upper left", fontsize=8)
    sel = b.v > 0
    ax2.plot(b.v[sel] * KMH, b.rel_pct[sel], color="tab:blue", label="Δv/v, all inputs")
    with np.errstate(divide="ignore", invalid="ignore"):
        ax2.plot(b.v[sel] * KMH, (b.dv_kept / b.v * 100)[sel], ":", color="tab:green", label="Δv/v, kept inputs")
        if mc is not None and mc.band_std is not None:
            ax2.plot(b.v[sel] * KMH, (mc.band_std / b.v * 100)[sel], "--", color="tab:red", label="σ/v, Monte Carlo")
    if published_pct is not None:
        ax2.fill_between([1, 40], [published_pct[0]] * 2, [published_pct[1]] * 2, color="0.6", alpha=0.3,
                         label=f"published {published_pct[0]:g}–{published_pct[1]:g} %")
    lo, hi = b.relative_range()
    ax2.set_title(f"relative speed uncertainty (1–40 km/h: {lo:.2f}–{hi:.2f} %)")
    ax2.set_xlabel("speed v [km/h]")
    ax2.set_ylabel("Δv / v [%]")
    ax2.set_xlim(0, max(41.0, float(b.v.max() * KMH)))
    top = np.nanmax(b.rel_pct[(b.v * KMH >= 1)]) if np.any(b.v * KMH >= 1) else 10
    ax2.set_ylim(0, max(12.0, 1.2 * float(top)))
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_a1(result: "ScreenResult", path: str | Path) -> Path:
    names = result.names
    a1 = np.array([r.a1_pct for r in result.rows])
    kept = np.array([r.kept for r in result.rows])
    fig = Figure(figsize=(11, 4.6))
    ax = fig.subplots()
    x = np.arange(len(names))
    ax.bar(x, np.maximum(a1, 1e-6), color=np.where(kept, "tab:orange", "tab:blue"))
    log_axis(ax)
    if not result.top_k:
        ax.axhline(result.threshold_pct, color="k", ls="--", lw=1, label=f"threshold {result.threshold_pct:g} %")
        ax.legend(fontsize=8)
    ax.set_xticks(x, names, rotation=70, fontsize=8)
    ax.set_ylabel(f"A1: output change for +{result.delta * 100:g} % input [%]")
    return _finish(fig, ax, path, f"Figure 7 (Table A1): {result.output}; kept (orange): {', '.join(result.kept)}",
                   grid_which="both", legend=False)


def plot_a2(result: "ScreenResult", path: str | Path) -> Path:
    rows = sorted(result.rows, key=lambda r: r.a2_pct)
    names = [r.name for r in rows]
    a2 = np.array([r.a2_pct for r in rows])
    present = np.array([r.uncertainty_rel_pct for r in rows])
    within = np.array([r.within_allowed for r in rows])
    fig = Figure(figsize=(11, 4.6))
    ax = fig.subplots()
    x = np.arange(len(names))
    ax.bar(x, np.where(np.isfinite(a2), a2, np.nan), color=np.where(within, "tab:blue", "tab:red"),
           label="A2: allowed input uncertainty")
    ax.plot(x, np.maximum(present, 1e-6), "k_", ms=14, mew=2, label="present (Table 1) uncertainty")
    log_axis(ax)
    for i in np.flatnonzero(~np.isfinite(a2)):  # no effect on the output: any uncertainty is allowed
        ax.text(i, max(present[i], 1e-6) * 2, "∞", ha="center", va="bottom", fontsize=11)
    ax.set_xticks(x, names, rotation=70, fontsize=8)
    ax.set_ylabel("relative input uncertainty [%]")
    return _finish(fig, ax, path, f"Figure 8 (Table A2): allowed uncertainty for an output share "
                   f"b = {result.budget_per_input * 100:.3g} % (red: present uncertainty exceeds it)", grid_which="both")


def plot_comparison(cmp: "PublishedComparison", path: str | Path) -> Path:
    rows = cmp.rows
    names = [r.name for r in rows]
    fig = Figure(figsize=(13, 5))
    ax1, ax2 = fig.subplots(1, 2, gridspec_kw={"width_ratios": [2.2, 1]})
    x = np.arange(len(rows))
    w = 0.4
    ax1.bar(x - w / 2, [max(r.a1_published_pct, 1e-6) for r in rows], w, color="0.55", label="published")
    ax1.bar(x + w / 2, [max(r.a1_ours_pct, 1e-6) for r in rows], w, color="tab:blue", label="this model")
    for i, r in enumerate(rows):
        if r.kept_published:
            ax1.text(i - w / 2, r.a1_published_pct * 1.15, "P", ha="center", fontsize=7)
        if r.kept_ours:
            ax1.text(i + w / 2, max(r.a1_ours_pct, 1e-6) * 1.15, "K", ha="center", fontsize=7, color="tab:blue")
    log_axis(ax1)
    ax1.set_xticks(x, names, rotation=70, fontsize=8)
    ax1.set_ylabel("A1 [%]  (A2 = 10/A1 at δ = 5 %, b = 2 %)")
    ax1.set_title("Table A1 side by side (P: published kept, K: our kept)", fontsize=9)
    ax1.grid(axis="y", alpha=0.3, which="both")
    ax1.legend(fontsize=8)
    ro = [r.rank_ours for r in rows]
    rp = [r.rank_published for r in rows]
    ax2.scatter(rp, ro, c=["tab:orange" if r.kept_published else "tab:blue" for r in rows], s=18)
    for r in rows:
        ax2.annotate(r.name, (r.rank_published, r.rank_ours), fontsize=6, xytext=(2, 2), textcoords="offset points")
    n = len(rows)
    ax2.plot([1, n], [1, n], "k:", lw=1)
    ax2.set_xlabel("published rank")
    ax2.set_ylabel("our rank")
    return _finish(fig, ax2, path, f"Spearman ρ = {cmp.spearman_rho:.3f}; kept overlap {cmp.overlap_count}/"
                   f"{len(cmp.kept_published)} (Jaccard {cmp.jaccard:.2f})", grid_axis="both", legend=False)


def plot_monte_carlo(mc: "MonteCarloResult", path: str | Path) -> Path:
    fig = Figure(figsize=(6.5, 4.4))
    ax = fig.subplots()
    ax.hist(mc.y, bins=60, density=True, color="tab:blue", alpha=0.6, label=f"Monte Carlo, M = {mc.n_samples}")
    xs = np.linspace(mc.y.min(), mc.y.max(), 300)
    s = mc.linear_delta_y
    ax.plot(xs, np.exp(-0.5 * ((xs - mc.y0) / s) ** 2) / (s * np.sqrt(2 * np.pi)), "k", label="Gaussian (linear)")
    for v, st in ((mc.ci_low, "tab:red"), (mc.ci_high, "tab:red")):
        ax.axvline(v, color=st, ls="--", lw=1)
    for v in (mc.linear_ci_low, mc.linear_ci_high):
        ax.axvline(v, color="k", ls=":", lw=1)
    ax.set_xlabel(f"{mc.output} [{mc.output_unit}]")
    ax.set_ylabel("density")
    return _finish(fig, ax, path, f"std MC {mc.std:.4g} vs linear {s:.4g} ({mc.std_rel_diff * 100:.1f} %); "
                   f"{'validated' if mc.jcgm_validated else 'not validated'} (JCGM 101)", grid_axis=None)


def plot_morris(m: "MorrisResult", path: str | Path) -> Path:
    fig = Figure(figsize=(7, 5))
    ax = fig.subplots()
    ax.scatter(m.mu_star, m.sigma, s=16)
    for n, a, b in zip(m.names, m.mu_star, m.sigma):
        ax.annotate(n, (a, b), fontsize=7, xytext=(2, 2), textcoords="offset points")
    top = float(max(m.mu_star.max(), m.sigma.max(), 1e-300))
    ax.plot([0, top], [0, 0.5 * top], "k:", lw=1, label="σ = μ*/2")
    ax.set_xscale("symlog", linthresh=top * 1e-4)
    ax.set_yscale("symlog", linthresh=top * 1e-4)
    ax.set_xlabel(f"μ* [{m.output_unit} per range]")
    ax.set_ylabel(f"σ [{m.output_unit} per range]")
    return _finish(fig, ax, path, f"Morris elementary effects ({m.trajectories} trajectories, {m.n_runs} runs)",
                   grid_axis="both")


def plot_sobol(s: "SobolResult", path: str | Path) -> Path:
    order = [s.names.index(n) for n in s.ranking]
    fig = Figure(figsize=(11, 4.4))
    ax = fig.subplots()
    x = np.arange(len(order))
    w = 0.4
    ax.bar(x - w / 2, s.S1[order], w, yerr=s.S1_conf[order], label="S1 (first order)")
    ax.bar(x + w / 2, s.ST[order], w, yerr=s.ST_conf[order], label="ST (total)")
    ax.set_xticks(x, [s.names[j] for j in order], rotation=70, fontsize=8)
    ax.set_ylabel("Sobol index")
    return _finish(fig, ax, path, f"Sobol indices ({s.distribution}, N = {s.n_base}, {s.n_runs} runs); "
                   "ST − S1 = interactions")


def save_all(out_dir: str | Path, result: "ScreenResult", comparison: "PublishedComparison | None" = None,
             mc: "MonteCarloResult | None" = None, morris: "MorrisResult | None" = None,
             sobol: "SobolResult | None" = None) -> list[Path]:
    d = Path(out_dir)
    out = []
    if result.band is not None:
        out.append(plot_band(result, d / "fig6_speed_band.png", mc))
    out.append(plot_a1(result, d / "fig7_a1.png"))
    out.append(plot_a2(result, d / "fig8_a2.png"))
    if comparison is not None:
        out.append(plot_comparison(comparison, d / "compare_published.png"))
    if mc is not None:
        out.append(plot_monte_carlo(mc, d / "monte_carlo.png"))
    if morris is not None:
        out.append(plot_morris(morris, d / "morris.png"))
    if sobol is not None:
        out.append(plot_sobol(sobol, d / "sobol.png"))
    return out
