"""PNG figures of the model-structure study (:mod:`racecar_sim_ros.analysis.model_study`).

* :func:`plot_ranking`   -- prediction error per structure (best first) with its fit error and its
  number of free parameters; the line at 1 is "every predicted figure at its tolerance";
* :func:`plot_residuals` -- the normalised residual (model - paper) / tolerance of every figure of
  every structure (fitted figures marked *), clipped at +-3;
* :func:`plot_figures`   -- per figure, each structure's value against the paper's and its tolerance;
* :func:`save_all`       -- all three into a folder.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from racecar_sim_ros.plots.figure import new_figure, save_figure

if TYPE_CHECKING:  # pragma: no cover
    from racecar_sim_ros.analysis.model_study import StudyResult

CLIP = 3.0  # |normalised residual| shown at most


def _label(r) -> str:
    return f"{r.rank}. {r.name} ({r.n_free} free)"


def plot_ranking(result: "StudyResult", path: str | Path) -> Path:
    """Horizontal bars: prediction error (RMS of normalised residuals) per structure, fit error as dots."""
    rows = result.rows
    fig = new_figure(8.0, 1.2 + 0.28 * len(rows))
    ax = fig.add_subplot(1, 1, 1)
    y = np.arange(len(rows))[::-1]
    pred = np.array([r.predicted_error if not r.failed and math.isfinite(r.predicted_error) else np.nan for r in rows])
    top = np.nanmax(pred) if np.isfinite(pred).any() else 1.0
    bars = np.where(np.isfinite(pred), pred, np.nan)  # a failed structure has no bar
    ax.barh(y, bars, color=["tab:grey" if r.failed else "tab:blue" for r in rows], label="prediction error")
    fit = np.array([r.fitted_error if math.isfinite(r.fitted_error) else np.nan for r in rows])
    if np.isfinite(fit).any():
        ax.plot(fit, y, "o", color="tab:orange", ms=4, label="fit error")
    for yi, r in zip(y, rows):
        if r.failed:
            ax.text(0.02 * top, yi, "failed: " + r.reason[:70], va="center", fontsize=7, color="tab:red")
    ax.axvline(1.0, color="k", lw=0.8, ls="--", label="tolerance")
    if np.nanmax(np.r_[pred, fit, 1.0]) > 20:
        ax.set_xscale("log")
    ax.set_yticks(y, [_label(r) for r in rows], fontsize=7)
    ax.set_xlabel("RMS of (model - paper) / tolerance")
    ax.set_title(f"model structures ranked by prediction error (fitted on {', '.join(result.fit_keys) or 'nothing'})",
                 fontsize=9)
    ax.grid(axis="x", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    return save_figure(fig, path)


def plot_residuals(result: "StudyResult", path: str | Path) -> Path:
    """Heat map: normalised residual of every figure (columns) of every structure (rows)."""
    from racecar_sim_ros.analysis.model_study.figures import residuals, spec

    keys = [k for k in result.keys if math.isfinite(spec(k).published)]
    rows = result.rows
    R = np.array([residuals(r.figures, keys) if not r.failed else np.full(len(keys), np.nan) for r in rows])
    fig = new_figure(1.6 + 0.62 * len(keys), 1.4 + 0.28 * len(rows))
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(np.clip(np.where(np.isfinite(R), R, np.nan), -CLIP, CLIP), cmap="RdBu_r", vmin=-CLIP, vmax=CLIP,
                   aspect="auto")
    for i in range(R.shape[0]):
        for j in range(R.shape[1]):
            v = R[i, j]
            txt = "-" if np.isnan(v) else ("inf" if np.isinf(v) else f"{v:.1f}")
            ax.text(j, i, txt, ha="center", va="center", fontsize=6, color="w" if abs(v) > 2 else "k")
    ax.set_xticks(range(len(keys)), [k + ("*" if k in result.fit_keys else "") for k in keys], rotation=45,
                  ha="right", fontsize=7)
    ax.set_yticks(range(len(rows)), [_label(r) for r in rows], fontsize=7)
    ax.set_title("(model - paper) / tolerance (* = fitted; |x| <= 1 reproduces the figure)", fontsize=9)
    fig.colorbar(im, ax=ax, shrink=0.8)
    return save_figure(fig, path)


def plot_figures(result: "StudyResult", path: str | Path) -> Path:
    """Small multiples: per figure the structures' values (rank order) against the paper's +- tolerance."""
    from racecar_sim_ros.analysis.model_study.figures import spec

    keys = list(result.keys)
    ncol = 3
    nrow = max(1, math.ceil(len(keys) / ncol))
    fig = new_figure(11.0, 2.4 * nrow)
    x = np.arange(1, len(result.rows) + 1)
    for n, k in enumerate(keys):
        ax = fig.add_subplot(nrow, ncol, n + 1)
        f = spec(k)
        v = np.array([r.figures.get(k, np.nan) if not r.failed else np.nan for r in result.rows], float)
        ax.plot(x, np.where(np.isfinite(v), v, np.nan), "o", ms=3, color="tab:orange" if k in result.fit_keys else "tab:blue")
        if math.isfinite(f.published):
            ax.axhline(f.published, color="k", lw=0.8)
            if math.isfinite(f.tolerance):
                ax.axhspan(f.published - f.tolerance, f.published + f.tolerance, color="k", alpha=0.08)
        ax.set_title(f"{k}{' (fitted)' if k in result.fit_keys else ''}: {f.label}", fontsize=7)
        ax.set_ylabel(f.unit, fontsize=7)
        ax.tick_params(labelsize=6)
        ax.grid(alpha=0.3)
    fig.supxlabel("structure rank (best prediction first); line and band: the paper's value +- tolerance", fontsize=8)
    return save_figure(fig, path)


def save_all(result: "StudyResult", out: str | Path) -> list[Path]:
    out = Path(out)
    return [plot_ranking(result, out / "ranking.png"), plot_residuals(result, out / "residuals.png"),
            plot_figures(result, out / "figures.png")]
