"""sim_node's lap mode (docs/laps.md): the ``track`` and ``lap.*`` parameters, a run of laps
(model.laps.simulate_lap) sampled at the publish rate, and its messages.

With ``track`` set, sim_node runs ``lap.laps`` laps of that track with the ``lap.driver``
(full throttle, or eco between ``lap.v_lo_kmh`` and ``lap.v_hi_kmh``) instead of the straight
event, and publishes, besides today's topics:

- odom (nav_msgs/Odometry): the car's pose on the track (x, y, z = elevation and the heading yaw
  from the track's plan view), twist linear.x = v, angular.z = v * curvature;
- track (nav_msgs/Path, latched): the centre line, one pose per station.

velocity, acceleration (dv/dt of the sampled speed), motor_current (current = -I, voltage = the
battery's terminal voltage) and state are as for the straight event; the lap model records t, s,
v, I, the energy drawn and the battery voltage, so the other VehicleState fields are NaN. The
lap model runs on the battery model (no measured voltage). Nothing here publishes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor

from racecar_sim_interfaces.msg import VehicleState
from racecar_sim_ros.logs.stamps import seconds_to_stamp
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.laps import Driver, LapResult, simulate_lap
from racecar_sim_ros.model.params import CarParams
from racecar_sim_ros.model.track import Track, TrackError, load_track, shipped_tracks
from racecar_sim_ros.nodes.infra import conversions
from racecar_sim_ros.nodes.infra.shared import float_range

FRAME = "track"
#: the most samples a run of laps may publish (as the straight event's check in sim_node)
MAX_SAMPLES = 2_000_000
#: VehicleState fields the lap model records (field <- sample column); the others are NaN
LAP_STATE = {"t": "t", "s": "s", "v": "v", "a": "a", "current": "I", "e_cons": "E_cons", "u_term": "U_batt"}


@dataclass(frozen=True)
class LapSetup:
    """The lap to run: the track, the number of laps and the driver."""

    track: Track
    laps: int
    driver: Driver


def declare_lap_parameters(node) -> None:
    """Declare ``track`` and ``lap.laps``, ``lap.driver``, ``lap.v_lo_kmh``, ``lap.v_hi_kmh``."""
    node.declare_parameter("track", "", ParameterDescriptor(description=(
        f"run laps of this track instead of the straight event: {', '.join(shipped_tracks())} or a track file "
        "(.yaml); empty = the straight event (event.*)")))
    node.declare_parameter("lap.laps", 1, ParameterDescriptor(
        description="laps of the track, from standstill [1] (an open track: 1)",
        integer_range=[IntegerRange(from_value=1, to_value=1000, step=1)]))
    node.declare_parameter("lap.driver", "full", ParameterDescriptor(
        description="full (full throttle under the corner limits) or eco (burn to lap.v_hi_kmh, coast to "
                    "lap.v_lo_kmh)"))
    for name, v in (("lap.v_lo_kmh", 20.0), ("lap.v_hi_kmh", 30.0)):
        node.declare_parameter(name, v, ParameterDescriptor(
            description=f"eco driver: {'coast down to' if 'lo' in name else 'burn up to'} this speed [km/h]",
            floating_point_range=float_range(0.1, 200.0)))


def lap_from_parameters(get) -> LapSetup | None:
    """The lap of the parameters (``get(name)``: a value, pending changes included), None for the
    straight event; ValueError in one line naming the parameter, the value and what is allowed."""
    name, kind = get("track"), get("lap.driver")
    if kind not in ("full", "eco"):
        raise ValueError(f"parameter lap.driver = {kind!r}: not allowed; allowed 'full' or 'eco'")
    if not name:
        return None
    shipped = shipped_tracks()
    if name not in shipped and not name.endswith((".yaml", ".yml")):
        raise ValueError(f"parameter track = {name!r}: not allowed; allowed '' (the straight event), a shipped track "
                         f"({', '.join(shipped)}) or a track file (.yaml)")
    try:
        track = load_track(name)
    except TrackError as e:  # names the file, the key, the value and what is allowed
        raise ValueError(f"parameter track = {name!r}: {e}") from None
    laps = int(get("lap.laps"))
    if laps > 1 and not track.closed:
        raise ValueError(f"parameter lap.laps = {laps}: not allowed on the open track {track.name!r}; allowed 1")
    lo, hi = float(get("lap.v_lo_kmh")), float(get("lap.v_hi_kmh"))
    if kind == "eco" and lo > hi:
        raise ValueError(f"parameter lap.v_lo_kmh = {lo:g} km/h: not allowed; allowed <= lap.v_hi_kmh ({hi:g} km/h)")
    return LapSetup(track, laps, Driver.eco(lo, hi) if kind == "eco" else Driver())


def _quaternion(yaw: float, q) -> None:
    q.x = q.y = 0.0
    q.z, q.w = math.sin(0.5 * yaw), math.cos(0.5 * yaw)


def track_path(track: Track) -> Path:
    """The centre line as a nav_msgs/Path in the track frame (z = elevation), stamped t = 0."""
    x, y, yaw = track.plan()
    path = Path()
    path.header.frame_id = FRAME
    seconds_to_stamp(0.0, path.header.stamp)
    poses = []
    for k in range(track.s.size):
        ps = PoseStamped()
        ps.header = path.header
        ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = float(x[k]), float(y[k]), float(track.elevation[k])
        _quaternion(float(yaw[k]), ps.pose.orientation)
        poses.append(ps)
    path.poses = poses
    return path


class LapRun:
    """A run of laps sampled every 1/rate_hz s of simulated time (and at its end): what sim_node
    publishes, sample by sample (:meth:`messages`)."""

    def __init__(self, lap: LapResult, rate_hz: float):
        self.lap = lap
        rows, track = lap.rows, lap.track
        t_end = float(rows["t"][-1])
        if t_end * rate_hz > MAX_SAMPLES:
            raise RacecarError(f"publish_rate_hz = {rate_hz:g} over the {t_end:.0f} s of the laps would hold more "
                               f"than {MAX_SAMPLES:.0e} samples: lower the rate or lap.laps")
        t = np.arange(0.0, t_end, 1.0 / rate_hz)
        self.t = t if t.size and t[-1] == t_end else np.append(t, t_end)
        col = {n: np.interp(self.t, rows["t"], rows[n]) for n in ("s", "v", "I", "E_cons", "U_batt")}
        col["t"] = self.t
        col["a"] = np.gradient(col["v"], self.t) if self.t.size > 1 else np.zeros(1)
        s_on = np.mod(col["s"], track.length) if track.closed else np.clip(col["s"], 0.0, track.length)
        x, y, yaw = track.plan()
        col["x"], col["y"] = np.interp(s_on, track.s, x), np.interp(s_on, track.s, y)
        col["z"], col["yaw"] = np.interp(s_on, track.s, track.elevation), np.interp(s_on, track.s, yaw)
        col["curvature"] = np.interp(s_on, track.s, track.curvature)
        self.col = col

    def summary(self) -> str:
        return self.lap.summary()

    def result_dict(self, run: int, car: str, i12: float) -> dict:
        """The run_result JSON of the laps."""
        lap = self.lap
        return {"run": run, "car": car, "track": lap.track.name, "laps": lap.laps, "driver": lap.driver.describe(),
                "reached": lap.reached, "event_time_s": lap.time if lap.reached else None, "reason": lap.reason,
                "i12": i12, "final_speed_mps": float(lap.rows["v"][-1]), "final_distance_m": float(lap.rows["s"][-1]),
                "energy_J": lap.energy, "lap_times_s": lap.lap_times.tolist(),
                "lap_energies_J": lap.lap_energies.tolist(), "peak_current_A": float(lap.rows["I"].max()),
                "supply": "battery model", "supply_covers_run": True, "samples": int(self.t.size)}

    def state(self, j: int) -> VehicleState:
        st = VehicleState()
        seconds_to_stamp(float(self.t[j]), st.header.stamp)
        st.header.frame_id = FRAME
        for f in conversions.STATE_FIELDS:
            setattr(st, f, float(self.col[LAP_STATE[f]][j]) if f in LAP_STATE else math.nan)
        return st

    def messages(self, j: int) -> tuple:
        """Sample ``j`` as (TwistStamped, AccelStamped, Odometry on the track, BatteryState, VehicleState)."""
        st = self.state(j)
        tw, ac, od, bs = conversions.standard_messages(st)
        c = self.col
        p = od.pose.pose
        p.position.x, p.position.y, p.position.z = float(c["x"][j]), float(c["y"][j]), float(c["z"][j])
        _quaternion(float(c["yaw"][j]), p.orientation)
        od.twist.twist.angular.z = float(c["v"][j] * c["curvature"][j])
        return tw, ac, od, bs, st


def run_lap(params: CarParams, setup: LapSetup, dt: float, rate_hz: float) -> LapRun:
    """Simulate the laps and sample them for publishing."""
    return LapRun(simulate_lap(params, setup.track, setup.driver, setup.laps, dt=dt), rate_hz)
