"""PNG plots of simulated runs (matplotlib Agg canvas, plots.figure: no display needed)."""
from __future__ import annotations

from pathlib import Path

from racecar_sim_ros.model.sim import SimResult
from racecar_sim_ros.plots.figure import new_figure, save_figure


def plot_run(result: SimResult, path: str | Path, title: str = "", measured: dict | None = None) -> Path:
    """Speed, distance, current, motor torque, supply voltage and energy over time, one panel each.

    ``measured`` may hold arrays 't' and any of 'v' (m/s), 'I' (A), 'U' (V) to overlay a logged run.
    """
    r = result
    t = r.t
    fig = new_figure(11, 8.5)
    ax = fig.subplots(3, 2, sharex=True)
    panels = [
        (ax[0, 0], r["v"] * 3.6, "speed [km/h]", "v", 3.6),
        (ax[0, 1], r["s"], "distance [m]", None, 1.0),
        (ax[1, 0], r["I"], "motor current [A]", "I", 1.0),
        (ax[1, 1], r["M_motor"], "motor torque [N m]", None, 1.0),
        (ax[2, 0], r["U_term"], "terminal voltage [V]", "U", 1.0),
        (ax[2, 1], r["E_cons"] / 1e3, "energy from the supply [kJ]", None, 1.0),
    ]
    for a, y, label, key, scale in panels:
        a.plot(t, y, lw=1.4, label="simulated")
        if measured is not None and key in measured:
            a.plot(measured["t"], measured[key] * scale, lw=0.8, alpha=0.8, label="measured")
            a.legend(loc="best", fontsize=8)
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    slide = r["sliding_b"] > 0
    if slide.any():
        ax[0, 0].fill_between(t, 0, (r["v"] * 3.6).max(), where=slide, color="tab:red", alpha=0.15,
                              label="rear wheel sliding")
        ax[0, 0].legend(loc="best", fontsize=8)
    if r.reached:
        for a in ax.flat:
            a.axvline(r.event_time, color="k", ls=":", lw=0.8)
    for a in ax[-1]:
        a.set_xlabel("time [s]")
    fig.suptitle(title or f"{r.event.describe()}: " + (f"{r.event_time:.3f} s" if r.reached else r.reason))
    return save_figure(fig, path)

