"""Figure of a measured-vs-simulated comparison (racecar_sim compare-log): PNG on an Agg canvas (plots.figure)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from racecar_sim_ros.analysis.logcompare import SIGNALS, LogComparison
from racecar_sim_ros.model.encoding import write_json
from racecar_sim_ros.plots.figure import new_figure, save_figure


def plot_comparison(cmp: LogComparison, path: str | Path) -> Path:
    """Speed, current and voltage over time (measured, simulated, calibrated) and their residuals; PNG."""
    log = cmp.log
    T = cmp.duration
    tv = cmp.voltage.supply.t + cmp.voltage.t_offset_s
    series = {"speed": (log.t_v, log.v, 3.6, "speed [km/h]"), "current": (log.t_i, log.i, 1.0, "battery current [A]"),
              "voltage": (tv, cmp.voltage.supply.u, 1.0, "battery voltage [V]")}
    fig = new_figure(13, 9)
    ax = fig.subplots(3, 2, sharex=True, gridspec_kw={"width_ratios": [3, 2]})
    for row, (name, unit, key) in enumerate(SIGNALS):
        a, b = ax[row, 0], ax[row, 1]
        t, x, k, label = series[name]
        if t is None or x is None:
            a.text(0.5, 0.5, f"no {name} in the log", transform=a.transAxes, ha="center")
            b.set_visible(True)
            a.set_ylabel(label)
            continue
        tr = t - cmp.t_launch
        a.plot(tr, x * k, color="0.55", lw=0.6, label="measured")
        sims = [(cmp.sim, cmp.errors, "simulated", "tab:blue", "-")]
        if cmp.sim_cal is not None:
            sims.append((cmp.sim_cal, cmp.errors_cal, "calibrated", "tab:orange", "--"))
        for sim, errs, lab, col, ls in sims:
            e = errs.get(name)
            txt = f"{lab}" + (f" (RMS {e.rms:.3g} {unit}, max {e.max_abs:.3g})" if e else "")
            a.plot(sim["t"], sim[key] * k, color=col, ls=ls, lw=1.3, label=txt)
            sel = (tr >= 0) & (tr <= T) & np.isfinite(x)
            b.plot(tr[sel], (x[sel] - np.interp(tr[sel], sim["t"], sim[key])) * k, color=col, lw=0.6, alpha=0.8,
                   label=lab)
        a.set_ylabel(label)
        b.set_ylabel(f"measured - model [{label.split('[')[-1]}")
        b.axhline(0, color="k", lw=0.5)
        for axx in (a, b):
            axx.axvline(0, color="k", lw=0.5, ls=":")
            axx.axvline(T, color="k", lw=0.5, ls=":")
            axx.grid(alpha=0.3)
        a.legend(fontsize=8, loc="best")
        if name == "voltage":
            lo, hi = np.nanpercentile(x, [0.5, 99.5])
            pad = 0.1 * (hi - lo) + 0.5
            a.set_ylim(lo - pad, hi + pad)
    ax[-1, 0].set_xlabel("time after the launch [s]")
    ax[-1, 1].set_xlabel("time after the launch [s]")
    tag = "SYNTHETIC log" if log.synthetic else "log"
    sup = "battery model" if cmp.supply_mode == "model" else "measured voltage"
    title = (f"{tag} {Path(log.path).name} vs {cmp.car_name} (i12 = {cmp.params.i12:g}, supply: {sup}); "
             f"launch at {cmp.t_launch:.3f} s, {T:.2f} s compared")
    if cmp.calibration is not None:
        title += "\ncalibrated on the speed trace: " + ", ".join(f"{k} = {v:.4g}" for k, v in cmp.calibration.values.items())
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)


def write_comparison(cmp: LogComparison, out_dir: str | Path) -> dict[str, Path]:
    """compare.png (plot) and compare.json (numbers) in out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    png = plot_comparison(cmp, out / "compare.png")
    js = write_json(out / "compare.json", cmp.as_dict(), indent=2)
    return {"png": png, "json": js}
