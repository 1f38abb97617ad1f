"""PNG plots of laps (matplotlib Agg canvas, plots.figure: no display needed)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from racecar_sim_ros.model.laps import LapResult
from racecar_sim_ros.plots.figure import new_figure, save_figure


def plot_lap(result: LapResult, path: str | Path, title: str = "") -> Path:
    """Speed and motor current over distance, the track coloured by speed, the energy per lap."""
    r = result.rows
    fig = new_figure(12, 8.5)
    ax = fig.subplots(2, 2)
    s, v = r["s"], r["v"] * 3.6
    ax[0, 0].plot(s, v, lw=1.2)
    ax[0, 0].set_ylabel("speed [km/h]")
    ax[1, 0].plot(s, r["I"], lw=1.0, color="tab:orange")
    ax[1, 0].set_ylabel("motor current [A]")
    for a in (ax[0, 0], ax[1, 0]):
        a.set_xlabel("distance [m]")
        a.grid(alpha=0.3)
    x, y, _ = result.track.plan()
    sl = np.mod(s, result.track.length) if result.track.closed else s
    px, py = np.interp(sl, result.track.s, x), np.interp(sl, result.track.s, y)
    sc = ax[0, 1].scatter(px, py, c=v, s=4, cmap="viridis")
    ax[0, 1].plot(x, y, lw=0.4, color="0.6")
    ax[0, 1].set_aspect("equal", adjustable="datalim")
    ax[0, 1].set_xlabel("x [m]")
    ax[0, 1].set_ylabel("y [m]")
    fig.colorbar(sc, ax=ax[0, 1], label="speed [km/h]")
    n = len(result.lap_energies)
    if n:
        ax[1, 1].bar(np.arange(1, n + 1), result.lap_energies / 1e3, color="tab:green")
    ax[1, 1].set_xlabel("lap")
    ax[1, 1].set_ylabel("battery energy per lap [kJ]")
    ax[1, 1].grid(alpha=0.3, axis="y")
    fig.suptitle(title or result.summary(), fontsize=10)
    return save_figure(fig, path)
