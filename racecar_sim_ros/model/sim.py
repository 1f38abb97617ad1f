"""Simulation API: events, supply modes, one run with every output, and batches of runs.

>>> from racecar_sim_ros.model import load_car, simulate, Event
>>> r = simulate(load_car().params, Event.speed_kmh(40))
>>> r.reached, round(r.event_time, 3)          # doctest: +SKIP
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numba
import numpy as np

from racecar_sim_ros.model import kernel as K, outputs
from racecar_sim_ros.model.lanes import LANES, integrate_batch_lanes
from racecar_sim_ros.model.params import CarParams, ParameterError, NPARAM
from racecar_sim_ros.model.events import Event, SimulationError  # noqa: F401 - the event vocabulary (model.events)

PARALLEL_MIN_ROWS = 4  # batches smaller than this run on one thread
LANES_MIN_ROWS = LANES  # batches of at least this many rows run in lockstep (model/lanes.py)
DEFAULT_DT = 2e-2  # s, the longest step (refined through the launch and at switches); see bench/bench_core.py
#: integrators: exponential RK4 on the motor current (default: steps follow the slow mechanics),
#: classical RK4 with steps inside its stability limit for the current (the reference up to 0.2)
METHODS = {"exp4": K.M_EXP4, "rk4": K.M_RK4}


@dataclass(frozen=True)
class MeasuredVoltage:
    """The model's supply input u(t): terminal voltage samples (t in s, u in V) replacing the
    Thevenin battery, held constant outside them, with the 1-sigma uncertainty of U. A measured
    series gives one: the ``supply`` of a ``racecar_sim_ros.measured.VoltageSeries``."""

    t: np.ndarray
    u: np.ndarray
    uncertainty: float = 0.0  # V, 1-sigma of the measurement (noise + calibration)

    def __post_init__(self) -> None:
        t = np.ascontiguousarray(self.t, dtype=np.float64)
        u = np.ascontiguousarray(self.u, dtype=np.float64)
        if t.ndim != 1 or u.shape != t.shape or t.size == 0:
            raise SimulationError(f"measured voltage: t and u must be equal-length 1-D arrays, got {t.shape} and {u.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(u))):
            raise SimulationError("measured voltage: NaN or infinite samples; clean the series first "
                                  "(racecar_sim_ros.measured)")
        if t.size > 1 and np.any(np.diff(t) <= 0):
            i = int(np.argmax(np.diff(t) <= 0))
            raise SimulationError(f"measured voltage: time not strictly increasing at index {i + 1} (t={t[i + 1]!r} s)")
        if np.any(u < 0):
            raise SimulationError(f"measured voltage: negative voltage {u.min()!r} V")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "u", u)

    def scaled(self, factor: float) -> "MeasuredVoltage":
        return MeasuredVoltage(self.t, self.u * factor, self.uncertainty * factor)


_EMPTY = np.zeros(0)


def _supply_arrays(supply: MeasuredVoltage | None) -> tuple[np.ndarray, np.ndarray]:
    if supply is None:
        return _EMPTY, _EMPTY
    if not isinstance(supply, MeasuredVoltage):
        raise SimulationError(f"supply must be None (Thevenin battery) or MeasuredVoltage, got {type(supply).__name__}")
    return supply.t, supply.u


#: the allowed range of the longest step dt (s)
DT_RANGE = (1e-6, 5e-2)


def check_dt(dt: float, error: type[Exception] = SimulationError) -> float:
    """dt as a float, or ``error`` naming the value and DT_RANGE."""
    lo, hi = DT_RANGE
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and lo <= dt <= hi):
        raise error(f"dt = {dt!r} s outside the allowed range [{lo:g}, {hi:g}] s")
    return float(dt)


def _supply_dt(dt: float, u_t: np.ndarray) -> float:
    """The longest step with a measured supply: no longer than its samples' spacing. The voltage is
    interpolated linearly between samples; a step across several of them would see it at its
    stage times only (aliasing the pack's noise into the current), so steps follow the samples."""
    if u_t.size > 1:
        return min(dt, max(float(np.min(np.diff(u_t))), DT_RANGE[0]))
    return dt


def _method(method: str) -> int:
    if method not in METHODS:
        raise SimulationError(f"method {method!r} unknown; allowed: {', '.join(METHODS)}")
    return METHODS[method]


REASONS = {
    K.R_REACHED: "reached",
    K.R_TMAX: "target not reached within t_max",
    K.R_CANNOT: "target cannot be reached: the car settles below it",
    K.R_STUCK: "the car does not move: drive torque below the static resistance",
    K.R_BUDGET: "step budget exhausted: the run needs more integration steps or mode switches than allowed "
                "(time constants far below dt)",
    K.R_TIPPED: "the car tips over: a wheel lifts off (w too high for l_f, l_b)",
    K.R_NO_CURRENT: "the car does not move: the supply voltage does not exceed U_brush, no current flows",
    K.R_DIVERGED: "numerical failure: even the shortest step breaks the energy balance (parameters at the limits "
                  "of floating point)",
    K.R_UNBALANCED: "numerical failure: the run's energy balance does not close (stiff dynamics the steps did not "
                    "resolve)",
}
#: step budget of one run: STEP_BUDGET_PER_DT * t_max/dt + STEP_BUDGET_FIXED steps (the electrical
#: time constant and the launch shorten steps below dt) and at most SWITCH_BUDGET mode switches
STEP_BUDGET_PER_DT = 10
STEP_BUDGET_FIXED = 100_000
SWITCH_BUDGET = 10_000


def step_budget(event: Event, dt: float) -> tuple[int, int]:
    """(max steps, max mode switches) of one run of ``event`` with step ``dt`` (s)."""
    return int(STEP_BUDGET_PER_DT * event.t_max / dt) + STEP_BUDGET_FIXED, SWITCH_BUDGET


def _budget_detail(p: CarParams, final: dict[str, float], n_switches: int, dt: float, battery: bool) -> str:
    """Why a run used up its step budget: switches, or the electrical time constant."""
    if n_switches >= SWITCH_BUDGET:
        return f"step budget exhausted: {n_switches} mode switches"
    r_source = p.R_batt if battery else 0.0
    tau = (p.L_s + p.L_r) / (p.R_s + p.R_r + p.R_wire + r_source + p.L_sr * p.i12 * final["omega_b"])
    if 1.5 * tau < dt:
        return (f"step budget exhausted: the electrical time constant L/(R + L_sr*omega_m) = {tau:.3g} s "
                f"needs steps far below dt = {dt:g} s")
    return REASONS[K.R_BUDGET]


def balance_detail(params: CarParams, final: dict[str, float]) -> str:
    """Which term breaks the whole-run energy balance of a run that ended R_UNBALANCED: the most
    negative loss, else the largest stored or lost term against the supplied energy."""
    b = balance_of(params, final)
    neg = min(LOSSES, key=lambda k: b[k])
    if b[neg] < 0.0:
        return (f"numerical failure: the energy balance does not close, {neg} = {b[neg]:.4g} J < 0 "
                f"(supplied {b['supply']:.4g} J)")
    big = max(("kinetic", "rotational", "magnetic") + LOSSES, key=lambda k: abs(b[k]))
    return (f"numerical failure: the energy balance does not close, stored + lost {b['sum']:.4g} J against "
            f"supplied {b['supply']:.4g} J (relative error {b['relative_error']:.3g}; largest term {big} = "
            f"{b[big]:.4g} J)")


def _tip_detail(signals: dict[str, np.ndarray]) -> str:
    """Which axle lifted at the end of a tipped run."""
    if not signals["t"].size:
        return REASONS[K.R_TIPPED]
    front = signals["F_nf"][-1] <= signals["F_nb"][-1]
    return ("the car tips over: the front wheels lift off (w too high for l_b)" if front else
            "the car tips over: the rear wheels lift off (w too high for l_f)")


@dataclass
class SimResult:
    """One run: whether and when the event was reached, and every output over time (SI)."""

    event: Event
    reached: bool
    event_time: float  # s (interpolated inside the step); nan when not reached
    code: int
    reason: str
    signals: dict[str, np.ndarray]  # OUTPUT_NAMES -> array over the recorded times
    final_state: dict[str, float]  # STATE_NAMES -> value at the end of the run (incl. loss integrals)
    n_switches: int
    dt: float
    n_steps: int = 0  # integration steps taken (at most sim.step_budget)

    units = dict(zip(K.OUTPUT_NAMES, K.OUTPUT_UNITS))

    @property
    def t(self) -> np.ndarray:
        return self.signals["t"]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def at(self, name: str, t: float | np.ndarray) -> float | np.ndarray:
        """Signal ``name`` linearly interpolated at time(s) t."""
        return np.interp(t, self.signals["t"], self.signals[name])

    def to_csv(self, path) -> None:
        """Every signal as one CSV column (header: name [unit])."""
        names = list(K.OUTPUT_NAMES)
        header = ",".join(f"{n} [{self.units[n]}]" for n in names)
        with outputs.replacing(path) as tmp:
            np.savetxt(tmp, np.column_stack([self.signals[n] for n in names]), delimiter=",", header=header,
                       comments="", fmt="%.9g")

    def summary(self) -> str:
        fs = self.final_state
        s = (f"{self.event.describe()}: " + (f"{self.event_time:.4f} s" if self.reached else self.reason)
             + f"; final v {fs['v'] * 3.6:.2f} km/h, s {fs['s']:.2f} m, E {fs['E_cons'] / 1e3:.2f} kJ,"
             f" peak I {float(np.max(self.signals['I'])):.1f} A")
        return s


def simulate(params: CarParams, event: Event, supply: MeasuredVoltage | None = None,
             dt: float = DEFAULT_DT, record_dt: float | None = 0.01, method: str = "exp4") -> SimResult:
    """Simulate one run of ``event``.

    ``dt`` (s) is the longest step; ``method`` the integrator (:data:`METHODS`).

    Outputs on a uniform grid t = 0, record_dt, 2 record_dt, ... plus the last row at the end of
    the run (the event time), interpolated inside the steps; ``record_dt=None`` gives every
    integration step instead.
    """
    if not isinstance(params, CarParams):
        raise SimulationError(f"params must be a CarParams, got {type(params).__name__}")
    dt = check_dt(dt)
    meth = _method(method)
    if record_dt is not None and not (math.isfinite(record_dt) and record_dt > 0):
        raise SimulationError(f"record_dt = {record_dt!r} s must be > 0 (or None for every step)")
    u_t, u_v = _supply_arrays(supply)
    dt = _supply_dt(dt, u_t)
    if record_dt is None:
        cap = int(event.t_max / dt) * 2 + 20000
    else:
        cap = int(event.t_max / record_dt) + 3
    if cap > 5_000_000:
        raise SimulationError(f"recording {cap} rows (t_max {event.t_max:g} s every {record_dt or dt:g} s) is more "
                              "than 5e6: give a larger record_dt or a shorter t_max")
    rec = np.zeros((cap, K.NREC))
    p = params.as_array()
    samples = np.zeros((0, 4))
    ws = np.zeros(K.NWORK)
    kind, target, t_max, rdt = Event.KINDS[event.kind], float(event.target), float(event.t_max), float(record_dt or 0.0)
    max_steps, max_switches = step_budget(event, dt)
    K.begin(p, u_t, u_v, _EMPTY, samples, rec, cap, ws)
    ws[K.W_METHOD] = meth
    # in slices of bounded work: a compiled kernel cannot be interrupted, Python between slices can (Ctrl-C)
    while not K.advance(p, kind, target, t_max, dt, u_t, u_v, _EMPTY, samples, rdt, rec, cap, ws,
                        max_steps, max_switches, K.SLICE_EVALS):
        pass
    code, te, n_rec, nsw = int(ws[K.W_CODE]), float(ws[K.W_TEVENT]), int(ws[K.W_NREC]), int(ws[K.W_NSW])
    yf = ws[K.W_Y:K.W_Y + K.NS]
    if n_rec >= cap and record_dt is None:
        raise SimulationError(f"more than {cap} integration steps to record; give record_dt")
    out = K.outputs_from_records(p, rec, n_rec, u_t, u_v)
    signals = {name: out[:, j].copy() for j, name in enumerate(K.OUTPUT_NAMES)}
    final = {name: float(yf[j]) for j, name in enumerate(K.STATE_NAMES)}
    reason = (_tip_detail(signals) if code == K.R_TIPPED else
              _budget_detail(params, final, nsw, dt, supply is None) if code == K.R_BUDGET else
              balance_detail(params, final) if code == K.R_UNBALANCED else REASONS[code])
    return SimResult(event, code == K.R_REACHED, te, code, reason, signals, final, nsw, dt, int(ws[K.W_STEP]))


@dataclass
class BatchResult:
    """Many runs of one event: per run the code, event time, final state and sampled signals."""

    event: Event
    codes: np.ndarray  # (n,) int, K.R_*
    event_time: np.ndarray  # (n,) s, nan where not reached
    final: np.ndarray  # (n, NS) final states (order kernel.STATE_NAMES)
    sample_t: np.ndarray  # (m,) s
    samples: np.ndarray  # (n, m, 4): v (m/s), s (m), I (A), E_cons (J) at sample_t
    switches: np.ndarray  # (n,) number of grip/slide switches

    SAMPLE_NAMES = ("v", "s", "I", "E_cons")

    @property
    def reached(self) -> np.ndarray:
        return self.codes == K.R_REACHED

    def sample(self, name: str) -> np.ndarray:
        return self.samples[:, :, self.SAMPLE_NAMES.index(name)]

    def final_value(self, name: str) -> np.ndarray:
        return self.final[:, K.STATE_NAMES.index(name)]


def as_param_matrix(params: CarParams | Sequence[CarParams] | np.ndarray) -> np.ndarray:
    """Rows of packed parameter vectors from CarParams object(s) or an (n, NPARAM) array."""
    if isinstance(params, CarParams):
        return params.as_array()[None, :]
    if isinstance(params, np.ndarray):
        P = np.ascontiguousarray(params, dtype=np.float64)
        if P.ndim != 2 or P.shape[1] != NPARAM:
            raise SimulationError(f"parameter matrix must have shape (n, {NPARAM}), got {P.shape}")
        from racecar_sim_ros.model.params import IDX
        finite = np.isfinite(P)
        finite[:, IDX["I_max"]] = ~np.isnan(P[:, IDX["I_max"]])  # I_max = inf means no limit
        if not np.all(finite):
            raise SimulationError("parameter matrix has NaN (or infinite) entries")
        return P
    rows = list(params)
    if not rows or not all(isinstance(r, CarParams) for r in rows):
        raise SimulationError("params must be CarParams, a non-empty sequence of CarParams or an array")
    return np.stack([r.as_array() for r in rows])


def batch_arguments(params: CarParams | Sequence[CarParams] | np.ndarray, event: Event,
                    supply: MeasuredVoltage | None = None, dt: float = DEFAULT_DT,
                    sample_t: Iterable[float] | None = None, method: str = "exp4") -> tuple:
    """The checked arguments of the batch kernels (kernel.integrate_batch, lanes.integrate_batch_lanes
    without its thread count) for :func:`simulate_batch`'s arguments."""
    P = as_param_matrix(params)
    dt = check_dt(dt)
    meth = _method(method)
    u_t, u_v = _supply_arrays(supply)
    dt = _supply_dt(dt, u_t)
    st = np.ascontiguousarray(np.zeros(0) if sample_t is None else np.asarray(list(sample_t) if not isinstance(sample_t, np.ndarray) else sample_t, dtype=np.float64))
    if st.size and np.any(np.diff(st) < 0):
        raise SimulationError("sample_t must be sorted")
    return (P, Event.KINDS[event.kind], float(event.target), float(event.t_max), dt, u_t, u_v, st,
            *step_budget(event, dt), meth)


def simulate_batch(params: CarParams | Sequence[CarParams] | np.ndarray, event: Event,
                   supply: MeasuredVoltage | None = None, dt: float = DEFAULT_DT,
                   sample_t: Iterable[float] | None = None, method: str = "exp4") -> BatchResult:
    """Simulate many parameter sets in one call (numba, parallel over the machine's cores).

    Matrix rows are not re-validated element by element (build them from validated CarParams,
    e.g. with :func:`gear_ratio_matrix` or ``CarParams.as_array``).
    """
    args = batch_arguments(params, event, supply, dt, sample_t, method)
    P, st = args[0], args[7]
    if P.shape[0] >= LANES_MIN_ROWS:  # lockstep: the common steps of LANES rows at once (model/lanes.py)
        codes, times, finals, samples, sw = integrate_batch_lanes(*args, numba.get_num_threads())
    else:  # a parallel region costs more than it gives for a few rows (measured: bench/bench_optimize.py)
        run = K.integrate_batch if P.shape[0] >= PARALLEL_MIN_ROWS else K.integrate_batch_serial
        codes, times, finals, samples, sw = run(*args)
    return BatchResult(event, codes, times, finals, st, samples, sw)


def gear_ratio_matrix(params: CarParams, ratios: Iterable[float]) -> np.ndarray:
    """Packed parameter rows of ``params`` with i12 set to each ratio (validated > 0)."""
    r = np.asarray(list(ratios) if not isinstance(ratios, np.ndarray) else ratios, dtype=np.float64)
    if r.ndim != 1 or r.size == 0 or not np.all(np.isfinite(r)) or np.any(r <= 0):
        raise ParameterError(f"i12: gear ratios must be finite and > 0, got {r!r}")
    P = np.repeat(params.as_array()[None, :], r.size, axis=0)
    P[:, K.P_I12] = r
    return P


def event_times(params: CarParams, event: Event, ratios: Iterable[float],
                supply: MeasuredVoltage | None = None, dt: float = DEFAULT_DT) -> np.ndarray:
    """Event time (s; inf where not reached) for each gear ratio: the optimiser's objective."""
    b = simulate_batch(gear_ratio_matrix(params, ratios), event, supply, dt)
    t = b.event_time.copy()
    t[~b.reached] = np.inf
    return t


def energy_balance(result: SimResult, params: CarParams) -> dict[str, float]:
    """Supply energy against kinetic + rotational + magnetic energy + every loss (J) at the end of a run.

    relative_error = (sum - supply) / |supply|; a run that drew nothing (no current) has 0 when
    nothing was stored or lost either.
    """
    return balance_of(params, result.final_state)


#: the loss integrals of the state (J), in STATE_NAMES order
LOSSES = ("E_ohmic", "E_brush", "E_res", "E_chain", "E_roll", "E_bear", "E_air", "E_slip")


def balance_of(params: CarParams, f: dict[str, float]) -> dict[str, float]:
    """:func:`energy_balance` of a final state f (STATE_NAMES -> value)."""
    p = params
    v, wf, wb, I = f["v"], f["omega_f"], f["omega_b"], f["I"]
    wm = p.i12 * wb
    kinetic = 0.5 * (p.m0 + p.m_f + p.m_b) * v * v
    rotational = 0.5 * p.J_f * wf * wf + 0.5 * p.J_b * wb * wb + 0.5 * p.J_r * wm * wm
    magnetic = float(K.magnetic_energy(p.as_array(), I))  # integral of I dpsi (saturation option: rhs.py)
    losses = {k: f[k] for k in LOSSES}
    stored = kinetic + rotational + magnetic
    total = stored + sum(losses.values())
    supply = f["E_cons"]
    if supply != 0.0:
        err = (total - supply) / abs(supply)
    else:  # nothing drawn (e.g. U <= U_brush: no current): balanced when nothing was stored or lost
        err = 0.0 if total == 0.0 else math.copysign(math.inf, total)
    return {"supply": supply, "kinetic": kinetic, "rotational": rotational, "magnetic": magnetic,
            **losses, "sum": total, "relative_error": err}
