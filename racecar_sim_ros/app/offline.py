"""The main job's offline re-computation: the screen, its comparison with the published tables,
the figures and the offline optima, on the measured voltage the nodes used.

:class:`OfflineWork` runs it in a thread of the job's process, started as soon as the job holds
every estimate (after the replay), so it runs while the nodes answer the job's requests and stop.
Its first-use costs are paid earlier (:func:`warm_up`, started with the job, while it waits
for its nodes). Not in worker processes: the job is CPU-bound on two cores, and a worker's own
start-up (imports, numba's set-up, matplotlib's first figure: ~3 s of CPU) cost more than the
parallel report stage saved (measured with bench/bench_main_job.py: a spawned worker made the job ~1.5 s slower). A
failure in the work is raised by :meth:`OfflineWork.result`.
"""
from __future__ import annotations

import threading
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the model (numba) is imported by the work, not by the job's start
    from racecar_sim_ros.model import Car, MeasuredVoltage

#: the optimiser queries: (report key, task, target [SI])
QUERIES = (("40kmh", "time_to_speed", 40 / 3.6), ("100m", "time_over_distance", 100.0))


def screen_part(out: Path, car: Car, supply: MeasuredVoltage):
    """(screen, comparison with the published tables, their four figures: name -> path)."""
    from racecar_sim_ros.analysis.sensitivity import compare_published, screen
    from racecar_sim_ros.plots.sensitivity import plot_a1, plot_a2, plot_band, plot_comparison

    res = screen(car, supply=supply)  # the node's output (speed at t*): checked against the node's report
    # compared with the published table on the output its magnitudes are of (docs/table_a1.md), the
    # node's beside it
    cmp = compare_published(screen(car, supply=supply, output="event_time"), other=res)
    figs = {"fig6_speed_band": plot_band(res, out / "fig6_speed_band.png"),
            "fig7_a1": plot_a1(res, out / "fig7_a1.png"), "fig8_a2": plot_a2(res, out / "fig8_a2.png"),
            "compare_published": plot_comparison(cmp, out / "compare_published.png")}
    return res, cmp, figs


def optimizer_part(out: Path, car: Car, supply: MeasuredVoltage):
    """(the optimiser's figures and the 100 m run: name -> path, the offline optima of the queries
    with the exact search: key -> i12)."""
    from racecar_sim_ros.analysis.optimize import optimize_gear_ratio
    from racecar_sim_ros.model import Event, simulate
    from racecar_sim_ros.plots.optimize import plot_distance_time, plot_objective
    from racecar_sim_ros.plots.run import plot_run

    figs, optima = {}, {}
    for key, task, target in QUERIES:
        r = optimize_gear_ratio(car.params, task, target, (3.0, 5.0), "exact", supply=supply)
        optima[key] = r.optimum
        figs[f"objective_{key}"] = plot_objective(r, car.params, out / f"objective_{key}.png", supply=supply)
        if key == "100m":
            figs["fig5_distance_time"] = plot_distance_time(car.params, r.optimum, out / "fig5_distance_time.png",
                                                            supply=supply)
    run = simulate(car.params, Event.distance(100), supply=supply)
    figs["run_100m_measured_voltage"] = plot_run(run, out / "run_100m_measured_voltage.png",
                                                 title=f"100 m on the measured voltage, i12 = {car.params.i12:g}")
    return figs, optima


def offline(out: Path, car: Car, supply: MeasuredVoltage):
    """Both parts in this process: (supply, screen, comparison, figures, optima)."""
    res, cmp, figs = screen_part(out, car, supply)
    more, optima = optimizer_part(out, car, supply)
    return supply, res, cmp, {**figs, **more}, optima


def same_supply(a: MeasuredVoltage, b: MeasuredVoltage) -> bool:
    return np.array_equal(a.t, b.t) and np.array_equal(a.u, b.u) and a.uncertainty == b.uncertainty


def _warm_up() -> None:
    """The first-use costs of :func:`offline` (imports of scipy.stats and matplotlib, the kernels
    and numba's set-up as a node loads them, a first figure: ~3 s of CPU), paid while the job waits
    for its nodes to start."""
    import io

    import scipy.stats  # noqa: F401 -- compare_published

    from racecar_sim_ros.analysis.sensitivity import screen  # noqa: F401
    from racecar_sim_ros.nodes.infra.runner import warm_up_kernels
    from racecar_sim_ros.plots import optimize, run, sensitivity  # noqa: F401
    from racecar_sim_ros.plots.figure import log_axis, new_figure

    warm_up_kernels()
    fig = new_figure(2, 2)
    ax = fig.subplots()
    log_axis(ax)
    ax.bar([0, 1], [1e-3, 1.0])
    ax.set_title("x")
    fig.tight_layout()
    fig.canvas.print_png(io.BytesIO())


def warm_up() -> threading.Thread:
    """Start :func:`_warm_up` in a daemon thread; :class:`OfflineWork` waits for it (errors are
    ignored here: the work itself meets and reports them)."""
    def run() -> None:
        try:
            _warm_up()
        except Exception:  # noqa: BLE001
            pass
    t = threading.Thread(target=run, name="main_job-warm-up", daemon=True)
    t.start()
    return t


class OfflineWork:
    """:func:`offline` on ``supply`` in a thread of its own; :meth:`result` waits for it. The job
    does not wait for it when it fails before its report (a daemon thread; it writes only PNGs)."""

    def __init__(self, out: Path, car: Car, supply: MeasuredVoltage, after: threading.Thread | None = None):
        from concurrent.futures import Future

        self.supply = supply
        self._future: Future = Future()

        def work() -> None:
            if after is not None:
                after.join()  # the warm-up: one of us draws at a time
            try:
                self._future.set_result(offline(out, car, supply))
            except BaseException as e:  # noqa: BLE001 -- given to result()
                self._future.set_exception(e)
        threading.Thread(target=work, name="main_job-offline", daemon=True).start()

    def result(self, timeout_s: float = 600.0):
        """(supply, screen, comparison, figures, optima), as :func:`offline`; its error is raised."""
        return self._future.result(timeout_s)
