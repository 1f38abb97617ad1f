"""Figure of a measured battery voltage: the logged samples and the series the model is driven by."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from racecar_sim_ros.model.sim import MeasuredVoltage
from racecar_sim_ros.plots.figure import new_figure, save_figure


def plot_voltage(t_raw_s: np.ndarray | None, u_raw_v: np.ndarray | None, supply: MeasuredVoltage,
                 path: str | Path) -> Path:
    """Logged samples (t since the launch in s, V; None = not recorded) against the supply u(t)
    used by the model (t = 0 at the launch); PNG."""
    fig = new_figure(9, 4)
    ax = fig.add_subplot()
    if t_raw_s is not None and len(t_raw_s):
        ax.plot(t_raw_s, u_raw_v, lw=0.5, alpha=0.6, label="logged samples (as replayed)")
    ax.plot(supply.t, supply.u, lw=1.5, label="filter_node estimate (used as U_term(t), from the launch)")
    ax.set_xlabel("time since the launch [s]")
    ax.set_ylabel("battery voltage [V]")
    lo, hi = np.nanpercentile(supply.u, [0, 100])
    ax.set_ylim(lo - 3, hi + 3)
    ax.grid(alpha=0.3)
    ax.legend()
    return save_figure(fig, path)
