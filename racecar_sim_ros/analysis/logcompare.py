"""Measured against simulated: a logged run (MCAP from logs.logimport or a recording) compared with the model.

Where a log has speed and/or current (and always voltage), :func:`compare_log` aligns the
simulation with the launch found in the log, simulates the same stretch of driving with the car's
parameters, and gives per signal the residual ``measured - simulated`` (:class:`SignalResidual`:
RMS and largest magnitude) over the compared window. With ``calibrate=True`` it fits R_batt /
I_max to the measured speed trace with analysis.calibration (``Target("speed_trace", ...)`` +
``calibrate``), re-simulates with the fitted values and gives their residuals too.
:func:`racecar_sim_ros.plots.logcompare.plot_comparison` draws it (PNG).

Alignment: the launch is the last sample before the battery current first exceeds
``launch_current_a`` (a current logger resolves it to one sample period); without a current, the
speed crossing ``launch_speed_mps`` extrapolated back to zero speed with the slope over the next
0.2 s. The window ends where the current last exceeds the threshold (the driver lifts off: the
model has no coasting), without a current at the highest speed; or at the given times.

Supply: ``"model"`` (default) runs the car's Thevenin battery (U, R_batt), so the voltage error
says how well the battery model fits; ``"measured"`` drives the model with the logged voltage
(cleaned with measured.VoltageSeries.from_samples(..., lowpass=False) over the one voltage range
measured.U_MIN_V .. U_MAX_V unless given, repair counted), the way the filter node replaces
Table 1's U; then R_batt has no effect and only I_max can be fitted.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from racecar_sim_ros.analysis.calibration import CalibrationResult, Target, calibrate as _calibrate
from racecar_sim_ros.logs.logimport import MeasuredLog, read_log_mcap
from racecar_sim_ros.model.params import CarParams, ParameterError
from racecar_sim_ros.model.sim import DEFAULT_DT, Event, MeasuredVoltage, SimResult, simulate
from racecar_sim_ros.measured import U_MAX_V, U_MIN_V, VoltageSeries, VoltageSeriesError
from racecar_sim_ros.model.errors import RacecarError

SUPPLIES = ("model", "measured")
SIGNALS = (("speed", "m/s", "v"), ("current", "A", "I_batt"), ("voltage", "V", "U_batt"))
#: the simulated signals are compared on a 1 ms grid (interpolated inside the steps): the logs' scale
COMPARE_RECORD_DT_S = 1e-3
#: a log longer than the compared window by more than LONG_LOG_S [s] is cut to the window and
#: WINDOW_MARGIN_S [s] around it before the voltage is cleaned
LONG_LOG_S = 60.0
WINDOW_MARGIN_S = 5.0


class LogCompareError(RacecarError):
    """A log cannot be compared (names what is missing and what is expected)."""


@dataclass(frozen=True)
class SignalResidual:
    """Statistics of measured - simulated of one signal over the window: RMS, mean, largest
    magnitude and where (s after the launch), in ``unit``; ``n`` samples compared."""

    signal: str
    unit: str
    rms: float
    max_abs: float
    t_max_s: float
    n: int
    mean: float

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class LogComparison:
    """A measured log against the simulation over the compared window: the residuals per signal,
    and with a calibration the fitted values and their residuals (see the module docstring)."""

    log: MeasuredLog
    params: CarParams
    car_name: str
    supply_mode: str
    t_launch: float  # s, log time (relative to the first voltage sample)
    launch_from: str
    t_end: float  # s, log time
    end_from: str
    voltage: VoltageSeries  # the cleaned measured voltage (log time)
    sim: SimResult  # time 0 = launch
    errors: dict[str, SignalResidual]  # signal -> residual
    calibration: CalibrationResult | None = None
    sim_cal: SimResult | None = None
    errors_cal: dict[str, SignalResidual] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    u_range_v: tuple[float, float] = (U_MIN_V, U_MAX_V)  # the allowed voltage the measured series was cleaned with

    @property
    def duration(self) -> float:
        return self.t_end - self.t_launch

    def as_dict(self) -> dict:
        d = {"log": self.log.path, "synthetic": self.log.synthetic, "car": self.car_name, "supply": self.supply_mode,
             "t_launch_s": self.t_launch, "launch_from": self.launch_from,
             "t_end_s": self.t_end, "end_from": self.end_from, "window_s": self.duration,
             "voltage_repair": self.voltage.report.as_dict(), "u_range_v": list(self.u_range_v),
             "params": {"R_batt": self.params.R_batt, "I_max": self.params.I_max, "i12": self.params.i12,
                        "U": self.params.U},
             "errors": {k: e.as_dict() for k, e in self.errors.items()}, "notes": self.notes}
        if self.calibration is not None:
            c = self.calibration
            d["calibration"] = {"values": c.values, "rows": c.rows, "cost": c.cost, "evaluations": c.evaluations,
                                "wall_time_s": c.wall_time, "success": c.success, "message": c.message,
                                "errors": {k: e.as_dict() for k, e in self.errors_cal.items()}}
        return d

    def table(self) -> str:
        tag = " (SYNTHETIC)" if self.log.synthetic else ""
        sup = (f"battery model (U = {self.params.U:g} V, R_batt = {self.params.R_batt:.4g} ohm)"
               if self.supply_mode == "model" else "measured voltage")
        lines = [f"compare-log {self.log.path}{tag} with car {self.car_name}, i12 = {self.params.i12:g}, supply: {sup}, "
                 f"I_max = {self.params.I_max:.4g} A",
                 f"  launch at t = {self.t_launch:.3f} s ({self.launch_from}); compared until {self.t_end:.3f} s "
                 f"({self.end_from}): {self.duration:.3f} s",
                 f"  measured voltage (allowed {self.u_range_v[0]:g} .. {self.u_range_v[1]:g} V): "
                 f"{self.voltage.report.summary()}"]
        for n in self.notes:
            lines.append(f"  note: {n}")
        hdr = f"  {'signal':9s} {'unit':5s} {'RMS':>9s} {'max |err|':>10s} {'at t [s]':>9s} {'mean':>9s} {'n':>7s}"

        def rows(errs, title):
            out = [f"  {title}", hdr]
            for e in errs.values():
                out.append(f"  {e.signal:9s} {e.unit:5s} {e.rms:9.4g} {e.max_abs:10.4g} {e.t_max_s:9.3f} "
                           f"{e.mean:+9.3g} {e.n:7d}")
            return out

        lines += rows(self.errors, "measured - simulated:")
        if self.calibration is not None:
            c = self.calibration
            vals = ", ".join(f"{k} = {v:.5g}" for k, v in c.values.items())
            lines.append(f"  calibration on the speed trace: {vals} ({c.message}, {c.evaluations} evaluations, "
                         f"{c.wall_time:.1f} s)")
            lines += rows(self.errors_cal, "measured - simulated with the calibrated values:")
        return "\n".join(lines)


def _first_true(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def detect_launch(log: MeasuredLog, launch_current_a: float = 10.0, launch_speed_mps: float = 0.5
                  ) -> tuple[float, str]:
    """Log time of the launch and how it was found (see the module docstring)."""
    if log.has_current:
        with np.errstate(invalid="ignore"):
            k = _first_true(log.i > launch_current_a)
        if k is not None:
            return float(log.t_i[max(k - 1, 0)]), f"current > {launch_current_a:g} A"
    if log.has_speed:
        with np.errstate(invalid="ignore"):
            k = _first_true(log.v > launch_speed_mps)
        if k is not None:
            sel = (log.t_v >= log.t_v[k]) & (log.t_v <= log.t_v[k] + 0.2) & np.isfinite(log.v)
            if sel.sum() >= 3:
                slope = float(np.polyfit(log.t_v[sel], log.v[sel], 1)[0])
                if slope > 0:
                    return float(log.t_v[k] - log.v[k] / slope), f"speed > {launch_speed_mps:g} m/s, extrapolated"
            return float(log.t_v[k]), f"speed > {launch_speed_mps:g} m/s"
    raise LogCompareError(f"{log.path}: no launch found: the current never exceeds {launch_current_a:g} A and the "
                          f"speed never exceeds {launch_speed_mps:g} m/s; pass the launch time")


def detect_end(log: MeasuredLog, t_launch: float, launch_current_a: float = 10.0) -> tuple[float, str]:
    """Log time where the drive ends (see the module docstring)."""
    if log.has_current:
        with np.errstate(invalid="ignore"):
            on = (log.i > launch_current_a) & (log.t_i > t_launch)
        idx = np.flatnonzero(on)
        if idx.size:
            return float(log.t_i[idx[-1]]), f"current last > {launch_current_a:g} A"
    if log.has_speed:
        sel = (log.t_v > t_launch) & np.isfinite(log.v)
        if sel.any():
            k = int(np.argmax(np.where(sel, log.v, -np.inf)))
            return float(log.t_v[k]), "highest speed"
    return float(log.t[-1]), "end of the log"


def signal_residual(name: str, unit: str, t_rel: np.ndarray, measured: np.ndarray, sim: SimResult, key: str,
                    t_window: float) -> SignalResidual | None:
    """measured - simulated at the measured times 0 <= t_rel <= t_window (NaN samples left out)."""
    sel = (t_rel >= 0) & (t_rel <= t_window) & np.isfinite(measured)
    if not sel.any():
        return None
    e = measured[sel] - np.interp(t_rel[sel], sim["t"], sim[key])
    k = int(np.argmax(np.abs(e)))
    return SignalResidual(name, unit, float(np.sqrt(np.mean(e ** 2))), float(abs(e[k])), float(t_rel[sel][k]),
                       int(sel.sum()), float(np.mean(e)))


def _residuals(log: MeasuredLog, voltage: VoltageSeries, sim: SimResult, t_launch: float, window: float
               ) -> dict[str, SignalResidual]:
    out = {}
    tv = voltage.supply.t + voltage.t_offset_s
    series = {"speed": (log.t_v, log.v), "current": (log.t_i, log.i), "voltage": (tv, voltage.supply.u)}
    for name, unit, key in SIGNALS:
        t, x = series[name]
        if t is None or x is None:
            continue
        e = signal_residual(name, unit, t - t_launch, x, sim, key, window)
        if e is not None:
            out[name] = e
    return out


def compare_log(log: MeasuredLog | str | Path, params: CarParams | None = None, car_name: str | None = None,
                supply: str = "model", t_launch: float | None = None, t_end: float | None = None,
                launch_current_a: float = 10.0, launch_speed_mps: float = 0.5, calibrate: bool = False,
                fit: Sequence[str] | None = None, calibrate_grid: int = 9, speed_scale_mps: float = 0.1,
                dt: float = DEFAULT_DT, u_min_v: float = U_MIN_V, u_max_v: float = U_MAX_V,
                progress: Callable[[int, dict[str, float], float], None] | None = None) -> LogComparison:
    """Compare a measured log with the simulation of ``params`` (default: the default car); see the module docstring.

    ``u_min_v`` / ``u_max_v`` [V]: the allowed voltage, by default the project's one range
    (:data:`racecar_sim_ros.measured.U_MIN_V` .. :data:`~racecar_sim_ros.measured.U_MAX_V`, also
    import-log's and filter_node's); samples outside are dropped and counted.

    ``t_launch`` / ``t_end``: log times (s from the first voltage sample) instead of the detected ones.
    ``fit``: what ``calibrate`` fits (default R_batt, I_max with the battery model, I_max with the
    measured voltage). ``speed_scale_mps``: the speed RMS that counts as a good fit (calibration scale).
    """
    _check_supply(supply)
    if not isinstance(log, MeasuredLog):
        log = read_log_mcap(log)
    params, car_name = _car(supply, params, car_name)
    t_launch, how, t_end, end_how = _window(log, t_launch, t_end, launch_current_a, launch_speed_mps)
    notes: list[str] = []
    cut = _cut_range(log, t_launch, t_end)
    if cut is not None:
        notes.append(_cut_note(log_span_s(log), *cut))
        log = _cut(log, *cut)
    return _compare_window(log, notes, params, car_name, supply, t_launch, how, t_end, end_how, calibrate, fit,
                           calibrate_grid, speed_scale_mps, dt, u_min_v, u_max_v, progress)


def compare_log_file(path: str | Path, params: CarParams | None = None, car_name: str | None = None,
                     supply: str = "model", t_launch: float | None = None, t_end: float | None = None,
                     launch_current_a: float = 10.0, launch_speed_mps: float = 0.5, allow_truncated: bool = False,
                     note=None, read_progress=None, **kw) -> LogComparison:
    """:func:`compare_log` of the MCAP ``path`` (the same comparison), reading a long log in memory by
    its window: one pass outlines it (:func:`racecar_sim_ros.logs.logimport.log_window.outline_log_mcap`:
    the launch and end rules run on it), a second keeps the window's samples. ``note``, ``read_progress``:
    :func:`read_log_mcap`'s ``note`` and ``progress`` (both passes report progress); ``kw``: compare_log's."""
    from racecar_sim_ros.logs.logimport.log_window import outline_log_mcap, read_log_window

    _check_supply(supply)
    outline = outline_log_mcap(path, launch_current_a, allow_truncated, note, read_progress)
    whole = dict(t_launch=t_launch, t_end=t_end, launch_current_a=launch_current_a,
                 launch_speed_mps=launch_speed_mps, **kw)
    if outline is None:  # no voltage: the whole read names what is there
        return compare_log(read_log_mcap(path, allow_truncated), params, car_name, supply, **whole)
    params, car_name = _car(supply, params, car_name)
    rough = outline.as_log()
    end_given = t_end is not None
    t_launch, how, t_end, end_how = _window(rough, t_launch, t_end, launch_current_a, launch_speed_mps)
    cut = _cut_range(rough, t_launch, t_end)
    if cut is None or not (end_given or outline.end_rule_exact(t_launch)):
        return compare_log(read_log_mcap(path, allow_truncated), params, car_name, supply, **whole)
    log = read_log_window(path, outline, *cut, allow_truncated=allow_truncated, progress=read_progress)
    opts = dict(calibrate=False, fit=None, calibrate_grid=9, speed_scale_mps=0.1, dt=DEFAULT_DT, u_min_v=U_MIN_V,
                u_max_v=U_MAX_V, progress=None) | kw
    return _compare_window(log, [_cut_note(log_span_s(rough), *cut)], params, car_name, supply, t_launch, how, t_end,
                           end_how, **opts)


def _check_supply(supply: str) -> None:
    if supply not in SUPPLIES:
        raise LogCompareError(f"supply {supply!r} unknown; allowed: {', '.join(SUPPLIES)}")


def _car(supply: str, params: CarParams | None, car_name: str | None) -> tuple[CarParams, str]:
    _check_supply(supply)
    if params is None:
        from racecar_sim_ros.model.params import load_car
        car = load_car()
        params, car_name = car.params, car_name or car.name
    return params, car_name or "car"


def _window(log: MeasuredLog, t_launch: float | None, t_end: float | None, launch_current_a: float,
            launch_speed_mps: float) -> tuple[float, str, float, str]:
    """(launch, how, end, how) of ``log`` [s]: given, or by the launch and end rules; checked."""
    if not (log.has_speed or log.has_current):
        raise LogCompareError(f"{log.path}: the log has neither a speed (/racecar/measured/velocity) nor a current "
                              "(/racecar/battery current); a comparison needs at least one of them")
    if t_launch is None:
        t_launch, how = detect_launch(log, launch_current_a, launch_speed_mps)
    else:
        how = "given"
    if t_end is None:
        t_end, end_how = detect_end(log, t_launch, launch_current_a)
    else:
        end_how = "given"
    for name, val in (("t_launch", t_launch), ("t_end", t_end)):
        if not (math.isfinite(val) and log.t[0] - 1.0 <= val <= log.t[-1] + 1.0):
            raise LogCompareError(f"{name} = {val!r} s is outside the log ({log.t[0]:.3f} .. {log.t[-1]:.3f} s)")
    window = t_end - t_launch
    if not window > 0.05:
        raise LogCompareError(f"compared window {t_launch:.3f} .. {t_end:.3f} s is too short (need > 0.05 s); "
                              "pass t_launch / t_end")
    return t_launch, how, t_end, end_how


def _compare_window(log: MeasuredLog, notes: list[str], params: CarParams, car_name: str, supply: str,
                    t_launch: float, how: str, t_end: float, end_how: str, calibrate: bool, fit, calibrate_grid: int,
                    speed_scale_mps: float, dt: float, u_min_v: float, u_max_v: float, progress) -> LogComparison:
    """The comparison over the window of ``log`` (cut to it and its margins when the log is long)."""
    window = t_end - t_launch
    try:
        voltage = VoltageSeries.from_samples(log.t, log.u, repair=True, align="none", lowpass=False, u_min_v=u_min_v,
                                             u_max_v=u_max_v)
    except VoltageSeriesError as e:
        raise LogCompareError(f"{log.path}: measured voltage ({log.voltage_topic}), allowed {u_min_v:g} .. "
                              f"{u_max_v:g} V: {e}") from None
    supply_mv: MeasuredVoltage | None = None
    if supply == "measured":
        tv = voltage.supply.t + voltage.t_offset_s - t_launch
        sel = tv >= -0.5
        supply_mv = MeasuredVoltage(tv[sel], voltage.supply.u[sel], voltage.supply.uncertainty)
    event = Event.duration(window)
    sim = simulate(params, event, supply_mv, dt=dt, record_dt=COMPARE_RECORD_DT_S)
    errors = _residuals(log, voltage, sim, t_launch, window)
    if supply == "measured":
        notes.append("supply = measured voltage: the simulated battery voltage is the measured one, so its error "
                     "only shows the cleaning; R_batt has no effect")
    cmp = LogComparison(log, params, car_name, supply, t_launch, how, t_end, end_how, voltage, sim, errors,
                        notes=notes, u_range_v=(float(u_min_v), float(u_max_v)))
    if calibrate:
        res = _calibrate_on_speed(cmp, event, supply_mv, fit, calibrate_grid, speed_scale_mps, dt, progress)
        cmp.calibration = res
        cmp.sim_cal = simulate(res.params, event, supply_mv, dt=dt, record_dt=COMPARE_RECORD_DT_S)
        cmp.errors_cal = _residuals(log, voltage, cmp.sim_cal, t_launch, window)
    return cmp


def log_span_s(log: MeasuredLog) -> float:
    """How long ``log`` is [s] (its voltage's first to last sample)."""
    return float(log.t[-1] - log.t[0])


def _cut_range(log: MeasuredLog, t_launch: float, t_end: float) -> tuple[float, float] | None:
    """The compared window and WINDOW_MARGIN_S around it [s] when the log is much longer (a session's
    log: the cleaning and the comparison then take memory by the window, not the log), else None."""
    lo, hi = t_launch - WINDOW_MARGIN_S, t_end + WINDOW_MARGIN_S
    if log.t[-1] - log.t[0] <= (hi - lo) + LONG_LOG_S:
        return None
    return lo, hi


def _cut_note(span_s: float, lo: float, hi: float) -> str:
    return (f"the log spans {span_s:.1f} s: the samples from {lo:.3f} to {hi:.3f} s (the compared "
            f"window and {WINDOW_MARGIN_S:g} s around it) were used")


def _cut(log: MeasuredLog, lo: float, hi: float) -> MeasuredLog:
    """``log``'s samples with log time in [``lo``, ``hi``] s."""

    def cut(t, x):
        if t is None or x is None:
            return t, x
        sel = (t >= lo) & (t <= hi)
        return t[sel], x[sel]

    (t, u), (t_i, i), (t_v, v) = cut(log.t, log.u), cut(log.t_i, log.i), cut(log.t_v, log.v)
    return replace(log, t=t, u=u, t_i=t_i, i=i, t_v=t_v, v=v)


def _calibrate_on_speed(cmp: LogComparison, event: Event, supply_mv: MeasuredVoltage | None,
                        fit: Sequence[str] | None, grid: int, speed_scale_mps: float, dt: float,
                        progress: Callable[[int, dict[str, float], float], None] | None) -> CalibrationResult:
    """Fit ``fit`` (default: R_batt, I_max with the battery model, I_max with the measured voltage)
    to the measured speed trace in the compared window."""
    log, supply = cmp.log, cmp.supply_mode
    if not log.has_speed:
        raise LogCompareError(f"{log.path}: calibration needs a measured speed (/racecar/measured/velocity)")
    if fit is None:
        fit = ("R_batt", "I_max") if supply == "model" else ("I_max",)
    fit = tuple(fit)
    if supply == "measured" and "R_batt" in fit:
        raise LogCompareError("fit R_batt with supply 'measured': R_batt has no effect when the measured voltage "
                              "drives the model; fit I_max only, or use supply 'model'")
    tr = log.t_v - cmp.t_launch
    sel = (tr > 0) & (tr <= cmp.duration) & np.isfinite(log.v)
    if sel.sum() < 2:
        raise LogCompareError(f"{log.path}: fewer than 2 speed samples in the compared window")
    target = Target("speed_trace", event, 0.0, label="measured speed trace RMS (m/s)", scale=speed_scale_mps,
                    trace_t=tuple(float(x) for x in tr[sel]), trace_v=tuple(float(x) for x in log.v[sel]))
    try:
        return _calibrate(cmp.params, [target], fit=fit, supply=supply_mv, dt=dt, grid=grid, progress=progress)
    except ParameterError as e:
        raise LogCompareError(f"calibration: {e}") from None
