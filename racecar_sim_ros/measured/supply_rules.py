"""When a collected series of voltage estimates may drive the model (no ROS).

A node collects filter_node's estimates (:class:`~.series.EstimateCollector` and the sender's
counts); before it runs or answers from them, :func:`series_refusal` says why it must not (two
publishers of one source, or estimates the sender numbered that never arrived), and after a run
:func:`held_after` says whether the series covered it (past its end a series holds its last
value). Each returns one line, or '' when there is nothing to say.
"""
from __future__ import annotations

from racecar_sim_ros.model.sim import MeasuredVoltage


def series_refusal(problem: str | None, missing: str | None, use: str) -> str:
    """Why the series must not be used, or ''.

    Parameters
    ----------
    problem : why the series is not one measured stream (the collector's ``problem()``), or None
    missing : what the sender's series lacks (the ledger's ``missing()``: holes, a missed start, a
        tail not arrived), or None
    use : what would be done with it, for the message ("answered from", "run on")
    """
    if problem:
        return f"use_measured_voltage: {problem}"
    if missing:
        return f"use_measured_voltage: not {use} a series with holes: {missing}"
    return ""


def held_after(supply: MeasuredVoltage | None, t_end_s: float) -> str:
    """'' when ``supply`` covers a run of ``t_end_s`` [s] from the launch (or there is none), else
    one line naming both lengths: its last value was held for the rest."""
    if supply is None or supply.t[-1] >= t_end_s:
        return ""
    return (f"the measured voltage covers {supply.t[-1]:.2f} s of the {t_end_s:.2f} s run: its last value was "
            "held for the rest")
