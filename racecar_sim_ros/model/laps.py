"""Laps: the longitudinal model along a track, with corners, hills and a driver (docs/laps.md).

:func:`speed_limits` is the quasi-steady-state part: the corner speed from the lateral grip
(v = sqrt(mu_s*g_n/|kappa|), g_n = g*cos of the grade) and the braking curve of a backward pass
(the friction circle's longitudinal grip plus the grade; the drag is left out, so the brakes
never have to do more than the curve assumes). :func:`simulate_lap` runs the dynamic model (the
series-DC powertrain, the tyres' switches, the exponential integrator: model/lapkernel.py) under
that curve, with the full-throttle driver or the eco driver (burn to v_hi, coast to v_lo).

Energy per lap is the battery's: what the motor drew (E_cons) plus the pack's own ohmic loss.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from racecar_sim_ros.model import lapkernel as LK
from racecar_sim_ros.model import sim
from racecar_sim_ros.model.laplanes import run_laps_lanes
from racecar_sim_ros.model.params import G, CarParams
from racecar_sim_ros.model.sim import LANES_MIN_ROWS, REASONS, SimulationError, check_dt
from racecar_sim_ros.model.track import Track

#: the speed a corner-free station allows (m/s): no limit in practice
V_FREE = 1e3
#: the share of the grip the braking curve asks of the brakes: the driver's margin, so that the
#: brakes (up to the whole grip) can always hold the car on the curve between two steps
BRAKE_GRIP = 0.95
#: the longest run of laps (s): an eco-marathon's time limit is under an hour
MAX_LAP_TIME_S = 3 * 3600.0


@dataclass(frozen=True)
class Driver:
    """How the car is driven below the braking curve: "full" (full throttle) or "eco" (burn to
    v_hi_kmh, coast to v_lo_kmh; v_lo_kmh = v_hi_kmh holds about a constant speed)."""

    kind: str = "full"
    v_lo_kmh: float = 0.0
    v_hi_kmh: float = 0.0

    def __post_init__(self):
        if self.kind not in ("full", "eco"):
            raise SimulationError(f"driver = {self.kind!r} is not allowed; allowed 'full' or 'eco'")
        if self.kind == "eco":
            for name in ("v_lo_kmh", "v_hi_kmh"):
                v = getattr(self, name)
                if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 < v <= 200.0):
                    raise SimulationError(f"driver {name} = {v!r} is not allowed; allowed (0, 200] km/h")
            if self.v_lo_kmh > self.v_hi_kmh:
                raise SimulationError(f"driver v_lo_kmh = {self.v_lo_kmh!r} is not allowed; allowed <= v_hi_kmh "
                                      f"({self.v_hi_kmh!r} km/h)")

    @staticmethod
    def eco(v_lo_kmh: float, v_hi_kmh: float) -> "Driver":
        return Driver("eco", float(v_lo_kmh), float(v_hi_kmh))

    def describe(self) -> str:
        return "full throttle" if self.kind == "full" else f"eco {self.v_lo_kmh:g}-{self.v_hi_kmh:g} km/h"


def speed_limits(track: Track, params: CarParams | float) -> tuple[np.ndarray, np.ndarray]:
    """(corner speed, braking curve) at the track's stations (m/s).

    Corner: mu_s*m*g_n = m*v^2*|kappa| (the friction circle's flat-road case: sqrt(mu_s*g*R)).
    Braking curve: from the end backwards (a closed track: twice round, so the first corner's
    limit reaches the last straight), v_i = min(corner_i, sqrt(v_{i+1}^2 + 2*a_i*ds)) with the
    deceleration a = BRAKE_GRIP*sqrt((mu_s*g_n)^2 - (v^2*kappa)^2) + g*sin (the grade helps uphill).
    """
    mu = params.mu_s if isinstance(params, CarParams) else float(params)  # (or mu_s itself)
    sin = np.clip(track.grade, -1.0, 1.0)
    gn = G * np.sqrt(1.0 - sin * sin)
    k = np.abs(track.curvature)
    corner = np.where(k > 0, np.sqrt(mu * gn / np.maximum(k, 1e-300)), V_FREE)
    corner = np.minimum(corner, V_FREE)
    vb = LK.braking_curve(corner, k, gn, sin, np.diff(track.s), float(mu), bool(track.closed), BRAKE_GRIP)
    return corner, vb


@dataclass
class LapResult:
    """One run of laps: per step rows (LAP_COLUMNS), per-lap times and energies, the balance."""

    track: Track
    driver: Driver
    laps: int
    code: int
    reason: str
    time: float  # s to the end of the last lap (nan when not reached)
    rows: dict[str, np.ndarray]
    lap_times: np.ndarray  # s
    lap_energies: np.ndarray  # J drawn from the battery per lap
    final_state: dict[str, float]
    balance: dict[str, float]

    @property
    def reached(self) -> bool:
        return self.code == sim.K.R_REACHED

    @property
    def energy(self) -> float:
        """Battery energy of the whole run (J): what the motor drew plus the pack's ohmic loss."""
        return self.final_state["E_cons"] + self.final_state["E_batt"]

    @property
    def km_per_kwh(self) -> float:
        return (self.laps * self.track.length / 1000.0) / (self.energy / 3.6e6) if self.energy > 0 else math.inf

    def summary(self) -> str:
        if not self.reached:
            return f"{self.track.name}, {self.laps} lap(s), {self.driver.describe()}: {self.reason}"
        return (f"{self.track.name}, {self.laps} lap(s), {self.driver.describe()}: {self.time:.3f} s, "
                f"{self.energy / 1e3:.2f} kJ ({self.energy / self.laps / 1e3:.2f} kJ per lap), "
                f"{self.km_per_kwh:.1f} km/kWh")


def _boundaries(rows: dict[str, np.ndarray], L: float, laps: int, total: float) -> np.ndarray:
    """Times at which the car crosses k*L, k = 0..laps (linear inside a step)."""
    t, s = rows["t"], rows["s"]
    marks = np.arange(laps + 1) * L
    out = np.interp(marks, s, t)
    out[-1] = total
    return out


def lap_balance(params: CarParams, final: dict[str, float], e_grade: float, e_brake: float) -> dict[str, float]:
    """sim.energy_balance of a lap's final state, with the work against the grade (potential
    energy gained) and the brakes."""
    b = sim.balance_of(params, final)
    total = b["sum"] + e_grade + e_brake
    supply = b["supply"]
    return {**b, "potential": e_grade, "brakes": e_brake, "sum": total,
            "relative_error": (total - supply) / abs(supply) if supply else 0.0}


def _lap_setup(track: Track, laps: int, dt: float, t_max: float | None):
    """The checked (distance, dt, t_max, max_steps) of a run of laps."""
    if not isinstance(laps, int) or isinstance(laps, bool) or not 1 <= laps <= 1000:
        raise SimulationError(f"laps = {laps!r} is not allowed; allowed a whole number in [1, 1000]")
    if laps > 1 and not track.closed:
        raise SimulationError(f"laps = {laps} is not allowed on the open track {track.name!r}; allowed 1")
    dt = check_dt(dt)
    distance = laps * track.length
    if t_max is None:
        t_max = min(MAX_LAP_TIME_S, max(120.0, 3.0 * distance))  # at least 1/3 m/s on average
    if not (isinstance(t_max, (int, float)) and 0 < t_max <= MAX_LAP_TIME_S):
        raise SimulationError(f"t_max = {t_max!r} s is not allowed; allowed (0, {MAX_LAP_TIME_S:g}] s")
    return distance, dt, float(t_max), int(sim.STEP_BUDGET_PER_DT * t_max / dt) + sim.STEP_BUDGET_FIXED


def _driver_args(driver: Driver) -> tuple[int, float, float]:
    return (LK.ECO if driver.kind == "eco" else LK.FULL), driver.v_lo_kmh / 3.6, driver.v_hi_kmh / 3.6


def lap_batch_arguments(params: CarParams | np.ndarray, track: Track, driver: Driver, ratios=None, laps: int = 1,
                        dt: float = sim.DEFAULT_DT, t_max: float | None = None,
                        speeds_kmh: np.ndarray | None = None) -> tuple:
    """The checked arguments of the lap batch kernels (lapkernel.run_laps, laplanes.run_laps_lanes)
    for :func:`simulate_laps`'s arguments."""
    P = sim.gear_ratio_matrix(params, ratios) if ratios is not None else sim.as_param_matrix(params)
    mode, v_lo, v_hi = _driver_args(driver)
    if speeds_kmh is None:
        VLO, VHI = np.full(P.shape[0], v_lo), np.full(P.shape[0], v_hi)
    else:
        sp = np.asarray(speeds_kmh, dtype=float).reshape(P.shape[0], 2)
        VLO, VHI = sp[:, 0] / 3.6, sp[:, 1] / 3.6
    distance, dt, t_max, max_steps = _lap_setup(track, laps, dt, t_max)
    # the braking curve depends on the grip only
    mus = P[:, sim.K.P_MUS]
    curves = {m: speed_limits(track, m)[1] for m in np.unique(mus)}
    VB = np.ascontiguousarray(np.stack([curves[m] for m in mus]))
    sin = np.clip(track.grade, -1.0, 1.0)
    return (P, track.s, sin, track.curvature, VB, track.length, track.closed, distance, mode, VLO, VHI, dt, t_max,
            max_steps)


def simulate_laps(params: CarParams | np.ndarray, track: Track, driver: Driver, ratios=None, laps: int = 1,
                  dt: float = sim.DEFAULT_DT, t_max: float | None = None,
                  speeds_kmh: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Many runs of ``laps`` laps (numba's threads; from sim.LANES_MIN_ROWS runs on, LANES of them
    per thread in lockstep: laplanes.run_laps_lanes), one per gear ratio of ``params``, or one per
    row of a parameter matrix (ratios None): reached, time (s), energy (J).
    ``speeds_kmh`` (n, 2): each run's eco speeds (v_lo, v_hi) instead of the driver's."""
    args = lap_batch_arguments(params, track, driver, ratios, laps, dt, t_max, speeds_kmh)
    P = args[0]
    if P.shape[0] >= LANES_MIN_ROWS:  # lockstep: LANES laps per thread stepped together (model/laplanes.py)
        codes, times, finals = run_laps_lanes(*args, numba.get_num_threads())
    else:
        codes, times, finals = LK.run_laps(*args)
    reached = codes == sim.K.R_REACHED
    energy = finals[:, sim.K.STATE_NAMES.index("E_cons")] + finals[:, sim.K.STATE_NAMES.index("E_batt")]
    return {"ratio": P[:, sim.K.P_I12].copy(), "reached": reached, "time": np.where(reached, times, np.inf),
            "energy": np.where(reached, energy, np.inf), "codes": codes}


def _run_lap_rows(args, capacity: int, max_steps: int):
    """lapkernel.run_lap with room for every row: a lap that fills the rows it was given (a narrow
    eco band's many short steps, a long dt) is run again, deterministically, with more, so no row
    (and no energy of the last ones) is dropped. (code, event time, rows used, final state, rows)."""
    while True:
        rows = np.zeros((capacity, LK.NLC))
        code, t_end, nrow, yf = LK.run_lap(*args, rows)
        if nrow < capacity:
            return code, t_end, nrow, yf, rows
        if capacity >= max_steps + 2:
            raise SimulationError(f"the lap wrote more than {capacity} rows for at most {max_steps} steps; "
                                  "allowed one row per step")
        capacity = min(max_steps + 2, 4 * capacity)


def simulate_lap(params: CarParams, track: Track, driver: Driver = Driver(), laps: int = 1,
                 dt: float = sim.DEFAULT_DT, t_max: float | None = None) -> LapResult:
    """Run ``laps`` laps of ``track`` from standstill (an open track: its length once)."""
    if not isinstance(params, CarParams):
        raise SimulationError(f"params must be a CarParams, got {type(params).__name__}")
    distance, dt, t_max, max_steps = _lap_setup(track, laps, dt, t_max)
    _, vb = speed_limits(track, params)
    sin = np.clip(track.grade, -1.0, 1.0)
    args = (params.as_array(), track.s, sin, track.curvature, vb, track.length, track.closed, distance,
            *_driver_args(driver), dt, t_max, max_steps)
    code, t_end, nrow, yf, rows = _run_lap_rows(args, min(max_steps, int(t_max / dt) * 4 + 20000) + 2, max_steps)
    cols = rows[:nrow].T.copy()  # (one copy: the columns, each contiguous)
    r = {name: cols[j] for j, name in enumerate(LK.LAP_COLUMNS)}
    final = {name: float(yf[j]) for j, name in enumerate(sim.K.STATE_NAMES)}
    reached = code == sim.K.R_REACHED
    e_grade, e_brake = float(r["E_grade"][-1]), float(r["E_brake"][-1])
    bal = lap_balance(params, final, e_grade, e_brake)
    if reached:
        b = _boundaries(r, track.length, laps, float(t_end))
        b[0] = 0.0  # (the car may stand at s = 0 for a while: the first lap starts at t = 0)
        lap_times = np.diff(b)
        e_b = np.interp(b, r["t"], r["E_cons"] + r["E_batt"])
        e_b[-1] = final["E_cons"] + final["E_batt"]
        lap_energies = np.diff(e_b)
    else:
        lap_times = np.zeros(0)
        lap_energies = np.zeros(0)
    return LapResult(track, driver, laps, code, REASONS.get(code, "running"), float(t_end) if reached else math.nan,
                     r, lap_times, lap_energies, final, bal)
