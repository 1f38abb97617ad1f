"""The one way figures are made and written: a ``matplotlib.figure.Figure`` on an Agg canvas
(no pyplot, no process-wide backend or figure registry) and the PNG save tail."""
from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from racecar_sim_ros.model import outputs

DPI = 110  # dots per inch of every PNG of the package


def new_figure(width: float, height: float, dpi: float | None = None) -> Figure:
    """A figure of ``width`` x ``height`` inches on its own Agg canvas (``dpi`` None = matplotlib's default)."""
    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def log_axis(ax, axis: str = "y") -> None:
    """A log scale with ticks at the decades only: the bar charts span six or more decades, where
    minor ticks are not readable, and their tick objects were a third of the drawing time."""
    from matplotlib.ticker import NullLocator

    (ax.set_yscale if axis == "y" else ax.set_xscale)("log")
    (ax.yaxis if axis == "y" else ax.xaxis).set_minor_locator(NullLocator())


def save_figure(fig: Figure, path: str | Path, *, dpi: float = DPI, tight: bool = True) -> Path:
    """Lay out (``tight``), write ``fig`` as PNG at ``dpi`` (parent folders created);
    returns the path."""
    if tight:
        fig.tight_layout()
    with outputs.replacing(path) as tmp:
        fig.savefig(tmp, dpi=dpi)
    return Path(path)
