"""Messages <-> core types: the one place where ROS message classes meet the numerical core.

Type names ('pkg/msg/Type', 'pkg/srv/Type') <-> generated classes; logger batches -> SI arrays;
core results (voltage estimates, a run, a screen, an optimisation and its progress) -> the
messages the nodes publish or answer with, and answers -> plain dicts for reports. Stamps come
from :mod:`racecar_sim_ros.logs.stamps`. Nothing here publishes or holds state.
"""
from __future__ import annotations

import importlib
import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped, TwistStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import BatteryState

from racecar_sim_interfaces.msg import OptimizerProgress, SensitivityReport, VehicleState, VoltageEstimate
from racecar_sim_ros.logs.stamps import ns_to_stamp, seconds_to_stamp, stamp_to_ns
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.units import factor

#: VehicleState field <- core signal name
STATE_FIELDS = {name.lower() if name != "I" else "current": name for name in (
    "t", "s", "v", "a", "omega_f", "omega_b", "alpha_f", "alpha_b", "F_tf", "F_tb", "F_nf", "F_nb", "T_f", "T_b",
    "N_f", "N_b", "M_roll_f", "M_roll_b", "M_bear_f", "M_bear_b", "slip_f", "slip_b", "F_air", "I", "M_motor",
    "omega_motor", "E_cons", "U_term")}

#: what an OptimizeGearRatio answer carries, as plain data (report key <- response field)
ANSWER_FIELDS = {"success": "success", "message": "message", "optimum_ratio": "optimum_ratio", "z1": "z1",
                 "z2": "z2", "objective_at_optimum": "objective_at_optimum",
                 "objective_at_present": "objective_at_present", "present_ratio": "present_ratio", "gain": "gain",
                 "unit": "objective_unit", "evaluations": "evaluations", "wall_time_s": "wall_time"}


class InterfaceTypeError(RacecarError):
    """A type name that is not 'pkg/msg/Type' (or 'pkg/srv/Type'), or whose package is not installed."""


def interface_class(type_name: str, kind: str = "msg"):
    """The generated class of ``'pkg/<kind>/Type'``; ``kind`` is ``msg`` or ``srv``, ``'pkg/Type'``
    means that kind. As a message, any ``'pkg/<sub>/Type'`` is taken: action feedback and
    service-event messages are messages too (``pkg/action/Base_FeedbackMessage``, found in the
    module of ``Base``). Raises :class:`InterfaceTypeError` for another form or a missing
    package."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], kind, parts[1]]
    if len(parts) != 3 or (kind != "msg" and parts[1] != kind):
        raise InterfaceTypeError(f"type name {type_name!r} is not a ROS 2 {kind} type (pkg/{kind}/Type)")
    try:
        module = importlib.import_module(f"{parts[0]}.{parts[1]}")
        if hasattr(module, parts[2]):
            return getattr(module, parts[2])
        # the messages rosidl makes from an action or service (Base_FeedbackMessage, Base_Event, ...)
        # live in Base's own module; the package exports only Base
        base = getattr(module, parts[2].partition("_")[0])
        return getattr(importlib.import_module(base.__module__), parts[2])
    except (ImportError, AttributeError):
        raise InterfaceTypeError(f"{kind} type {type_name} is not available here (package {parts[0]} "
                                 "not installed or built)") from None


def type_name(msg_type) -> str:
    """'pkg/msg/Type' of a generated message class."""
    mod = msg_type.__module__.split(".")  # e.g. sensor_msgs.msg._battery_state
    return f"{mod[0]}/msg/{msg_type.__name__}"


def battery_sample(msg: BatteryState) -> tuple[np.ndarray, np.ndarray]:
    """One BatteryState as (stamp [ns], voltage [V]) arrays of one sample."""
    return np.array([stamp_to_ns(msg.header.stamp)]), np.array([msg.voltage])


def samples_si(msg) -> tuple[np.ndarray, np.ndarray]:
    """A VoltageSamples batch as (stamps [ns], voltages [V]): sample k at header.stamp +
    k * sample_period. ``unit`` is any voltage unit of model.units ('' means V). Raises
    :class:`~racecar_sim_ros.model.units.UnitError` for another unit, :class:`RacecarError` for a
    sample_period that is not a positive number of seconds."""
    scale = factor(msg.unit or "V", "V", where="VoltageSamples.unit")
    if not (msg.sample_period > 0 and math.isfinite(msg.sample_period)):
        raise RacecarError(f"VoltageSamples.sample_period = {msg.sample_period!r} s: must be > 0")
    n = len(msg.samples)
    t = stamp_to_ns(msg.header.stamp) + np.round(np.arange(n) * msg.sample_period * 1e9).astype(np.int64)
    return t, np.asarray(msg.samples, dtype=np.float64) * scale


def voltage_estimate(estimate, counters, source: str, window_s: float) -> VoltageEstimate:
    """A VoltageEstimate from one estimate of measured.stream (t_ns, voltage, uncertainty) with the
    counters of its stream at that moment."""
    m = VoltageEstimate()
    ns_to_stamp(estimate.t_ns, m.header.stamp)
    m.header.frame_id = "battery"
    m.voltage = estimate.voltage
    m.uncertainty = estimate.uncertainty
    m.samples_accepted = counters.accepted
    m.samples_rejected_nan = counters.rejected_nan
    m.samples_rejected_range = counters.rejected_range
    m.samples_rejected_order = counters.rejected_order
    m.samples_rejected_duplicate = counters.rejected_duplicate
    m.window = window_s
    m.source = source
    return m


def filled(msg, fields: dict):
    """``msg`` with ``fields`` set (nested dicts for nested messages: the dicts mcap_ros2's encoder
    takes, as logs.stream_contract builds them); rclpy's setters refuse a value the type cannot hold."""
    for k, v in fields.items():
        if isinstance(v, dict):
            filled(getattr(msg, k), v)
        else:
            setattr(msg, k, v)
    return msg


def diagnostic_array(values: dict, *, name: str, hardware_id: str, ok: bool, message: str,
                     stamp=None) -> DiagnosticArray:
    """One DiagnosticStatus (OK or WARN, every value as a key/value string) in a DiagnosticArray."""
    arr = DiagnosticArray()
    if stamp is not None:
        arr.header.stamp = stamp
    ds = DiagnosticStatus()
    ds.name = name
    ds.hardware_id = hardware_id
    ds.level = DiagnosticStatus.OK if ok else DiagnosticStatus.WARN
    ds.message = message
    ds.values = [KeyValue(key=k, value=f"{v}") for k, v in values.items()]
    arr.status = [ds]
    return arr


def vehicle_state(result, j: int) -> VehicleState:
    """Sample ``j`` of a SimResult as a VehicleState stamped in simulation time."""
    st = VehicleState()
    seconds_to_stamp(float(result.t[j]), st.header.stamp)
    st.header.frame_id = "track"
    for f, name in STATE_FIELDS.items():
        setattr(st, f, float(result.signals[name][j]))
    st.sliding_f = bool(result.signals["sliding_f"][j] > 0)
    st.sliding_b = bool(result.signals["sliding_b"][j] > 0)
    return st


def standard_messages(st: VehicleState) -> tuple[TwistStamped, AccelStamped, Odometry, BatteryState]:
    """The standard-type views of one VehicleState: velocity, acceleration, odometry and the motor
    current (BatteryState: current = -I [A] while discharging, voltage = U_term [V])."""
    tw = TwistStamped()
    tw.header = st.header
    tw.twist.linear.x = st.v
    ac = AccelStamped()
    ac.header = st.header
    ac.accel.linear.x = st.a
    od = Odometry()
    od.header = st.header
    od.child_frame_id = "car"
    od.pose.pose.position.x = st.s
    od.pose.pose.orientation.w = 1.0
    od.twist.twist.linear.x = st.v
    bs = BatteryState()
    bs.header = st.header
    bs.voltage = float(st.u_term)
    bs.current = -float(st.current)
    bs.present = True
    bs.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
    return tw, ac, od, bs


def sensitivity_report(result, stamp=None) -> SensitivityReport:
    """A SensitivityReport from a ScreenResult (its to_report_dict)."""
    msg = SensitivityReport()
    if stamp is not None:
        msg.header.stamp = stamp
    for k, v in result.to_report_dict().items():
        setattr(msg, k, v)
    return msg


def _first(x) -> float:
    return float(x if isinstance(x, float) else x[0])


def optimizer_progress(p, request_id: int, stamp=None) -> OptimizerProgress:
    """An OptimizerProgress from an analysis.optimize Progress (first coordinate of a point)."""
    m = OptimizerProgress()
    if stamp is not None:
        m.header.stamp = stamp
    m.request_id = request_id
    m.evaluations = int(p.evaluations)
    m.current_x = _first(p.current_x)
    m.current_f = float(p.current_f)
    m.best_x = _first(p.best_x)
    m.best_f = float(p.best_f)
    m.fraction = float(p.fraction)
    m.method = p.method
    return m


def optimize_request(request):
    """The analysis.optimize OptimizeRequest of an OptimizeGearRatio request (empty task / method:
    time_to_speed / exact; zeros stay zeros, i.e. the configuration's defaults; the lap fields
    as given)."""
    from racecar_sim_ros.analysis.optimize import OptimizeRequest

    return OptimizeRequest(task=request.task or "time_to_speed", target=request.target, lower=request.lower,
                           upper=request.upper, method=request.method or "exact", z1_min=request.z1_min,
                           z1_max=request.z1_max, z2_min=request.z2_min, z2_max=request.z2_max,
                           seed=request.seed, tolerance=request.tolerance, track=request.track, laps=request.laps,
                           time_limit_s=request.time_limit_s, driver=request.driver, v_lo_kmh=request.v_lo_kmh,
                           v_hi_kmh=request.v_hi_kmh)


def fill_optimize_response(response, result) -> None:
    """The numbers of an OptimizationResult / SprocketResult / LapTaskResult into an
    OptimizeGearRatio response (NaN where the result has none; tooth pair 0/0 when it is not a
    sprocket search; time_s and energy_j NaN, the eco speeds 0 when it is not a lap task)."""
    f = lambda x: float(x) if x is not None and math.isfinite(x) else math.nan  # noqa: E731
    response.optimum_ratio = f(result.optimum)
    response.objective_at_optimum = f(result.objective)
    response.objective_at_present = f(result.objective_at_present)
    response.present_ratio = f(result.present)
    response.gain = f(result.gain)
    response.objective_unit = result.objective_unit
    response.evaluations = int(result.evaluations)
    response.z1 = int(getattr(result, "z1", 0) or 0)
    response.z2 = int(getattr(result, "z2", 0) or 0)
    lap = getattr(result, "answer", None)
    response.time_s = f(lap.time) if lap is not None else math.nan
    response.energy_j = f(lap.energy) if lap is not None else math.nan
    response.v_lo_kmh = float(lap.driver.v_lo_kmh) if lap is not None else 0.0
    response.v_hi_kmh = float(lap.driver.v_hi_kmh) if lap is not None else 0.0


def optimize_answer(response) -> dict:
    """An OptimizeGearRatio response as a plain dict (keys of :data:`ANSWER_FIELDS`)."""
    return {key: getattr(response, field) for key, field in ANSWER_FIELDS.items()}
