"""Alignment of a measured voltage series with the simulated run: t = 0 at the launch.

The simulated run starts from standstill at t = 0, so an idle stretch of the log before the
launch must not be in front of the supply. ``align``:

* ``"launch"`` (default): t = 0 at the last idle sample before the launch (:func:`launch_index`);
* ``"start"``:  t = 0 at the first sample;
* ``"none"``:   the times as given (log time, s).

:func:`estimates_supply` is the one conversion of voltage estimates (filter_node's, as
VoltageEstimate messages or straight from the filter) into the model's supply input.
"""
from __future__ import annotations

import numpy as np

from racecar_sim_ros.measured.validate import VoltageSeriesError
from racecar_sim_ros.model.sim import MeasuredVoltage

ALIGNMENTS = ("launch", "start", "none")
DROP_V = 0.5  # V: a sag this far below the idle level is the launch


def launch_index(t_s: np.ndarray, u: np.ndarray, drop_v: float = DROP_V, window_s: float = 0.2) -> int:
    """Index of the launch in a battery-voltage series: the first sample more than ``drop_v`` below
    the highest voltage of the ``window_s`` before it (the sudden sag when the motor takes current;
    a slow drift never triggers). 0 when the series starts with the run or shows no launch."""
    t_s = np.asarray(t_s, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    if u.size < 3:
        return 0
    dt = float(np.median(np.diff(t_s)))
    w = max(2, int(round(window_s / dt))) if dt > 0 else 2
    if u.size <= w:
        return 0
    from numpy.lib.stride_tricks import sliding_window_view

    prev_max = sliding_window_view(u[:-1], w).max(axis=1)  # max of u[k-w:k] for k = w..n-1
    hit = np.flatnonzero(u[w:] < prev_max - drop_v)
    if hit.size == 0:
        return 0
    k = int(hit[0] + w)
    # step back to the last sample still at the idle level (the sag starts right after it)
    j = k
    while j > 0 and u[j - 1] < prev_max[k - w] - 0.1 * drop_v:
        j -= 1
    return max(0, j - 1)


def align_index(t_s, u, align: str = "launch", drop_v: float = DROP_V) -> int:
    """Index of the sample that becomes t = 0 (0 for ``"start"`` and ``"none"``)."""
    if align not in ALIGNMENTS:
        raise VoltageSeriesError(f"align = {align!r}: allowed {', '.join(repr(a) for a in ALIGNMENTS)}")
    return launch_index(t_s, u, drop_v) if align == "launch" else 0


def align_series(t_s: np.ndarray, u: np.ndarray, uncertainty: float, align: str = "launch",
                 drop_v: float = DROP_V) -> tuple[MeasuredVoltage, int]:
    """U_term(t) for the simulation from a measured series (``t_s`` in s), aligned by ``align``,
    and the index of the sample that became t = 0."""
    t_s = np.asarray(t_s, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    k = align_index(t_s, u, align, drop_v)
    if align == "none":
        return MeasuredVoltage(t_s, u, uncertainty), k
    return MeasuredVoltage(t_s[k:] - t_s[k], u[k:], uncertainty), k


def measured_supply(t_s: np.ndarray, u: np.ndarray, uncertainty: float, align: str = "launch",
                    drop_v: float = DROP_V) -> MeasuredVoltage:
    """U_term(t) for the simulation from a measured series (``t_s`` in s), aligned by ``align``."""
    return align_series(t_s, u, uncertainty, align, drop_v)[0]


def estimates_supply(t_ns, voltage_v, uncertainty_v, align: str = "launch",
                     drop_v: float = DROP_V) -> tuple[MeasuredVoltage, int]:
    """The model's supply input from voltage estimates at log times ``t_ns`` (int ns, increasing),
    and the log time (ns) of its t = 0. Times are taken relative to the first estimate, then
    aligned (``"none"``: log time in s, t = 0 at log time 0); the uncertainty is the last
    estimate's (``uncertainty_v``: one per estimate, or one number)."""
    t_ns = np.asarray(t_ns, dtype=np.int64).ravel()
    u = np.asarray(voltage_v, dtype=np.float64).ravel()
    unc = np.asarray(uncertainty_v, dtype=np.float64).ravel()
    if t_ns.size == 0 or u.size != t_ns.size or unc.size not in (1, t_ns.size):
        raise VoltageSeriesError(f"voltage estimates: {t_ns.size} times, {u.size} voltages and {unc.size} "
                                 "uncertainties; need at least 1 estimate, as many voltages, 1 or as many "
                                 "uncertainties")
    if align == "none":
        return MeasuredVoltage(t_ns * 1e-9, u, float(unc[-1])), 0
    supply, k = align_series((t_ns - t_ns[0]) * 1e-9, u, float(unc[-1]), align, drop_v)
    return supply, int(t_ns[k])
