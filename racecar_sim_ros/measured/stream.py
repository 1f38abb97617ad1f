"""The streaming voltage filter: validate, count, low-pass filter, decimate to estimates.

:class:`VoltageFilter` is what filter_node runs on every incoming message (a BatteryState sample
or a batch of logger samples), with no ROS in it; :class:`~racecar_sim_ros.measured.series.VoltageSeries`
runs the same filter over the samples of a file, so a file and the nodes give the same series.
Every sample is either accepted or rejected with a reason (NaN/inf, out of range, out of order,
duplicate timestamp; the rules of :mod:`.validate`, time order as :mod:`.clock` judges a logger's
clock) and counted; nothing is dropped silently.
Samples that never arrived are counted too (``missing``): against the nominal sample period (a
batch's ``sample_period``, else the median spacing of the recent samples), a gap of k periods
between two consecutive samples is k - 1 missing samples.
Accepted samples pass a first-order low-pass (exact for any sample spacing: alpha = 1 -
exp(-dt/tau)); an estimate (time, filtered voltage, 1-sigma uncertainty) is emitted every
``estimate_period_s`` of log time. The uncertainty combines the filtered noise (noise sigma
estimated from the recent raw samples, :func:`.uncertainty.estimate_noise_sigma`, reduced by the
filter's equivalent averaging) with the logger's calibration (gain and offset error).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from racecar_sim_ros.measured.align import estimates_supply
from racecar_sim_ros.measured.clock import AHEAD, DUPLICATE, HELD, KEEP, OLDER, ahead_threshold_s, order_codes
from racecar_sim_ros.measured.estimates import EstimateBuffer
from racecar_sim_ros.measured.uncertainty import GAIN_REL, OFFSET_V, calibration_v, estimate_noise_sigma
from racecar_sim_ros.measured.validate import U_MAX_V, U_MIN_V, VoltageSeriesError
from racecar_sim_ros.model.sim import MeasuredVoltage

TAU_S = 0.05  # s, low-pass time constant (filter_node's filter_time_constant_s)
ESTIMATE_PERIOD_S = 0.01  # s of log time between estimates (filter_node's estimate_period_s)
MAX_ESTIMATES = 1_000_000  # estimates held per stream (filter_node's max_estimates): 2.8 h at the default period


def primary_source(series: dict) -> str | None:
    """Which of several measured sources drives the analysis: the one covering the longest log
    time, then the one with more samples. ``series`` maps a source name to (span_ns, n_samples)."""
    if not series:
        return None
    return max(series, key=lambda k: (series[k][0], series[k][1]))


@dataclass
class StreamCounters:
    """Counts of one stream: every sample received is accepted or rejected for one reason; samples
    that never arrived (against the nominal rate) are ``missing``, not rejected."""

    accepted: int = 0
    rejected_nan: int = 0
    rejected_range: int = 0
    rejected_order: int = 0
    rejected_duplicate: int = 0
    restarts: int = 0  # the time went back by more than restart_jump_s: a new log (series restarted)
    missing: int = 0  # samples that did not arrive: a gap of k nominal periods is k - 1 missing samples
    gaps: int = 0  # gaps (two consecutive samples more than 1.5 nominal periods apart) counted in missing
    jumps: int = 0  # forward jumps longer than max_gap_s (a pause of the logger, a new time base): not in missing
    outliers: int = 0  # lone stamps far ahead of the series (in rejected_order; see measured.clock)

    @property
    def rejected(self) -> int:
        return self.rejected_nan + self.rejected_range + self.rejected_order + self.rejected_duplicate

    def as_dict(self) -> dict:
        return {"accepted": self.accepted, "rejected_nan": self.rejected_nan, "rejected_range": self.rejected_range,
                "rejected_order": self.rejected_order, "rejected_duplicate": self.rejected_duplicate,
                "restarts": self.restarts, "missing": self.missing, "gaps": self.gaps, "jumps": self.jumps,
                "outliers": self.outliers}


#: the sample counters an estimate carries (those of its stream when it was completed)
SNAPSHOT_FIELDS = ("accepted", "rejected_nan", "rejected_range", "rejected_order", "rejected_duplicate")


@dataclass
class Estimate:
    t_ns: int  # log time of the estimate
    voltage: float  # V, low-passed
    uncertainty: float  # V, 1 sigma
    #: the stream's counters when the sample completing it came in (SNAPSHOT_FIELDS; the other
    #: counters as at the end of its message); None: as ``counters`` now
    counters: StreamCounters | None = None


@dataclass
class VoltageFilter:
    """State of one measured-voltage stream. Times in ns (log time), voltages in V."""

    u_min_v: float = U_MIN_V
    u_max_v: float = U_MAX_V
    tau_s: float = TAU_S  # low-pass time constant
    estimate_period_s: float = ESTIMATE_PERIOD_S  # one estimate per this much log time
    noise_window: int = 2000  # raw samples kept for the noise estimate
    gain_rel: float = GAIN_REL  # logger gain error (relative, 1 sigma)
    offset_v: float = OFFSET_V  # logger offset error (V, 1 sigma)
    max_estimates: int = MAX_ESTIMATES  # held for the series (24 B each; the oldest roll off, counted: dropped)
    restart_jump_s: float = 1.0  # samples this far behind the series (and a stamp this far ahead: held) ...
    restart_after: int = 50  # ... this many in a row: a new log (those samples are counted as out of order)
    max_gap_s: float = 60.0  # a longer forward jump is counted in ``jumps``, not as missing samples
    period_window: int = 1000  # recent sample spacings whose median is the nominal period (no batch period)
    counters: StreamCounters = field(default_factory=StreamCounters)

    def __post_init__(self) -> None:
        for name in ("tau_s", "estimate_period_s", "max_gap_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise VoltageSeriesError(f"{name} = {v!r} must be > 0 s")
        if not (self.u_min_v < self.u_max_v):
            raise VoltageSeriesError(f"u_min_v = {self.u_min_v!r} must be < u_max_v = {self.u_max_v!r}")
        self._last_ns: int | None = None
        self._y: float | None = None
        self._next_est_ns: int | None = None
        self._raw: deque = deque(maxlen=self.noise_window)
        self._sigma_noise = math.nan
        self._since_sigma = 0
        self._dt_raw = 0.0
        self._started_ns = None
        self._order_run = 0
        self._held = (np.zeros(0, dtype=np.int64), np.zeros(0))  # a stamp far ahead awaiting the next sample
        self._seen_ns: int | None = None  # the newest sample time received (any value): gaps count from it
        self._spacings: deque = deque(maxlen=self.period_window)  # ns, between consecutive received samples
        self._unjudged: list[np.ndarray] = []  # spacings seen before a nominal period was known
        self._period_ns = 0.0  # nominal period from the spacings (0: not known yet)
        self._since_period = 0
        self.estimates = EstimateBuffer(self.max_estimates)

    def _ahead_ns(self) -> int:
        """A stamp this far after the series is held until the next sample confirms it (:mod:`.clock`)."""
        return int(ahead_threshold_s(self._period_ns * 1e-9, self.restart_jump_s) * 1e9)

    def reset(self) -> None:
        """Forget the series (a new log); counters are kept."""
        self._last_ns = None
        self._seen_ns = None
        self._unjudged.clear()
        self._started_ns = None
        self._order_run = 0
        self._y = None
        self._next_est_ns = None
        self._raw.clear()
        self.estimates.clear()

    def _accept(self, t_ns: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The samples accepted (counted by reason in ``counters``): finite, in range, in time order
        as :mod:`.clock` judges it (a lone stamp far ahead rejected alone; one still undecided at
        the message's end is held, and counted with the next message)."""
        c = self.counters
        bad_nan = ~np.isfinite(u)
        bad_rng = ~bad_nan & ((u < self.u_min_v) | (u > self.u_max_v))
        ok = ~(bad_nan | bad_rng)
        c.rejected_nan += int(bad_nan.sum())
        c.rejected_range += int(bad_rng.sum())
        idx = np.flatnonzero(ok)
        self._held = (t_ns[:0], u[:0])
        self._codes, self._src, self._gap_mask = np.where(bad_nan, 1, 2), idx, np.ones(t_ns.size, dtype=bool)
        if idx.size == 0:
            return t_ns[:0], u[:0]
        if self._order_run >= self.restart_after:
            # a whole run of samples far behind the series: the log started again (a second replay,
            # a restarted bridge), not a few stray samples; they start a new series
            self.reset()
            c.restarts += 1
        tt = t_ns[idx]
        oc = order_codes(tt, self._last_ns, self._ahead_ns())
        older = (oc == OLDER) | (oc == AHEAD)
        dup = oc == DUPLICATE
        c.rejected_duplicate += int(dup.sum())
        c.rejected_order += int(older.sum())
        c.outliers += int((oc == AHEAD).sum())
        if self._last_ns is not None:
            far = tt < self._last_ns - int(self.restart_jump_s * 1e9)
            self._order_run = self._order_run + int(far.sum()) if far.all() else 0
        keep = oc == KEEP
        held = np.flatnonzero(oc == HELD)
        self._held = (t_ns[idx[held]], u[idx[held]])
        code = np.where(bad_nan, 1, np.where(bad_rng, 2, 0))  # per input: 0 accepted, 1..4 the reason, 6 held
        code[idx[older]] = 3
        code[idx[dup]] = 4
        code[idx[held]] = 6
        self._codes, self._src = code, idx[keep]
        self._gap_mask = code < 5
        self._gap_mask[idx[oc == AHEAD]] = False
        return tt[keep], u[idx][keep]

    def _count_gaps(self, t_ns: np.ndarray, period_s: float | None) -> None:
        """Count the samples that did not arrive: over every received sample that is newer than all
        before it (whatever its value: a NaN sample arrived, it is rejected, not missing), a spacing
        of k nominal periods (k = round(spacing / period) >= 2) is k - 1 missing samples. The period
        is ``period_s`` (a batch's sample_period) or the median of the recent spacings; spacings
        seen before it is known are judged once it is. A spacing over ``max_gap_s`` is a jump."""
        seen = self._seen_ns
        if t_ns.size == 1:  # a BatteryState: plain integers (this runs for every message)
            t = int(t_ns[0])
            if seen is not None and t <= seen:
                return
            self._seen_ns = t
            if seen is None:
                return
            sp: list[int] | np.ndarray = [t - seen]
        else:
            prev = np.empty_like(t_ns)
            prev[0] = seen if seen is not None else np.iinfo(np.int64).min
            prev[1:] = np.maximum(np.maximum.accumulate(t_ns)[:-1], prev[0])
            ts = t_ns[t_ns > prev]
            if ts.size == 0:
                return
            self._seen_ns = int(ts[-1])
            sp = np.diff(ts) if seen is None else np.diff(ts, prepend=seen)
            if sp.size == 0:
                return
        if period_s is not None and math.isfinite(period_s) and period_s > 0:
            self._period_ns = period_s * 1e9
        else:
            self._spacings.extend(sp if isinstance(sp, list) else sp.tolist())
            self._since_period += len(sp)
            if len(self._spacings) >= 8 and (self._period_ns == 0 or self._since_period >= 64):
                self._period_ns = float(np.median(np.fromiter(self._spacings, dtype=np.float64)))
                self._since_period = 0
        if not self._period_ns > 0:
            self._unjudged.append(np.asarray(sp, dtype=np.int64))
            return
        if self._unjudged:
            sp = np.concatenate((*self._unjudged, np.asarray(sp, dtype=np.int64)))
            self._unjudged.clear()
        self._judge(sp)

    def _judge(self, sp: list[int] | np.ndarray) -> None:
        """Count gaps, missing samples and jumps among spacings (ns) against the nominal period."""
        c = self.counters
        period_ns, max_ns = self._period_ns, self.max_gap_s * 1e9
        if isinstance(sp, list):  # one spacing
            x = sp[0]
            if x > max_ns:
                c.jumps += 1
            elif x >= 1.5 * period_ns:  # round half to even, as np.rint below
                c.gaps += 1
                c.missing += round(x / period_ns) - 1
            return
        jump = sp > max_ns
        k = np.rint(sp[~jump] / period_ns)
        gap = k >= 2
        c.jumps += int(jump.sum())
        c.gaps += int(gap.sum())
        c.missing += int((k[gap] - 1).sum())

    def nominal_period_s(self) -> float:
        """The nominal sample period the gaps are counted against (s; nan while unknown): the last
        batch's sample_period, else the median of the recent spacings."""
        return self._period_ns * 1e-9 if self._period_ns > 0 else math.nan

    def _lowpass(self, tt: np.ndarray, uu: np.ndarray) -> np.ndarray:
        """y_k = y_{k-1} + a_k (x_k - y_{k-1}), a_k = 1 - exp(-dt_k / tau), from the filter's state."""
        if self._y is None:
            self._y = float(uu[0])
            self._last_ns = int(tt[0]) - 1  # the first sample starts the filter
            self._next_est_ns = int(tt[0])
            self._started_ns = int(tt[0])
        dts = np.diff(np.concatenate(([self._last_ns], tt))) * 1e-9
        spacing = dts[1:] if self._started_ns == tt[0] else dts  # the first sample has no spacing
        if spacing.size:
            self._dt_raw = float(np.median(spacing))
        a = 1.0 - np.exp(-dts / self.tau_s)
        y = _varying_lowpass(tt, uu, a, self._y, self._last_ns, self.tau_s)
        self._y = float(y[-1])
        self._last_ns = int(tt[-1])
        return y

    def _decimate(self, tt: np.ndarray, y: np.ndarray, t_before: int | None, y_before: float | None) -> list[Estimate]:
        """One estimate at each period boundary b reached: stamped b, the filtered value of the
        last sample at or before b (``t_before``/``y_before``: the sample before this message);
        none for the boundaries inside a gap (more than one period before the next sample). So
        each sample completes at most one boundary (the last one at or before it, if no earlier
        sample did): all of a message's at once, and how the samples are split into messages
        (one BatteryState each, or a drained queue of them) does not change the estimates."""
        period = int(round(self.estimate_period_s * 1e9))
        nxt = self._next_est_ns
        if nxt > int(tt[-1]):
            return []
        b = nxt + (tt - nxt) // period * period  # the last boundary at or before each sample
        prev = np.empty_like(tt)
        prev[0] = t_before if t_before is not None else np.iinfo(np.int64).min
        prev[1:] = tt[:-1]
        first = (tt >= nxt) & (b > prev)  # the first sample at or after its boundary
        self._next_est_ns = int(b[-1]) + period
        k = np.flatnonzero(first)
        bounds = b[k]
        j = np.where(tt[k] == bounds, k, k - 1)  # the last sample at or before b (-1: the one before)
        if y_before is None:
            bounds, j = bounds[j >= 0], j[j >= 0]
        if self.estimates and bounds.size:
            later = bounds > self.estimates[-1].t_ns
            bounds, j = bounds[later], j[later]
        v = np.where(j >= 0, y[np.maximum(j, 0)], y_before if y_before is not None else np.nan)
        snaps = self._snapshots(np.searchsorted(tt, bounds, side="left"))  # the sample completing each
        out = [Estimate(t, x, self.uncertainty(x), sn) for t, x, sn in zip(bounds.tolist(), v.tolist(), snaps)]
        if out:
            self.estimates.extend(bounds, v, [e.uncertainty for e in out])
        return out

    def _snapshots(self, k: np.ndarray) -> list[StreamCounters]:
        """The counters as they were when accepted sample ``k`` of this message came in: those
        before the message plus this message's inputs up to it (accepted or rejected by reason)."""
        if k.size == 0:
            return []
        upto = self._src[k]  # input positions
        cum = np.cumsum(self._codes[:, None] == np.arange(5), axis=0)[upto]  # (n, 5) in SNAPSHOT_FIELDS order
        rest = {f: getattr(self.counters, f) for f in ("restarts", "missing", "gaps", "jumps", "outliers")}
        return [StreamCounters(*(b + x for b, x in zip(self._base, row)), **rest) for row in cum.tolist()]

    def add(self, t_ns: np.ndarray, u: np.ndarray, period_s: float | None = None) -> list[Estimate]:
        """Feed samples (log times in ns, voltages in V); returns the estimates they complete.
        ``period_s``: the nominal sample period when the source states it (a batch's
        sample_period, s); else the gaps are judged against the median spacing."""
        t_ns = np.asarray(t_ns, dtype=np.int64).ravel()
        u = np.asarray(u, dtype=np.float64).ravel()
        if t_ns.shape != u.shape:
            raise VoltageSeriesError(f"times and voltages differ in length: {t_ns.size} vs {u.size}")
        if t_ns.size == 0:
            return []
        self._base = tuple(getattr(self.counters, f) for f in SNAPSHOT_FIELDS)
        if self._held[0].size:  # a stamp far ahead held from the last message: the first input now
            t_ns, u = np.concatenate((self._held[0], t_ns)), np.concatenate((self._held[1], u))
        tt, uu = self._accept(t_ns, u)
        if self._gap_mask.any():
            self._count_gaps(t_ns[self._gap_mask], period_s)
        if tt.size == 0:
            return []
        self.counters.accepted += int(tt.size)
        self._raw.extend(uu.tolist())
        self._since_sigma += tt.size
        t_before, y_before = self._last_ns, self._y
        y = self._lowpass(tt, uu)
        if self._since_sigma >= 200 or not math.isfinite(self._sigma_noise):
            if len(self._raw) >= 8:
                self._sigma_noise = estimate_noise_sigma(np.fromiter(self._raw, dtype=np.float64))
            self._since_sigma = 0
        return self._decimate(tt, y, t_before, y_before)

    def uncertainty(self, voltage: float) -> float:
        """1-sigma of a filtered value: noise through the low-pass plus logger calibration."""
        calib = calibration_v(voltage, self.gain_rel, self.offset_v)
        if not math.isfinite(self._sigma_noise) or self._last_ns is None or len(self._raw) < 8:
            return calib
        # equivalent number of averaged samples of an exponential filter: (2 - a) / a
        dt = self._dt_raw
        a = 1.0 - math.exp(-dt / self.tau_s) if dt > 0 else 1.0
        noise = self._sigma_noise * math.sqrt(a / (2.0 - a))
        return math.hypot(noise, calib)

    def sample_period_s(self) -> float:
        """Typical spacing of the raw samples (s; median over the last message)."""
        return self._dt_raw

    @property
    def noise_sigma_v(self) -> float:
        return self._sigma_noise

    def estimate_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The estimates so far as arrays: log time (ns), voltage (V), uncertainty (V, 1 sigma)."""
        return self.estimates.arrays()

    def supply(self, align: str = "launch") -> MeasuredVoltage | None:
        """The estimates so far as U_term(t) (:func:`.align.estimates_supply`: t = 0 at the launch,
        the last estimate's uncertainty), or None (fewer than 2)."""
        if len(self.estimates) < 2:
            return None
        return estimates_supply(*self.estimate_arrays(), align)[0]

    def mean_voltage(self) -> float:
        return self.estimates.mean_voltage()


#: a segment of the varying-coefficient low-pass spans at most this many time constants (exp stays finite)
_SEGMENT_TAUS = 400.0


def _varying_lowpass(tt: np.ndarray, uu: np.ndarray, a: np.ndarray, y0: float, t_prev_ns: int,
                     tau_s: float) -> np.ndarray:
    """y_k = (1 - a_k) y_{k-1} + a_k x_k for any sample spacing (times ``tt`` [ns], the state
    ``y0`` at ``t_prev_ns``), without a loop per sample: since prod_{i=j+1..k} (1 - a_i) =
    exp(-(t_k - t_j) / tau), y_k = exp(-(t_k - t_{s-1}) / tau) y_{s-1} + exp(-(t_k - t_s) / tau)
    cumsum_j(exp((t_j - t_s) / tau) a_j x_j), over segments s.. spanning at most _SEGMENT_TAUS
    time constants (the exponentials stay finite); one numpy pass per segment (no scipy.signal: its
    import alone cost every node ~1 s of start-up)."""
    rel = (tt - t_prev_ns) * (1e-9 / tau_s)  # time since the state's sample [tau]
    y = np.empty_like(uu)
    prev_rel, s, n = 0.0, 0, uu.size
    while s < n:
        e = int(np.searchsorted(rel, rel[s] + _SEGMENT_TAUS, side="right"))
        r = rel[s:e] - rel[s]
        acc = np.cumsum(np.exp(r) * a[s:e] * uu[s:e])
        y[s:e] = np.exp(-r) * acc + np.exp(-(rel[s:e] - prev_rel)) * y0
        y0, prev_rel, s = float(y[e - 1]), rel[e - 1], e
    return y
