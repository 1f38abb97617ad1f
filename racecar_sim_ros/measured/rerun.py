"""When the measured voltage asks for the filtering process again (filter_node's automatic rerun).

The sensitivity report holds for the voltage it was computed with. A live series reruns it when
it is long enough to simulate from (``min_series_s`` of log time), its mean moved by more than
``threshold_v`` from the voltage of the screen that holds (the running measured one, else the
last report's; none yet: always), nothing but an automatic screen runs (a request or the
start-up report is waited for; a newer automatic one supersedes the older) and the last
automatic one started at least ``min_period_s`` of wall time ago. No ROS; SI units.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class RerunRule:
    """The settings of the automatic rerun (filter_node's rerun_threshold_v, min_series_s, rerun_min_period_s)."""

    threshold_v: float
    min_series_s: float
    min_period_s: float

    def due(self, series_s: float, mean_v: float, running: str = "", running_voltage_v: float = math.nan,
            report_voltage_v: float = math.nan, since_last_s: float = math.inf) -> bool:
        """True when a rerun should start now. ``series_s``: log time the series covers;
        ``mean_v``: its mean; ``running``: the kind of the running screen ("" none, "auto",
        "request", "start") and ``running_voltage_v`` its mean measured voltage (nan: Table 1 U);
        ``report_voltage_v``: the voltage of the last report (nan: none measured);
        ``since_last_s``: wall time since the last automatic rerun started."""
        if series_s < self.min_series_s:
            return False
        ref = running_voltage_v if running and math.isfinite(running_voltage_v) else report_voltage_v
        if math.isfinite(ref) and abs(mean_v - ref) <= self.threshold_v:
            return False
        if running and running != "auto":
            return False
        return since_last_s >= self.min_period_s
