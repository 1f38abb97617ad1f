"""The one measured battery-voltage series type, :class:`VoltageSeries`, and what it means.

What one measured series means, everywhere (``racecar_sim optimize --voltage-csv``,
``racecar_sim screen --voltage-csv``, filter_node, optimizer_node, sim_node, the main job):

    the samples as filter_node sees them -- validated by the rules of :mod:`.validate` (the same
    counted rejections, one voltage range :data:`~.validate.U_MIN_V` .. :data:`~.validate.U_MAX_V`),
    low-pass filtered and decimated to estimates by :class:`~.stream.VoltageFilter` with
    filter_node's default settings, t = 0 at the launch (:func:`~.align.launch_index`), and the
    uncertainty of the last estimate (noise after the low-pass + logger calibration).

So a file and the nodes agree by construction: :meth:`VoltageSeries.from_samples` (and
:meth:`~VoltageSeries.from_csv`) feed the validated samples to one ``VoltageFilter`` in one call
(as one message), and :meth:`VoltageSeries.from_estimates` turns the estimates into the series;
the nodes and the main job collect filter_node's VoltageEstimate messages in an
:class:`EstimateCollector`, whose :meth:`~EstimateCollector.series` is the same
``from_estimates``. A file's samples are refused on the first problem unless ``repair=True``
(then dropped and counted, as filter_node drops them); filter_node always drops and counts.

``lowpass=False`` keeps the validated raw samples instead (no filter; the uncertainty is then
the level's, :func:`~.uncertainty.estimate_uncertainty`): for comparing a log sample by sample
with the simulation (analysis.logcompare), not for the entry points above.

:attr:`VoltageSeries.supply` is the model's input u(t), a
:class:`~racecar_sim_ros.model.sim.MeasuredVoltage` (t = 0 at the alignment point, V, 1-sigma V).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from racecar_sim_ros.measured.align import align_series, estimates_supply
from racecar_sim_ros.measured.csvfile import load_voltage_csv
from racecar_sim_ros.measured.stream import ESTIMATE_PERIOD_S, TAU_S, StreamCounters, VoltageFilter, primary_source
from racecar_sim_ros.measured.uncertainty import (GAIN_REL, OFFSET_V, VoltageUncertainty, check_uncertainty_v,
                                                  estimate_uncertainty)
from racecar_sim_ros.measured.validate import U_MAX_V, U_MIN_V, RepairReport, VoltageSeriesError, validate_series
from racecar_sim_ros.model.sim import MeasuredVoltage


@dataclass(frozen=True)
class VoltageSeries:
    """A measured battery-voltage series ready for the simulation, with how it was obtained."""

    supply: MeasuredVoltage  # the model's input: t = 0 at the alignment point (s), u (V), 1-sigma (V)
    t_offset_s: float  # time of t = 0 in the input's time base (s): the launch in the log
    report: RepairReport | None = None  # validation of the raw samples (None: built from estimates)
    uncertainty: VoltageUncertainty | None = None  # level statistics of the raw samples from t = 0 on
    counters: StreamCounters | None = None  # the filter's counts (None: raw samples or received estimates)
    align: str = "launch"
    lowpass: bool = True  # u is the filter's estimates (False: the validated raw samples)
    source: str = ""  # where the estimates came from (filter_node's source name), if known

    @property
    def uncertainty_v(self) -> float:
        """The standard uncertainty (V) the model uses for U."""
        return self.supply.uncertainty

    @classmethod
    def from_estimates(cls, t_ns, voltage_v, uncertainty_v, *, align: str = "launch", source: str = "",
                       **provenance) -> "VoltageSeries":
        """The series of voltage estimates at log times ``t_ns`` (int ns, increasing), one
        uncertainty per estimate (the last one is used): :func:`.align.estimates_supply`."""
        supply, t0_ns = estimates_supply(t_ns, voltage_v, uncertainty_v, align)
        return cls(supply, t0_ns * 1e-9, align=align, source=source, **provenance)

    @classmethod
    def from_filter(cls, flt: VoltageFilter, *, align: str = "launch", **provenance) -> "VoltageSeries":
        """The estimates of a :class:`VoltageFilter` so far (at least 2) as a series."""
        if len(flt.estimates) < 2:
            raise VoltageSeriesError(f"measured voltage series: {len(flt.estimates)} estimate(s) from "
                                     f"{flt.counters.accepted} accepted sample(s); at least 2 are needed "
                                     f"(one every estimate_period_s = {flt.estimate_period_s:g} s of log time)")
        return cls.from_estimates(*flt.estimate_arrays(), align=align, counters=flt.counters, **provenance)

    @classmethod
    def from_samples(cls, t_s, u_v, *, repair: bool = False, align: str = "launch", lowpass: bool = True,
                     uncertainty_v: float | None = None, u_min_v: float = U_MIN_V, u_max_v: float = U_MAX_V,
                     gain_rel: float = GAIN_REL, offset_v: float = OFFSET_V, noise_sigma_v: float | None = None,
                     tau_s: float = TAU_S, estimate_period_s: float = ESTIMATE_PERIOD_S, source: str = "",
                     **validate_kw) -> "VoltageSeries":
        """The one constructor from raw samples (``t_s`` in s, ``u_v`` in V); see the module docstring.

        ``repair``, ``u_min_v``, ``u_max_v`` and ``validate_kw`` (max_gap_s, gap_factor,
        max_drop_fraction, max_bridge_s): :func:`.validate.validate_series`. ``gain_rel``,
        ``offset_v``, ``tau_s``, ``estimate_period_s``: the filter's (filter_node's parameters).
        ``uncertainty_v``: use this standard uncertainty (V) instead of the estimate's.
        ``noise_sigma_v``: per-sample noise for the level statistics (default: estimated).
        """
        tc, uc, rep = validate_series(t_s, u_v, repair=repair, u_min_v=u_min_v, u_max_v=u_max_v, **validate_kw)
        level_kw = dict(gain_rel=gain_rel, offset_v=offset_v, noise_sigma_v=noise_sigma_v)
        if lowpass:
            flt = VoltageFilter(u_min_v=u_min_v, u_max_v=u_max_v, tau_s=tau_s, estimate_period_s=estimate_period_s,
                                gain_rel=gain_rel, offset_v=offset_v)
            flt.add(np.round(tc * 1e9).astype(np.int64), uc)
            series = cls.from_filter(flt, align=align, report=rep, source=source)
            if noise_sigma_v is None and math.isfinite(flt.noise_sigma_v):
                level_kw["noise_sigma_v"] = flt.noise_sigma_v  # what filter_node reports as noise_sigma_v
            level = estimate_uncertainty(tc, uc, t_from=series.t_offset_s if align != "none" else None, **level_kw)
            series = dataclasses.replace(series, uncertainty=level)
        else:
            supply, k = align_series(tc, uc, 0.0, align)
            level = estimate_uncertainty(supply.t, supply.u, **level_kw)
            t0 = 0.0 if align == "none" else float(tc[k])
            series = cls(dataclasses.replace(supply, uncertainty=level.total_v), t0, rep, level, align=align,
                         lowpass=False, source=source)
        return series if uncertainty_v is None else series.with_uncertainty(uncertainty_v)

    @classmethod
    def from_csv(cls, path: str | Path, **kw) -> "VoltageSeries":
        """:meth:`from_samples` of a two-column CSV ``t [s], u [V]`` (:func:`.csvfile.load_voltage_csv`)."""
        t, u = load_voltage_csv(path)
        return cls.from_samples(t, u, source=str(path), **kw)

    def with_uncertainty(self, uncertainty_v: float) -> "VoltageSeries":
        """The same series with a given standard uncertainty (V) for U."""
        u = check_uncertainty_v(uncertainty_v)
        return dataclasses.replace(self, supply=dataclasses.replace(self.supply, uncertainty=u))

    def summary(self) -> str:
        """One line: validation, level, uncertainty, alignment."""
        parts = [self.report.summary()] if self.report is not None else []
        lv = self.uncertainty
        mean = lv.mean_v if lv is not None else float(np.mean(self.supply.u))
        text = f"U = {mean:.4g} V +- {self.uncertainty_v:.3g} V"
        if lv is not None:
            text += f" (calibration {lv.calibration_v:.3g} V, noise sigma {lv.noise_sigma_v:.3g} V per sample)"
        parts.append(text)
        what = "estimates (low-passed)" if self.lowpass else "samples"
        where = {"launch": "t = 0 at the launch", "start": "t = 0 at the first sample", "none": "log time"}[self.align]
        parts.append(f"{self.supply.t.size} {what} over {self.supply.t[-1] - self.supply.t[0]:.3g} s, "
                     f"{where} ({self.t_offset_s:g} s)")
        return "; ".join(parts)

    def as_dict(self) -> dict:
        return {"n_samples": int(self.supply.t.size), "t_end_s": float(self.supply.t[-1]),
                "uncertainty_v": self.supply.uncertainty, "t_offset_s": self.t_offset_s, "align": self.align,
                "lowpass": self.lowpass, "source": self.source,
                "repair": self.report.as_dict() if self.report is not None else None,
                "uncertainty": self.uncertainty.as_dict() if self.uncertainty is not None else None,
                "counters": self.counters.as_dict() if self.counters is not None else None}


@dataclass
class SourceHistory:
    """What happened to one source's estimates: restarts (the stamp went back: a new log, or a
    second publisher of the same source), publisher changes (the publisher's sequence number went
    back), and how many estimates arrived since the last such jump."""

    restarts: int = 0
    publisher_changes: int = 0
    interleaved_jumps: int = 0  # jumps closer than INTERLEAVE_ESTIMATES to the previous one
    since_jump: int = -1  # estimates since the last jump (-1: none yet)
    since_interleaved: int = -1  # estimates since the last interleaved jump (-1: none yet)
    last_seq: int | None = None

    @property
    def interleaving(self) -> bool:
        """Two publishers of this source seen recently (the series in use is not one stream)."""
        return 0 <= self.since_interleaved < EstimateCollector.RECOVER_ESTIMATES


class EstimateCollector:
    """Voltage estimates as they arrive (filter_node's VoltageEstimate messages), one list of
    (stamp ns, V, 1-sigma V) per source; a stamp going back within a source starts its list again
    (a new log). :meth:`series` is the primary source's (longest span, then most estimates)
    :meth:`VoltageSeries.from_estimates`: what optimizer_node, sim_node and the main job use.

    One source from two publishers (e.g. two filter_nodes with the same name fed by one log)
    interleaves two streams: the stamps go back again and again (or, where the caller passes the
    publisher's sequence number, that goes back). Two jumps less than :attr:`INTERLEAVE_ESTIMATES`
    estimates apart mark the source as interleaving: its list starts again at every such jump
    (never a mixture of two streams) and :meth:`problem` names it until
    :attr:`RECOVER_ESTIMATES` estimates arrived without such a jump. A single jump is a new log
    (stamp) or a restarted publisher (sequence number only: the list continues)."""

    #: two jumps of one source closer than this (estimates) are two interleaved publishers
    INTERLEAVE_ESTIMATES = 10
    #: estimates without an interleaved jump after which the source counts as one stream again
    RECOVER_ESTIMATES = 100

    def __init__(self) -> None:
        self.by_source: dict[str, list[tuple[int, float, float]]] = {}
        self.history: dict[str, SourceHistory] = {}

    def add(self, source: str, t_ns: int, voltage_v: float, uncertainty_v: float,
            publisher_seq: int | None = None) -> int:
        """Take one estimate; returns how many earlier estimates of ``source`` it replaced (a new
        log, or an interleaving second publisher), else 0. ``publisher_seq``: the publisher's
        sequence number of the message, if known (rmw message info; None or 0: unknown). Raises
        :class:`VoltageSeriesError` for a voltage that is not a positive number."""
        v = float(voltage_v)
        if not (math.isfinite(v) and v > 0):
            raise VoltageSeriesError(f"voltage estimate {voltage_v!r} V ignored (not a positive number)")
        s = self.by_source.setdefault(source, [])
        h = self.history.setdefault(source, SourceHistory())
        back_t = bool(s) and t_ns <= s[-1][0]
        seq = int(publisher_seq) if publisher_seq else None
        back_seq = seq is not None and h.last_seq is not None and seq <= h.last_seq
        replaced = 0
        if h.since_jump >= 0:
            h.since_jump += 1
        if h.since_interleaved >= 0:
            h.since_interleaved += 1
        if back_t or back_seq:
            close = 0 <= h.since_jump < self.INTERLEAVE_ESTIMATES
            h.restarts += back_t
            h.publisher_changes += back_seq
            h.interleaved_jumps += close
            if back_t or close:
                replaced = len(s)
                s.clear()
            h.since_jump = 0
            if close:
                h.since_interleaved = 0
        if seq is not None:
            h.last_seq = seq
        s.append((int(t_ns), v, float(uncertainty_v)))
        return replaced

    @property
    def primary(self) -> str | None:
        return primary_source({k: ((s[-1][0] - s[0][0]) if s else -1, len(s)) for k, s in self.by_source.items()})

    @property
    def samples(self) -> list[tuple[int, float, float]]:
        """The estimates in use: the primary source's."""
        src = self.primary
        return self.by_source[src] if src is not None else []

    def problem(self) -> str | None:
        """Why the series in use is not one measured stream (two publishers of its source), or None."""
        src = self.primary
        h = self.history.get(src) if src is not None else None
        if h is None or not h.interleaving:
            return None
        jumps = (f"went back in time {h.restarts} times" if h.restarts else "") + \
            (" and " if h.restarts and h.publisher_changes else "") + \
            (f"changed publisher {h.publisher_changes} times" if h.publisher_changes else "")
        return (f"the voltage estimates of source {src!r} are inconsistent: they {jumps} "
                f"({h.interleaved_jumps} of these within {self.INTERLEAVE_ESTIMATES} estimates of the one "
                f"before): two publishers interleave one source (e.g. two filter_nodes with the same name); run "
                f"one filter_node per source and replay the log again (the series counts as one stream again after "
                f"{self.RECOVER_ESTIMATES} estimates without such a jump; {h.since_interleaved} so far)")

    def series(self, align: str = "launch") -> VoltageSeries | None:
        """The primary source's estimates as a :class:`VoltageSeries`, or None (no estimate yet)."""
        s = self.samples
        if not s:
            return None
        t_ns, u, unc = zip(*s)
        return VoltageSeries.from_estimates(t_ns, u, unc, align=align, source=self.primary or "")
