"""The filtering process (Section 4 of Szántó, Ádámkó, Sziki, Appl. Sci. 2025, 15, 6889) and beyond.

Specification: shared/docs/model.md, "The filtering process". SI units inside; every quantity
carries its unit in its name or docstring. No ROS.

What is here
------------
* :func:`screen` -- the one-at-a-time screen: for each input x_i (the 29 :data:`INPUTS`) the
  output change for x_i <- x_i (1 + delta) (Table A1, Figure 7), the derivative estimates
  (forward = the paper's, backward and central from the x_i (1 - delta) run), the allowed input
  uncertainty for a per-input share b of a total budget (Table A2, Figure 8), the ranking, the
  kept set (configurable threshold), the Gaussian propagation of the Table 1 uncertainties
  (Delta y, and the speed band along the whole run, Figure 6) and a per-input nonlinearity flag
  (forward against central difference). 1 + 2n runs in one batch (59 for n = 29).
* :func:`monte_carlo` -- JCGM 101 style propagation of the uncertainties (seeded, sample count
  configurable) compared with the linear result: output standard deviation, 95 % coverage
  interval endpoints (JCGM 101 section 8 validation of the GUM framework), the band, and per
  input the regression slope of the Monte Carlo sample against the finite-difference derivative;
  disagreements beyond a tolerance are flagged.
* :func:`morris_screen`, :func:`sobol_indices` -- global screens with SALib (elementary effects;
  first-order and total Sobol indices within a run budget) that show interactions the
  one-at-a-time screen cannot see.
* :func:`compare_published` -- our Table A1/A2 against the published ones: Spearman rank
  correlation and overlap of the kept sets (``python -m racecar_sim_ros.analysis.sensitivity
  --compare-published`` prints it).

The output y (:class:`OutputSpec`): ``speed_at_t_star`` (default; speed at the moment t* at which
the nominal run completes the event, e.g. reaches 40 km/h), ``event_time``, ``speed_at_distance``
(speed when the car passes a distance) or ``energy`` (energy delivered at the supply terminals,
E_cons, until the event is complete).

The measured-voltage case: pass ``supply=MeasuredVoltage(...)`` (see :mod:`.voltage`). U is then
no longer the Table 1 estimate: its nominal value is the time-weighted mean of the measured series
over [0, t*], its uncertainty the measurement uncertainty (``supply.uncertainty``), and perturbing
U scales the whole measured series (``MeasuredVoltage.scaled``). Because one batch call shares one
supply, rows with a different U scale are run as separate batch calls (grouped automatically).

Models: the analyses work on any object with the :class:`Model` interface; :class:`CarModel`
wraps the simulation, :class:`FunctionModel` an analytic function (used by the tests to check
the method against known derivatives). Studies too big for one machine run their batches
through an :mod:`executor <.executor>` (local by default, Dask when a scheduler is given).
"""
from __future__ import annotations

import csv
import io
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from racecar_sim_ros.model import kernel as K
from racecar_sim_ros.analysis.executor import Executor, get_executor, split_rows
from racecar_sim_ros.model.params import ALL_SPECS, Car, CarParams, INPUTS, PAIR, input_vector_index
from racecar_sim_ros.model.sim import DEFAULT_DT, Event, MeasuredVoltage, simulate_batch
from racecar_sim_ros.model.errors import RacecarError


def _rows_csv(rows, row_type, path: "str | Path | None" = None) -> str:
    """Dataclass rows as CSV (header: the field names; floats with 10 significant digits)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = [f.name for f in row_type.__dataclass_fields__.values()]
    w.writerow(names)
    for r in rows:
        d = asdict(r)
        w.writerow([f"{d[k]:.10g}" if isinstance(d[k], float) else d[k] for k in names])
    s = buf.getvalue()
    if path is not None:
        Path(path).write_text(s)
    return s


class SensitivityError(RacecarError):
    """A filtering-process request is invalid (names the field, the value and what is allowed)."""


# --------------------------------------------------------------------------------------------
# published figures (Table A1/A2 of the 2025 paper; shared/reference/tableA1_A2.csv)
# --------------------------------------------------------------------------------------------
#: (input, A1 [%] for a +5 % input change, A2 [%] allowed input uncertainty for a 2 % output share).
#: U's A1 is 6.2301 (the plain-text copy shows 0.2301; A1*A2 = 10 restores the lost digit).
PUBLISHED_A1_A2: tuple[tuple[str, float, float], ...] = (
    ("U", 6.2301, 1.6051), ("m0", 2.4704, 4.048), ("eta", 1.551279, 6.446293), ("U_brush", 1.2817, 7.8022),
    ("R", 0.5853, 17.086), ("R_s", 0.4972, 20.113), ("i12", 0.3157, 31.678), ("R_r", 0.294016, 34.01172),
    ("m_b", 0.2319, 43.125), ("mu_roll_b", 0.2295, 43.573), ("R_wire", 0.1774, 56.355),
    ("mu_roll_f", 0.1629, 61.371), ("m_f", 0.149842, 66.73718), ("L_r", 0.138, 72.459), ("J_r", 0.1369, 73.061),
    ("M_res", 0.1283, 77.949), ("l_b", 0.1114, 89.771), ("C", 0.103202, 96.89778), ("A", 0.1032, 96.898),
    ("rho_air", 0.1032, 96.898), ("w", 0.0984, 101.65), ("l_f", 0.0962, 103.91), ("mu_bearing", 0.068368, 146.2675),
    ("d", 0.0684, 146.27), ("L_s", 0.0585, 171.05), ("L_sr", 0.0512, 195.35), ("J_b", 0.0464, 215.67),
    ("mu_s_mu_c", 0.020672, 483.7421), ("J_f", 0.0036, 2796.4),
)
#: the paper's kept set for the 40 km/h task (Section 5): U, m0, eta, i12, R, U_brush and the
#: motor winding resistances (rotor R_r, stator R_s)
PUBLISHED_KEPT: tuple[str, ...] = ("U", "m0", "eta", "i12", "R", "U_brush", "R_r", "R_s")
#: published relative speed uncertainty over 1..40 km/h (Figure 6), %
PUBLISHED_BAND_PCT = (5.0, 9.0)
_PUBLISHED_ALIASES = {"mu_s_and_mu_c": PAIR, "mu_s/mu_c": PAIR, "mu_s_mu_c": PAIR}

#: output kinds and their SI units
OUTPUT_UNITS = {"speed_at_t_star": "m/s", "event_time": "s", "speed_at_distance": "m/s", "energy": "J"}


# --------------------------------------------------------------------------------------------
# settings
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class OutputSpec:
    """Which output y the filtering process analyses.

    * ``speed_at_t_star`` (m/s): speed at the nominal event time t* (the paper's y);
    * ``event_time`` (s): time to complete the event (speed or distance events);
    * ``speed_at_distance`` (m/s): speed when passing ``distance_m`` (default: the event's distance);
    * ``energy`` (J): energy delivered at the supply terminals (E_cons) until the event is complete.
    """

    kind: str = "speed_at_t_star"
    distance_m: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in OUTPUT_UNITS:
            raise SensitivityError(f"output {self.kind!r} unknown; allowed: {', '.join(OUTPUT_UNITS)}")
        if self.distance_m is not None:
            d = self.distance_m
            if isinstance(d, bool) or not isinstance(d, (int, float)) or not (math.isfinite(d) and d > 0):
                raise SensitivityError(f"output distance_m = {d!r} must be a finite number > 0 m")
            if self.kind != "speed_at_distance":
                raise SensitivityError(f"output distance_m is only used with 'speed_at_distance', not {self.kind!r}")

    @property
    def unit(self) -> str:
        return OUTPUT_UNITS[self.kind]

    @classmethod
    def parse(cls, spec: "OutputSpec | str | None") -> "OutputSpec":
        if spec is None:
            return cls()
        if isinstance(spec, OutputSpec):
            return spec
        if isinstance(spec, str):
            return cls(spec)
        raise SensitivityError(f"output must be an OutputSpec or one of {', '.join(OUTPUT_UNITS)}, got {spec!r}")


@dataclass(frozen=True)
class Budget:
    """Total allowed relative output uncertainty and its equal share per input.

    ``b = total / sqrt(n)`` (n = number of screened inputs unless given); ``paper_rounding``
    rounds b to one significant digit, as the paper does (10 % / sqrt(29) = 1.857 % -> 2 %);
    ``per_input`` overrides b. Fractions, not percent (0.10 = 10 %).
    """

    total: float = 0.10
    n: int | None = None
    paper_rounding: bool = False
    per_input: float | None = None

    def __post_init__(self) -> None:
        t = self.total
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t <= 0:
            raise SensitivityError(f"budget total = {t!r} must be a finite number > 0 (a fraction: 0.10 = 10 %)")
        if t > 1:
            raise SensitivityError(f"budget total = {t!r} is a fraction and must be <= 1 (0.10 = 10 %, not 10)")
        if self.n is not None and (isinstance(self.n, bool) or not isinstance(self.n, int) or self.n < 1):
            raise SensitivityError(f"budget n = {self.n!r} must be an integer >= 1 (number of inputs sharing it)")
        p = self.per_input
        if p is not None and (isinstance(p, bool) or not isinstance(p, (int, float)) or not (math.isfinite(p) and 0 < p <= 1)):
            raise SensitivityError(f"budget per_input = {p!r} must be in (0, 1] (a fraction)")

    def share(self, n_inputs: int) -> float:
        """b, the per-input share (fraction)."""
        if self.per_input is not None:
            return float(self.per_input)
        n = self.n if self.n is not None else n_inputs
        b = self.total / math.sqrt(n)
        if self.paper_rounding:
            b = float(f"{b:.1g}")
        return b


def _check_delta(delta: Any) -> float:
    if isinstance(delta, bool) or not isinstance(delta, (int, float)) or not math.isfinite(delta) or not 0 < delta < 1:
        raise SensitivityError(f"delta = {delta!r} must be a number with 0 < delta < 1 (relative perturbation, 0.05 = 5 %)")
    return float(delta)


def _check_inputs(inputs: Iterable[str] | None) -> tuple[str, ...]:
    if inputs is None:
        return INPUTS
    if isinstance(inputs, str):
        inputs = [inputs]
    names = tuple(inputs)
    if not names:
        raise SensitivityError("inputs: empty; give at least one of " + ", ".join(INPUTS))
    bad = [n for n in names if n not in INPUTS]
    if bad:
        raise SensitivityError(f"unknown input(s) {bad}; allowed: {', '.join(INPUTS)}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SensitivityError(f"input(s) {dup} given more than once")
    return names


# --------------------------------------------------------------------------------------------
# models
# --------------------------------------------------------------------------------------------
class Model:
    """Interface of what the analyses need (see :class:`CarModel`, :class:`FunctionModel`).

    ``evaluate(X)`` takes input values (n, k) in physical units (order ``names``) and returns
    (n, 1 + nb): column 0 the output y, columns 1.. the band quantity at ``band_t``.
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    x0: np.ndarray
    uncertainty: np.ndarray  # absolute, standard (1 sigma), input units
    output_name: str = "y"
    output_unit: str = "1"
    band_t: np.ndarray | None = None  # s
    band_name: str = "v"
    band_unit: str = "m/s"
    #: inputs the Monte Carlo must draw from a few stratified levels (name -> number of levels)
    discrete_levels: Mapping[str, int] = {}

    def evaluate(self, X: np.ndarray, with_band: bool = True,
                 progress: Callable[[int], None] | None = None) -> np.ndarray:
        raise NotImplementedError

    def limits(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(lo, hi, lo_open, hi_open) of every input's physically allowed range."""
        k = len(self.names)
        return np.full(k, -np.inf), np.full(k, np.inf), np.zeros(k, bool), np.zeros(k, bool)

    def valid(self, X: np.ndarray) -> np.ndarray:
        """(n, k) bool: True where the input value is inside its allowed range."""
        lo, hi, lo_open, hi_open = self.limits()
        with np.errstate(invalid="ignore"):
            ok_lo = np.where(lo_open, X > lo, X >= lo)
            ok_hi = np.where(hi_open, X < hi, X <= hi)
        return ok_lo & ok_hi & np.isfinite(X)

    def meta(self) -> dict:
        return {}

    def close(self) -> None:
        pass


class FunctionModel(Model):
    """y = f(X) for an analytic function: ``f`` maps (n, k) to (n,) or (n, 1 + len(band_t))."""

    def __init__(self, f: Callable[[np.ndarray], np.ndarray], names: Sequence[str], x0: Sequence[float],
                 uncertainty: Sequence[float] | None = None, *, units: Sequence[str] | None = None,
                 band_t: Sequence[float] | None = None, output_name: str = "y", output_unit: str = "1",
                 bounds: tuple[Sequence[float], Sequence[float]] | None = None) -> None:
        self.f = f
        self.names = tuple(names)
        self.x0 = np.asarray(x0, dtype=float)
        k = len(self.names)
        if self.x0.shape != (k,):
            raise SensitivityError(f"x0 must have {k} values (one per name), got shape {self.x0.shape}")
        self.uncertainty = np.zeros(k) if uncertainty is None else np.asarray(uncertainty, dtype=float)
        if self.uncertainty.shape != (k,) or np.any(~np.isfinite(self.uncertainty)) or np.any(self.uncertainty < 0):
            raise SensitivityError(f"uncertainty must be {k} finite values >= 0")
        self.units = tuple(units) if units is not None else ("1",) * k
        self.band_t = None if band_t is None else np.asarray(band_t, dtype=float)
        self.output_name, self.output_unit = output_name, output_unit
        self.band_name, self.band_unit = "y(t)", output_unit
        self._bounds = None if bounds is None else (np.asarray(bounds[0], float), np.asarray(bounds[1], float))
        self.n_runs = 0

    def limits(self):
        if self._bounds is None:
            return super().limits()
        k = len(self.names)
        return self._bounds[0], self._bounds[1], np.zeros(k, bool), np.zeros(k, bool)

    def evaluate(self, X, with_band=True, progress=None):
        X = np.atleast_2d(np.asarray(X, dtype=float))
        Y = np.asarray(self.f(X), dtype=float)
        if Y.ndim == 1:
            Y = Y[:, None]
        if Y.shape[0] != X.shape[0]:
            raise SensitivityError(f"model function returned {Y.shape[0]} rows for {X.shape[0]} inputs")
        self.n_runs += X.shape[0]
        if progress:
            progress(X.shape[0])
        return Y if with_band else Y[:, :1]


@dataclass(frozen=True)
class _RunSpec:
    """Everything a worker needs to turn parameter rows into outputs (picklable)."""

    output: str
    ev_kind: str
    ev_target: float
    ev_tmax: float
    dt: float
    supply_t: np.ndarray | None
    supply_u: np.ndarray | None
    t_star: float
    band_t: np.ndarray
    with_band: bool
    cross_var: str | None  # "v" or "s" for trace outputs, None: quantity at t*
    cross_target: float
    quantity: str  # "v" or "E_cons"
    trace_T: float  # s, first trace duration
    dense_dt: float  # s, sample spacing of the trace
    t_limit: float  # s, longest trace


def _lagrange4(tt: np.ndarray, yy: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Cubic through 4 points per row: tt, yy (n, 4), evaluated at x (n,)."""
    out = np.zeros(x.shape)
    for j in range(4):
        w = np.ones(x.shape)
        for m in range(4):
            if m != j:
                w *= (x - tt[:, m]) / (tt[:, j] - tt[:, m])
        out += w * yy[:, j]
    return out


def crossing_interp(tg: np.ndarray, C: np.ndarray, Q: np.ndarray, target: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row, the first time C crosses ``target`` upwards and Q at that time (local cubics).

    tg (m,) sample times, C and Q (n, m). Returns (t_cross, q_cross, ok)."""
    n, m = C.shape
    if m < 4:
        raise SensitivityError("crossing_interp needs at least 4 samples per row")
    above = C >= target
    k = np.argmax(above, axis=1)
    r = np.arange(n)
    ok = above[r, k] & (k >= 1)
    k = np.where(ok, k, 1)
    j0 = np.clip(k - 2, 0, m - 4)
    J = j0[:, None] + np.arange(4)[None, :]
    tt = tg[J]
    cc = np.take_along_axis(C, J, axis=1)
    qq = np.take_along_axis(Q, J, axis=1)
    lo = tg[k - 1].astype(float)
    hi = tg[k].astype(float)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        below = _lagrange4(tt, cc, mid) < target
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    tc = 0.5 * (lo + hi)
    return tc, _lagrange4(tt, qq, tc), ok


def _car_task(spec: _RunSpec, P: np.ndarray, scale: float) -> np.ndarray:
    """Outputs (n, 1 + nb) of parameter rows P with the measured supply scaled by ``scale``."""
    supply = None
    if spec.supply_t is not None:
        supply = MeasuredVoltage(spec.supply_t, spec.supply_u * scale, 0.0)
    n = P.shape[0]
    bt = spec.band_t if spec.with_band else np.zeros(0)
    nb = bt.size
    Y = np.full((n, 1 + nb), np.nan)
    if spec.output == "speed_at_t_star":
        st = np.append(bt, spec.t_star)
        b = simulate_batch(P, Event.duration(spec.t_star), supply, spec.dt, sample_t=st)
        v = b.sample("v")
        Y[:, 0] = v[:, -1]
        Y[:, 1:] = v[:, :nb]
        return Y
    if spec.output == "event_time":
        b = simulate_batch(P, Event(spec.ev_kind, spec.ev_target, spec.ev_tmax), supply, spec.dt)
        Y[:, 0] = np.where(b.reached, b.event_time, np.nan)
        if nb:
            bb = simulate_batch(P, Event.duration(spec.t_star), supply, spec.dt, sample_t=bt)
            Y[:, 1:] = bb.sample("v")
        return Y
    # trace outputs: a duration run sampled densely, the crossing located by local cubics
    T = spec.trace_T
    todo = np.arange(n)
    first = True
    while todo.size:
        grid = np.arange(0.0, T + 0.5 * spec.dense_dt, spec.dense_dt)
        st = np.unique(np.concatenate((bt, grid, [spec.t_star])))
        gi = np.searchsorted(st, grid)
        b = simulate_batch(P[todo], Event.duration(T), supply, spec.dt, sample_t=st)
        if first and nb:
            Y[todo, 1:] = b.sample("v")[:, np.searchsorted(st, bt)]
        first = False
        if spec.cross_var is None:  # quantity at t*
            Y[todo, 0] = b.sample(spec.quantity)[:, np.searchsorted(st, spec.t_star)]
            break
        _, q, ok = crossing_interp(st[gi], b.sample(spec.cross_var)[:, gi], b.sample(spec.quantity)[:, gi],
                                   spec.cross_target)
        Y[todo[ok], 0] = q[ok]
        retry = ~ok & (b.codes == K.R_REACHED)  # ran the whole trace without crossing: run longer
        todo = todo[retry]
        if T >= spec.t_limit:
            break
        T = min(2.0 * T, spec.t_limit)
    return Y


def _spec_limits(name: str) -> tuple[float, float, bool, bool]:
    syms = ("mu_s", "mu_c") if name == PAIR else (name,)
    s = ALL_SPECS[syms[0]]
    return s.lo, s.hi, s.lo_open, s.hi_open


class CarModel(Model):
    """The simulated car as a :class:`Model`: inputs (Table 1 values, SI) -> output y and the speed band.

    Parameters
    ----------
    car: the car (nominal parameters and Table 1 uncertainties, :func:`~.params.load_car`).
    event: the task (default 0 -> 40 km/h).
    output: :class:`OutputSpec` or its kind.
    supply: a :class:`MeasuredVoltage` (the measured-voltage case) or None (Thevenin battery).
    inputs: the inputs to analyse (default all 29 :data:`INPUTS`).
    uncertainty: absolute uncertainties overriding the car's (input -> value in SI).
    dt: integration step (s). n_band: points of the band over (0, t*].
    executor: where batches run (:func:`~.executor.get_executor`: None = this process).
    chunk_rows: rows per batch call. dense_dt: sample spacing (s) for the trace outputs
    (``speed_at_distance``, ``energy``); margin: their first trace lasts (1 + margin) x nominal.
    u_levels: stratified levels of the U scale in a measured-voltage Monte Carlo.
    """

    band_name = "v"
    band_unit = "m/s"

    def __init__(self, car: Car, event: Event | None = None, output: OutputSpec | str | None = None, *,
                 supply: MeasuredVoltage | None = None, inputs: Iterable[str] | None = None,
                 uncertainty: Mapping[str, float] | None = None, dt: float = DEFAULT_DT, n_band: int = 200,
                 executor: Any = None, chunk_rows: int = 512, dense_dt: float = 5e-3, margin: float = 0.3,
                 u_levels: int = 64) -> None:
        if not isinstance(car, Car):
            raise SensitivityError(f"car must be a Car (params + uncertainties, see load_car), got {type(car).__name__}")
        self.car = car
        self.event = Event.speed_kmh(40.0) if event is None else event
        if not isinstance(self.event, Event):
            raise SensitivityError(f"event must be an Event, got {type(self.event).__name__}")
        self.output = OutputSpec.parse(output)
        if supply is not None and not isinstance(supply, MeasuredVoltage):
            raise SensitivityError(f"supply must be a MeasuredVoltage or None, got {type(supply).__name__}")
        self.supply = supply
        self.names = _check_inputs(inputs)
        for nm, val, ok in (("n_band", n_band, isinstance(n_band, int) and not isinstance(n_band, bool) and 4 <= n_band <= 100000),
                            ("chunk_rows", chunk_rows, isinstance(chunk_rows, int) and chunk_rows >= 1),
                            ("dense_dt", dense_dt, isinstance(dense_dt, (int, float)) and 1e-4 <= dense_dt <= 0.1),
                            ("margin", margin, isinstance(margin, (int, float)) and 0 < margin <= 10),
                            ("u_levels", u_levels, isinstance(u_levels, int) and 2 <= u_levels <= 100000)):
            if not ok:
                raise SensitivityError(f"{nm} = {val!r} is not allowed (n_band in [4, 1e5], chunk_rows >= 1, "
                                       "dense_dt in [1e-4, 0.1] s, margin in (0, 10], u_levels in [2, 1e5])")
        self.dt = float(dt)
        self.chunk_rows = chunk_rows
        self.executor: Executor = get_executor(executor)
        self._own_executor = executor is None or isinstance(executor, str)
        self.output_name = self.output.kind
        self.output_unit = self.output.unit
        self.units = tuple("1" if n == PAIR else ALL_SPECS[n].unit for n in self.names)
        self.p0 = car.params.as_array()
        self.n_runs = 0
        self.notes: list[str] = []

        # nominal event time t*
        ev = self.event
        if ev.kind == "duration":
            self.t_star = float(ev.target)
        else:
            b = simulate_batch(self.p0[None, :], ev, supply, self.dt)
            self.n_runs += 1
            if not b.reached[0]:
                raise SensitivityError(f"the nominal run does not complete the event {ev.describe()}: "
                                       f"{_reason(int(b.codes[0]))}; the filtering process needs a nominal run that does")
            self.t_star = float(b.event_time[0])
        if supply is not None and supply.t[-1] < self.t_star - 1e-9:
            raise SensitivityError(f"measured voltage covers t = {supply.t[0]:g} .. {supply.t[-1]:g} s but the nominal "
                                   f"run lasts {self.t_star:g} s; give a series that covers the run")
        if supply is not None and supply.t[0] > 1e-9:
            self.notes.append(f"measured voltage starts at t = {supply.t[0]:g} s; the first sample is held before it")
        self.band_t = np.linspace(self.t_star / n_band, self.t_star, n_band)

        # inputs: nominal, uncertainty (the measured U: mean of the series over the run, measurement unc.)
        unc = dict(car.uncertainty)
        if uncertainty is not None:
            bad = [k for k in uncertainty if k not in INPUTS]
            if bad:
                raise SensitivityError(f"uncertainty: unknown input(s) {bad}; allowed: {', '.join(INPUTS)}")
            for k, v in uncertainty.items():
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                    raise SensitivityError(f"uncertainty of {k} = {v!r} must be a finite number >= 0 ({ALL_SPECS.get(k, ALL_SPECS['mu_s']).unit})")
                unc[k] = float(v)
        self.u_mean = None
        if supply is not None:
            from racecar_sim_ros.measured.series import time_weighted_mean

            self.u_mean = time_weighted_mean(supply.t, supply.u, 0.0, self.t_star)
            if not self.u_mean > 0:
                raise SensitivityError(f"measured voltage: mean over the run {self.u_mean!r} V must be > 0 V")
            unc["U"] = float(supply.uncertainty)
        self.x0 = np.array([self.u_mean if (n == "U" and supply is not None) else car.params.get(n) for n in self.names])
        missing = [n for n in self.names if n not in unc]
        if missing:
            self.notes.append(f"no uncertainty given for {missing}: taken as 0")
        self.uncertainty = np.array([unc.get(n, 0.0) for n in self.names])
        self.discrete_levels = {"U": u_levels} if (supply is not None and "U" in self.names) else {}

        # trace outputs
        self._cross_var, self._cross_target, self._quantity, self._trace_T = None, 0.0, "v", self.t_star
        if self.output.kind == "event_time" and ev.kind == "duration":
            raise SensitivityError("output 'event_time' needs a speed or distance event (a duration event's time is fixed)")
        if self.output.kind == "speed_at_distance":
            d = self.output.distance_m
            if d is None:
                if ev.kind != "distance":
                    raise SensitivityError("output 'speed_at_distance' needs distance_m (OutputSpec('speed_at_distance', "
                                           "distance_m=...)) unless the event is a distance event")
                d = float(ev.target)
            b = simulate_batch(self.p0[None, :], Event.distance(d, ev.t_max), supply, self.dt)
            self.n_runs += 1
            if not b.reached[0]:
                raise SensitivityError(f"the nominal run does not reach distance_m = {d:g} m: {_reason(int(b.codes[0]))}")
            self._cross_var, self._cross_target, self._quantity = "s", d, "v"
            self._trace_T = max(float(b.event_time[0]) * (1 + margin), self.t_star)
        elif self.output.kind == "energy":
            self._quantity = "E_cons"
            if ev.kind != "duration":
                self._cross_var = "v" if ev.kind == "speed" else "s"
                self._cross_target = float(ev.target)
                self._trace_T = self.t_star * (1 + margin)
        if supply is not None and self._trace_T > supply.t[-1] + 1e-9:
            self.notes.append(f"runs longer than the measured series ({supply.t[-1]:g} s) hold its last sample")
        self._spec = dict(output=self.output.kind, ev_kind=ev.kind, ev_target=float(ev.target), ev_tmax=float(ev.t_max),
                          dt=self.dt, supply_t=None if supply is None else supply.t,
                          supply_u=None if supply is None else supply.u, t_star=self.t_star, band_t=self.band_t,
                          cross_var=self._cross_var, cross_target=self._cross_target, quantity=self._quantity,
                          trace_T=self._trace_T, dense_dt=float(dense_dt), t_limit=float(max(ev.t_max, self._trace_T)))
        self._cols = {n: input_vector_index(n) for n in self.names}

    # --- input space <-> parameter rows ------------------------------------------------------
    def to_rows(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Packed parameter rows (n, NPARAM) and the measured-supply scale (n,) of inputs X (n, k)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape[1] != len(self.names):
            raise SensitivityError(f"input matrix must have {len(self.names)} columns ({', '.join(self.names)}), got {X.shape[1]}")
        P = np.repeat(self.p0[None, :], X.shape[0], axis=0)
        scale = np.ones(X.shape[0])
        for j, n in enumerate(self.names):
            if n == "U" and self.supply is not None:
                scale = X[:, j] / self.u_mean
            elif n == PAIR:
                i_s, i_c = self._cols[n]
                P[:, i_s] = X[:, j]
                P[:, i_c] = self.p0[i_c] * X[:, j] / self.p0[i_s]
            else:
                P[:, self._cols[n][0]] = X[:, j]
        return P, scale

    def limits(self):
        k = len(self.names)
        lo, hi, lo_o, hi_o = np.empty(k), np.empty(k), np.zeros(k, bool), np.zeros(k, bool)
        for j, n in enumerate(self.names):
            lo[j], hi[j], lo_o[j], hi_o[j] = _spec_limits(n)
            if n == PAIR:  # mu_c = mu_c0/mu_s0 * mu_s must be in mu_c's range too (it is smaller)
                s = ALL_SPECS["mu_c"]
                hi[j] = min(hi[j], s.hi * self.p0[input_vector_index(PAIR)[0]] / self.p0[input_vector_index(PAIR)[1]])
        return lo, hi, lo_o, hi_o

    def evaluate(self, X, with_band=True, progress=None):
        P, scale = self.to_rows(X)
        n = P.shape[0]
        spec = _RunSpec(with_band=with_band, **self._spec)
        if self.supply is None:
            groups = [(1.0, np.arange(n))]
        else:
            u, inv = np.unique(scale, return_inverse=True)
            groups = [(float(s), np.flatnonzero(inv == g)) for g, s in enumerate(u)]
        tasks, rowsets = [], []
        for s, idx in groups:
            for sl in split_rows(idx.size, self.chunk_rows):
                rows = idx[sl]
                tasks.append((spec, P[rows], s))
                rowsets.append(rows)
        cb = None
        if progress:
            def cb(i):  # noqa: E306
                progress(rowsets[i].size)
        results = self.executor.map(_car_task, tasks, on_done=cb)
        nb = self.band_t.size if with_band else 0
        Y = np.full((n, 1 + nb), np.nan)
        for rows, r in zip(rowsets, results):
            Y[rows] = r
        self.n_runs += n * (2 if (self.output.kind == "event_time" and with_band) else 1)
        return Y

    def meta(self) -> dict:
        m = {"car": self.car.name, "event": self.event.describe(), "event_kind": self.event.kind,
             "event_target": self.event.target, "t_star_s": self.t_star, "dt_s": self.dt,
             "voltage_source": "measured" if self.supply is not None else "table1",
             "executor": self.executor.describe(), "notes": list(self.notes)}
        if self.supply is not None:
            m.update(voltage_v=self.u_mean, voltage_uncertainty_v=float(self.supply.uncertainty),
                     voltage_samples=int(self.supply.t.size))
        else:
            m.update(voltage_v=self.car.params.U, voltage_uncertainty_v=float(self.car.uncertainty.get("U", 0.0)),
                     R_batt_ohm=self.car.params.R_batt, I_max_A=self.car.params.I_max)
        if self.output.kind == "speed_at_distance":
            m["distance_m"] = self._cross_target
        return m

    def close(self) -> None:
        if self._own_executor:
            self.executor.close()


def _reason(code: int) -> str:
    from racecar_sim_ros.model.sim import REASONS

    return REASONS.get(code, f"code {code}")


_MODEL_KW = ("event", "output", "supply", "inputs", "uncertainty", "dt", "n_band", "executor", "chunk_rows",
             "dense_dt", "margin", "u_levels")


def _as_model(model: Any, model_kw: dict) -> tuple[Model, bool]:
    """(model, created): a Car becomes a CarModel with the keyword settings."""
    if isinstance(model, Model):
        if model_kw:
            raise SensitivityError(f"settings {sorted(model_kw)} are for a Car; this model is already built")
        return model, False
    if isinstance(model, CarParams):
        raise SensitivityError("pass a Car (parameters with uncertainties, load_car()), not bare CarParams")
    if isinstance(model, Car):
        bad = [k for k in model_kw if k not in _MODEL_KW]
        if bad:
            raise SensitivityError(f"unknown setting(s) {bad}; allowed: {', '.join(_MODEL_KW)}")
        return CarModel(model, **model_kw), True
    raise SensitivityError(f"model must be a Car or a Model (CarModel, FunctionModel), got {type(model).__name__}")


# --------------------------------------------------------------------------------------------
# the one-at-a-time screen
# --------------------------------------------------------------------------------------------
@dataclass
class InputResult:
    """One row of Tables A1/A2 with the derivative and the Gaussian contribution (SI units)."""

    name: str
    unit: str
    nominal: float  # input unit
    uncertainty: float  # absolute standard uncertainty, input unit
    uncertainty_rel_pct: float  # uncertainty / |nominal| * 100
    y_plus: float  # output at x (1 + delta)
    y_minus: float  # output at x (1 - delta)
    a1_pct: float  # Table A1: |y+ - y0| / |y0| * 100 (from the chosen derivative)
    a1_signed_pct: float  # signed
    derivative: float  # dy/dx used (output unit / input unit)
    derivative_forward: float
    derivative_backward: float
    derivative_central: float
    elasticity: float  # (dy/y) / (dx/x)
    contribution: float  # |dy/dx| * uncertainty (output unit)
    contribution_rel_pct: float  # contribution / |y0| * 100
    a2_pct: float  # Table A2: allowed relative input uncertainty, %
    within_allowed: bool  # uncertainty_rel_pct <= a2_pct
    rank: int  # 1 = most influential (by a1_pct)
    kept: bool
    nonlinearity: float  # |forward - central| / |central| (0 where the response is below the noise floor)
    nonlinear: bool  # nonlinearity > tolerance
    outside_range: str  # "" or which perturbed point ("+", "-", "+-") left the physical range


@dataclass
class Band:
    """Gaussian uncertainty of the band quantity (speed) along the nominal run (Figure 6)."""

    t: np.ndarray  # s
    v: np.ndarray  # nominal speed, m/s
    dv: np.ndarray  # standard uncertainty, m/s (all inputs)
    dv_kept: np.ndarray  # from the kept inputs only, m/s
    name: str = "v"
    unit: str = "m/s"

    @property
    def rel_pct(self) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.v != 0, self.dv / np.abs(self.v) * 100.0, np.nan)

    def relative_range(self, v_lo: float = 1 / 3.6, v_hi: float = 40 / 3.6) -> tuple[float, float]:
        """(min, max) of the relative band (%) where v_lo <= v <= v_hi (m/s; default 1..40 km/h)."""
        sel = (self.v >= v_lo) & (self.v <= v_hi)
        if not sel.any():
            return math.nan, math.nan
        r = self.rel_pct[sel]
        return float(np.nanmin(r)), float(np.nanmax(r))

    def as_dict(self) -> dict:
        lo, hi = self.relative_range()
        return {"t_s": self.t.tolist(), "v_m_s": self.v.tolist(), "dv_m_s": self.dv.tolist(),
                "dv_kept_m_s": self.dv_kept.tolist(), "rel_pct_min_1_40_kmh": lo, "rel_pct_max_1_40_kmh": hi}

    def to_csv(self, path: str | Path | None = None) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["t_s", f"{self.name}_{_u(self.unit)}", f"d{self.name}_{_u(self.unit)}",
                    f"d{self.name}_kept_{_u(self.unit)}", f"d{self.name}_rel_pct"])
        for row in zip(self.t, self.v, self.dv, self.dv_kept, self.rel_pct):
            w.writerow([f"{x:.10g}" for x in row])
        s = buf.getvalue()
        if path is not None:
            Path(path).write_text(s)
        return s


def _u(unit: str) -> str:
    return unit.replace("/", "_per_").replace("*", "").replace("^", "")


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else (None if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


@dataclass
class ScreenResult:
    """Result of :func:`screen`: Tables A1/A2, ranking, kept set, Delta y and the band."""

    output: str
    output_unit: str
    y0: float
    delta: float
    derivative_kind: str  # "forward" (the paper) or "central"
    budget_total: float
    budget_n: int
    budget_per_input: float  # b (fraction)
    threshold_pct: float
    top_k: int | None
    rows: list[InputResult]  # ranked, most influential first
    kept: list[str]
    delta_y: float  # Gaussian, all inputs (output unit)
    delta_y_kept: float  # Gaussian, kept inputs only
    band: Band | None
    nonlinear_tol: float
    flagged_nonlinear: list[str]
    n_runs: int
    wall_time_s: float
    meta: dict = field(default_factory=dict)

    # --- access -------------------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        return [r.name for r in self.rows]

    def row(self, name: str) -> InputResult:
        for r in self.rows:
            if r.name == name:
                return r
        raise SensitivityError(f"input {name!r} not in this screen; screened: {', '.join(self.names)}")

    @property
    def delta_y_rel_pct(self) -> float:
        return self.delta_y / abs(self.y0) * 100.0

    @property
    def delta_y_kept_rel_pct(self) -> float:
        return self.delta_y_kept / abs(self.y0) * 100.0

    @property
    def a1_a2_product(self) -> float:
        """A1 * A2 in %^2 for every input: 1e4 * delta * b (= 10 for delta = 5 %, b = 2 %)."""
        return 1e4 * self.delta * self.budget_per_input

    # --- output -------------------------------------------------------------------------------
    def table(self) -> str:
        """Tables A1/A2 as text, ranked."""
        u = self.output_unit
        head = (f"{'rank':>4} {'input':<11} {'nominal':>11} {'unc %':>8} {'A1 %':>9} {'A2 %':>10} "
                f"{'dy/dx':>12} {'contrib ' + u:>14} {'within':>6} {'kept':>4} {'nonlin':>7}")
        lines = [head, "-" * len(head)]
        for r in self.rows:
            lines.append(f"{r.rank:>4} {r.name:<11} {r.nominal:>11.5g} {r.uncertainty_rel_pct:>8.3g} {r.a1_pct:>9.4g} "
                         f"{r.a2_pct:>10.5g} {r.derivative:>12.4g} {r.contribution:>14.4g} "
                         f"{'yes' if r.within_allowed else 'NO':>6} {'yes' if r.kept else '':>4} "
                         f"{r.nonlinearity:>6.2g}{'!' if r.nonlinear else ' '}")
        return "\n".join(lines)

    def summary(self) -> str:
        m = self.meta
        lines = [f"filtering process: output {self.output} = {self.y0:.6g} {self.output_unit}"
                 + (f" ({m['event']}, t* = {m['t_star_s']:.4f} s, U from {m['voltage_source']}"
                    f" = {m['voltage_v']:.4g} +- {m['voltage_uncertainty_v']:.3g} V)" if "event" in m else ""),
                 f"delta = {self.delta * 100:g} %, {self.derivative_kind} differences, budget {self.budget_total * 100:g} % "
                 f"over n = {self.budget_n} -> b = {self.budget_per_input * 100:.4g} % per input; "
                 f"A1*A2 = {self.a1_a2_product:.4g} %^2",
                 f"Gaussian Delta y = {self.delta_y:.4g} {self.output_unit} ({self.delta_y_rel_pct:.3g} %), "
                 f"kept inputs only {self.delta_y_kept:.4g} ({self.delta_y_kept_rel_pct:.3g} %)",
                 f"kept ({'top ' + str(self.top_k) if self.top_k else 'A1 >= ' + format(self.threshold_pct, 'g') + ' %'}): "
                 + ", ".join(self.kept)]
        out = [r.name for r in self.rows if not r.within_allowed]
        lines.append("present uncertainty above the allowed one (A2): " + (", ".join(out) if out else "none"))
        lines.append(f"nonlinear (|forward - central| / |central| > {self.nonlinear_tol:g}): "
                     + (", ".join(self.flagged_nonlinear) if self.flagged_nonlinear else "none"))
        if self.band is not None:
            lo, hi = self.band.relative_range()
            lines.append(f"speed band over 1..40 km/h: {lo:.3g} .. {hi:.3g} % "
                         f"(published {PUBLISHED_BAND_PCT[0]:g} .. {PUBLISHED_BAND_PCT[1]:g} %)")
        lines.append(f"{self.n_runs} runs in {self.wall_time_s:.3g} s")
        for n in self.meta.get("notes", []):
            lines.append("note: " + n)
        return "\n".join(lines)

    CSV_FIELDS = tuple(f.name for f in InputResult.__dataclass_fields__.values())

    def to_csv(self, path: str | Path | None = None) -> str:
        """Per input (ranked) every field of :class:`InputResult`."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.CSV_FIELDS)
        for r in self.rows:
            d = asdict(r)
            w.writerow([f"{d[k]:.10g}" if isinstance(d[k], float) else d[k] for k in self.CSV_FIELDS])
        s = buf.getvalue()
        if path is not None:
            Path(path).write_text(s)
        return s

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("output", "output_unit", "y0", "delta", "derivative_kind", "budget_total",
                                           "budget_n", "budget_per_input", "threshold_pct", "top_k", "kept",
                                           "delta_y", "delta_y_kept", "nonlinear_tol", "flagged_nonlinear",
                                           "n_runs", "wall_time_s", "meta")}
        d["delta_y_rel_pct"] = self.delta_y_rel_pct
        d["delta_y_kept_rel_pct"] = self.delta_y_kept_rel_pct
        d["a1_a2_product_pct2"] = self.a1_a2_product
        d["inputs"] = [asdict(r) for r in self.rows]
        d["band"] = None if self.band is None else self.band.as_dict()
        return _jsonable(d)

    def to_json(self, path: str | Path | None = None) -> str:
        s = json.dumps(self.to_dict(), indent=1)
        if path is not None:
            Path(path).write_text(s)
        return s

    def to_report_dict(self) -> dict:
        """The fields of the ``SensitivityReport`` message (msg_defs/msg/SensitivityReport.msg)."""
        try:
            rho = compare_published(self).spearman_rho
        except SensitivityError:
            rho = math.nan
        b = self.band
        m = self.meta
        return {
            "output_name": self.output, "output_unit": self.output_unit, "y0": float(self.y0),
            "delta": self.delta, "budget_total": self.budget_total, "budget_per_input": self.budget_per_input,
            "inputs": self.names, "a1_pct": [r.a1_pct for r in self.rows], "a2_pct": [r.a2_pct for r in self.rows],
            "derivative": [r.derivative for r in self.rows], "uncertainty": [r.uncertainty for r in self.rows],
            "contribution": [r.contribution for r in self.rows],
            "within_allowed": [bool(r.within_allowed) for r in self.rows], "kept": list(self.kept),
            "delta_y": float(self.delta_y_kept),
            "band_t": [] if b is None else b.t.tolist(), "band_v": [] if b is None else b.v.tolist(),
            "band_dv": [] if b is None else b.dv.tolist(),
            "voltage_source": m.get("voltage_source", ""), "voltage": float(m.get("voltage_v", math.nan)),
            "voltage_uncertainty": float(m.get("voltage_uncertainty_v", math.nan)),
            "spearman_vs_published": float(rho), "flagged_nonlinear": list(self.flagged_nonlinear),
        }


def screen(model: Car | Model, *, delta: float = 0.05, budget: Budget | None = None, threshold_pct: float = 0.25,
           top_k: int | None = None, derivative: str = "forward", nonlinear_tol: float = 0.05,
           noise_floor_rel: float = 1e-9, out_of_range: str = "evaluate",
           progress: Callable[[int], None] | None = None, **model_kw) -> ScreenResult:
    """The one-at-a-time screen of model.md "The filtering process", steps 1-6 (central part).

    ``model``: a :class:`~.params.Car` (then ``model_kw`` go to :class:`CarModel`: event, output,
    supply, inputs, uncertainty, dt, n_band, executor, ...) or a :class:`Model`.

    delta: relative perturbation (0 < delta < 1). budget: :class:`Budget` (default 10 % over n).
    threshold_pct: keep inputs with A1 >= this (%); top_k: keep the top_k instead.
    derivative: "forward" (the paper: (y(x(1+delta)) - y0) / (delta x)) or "central".
    nonlinear_tol: flag inputs whose forward and central derivatives differ by more than this
    fraction. noise_floor_rel: |y+ - y-| / |y0| below which an input is not judged for linearity.
    out_of_range: what to do when x (1 +- delta) leaves an input's physical range (e.g. eta = 0.97
    -> 1.0185): "evaluate" (default; the model is evaluated there as a mathematical extension and
    the row is marked), "backward" (use the backward difference for that input), "error".
    Runs 1 + 2k model evaluations in one batch.
    """
    t0 = time.perf_counter()
    model, created = _as_model(model, model_kw)
    before = 0 if created else getattr(model, "n_runs", 0)
    try:
        res = _screen(model, delta, budget, threshold_pct, top_k, derivative, nonlinear_tol, noise_floor_rel,
                      out_of_range, progress)
    finally:
        if created:
            model.close()
    res.n_runs = int(getattr(model, "n_runs", res.n_runs)) - before
    res.wall_time_s = time.perf_counter() - t0
    return res


def _screen(model: Model, delta, budget, threshold_pct, top_k, derivative, nonlinear_tol, noise_floor_rel,
            out_of_range, progress) -> ScreenResult:
    t_wall = time.perf_counter()
    delta = _check_delta(delta)
    budget = Budget() if budget is None else budget
    if not isinstance(budget, Budget):
        raise SensitivityError(f"budget must be a Budget, got {type(budget).__name__}")
    if isinstance(threshold_pct, bool) or not isinstance(threshold_pct, (int, float)) or not (math.isfinite(threshold_pct) and threshold_pct >= 0):
        raise SensitivityError(f"threshold_pct = {threshold_pct!r} must be a finite number >= 0 (%)")
    k = len(model.names)
    if top_k is not None and (isinstance(top_k, bool) or not isinstance(top_k, int) or not 1 <= top_k <= k):
        raise SensitivityError(f"top_k = {top_k!r} must be an integer in [1, {k}] or None")
    if derivative not in ("forward", "central"):
        raise SensitivityError(f"derivative = {derivative!r}; allowed: 'forward' (the paper), 'central'")
    if out_of_range not in ("evaluate", "backward", "error"):
        raise SensitivityError(f"out_of_range = {out_of_range!r}; allowed: 'evaluate', 'backward', 'error'")
    if not (isinstance(nonlinear_tol, (int, float)) and math.isfinite(nonlinear_tol) and nonlinear_tol > 0):
        raise SensitivityError(f"nonlinear_tol = {nonlinear_tol!r} must be a finite number > 0 (fraction)")
    x0 = np.asarray(model.x0, dtype=float)
    zero = [n for n, x in zip(model.names, x0) if x == 0]
    if zero:
        raise SensitivityError(f"input(s) {zero} have nominal value 0: a relative perturbation cannot move them; "
                               "leave them out (inputs=...)")
    b = budget.share(k)
    X = np.repeat(x0[None, :], 1 + 2 * k, axis=0)
    ar = np.arange(k)
    X[1 + ar, ar] = x0 * (1 + delta)
    X[1 + k + ar, ar] = x0 * (1 - delta)
    V = model.valid(X)
    out_p = ~V[1 + ar, ar]
    out_m = ~V[1 + k + ar, ar]
    if out_of_range == "error" and (out_p.any() or out_m.any()):
        bad = [f"{n} ({x0[j]:g} -> {X[1 + j, j] if out_p[j] else X[1 + k + j, j]:g})"
               for j, n in enumerate(model.names) if out_p[j] or out_m[j]]
        raise SensitivityError(f"perturbation by +-{delta * 100:g} % leaves the physical range of {bad}")
    Y = model.evaluate(X, with_band=True, progress=progress)
    y = Y[:, 0]
    if not np.all(np.isfinite(y)):
        bad = []
        for i in np.flatnonzero(~np.isfinite(y)):
            bad.append("nominal" if i == 0 else f"{model.names[(i - 1) % k]}{'+' if i <= k else '-'}")
        raise SensitivityError(f"the output {model.output_name} could not be computed for the run(s) {bad} "
                               "(event not completed); choose another output or a smaller delta")
    y0 = float(y[0])
    if y0 == 0:
        raise SensitivityError(f"nominal output {model.output_name} = 0: relative changes (A1) are undefined")
    yp, ym = y[1:k + 1], y[k + 1:]
    dx = delta * x0
    d_f = (yp - y0) / dx
    d_b = (y0 - ym) / dx
    d_c = (yp - ym) / (2 * dx)
    one_sided = d_f.copy()
    if out_of_range == "backward":
        one_sided = np.where(out_p, d_b, d_f)
    d = one_sided if derivative == "forward" else d_c
    a1s = d * dx / y0 * 100.0
    a1 = np.abs(a1s)
    with np.errstate(divide="ignore"):
        a2 = np.where(a1 > 0, 1e4 * delta * b / a1, np.inf)
    unc = np.asarray(model.uncertainty, dtype=float)
    unc_rel = unc / np.abs(x0) * 100.0
    contrib = np.abs(d) * unc
    judged = np.abs(yp - ym) > noise_floor_rel * abs(y0)
    with np.errstate(divide="ignore", invalid="ignore"):
        nl = np.where(judged, np.abs(d_f - d_c) / np.abs(d_c), 0.0)
    nl = np.nan_to_num(nl, nan=0.0, posinf=np.inf)
    flagged = nl > nonlinear_tol
    order = sorted(range(k), key=lambda j: (-a1[j], j))
    rank = np.empty(k, dtype=int)
    rank[order] = np.arange(1, k + 1)
    kept_mask = (rank <= top_k) if top_k is not None else (a1 >= threshold_pct)
    within = unc_rel <= a2 * (1 + 1e-12)
    rows = []
    for j in order:
        oor = ("+" if out_p[j] else "") + ("-" if out_m[j] else "")
        rows.append(InputResult(
            name=model.names[j], unit=model.units[j], nominal=float(x0[j]), uncertainty=float(unc[j]),
            uncertainty_rel_pct=float(unc_rel[j]), y_plus=float(yp[j]), y_minus=float(ym[j]), a1_pct=float(a1[j]),
            a1_signed_pct=float(a1s[j]), derivative=float(d[j]), derivative_forward=float(d_f[j]),
            derivative_backward=float(d_b[j]), derivative_central=float(d_c[j]),
            elasticity=float(d[j] * x0[j] / y0), contribution=float(contrib[j]),
            contribution_rel_pct=float(contrib[j] / abs(y0) * 100), a2_pct=float(a2[j]),
            within_allowed=bool(within[j]), rank=int(rank[j]), kept=bool(kept_mask[j]), nonlinearity=float(nl[j]),
            nonlinear=bool(flagged[j]), outside_range=oor))
    kept = [r.name for r in rows if r.kept]
    band = None
    if Y.shape[1] > 1 and model.band_t is not None:
        Yb = Y[:, 1:]
        if derivative == "forward":
            D = (Yb[1:k + 1] - Yb[0][None, :]) / dx[:, None]
            if out_of_range == "backward" and out_p.any():
                D[out_p] = ((Yb[0][None, :] - Yb[k + 1:]) / dx[:, None])[out_p]
        else:
            D = (Yb[1:k + 1] - Yb[k + 1:]) / (2 * dx[:, None])
        C2 = (D * unc[:, None]) ** 2
        band = Band(model.band_t.copy(), Yb[0].copy(), np.sqrt(C2.sum(axis=0)), np.sqrt(C2[kept_mask].sum(axis=0)),
                    model.band_name, model.band_unit)
    meta = dict(model.meta())
    if out_p.any() or out_m.any():
        bad = [model.names[j] for j in range(k) if out_p[j] or out_m[j]]
        meta.setdefault("notes", []).append(
            f"x(1 +- delta) leaves the physical range of {bad}; handled by out_of_range = {out_of_range!r}")
    return ScreenResult(
        output=model.output_name, output_unit=model.output_unit, y0=y0, delta=delta, derivative_kind=derivative,
        budget_total=budget.total, budget_n=budget.n if budget.n is not None else k, budget_per_input=b,
        threshold_pct=float(threshold_pct), top_k=top_k, rows=rows, kept=kept,
        delta_y=float(np.sqrt(np.sum(contrib ** 2))), delta_y_kept=float(np.sqrt(np.sum(contrib[kept_mask] ** 2))),
        band=band, nonlinear_tol=float(nonlinear_tol), flagged_nonlinear=[r.name for r in rows if r.nonlinear],
        n_runs=int(X.shape[0]), wall_time_s=time.perf_counter() - t_wall, meta=meta)


# --------------------------------------------------------------------------------------------
# Monte Carlo propagation (JCGM 101 style) and the comparison with the linear result
# --------------------------------------------------------------------------------------------
def jcgm_numerical_tolerance(u: float, n_dig: int = 2) -> float:
    """JCGM 101 (7.9.2): write u as c x 10^l with c an n_dig-digit integer; tolerance = 10^l / 2."""
    if not (math.isfinite(u) and u > 0):
        return math.nan
    ell = math.floor(math.log10(u)) - n_dig + 1
    return 0.5 * 10.0 ** ell


@dataclass
class MonteCarloInput:
    """Per input: the Monte Carlo regression slope against the finite-difference derivative."""

    name: str
    unit: str
    uncertainty: float
    derivative_linear: float  # from the screen (output unit / input unit)
    slope_mc: float  # least-squares slope of y on x_i in the Monte Carlo sample
    slope_se: float  # its standard error
    contribution_linear: float  # |derivative_linear| * uncertainty
    contribution_mc: float  # |slope_mc| * uncertainty
    disagreement: float  # |slope_mc - derivative_linear| * uncertainty (output unit)
    flagged: bool  # disagreement beyond the tolerance and beyond z_flag standard errors
    truncated: int  # draws outside the physical range that were redrawn


@dataclass
class MonteCarloResult:
    """Result of :func:`monte_carlo`: statistics of y, the JCGM 101 check of the linear result, the band."""

    output: str
    output_unit: str
    n_samples: int
    seed: int
    distribution: str
    coverage: float
    y0: float
    mean: float
    std: float
    ci_low: float  # probabilistically symmetric coverage interval
    ci_high: float
    linear_delta_y: float
    linear_ci_low: float  # y0 -+ k_p * linear_delta_y
    linear_ci_high: float
    std_rel_diff: float  # |std - linear_delta_y| / linear_delta_y
    d_low: float  # JCGM 101 8.2: |linear_ci_low - ci_low|
    d_high: float
    jcgm_tolerance: float  # numerical tolerance from n_dig significant digits of std
    jcgm_validated: bool  # d_low and d_high <= jcgm_tolerance
    tolerance: float  # relative tolerance for the flags below
    output_flagged: bool  # std_rel_diff > tolerance or an endpoint off by > tolerance * half width
    r_squared: float  # of the linear regression of y on the inputs (1 = linear)
    inputs: list[MonteCarloInput]
    flagged_inputs: list[str]
    band_t: np.ndarray | None  # s
    band_mean: np.ndarray | None
    band_std: np.ndarray | None  # Monte Carlo standard deviation of the band quantity
    band_linear: np.ndarray | None  # the screen's Gaussian band at the same times
    n_truncated: int  # draws redrawn because outside the physical range (all inputs)
    n_runs: int
    wall_time_s: float
    y: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))  # the sample of y
    X: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0)))  # the input draws
    meta: dict = field(default_factory=dict)

    @property
    def band_rel_diff(self) -> np.ndarray | None:
        if self.band_std is None:
            return None
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.abs(self.band_std - self.band_linear) / self.band_linear

    def band_max_rel_diff(self, v_lo: float = 1 / 3.6, v_hi: float = 40 / 3.6) -> float:
        """Largest |MC - linear| / linear of the band where v_lo <= nominal speed <= v_hi (m/s)."""
        if self.band_std is None or self.meta.get("band_v") is None:
            return math.nan
        v = np.asarray(self.meta["band_v"])
        sel = (v >= v_lo) & (v <= v_hi)
        r = self.band_rel_diff[sel]
        return float(np.nanmax(r)) if r.size else math.nan

    def summary(self) -> str:
        u = self.output_unit
        lines = [f"Monte Carlo ({self.distribution}, M = {self.n_samples}, seed {self.seed}): {self.output} "
                 f"mean {self.mean:.6g} {u}, std {self.std:.4g} {u} (linear {self.linear_delta_y:.4g}, "
                 f"rel. diff {self.std_rel_diff * 100:.2f} %), R^2 of the linear fit {self.r_squared:.5f}",
                 f"{self.coverage * 100:g} % interval MC [{self.ci_low:.6g}, {self.ci_high:.6g}] vs linear "
                 f"[{self.linear_ci_low:.6g}, {self.linear_ci_high:.6g}]: d_low {self.d_low:.3g}, d_high {self.d_high:.3g}, "
                 f"JCGM 101 tolerance {self.jcgm_tolerance:.3g} -> {'validated' if self.jcgm_validated else 'NOT validated'}",
                 f"output {'FLAGGED' if self.output_flagged else 'agrees'} (tolerance {self.tolerance * 100:g} %); "
                 "inputs flagged: " + (", ".join(self.flagged_inputs) if self.flagged_inputs else "none")]
        if self.band_std is not None:
            lines.append(f"band: max |MC - linear| / linear over 1..40 km/h = {self.band_max_rel_diff() * 100:.2f} %")
        if self.n_truncated:
            tr = {i.name: i.truncated for i in self.inputs if i.truncated}
            lines.append(f"{self.n_truncated} draws outside the physical range redrawn (truncated distributions): {tr}")
        lines.append(f"{self.n_runs} runs in {self.wall_time_s:.3g} s")
        return "\n".join(lines)

    def to_csv(self, path: str | Path | None = None) -> str:
        """Per input: linear derivative against the Monte Carlo slope."""
        return _rows_csv(self.inputs, MonteCarloInput, path)

    def samples_to_csv(self, path: str | Path, names: Sequence[str]) -> None:
        """The input draws and the output sample, one row per run."""
        with open(path, "w", newline="") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(list(names) + [self.output])
            for x, y in zip(self.X, self.y):
                w.writerow([f"{v:.12g}" for v in x] + [f"{y:.12g}"])

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("output", "output_unit", "n_samples", "seed", "distribution", "coverage",
                                           "y0", "mean", "std", "ci_low", "ci_high", "linear_delta_y",
                                           "linear_ci_low", "linear_ci_high", "std_rel_diff", "d_low", "d_high",
                                           "jcgm_tolerance", "jcgm_validated", "tolerance", "output_flagged",
                                           "r_squared", "flagged_inputs", "n_truncated", "n_runs", "wall_time_s", "meta")}
        d["inputs"] = [asdict(i) for i in self.inputs]
        d["band"] = None if self.band_std is None else {
            "t_s": self.band_t, "mean": self.band_mean, "std_mc": self.band_std, "std_linear": self.band_linear,
            "max_rel_diff_1_40_kmh": self.band_max_rel_diff()}
        return _jsonable(d)

    def to_json(self, path: str | Path | None = None) -> str:
        s = json.dumps(self.to_dict(), indent=1)
        if path is not None:
            Path(path).write_text(s)
        return s


def _std_levels(kind: str, K_: int) -> np.ndarray:
    """K stratified levels of a zero-mean, unit-variance distribution (quantile midpoints, rescaled)."""
    from scipy import stats

    q = (np.arange(K_) + 0.5) / K_
    z = stats.norm.ppf(q) if kind == "normal" else (q - 0.5) * 2 * math.sqrt(3.0)
    return (z - z.mean()) / z.std()


def _draw(rng: np.random.Generator, kind: str, shape) -> np.ndarray:
    if kind == "normal":
        return rng.standard_normal(shape)
    return rng.uniform(-math.sqrt(3.0), math.sqrt(3.0), shape)


def monte_carlo(model: Car | Model, *, n_samples: int = 10000, seed: int = 0, distribution: str = "normal",
                reference: ScreenResult | None = None, tolerance: float = 0.1, coverage: float = 0.95,
                z_flag: float = 3.0, contribution_floor: float = 0.02, jcgm_digits: int = 2, with_band: bool = True,
                delta: float = 0.05, progress: Callable[[int], None] | None = None, **model_kw) -> MonteCarloResult:
    """Propagate the input uncertainties by Monte Carlo (JCGM 101) and compare with the linear result.

    Inputs are drawn independently: ``distribution`` "normal" (standard uncertainty = Table 1
    value) or "uniform" (rectangular with the same standard deviation). Draws outside an input's
    physical range (e.g. eta > 1) are redrawn (the distribution is truncated; counted). In the
    measured-voltage case U's scale is drawn from ``u_levels`` stratified levels (one batch per
    level, since a batch shares one supply).

    ``reference``: the linear screen to compare with (computed with ``delta`` if None).
    Flags: the output, when the MC standard deviation differs from the linear Delta y by more
    than ``tolerance`` (relative), or a coverage-interval endpoint by more than ``tolerance`` x
    the half-width; an input, when its MC regression slope differs from the finite-difference
    derivative by more than ``tolerance`` x max(its contribution, ``contribution_floor`` x
    Delta y) and by more than ``z_flag`` standard errors.
    """
    t0 = time.perf_counter()
    if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 10:
        raise SensitivityError(f"n_samples = {n_samples!r} must be an integer >= 10 (JCGM 101 suggests >= 1e4 "
                               "for a 95 % interval)")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SensitivityError(f"seed = {seed!r} must be an integer >= 0")
    if distribution not in ("normal", "uniform"):
        raise SensitivityError(f"distribution = {distribution!r}; allowed: 'normal', 'uniform'")
    for nm, v, ok in (("tolerance", tolerance, isinstance(tolerance, (int, float)) and 0 < tolerance < 10),
                      ("coverage", coverage, isinstance(coverage, (int, float)) and 0.5 <= coverage < 1),
                      ("z_flag", z_flag, isinstance(z_flag, (int, float)) and z_flag >= 0)):
        if not ok:
            raise SensitivityError(f"{nm} = {v!r} is not allowed (tolerance in (0, 10), coverage in [0.5, 1), z_flag >= 0)")
    model, created = _as_model(model, model_kw)
    before = 0 if created else getattr(model, "n_runs", 0)
    try:
        if reference is None:
            reference = _screen(model, delta, None, 0.25, None, "forward", 0.05, 1e-9, "evaluate", None)
        elif list(sorted(reference.names)) != list(sorted(model.names)):
            raise SensitivityError("reference screen was made for other inputs: "
                                   f"{sorted(reference.names)} vs {sorted(model.names)}")
        names = list(model.names)
        k = len(names)
        x0 = np.asarray(model.x0, float)
        unc = np.asarray(model.uncertainty, float)
        rng = np.random.default_rng(seed)
        Z = _draw(rng, distribution, (n_samples, k))
        disc = {names.index(n): L for n, L in model.discrete_levels.items() if n in names}
        for j, L in disc.items():
            lev = _std_levels(distribution, L)
            Z[:, j] = rng.permutation(np.resize(lev, n_samples))
        X = x0[None, :] + Z * unc[None, :]
        truncated = np.zeros(k, dtype=int)
        for _ in range(200):
            bad = ~model.valid(X)
            if not bad.any():
                break
            truncated += bad.sum(axis=0)
            rows, cols = np.nonzero(bad)
            Znew = _draw(rng, distribution, rows.size)
            for j, L in disc.items():
                sel = cols == j
                Znew[sel] = rng.choice(_std_levels(distribution, L), sel.sum())
            X[rows, cols] = x0[cols] + Znew * unc[cols]
        else:
            bad = ~model.valid(X)
            raise SensitivityError(f"could not draw valid inputs for {[names[j] for j in np.unique(np.nonzero(bad)[1])]}: "
                                   "their uncertainty reaches far outside the physical range")
        Y = model.evaluate(X, with_band=with_band, progress=progress)
        y = Y[:, 0]
        nbad = int((~np.isfinite(y)).sum())
        if nbad:
            raise SensitivityError(f"{nbad} of {n_samples} Monte Carlo runs could not compute {model.output_name} "
                                   "(event not completed); the uncertainties reach where the event fails")
        from scipy import stats

        y0 = reference.y0
        dy = reference.delta_y
        mean = float(y.mean())
        std = float(y.std(ddof=1))
        a = (1 - coverage) / 2
        lo, hi = (float(v) for v in np.quantile(y, [a, 1 - a]))
        kp = float(stats.norm.ppf(1 - a))
        llo, lhi = y0 - kp * dy, y0 + kp * dy
        d_low, d_high = abs(llo - lo), abs(lhi - hi)
        tol_j = jcgm_numerical_tolerance(std, jcgm_digits)
        std_rel = abs(std - dy) / dy if dy > 0 else math.inf
        out_flag = bool(std_rel > tolerance or max(d_low, d_high) > tolerance * kp * dy)
        # regression y ~ 1 + X (standardised columns), slopes in output unit / input unit
        var = unc > 0
        A = np.ones((n_samples, 1 + int(var.sum())))
        sx = X[:, var].std(axis=0)
        sx[sx == 0] = 1.0
        A[:, 1:] = (X[:, var] - X[:, var].mean(axis=0)) / sx
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        res = y - A @ coef
        dof = max(1, n_samples - A.shape[1])
        s2 = float(res @ res) / dof
        cov = s2 * np.linalg.pinv(A.T @ A)
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
        slope = np.full(k, np.nan)
        slope_se = np.full(k, np.nan)
        slope[var] = coef[1:] / sx
        slope_se[var] = se[1:] / sx
        sst = float(((y - mean) ** 2).sum())
        r2 = 1 - float(res @ res) / sst if sst > 0 else 1.0
        lin = {r.name: r for r in reference.rows}
        mins = []
        for j, n in enumerate(names):
            d = lin[n].derivative
            c = abs(d) * unc[j]
            dis = abs(slope[j] - d) * unc[j] if var[j] else 0.0
            flag = bool(var[j] and dis > tolerance * max(c, contribution_floor * dy) and dis > z_flag * slope_se[j] * unc[j])
            mins.append(MonteCarloInput(n, model.units[j], float(unc[j]), float(d), float(slope[j]), float(slope_se[j]),
                                        float(c), float(abs(slope[j]) * unc[j]) if var[j] else 0.0, float(dis), flag,
                                        int(truncated[j])))
        band_t = band_mean = band_std = band_lin = None
        meta = dict(model.meta())
        if with_band and Y.shape[1] > 1 and reference.band is not None:
            band_t = reference.band.t.copy()
            band_mean = Y[:, 1:].mean(axis=0)
            band_std = Y[:, 1:].std(axis=0, ddof=1)
            band_lin = reference.band.dv.copy()
            meta["band_v"] = reference.band.v.tolist()
        n_runs = int(getattr(model, "n_runs", n_samples)) - before
    finally:
        if created:
            model.close()
    return MonteCarloResult(
        output=model.output_name, output_unit=model.output_unit, n_samples=n_samples, seed=seed,
        distribution=distribution, coverage=coverage, y0=y0, mean=mean, std=std, ci_low=lo, ci_high=hi,
        linear_delta_y=dy, linear_ci_low=llo, linear_ci_high=lhi, std_rel_diff=std_rel, d_low=d_low, d_high=d_high,
        jcgm_tolerance=tol_j, jcgm_validated=bool(d_low <= tol_j and d_high <= tol_j), tolerance=float(tolerance),
        output_flagged=out_flag, r_squared=r2, inputs=mins, flagged_inputs=[i.name for i in mins if i.flagged],
        band_t=band_t, band_mean=band_mean, band_std=band_std, band_linear=band_lin, n_truncated=int(truncated.sum()),
        n_runs=n_runs, wall_time_s=time.perf_counter() - t0, y=y, X=X, meta=meta)


# --------------------------------------------------------------------------------------------
# global screens with SALib: Morris elementary effects, Sobol indices
# --------------------------------------------------------------------------------------------
def _span_bounds(model: Model, span: str, delta: float) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Uniform bounds per input: "uncertainty" = x0 +- sqrt(3) u (the Table 1 standard deviation),
    "delta" = x0 (1 +- delta); clipped to the physical range. Inputs without uncertainty use delta."""
    if span not in ("uncertainty", "delta"):
        raise SensitivityError(f"span = {span!r}; allowed: 'uncertainty' (x0 +- sqrt(3) u), 'delta' (x0 (1 +- delta))")
    delta = _check_delta(delta)
    x0 = np.asarray(model.x0, float)
    unc = np.asarray(model.uncertainty, float)
    half = np.where((span == "uncertainty") & (unc > 0), math.sqrt(3.0) * unc, delta * np.abs(x0))
    lo, hi = x0 - half, x0 + half
    llo, lhi, lo_o, hi_o = model.limits()
    notes = []
    eps = 1e-12
    for j, n in enumerate(model.names):
        a = llo[j] + (eps * max(1.0, abs(llo[j])) if lo_o[j] else 0.0)
        b = lhi[j] - (eps * max(1.0, abs(lhi[j])) if hi_o[j] else 0.0)
        if lo[j] < a or hi[j] > b:
            notes.append(f"{n}: range [{lo[j]:.6g}, {hi[j]:.6g}] clipped to the physical range")
            lo[j], hi[j] = max(lo[j], a), min(hi[j], b)
        if not hi[j] > lo[j]:
            raise SensitivityError(f"{n}: empty range after clipping to its physical range")
    return lo, hi, notes


@dataclass
class MorrisResult:
    """Morris elementary effects (SALib): mu* ranks the inputs, sigma shows nonlinearity/interaction."""

    output: str
    output_unit: str
    y0: float
    names: list[str]
    mu: np.ndarray  # mean elementary effect, output unit per full input range
    mu_star: np.ndarray  # mean |elementary effect|
    sigma: np.ndarray  # standard deviation of the elementary effects
    mu_star_conf: np.ndarray
    lower: np.ndarray  # bounds used (input units)
    upper: np.ndarray
    trajectories: int
    levels: int
    span: str
    seed: int
    n_runs: int
    wall_time_s: float
    notes: list[str] = field(default_factory=list)

    @property
    def mu_star_rel_pct(self) -> np.ndarray:
        return self.mu_star / abs(self.y0) * 100.0

    @property
    def ranking(self) -> list[str]:
        return [self.names[j] for j in sorted(range(len(self.names)), key=lambda j: (-self.mu_star[j], j))]

    @property
    def interacting(self) -> list[str]:
        """Inputs with sigma > mu* / 2 and a non-negligible mu* (> 1 % of the largest): nonlinear or interacting."""
        big = self.mu_star > 0.01 * self.mu_star.max() if self.mu_star.size else []
        return [n for n, s, m, b in zip(self.names, self.sigma, self.mu_star, big) if b and s > 0.5 * m]

    def table(self) -> str:
        lines = [f"{'input':<11} {'mu* %':>9} {'mu':>11} {'mu*':>11} {'sigma':>11} {'conf':>10}"]
        for n in self.ranking:
            j = self.names.index(n)
            lines.append(f"{n:<11} {self.mu_star_rel_pct[j]:>9.4g} {self.mu[j]:>11.4g} {self.mu_star[j]:>11.4g} "
                         f"{self.sigma[j]:>11.4g} {self.mu_star_conf[j]:>10.3g}")
        return "\n".join(lines)

    def to_csv(self, path: str | Path | None = None) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["name", "mu_star_rel_pct", "mu", "mu_star", "sigma", "mu_star_conf", "lower", "upper"])
        for n in self.ranking:
            j = self.names.index(n)
            w.writerow([n] + [f"{v:.10g}" for v in (self.mu_star_rel_pct[j], self.mu[j], self.mu_star[j],
                                                     self.sigma[j], self.mu_star_conf[j], self.lower[j], self.upper[j])])
        s = buf.getvalue()
        if path is not None:
            Path(path).write_text(s)
        return s

    def to_json(self, path: str | Path | None = None) -> str:
        d = _jsonable({**{k: getattr(self, k) for k in ("output", "output_unit", "y0", "names", "mu", "mu_star", "sigma",
                                                          "mu_star_conf", "lower", "upper", "trajectories", "levels",
                                                          "span", "seed", "n_runs", "wall_time_s", "notes")},
                       "mu_star_rel_pct": self.mu_star_rel_pct, "ranking": self.ranking, "interacting": self.interacting})
        s = json.dumps(d, indent=1)
        if path is not None:
            Path(path).write_text(s)
        return s


def morris_screen(model: Car | Model, *, trajectories: int = 20, levels: int = 4, span: str = "uncertainty",
                  delta: float = 0.05, seed: int = 0, optimal_trajectories: int | None = None,
                  progress: Callable[[int], None] | None = None, **model_kw) -> MorrisResult:
    """Morris elementary effects with SALib over uniform ranges (see ``span``): trajectories x (k + 1) runs."""
    t0 = time.perf_counter()
    if isinstance(trajectories, bool) or not isinstance(trajectories, int) or trajectories < 2:
        raise SensitivityError(f"trajectories = {trajectories!r} must be an integer >= 2")
    if isinstance(levels, bool) or not isinstance(levels, int) or levels < 2 or levels % 2:
        raise SensitivityError(f"levels = {levels!r} must be an even integer >= 2")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SensitivityError(f"seed = {seed!r} must be an integer >= 0")
    from SALib.analyze import morris as morris_analyze
    from SALib.sample import morris as morris_sample

    model, created = _as_model(model, model_kw)
    before = 0 if created else getattr(model, "n_runs", 0)
    try:
        lo, hi, notes = _span_bounds(model, span, delta)
        problem = {"num_vars": len(model.names), "names": list(model.names), "bounds": np.c_[lo, hi].tolist()}
        X = morris_sample.sample(problem, trajectories, num_levels=levels, optimal_trajectories=optimal_trajectories,
                                 seed=seed)
        Xall = np.vstack([np.asarray(model.x0, float)[None, :], X])
        Y = model.evaluate(Xall, with_band=False, progress=progress)[:, 0]
        if not np.all(np.isfinite(Y)):
            raise SensitivityError(f"{int((~np.isfinite(Y)).sum())} Morris runs could not compute {model.output_name}")
        Si = morris_analyze.analyze(problem, X, Y[1:], num_levels=levels, seed=seed)
        n_runs = int(getattr(model, "n_runs", Xall.shape[0])) - before
    finally:
        if created:
            model.close()
    return MorrisResult(model.output_name, model.output_unit, float(Y[0]), list(model.names), np.asarray(Si["mu"]),
                        np.asarray(Si["mu_star"]), np.asarray(Si["sigma"]), np.asarray(Si["mu_star_conf"]), lo, hi,
                        trajectories, levels, span, seed, n_runs, time.perf_counter() - t0, notes)


@dataclass
class SobolResult:
    """First-order and total Sobol indices (SALib, Saltelli sampling); ST - S1 = interaction share."""

    output: str
    output_unit: str
    names: list[str]
    S1: np.ndarray
    S1_conf: np.ndarray
    ST: np.ndarray
    ST_conf: np.ndarray
    S2: np.ndarray | None
    n_base: int
    n_runs: int
    distribution: str
    seed: int
    wall_time_s: float
    notes: list[str] = field(default_factory=list)

    @property
    def interaction(self) -> np.ndarray:
        return self.ST - self.S1

    @property
    def ranking(self) -> list[str]:
        return [self.names[j] for j in sorted(range(len(self.names)), key=lambda j: (-self.ST[j], j))]

    def table(self) -> str:
        lines = [f"{'input':<11} {'S1':>8} {'+-':>7} {'ST':>8} {'+-':>7} {'ST-S1':>8}"]
        for n in self.ranking:
            j = self.names.index(n)
            lines.append(f"{n:<11} {self.S1[j]:>8.4f} {self.S1_conf[j]:>7.4f} {self.ST[j]:>8.4f} {self.ST_conf[j]:>7.4f} "
                         f"{self.interaction[j]:>8.4f}")
        lines.append(f"sum S1 = {float(np.sum(self.S1)):.4f} (1 - sum S1 = interaction share); N = {self.n_base}, "
                     f"{self.n_runs} runs")
        return "\n".join(lines)

    def to_csv(self, path: str | Path | None = None) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["name", "S1", "S1_conf", "ST", "ST_conf", "ST_minus_S1"])
        for n in self.ranking:
            j = self.names.index(n)
            w.writerow([n] + [f"{v:.10g}" for v in (self.S1[j], self.S1_conf[j], self.ST[j], self.ST_conf[j],
                                                     self.interaction[j])])
        s = buf.getvalue()
        if path is not None:
            Path(path).write_text(s)
        return s

    def to_json(self, path: str | Path | None = None) -> str:
        d = _jsonable({**{k: getattr(self, k) for k in ("output", "output_unit", "names", "S1", "S1_conf", "ST",
                                                          "ST_conf", "S2", "n_base", "n_runs", "distribution", "seed",
                                                          "wall_time_s", "notes")}, "ranking": self.ranking})
        s = json.dumps(d, indent=1)
        if path is not None:
            Path(path).write_text(s)
        return s


def sobol_runs(n_base: int, k: int, calc_second_order: bool = False) -> int:
    """Model runs of a Saltelli design: N (k + 2), or N (2k + 2) with second-order indices."""
    return n_base * (2 * k + 2 if calc_second_order else k + 2)


def sobol_indices(model: Car | Model, *, n_base: int | None = None, max_runs: int = 20000,
                  distribution: str = "normal", delta: float = 0.05, seed: int = 0, calc_second_order: bool = False,
                  num_resamples: int = 100, progress: Callable[[int], None] | None = None, **model_kw) -> SobolResult:
    """Sobol indices with SALib (Saltelli/Sobol' sequence sampling) within a run budget.

    ``distribution``: "normal" (Table 1 standard uncertainties, truncated to the physical range,
    as in the Monte Carlo), "uniform" (x0 +- sqrt(3) u) or "delta" (uniform x0 (1 +- delta)).
    ``n_base`` (a power of 2) defaults to the largest that fits ``max_runs``; a budget below 8 base
    samples is refused.
    """
    t0 = time.perf_counter()
    if distribution not in ("normal", "uniform", "delta"):
        raise SensitivityError(f"distribution = {distribution!r}; allowed: 'normal', 'uniform', 'delta'")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SensitivityError(f"seed = {seed!r} must be an integer >= 0")
    if isinstance(max_runs, bool) or not isinstance(max_runs, int) or max_runs < 1:
        raise SensitivityError(f"max_runs = {max_runs!r} must be an integer >= 1")
    from SALib.analyze import sobol as sobol_analyze
    from SALib.sample import sobol as sobol_sample

    model, created = _as_model(model, model_kw)
    before = 0 if created else getattr(model, "n_runs", 0)
    try:
        k = len(model.names)
        per = sobol_runs(1, k, calc_second_order)
        if n_base is None:
            n_base = 2 ** int(math.floor(math.log2(max(1, max_runs // per))))
            if n_base < 8:
                raise SensitivityError(f"max_runs = {max_runs} allows only {max_runs // per} base samples for {k} inputs "
                                       f"({per} runs each); Sobol indices need >= 8 (>= {8 * per} runs)")
        elif (isinstance(n_base, bool) or not isinstance(n_base, int) or n_base < 2 or n_base & (n_base - 1)):
            raise SensitivityError(f"n_base = {n_base!r} must be a power of 2 >= 2 (Sobol' sequence)")
        elif n_base * per > max_runs:
            raise SensitivityError(f"n_base = {n_base} needs {n_base * per} runs, more than max_runs = {max_runs}")
        notes: list[str] = []
        x0 = np.asarray(model.x0, float)
        unc = np.asarray(model.uncertainty, float)
        if distribution == "normal":
            llo, lhi, lo_o, hi_o = model.limits()
            sd = np.where(unc > 0, unc, delta * np.abs(x0) / math.sqrt(3.0))
            with np.errstate(invalid="ignore"):
                nudge_lo = np.where(lo_o & np.isfinite(llo), 1e-12 * np.maximum(1, np.abs(llo)), 0.0)
                nudge_hi = np.where(hi_o & np.isfinite(lhi), 1e-12 * np.maximum(1, np.abs(lhi)), 0.0)
            lo = np.maximum(x0 - 8 * sd, llo + nudge_lo)
            hi = np.minimum(x0 + 8 * sd, lhi - nudge_hi)
            bounds = [[float(a), float(b), float(m), float(s)] for a, b, m, s in zip(lo, hi, x0, sd)]
            dists = ["truncnorm"] * k
            notes += [f"{n}: normal truncated to [{a:.6g}, {b:.6g}]" for n, a, b, m, s in
                      zip(model.names, lo, hi, x0, sd) if a > m - 4 * s or b < m + 4 * s]
        else:
            lo, hi, notes = _span_bounds(model, "uncertainty" if distribution == "uniform" else "delta", delta)
            bounds = np.c_[lo, hi].tolist()
            dists = ["unif"] * k
        problem = {"num_vars": k, "names": list(model.names), "bounds": bounds, "dists": dists}
        X = sobol_sample.sample(problem, n_base, calc_second_order=calc_second_order, seed=seed)
        Y = model.evaluate(X, with_band=False, progress=progress)[:, 0]
        if not np.all(np.isfinite(Y)):
            raise SensitivityError(f"{int((~np.isfinite(Y)).sum())} Sobol runs could not compute {model.output_name}")
        Si = sobol_analyze.analyze(problem, Y, calc_second_order=calc_second_order, num_resamples=num_resamples,
                                   seed=seed)
        n_runs = int(getattr(model, "n_runs", X.shape[0])) - before
    finally:
        if created:
            model.close()
    return SobolResult(model.output_name, model.output_unit, list(model.names), np.asarray(Si["S1"]),
                       np.asarray(Si["S1_conf"]), np.asarray(Si["ST"]), np.asarray(Si["ST_conf"]),
                       np.asarray(Si["S2"]) if calc_second_order else None, int(n_base), n_runs, distribution, seed,
                       time.perf_counter() - t0, notes)


# --------------------------------------------------------------------------------------------
# comparison with the published Tables A1/A2
# --------------------------------------------------------------------------------------------
def load_published(path: str | Path | None = None) -> dict[str, tuple[float, float]]:
    """Published (A1 %, A2 %) per input: from a CSV like shared/reference/tableA1_A2.csv, or the
    embedded copy (:data:`PUBLISHED_A1_A2`) when ``path`` is None."""
    if path is None:
        return {n: (a1, a2) for n, a1, a2 in PUBLISHED_A1_A2}
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise SensitivityError(f"cannot read published table {p}: {e.strerror}") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or len(rows[0]) < 3:
        raise SensitivityError(f"{p}: expected a header 'parameter,A1...,A2...' and 3 columns")
    out = {}
    for k, r in enumerate(rows[1:], start=2):
        if not r or not r[0].strip():
            continue
        name = _PUBLISHED_ALIASES.get(r[0].strip(), r[0].strip())
        if name not in INPUTS:
            raise SensitivityError(f"{p}:{k}: unknown input {r[0]!r}; known: {', '.join(INPUTS)}")
        try:
            a1, a2 = float(r[1]), float(r[2])
        except (ValueError, IndexError):
            raise SensitivityError(f"{p}:{k}: A1 and A2 must be numbers, got {r[1:3]!r}") from None
        out[name] = (a1, a2)
    return out


@dataclass
class ComparisonRow:
    name: str
    a1_ours_pct: float
    a1_published_pct: float
    a2_ours_pct: float
    a2_published_pct: float
    rank_ours: int
    rank_published: int
    kept_ours: bool
    kept_published: bool


@dataclass
class PublishedComparison:
    """Our Table A1/A2 against the published ones."""

    rows: list[ComparisonRow]  # ordered by the published rank
    spearman_rho: float  # rank correlation of A1 (identical for A2, which is 10 / A1 in both)
    spearman_p: float
    kendall_tau: float
    log_a1_pearson: float  # Pearson correlation of log10 A1 (magnitudes, not only ranks)
    kept_ours: list[str]
    kept_published: list[str]
    overlap: list[str]
    jaccard: float
    top_overlap: list[str]  # our top len(kept_published) inputs that are in the published kept set
    output: str
    meta: dict = field(default_factory=dict)

    @property
    def overlap_count(self) -> int:
        return len(self.overlap)

    def text(self) -> str:
        lines = [f"{'input':<11} {'A1 ours':>9} {'A1 publ':>9} {'ratio':>7} {'A2 ours':>10} {'A2 publ':>10} "
                 f"{'rank':>4} {'publ':>4} {'kept':>4} {'publ':>4}"]
        for r in self.rows:
            ratio = r.a1_ours_pct / r.a1_published_pct if r.a1_published_pct else math.nan
            lines.append(f"{r.name:<11} {r.a1_ours_pct:>9.4g} {r.a1_published_pct:>9.4g} {ratio:>7.3g} "
                         f"{r.a2_ours_pct:>10.5g} {r.a2_published_pct:>10.5g} {r.rank_ours:>4} {r.rank_published:>4} "
                         f"{'yes' if r.kept_ours else '':>4} {'yes' if r.kept_published else '':>4}")
        miss = [n for n in self.kept_published if n not in self.kept_ours]
        extra = [n for n in self.kept_ours if n not in self.kept_published]
        lines += [
            f"Spearman rank correlation of A1 (and A2): rho = {self.spearman_rho:.3f} (p = {self.spearman_p:.2g}); "
            f"Kendall tau = {self.kendall_tau:.3f}; Pearson of log10 A1 = {self.log_a1_pearson:.3f}",
            f"kept set overlap: {self.overlap_count} of {len(self.kept_published)} published kept inputs "
            f"({', '.join(self.overlap)}); Jaccard {self.jaccard:.2f}",
            f"  published only: {', '.join(miss) if miss else '-'}; ours only: {', '.join(extra) if extra else '-'}",
            f"our top {len(self.kept_published)}: {len(self.top_overlap)} of the published kept set"]
        if self.output != "speed_at_t_star":
            lines.append(f"note: the published table is for the speed at t* (40 km/h task); this is {self.output}")
        return "\n".join(lines)

    def to_csv(self, path: str | Path | None = None) -> str:
        return _rows_csv(self.rows, ComparisonRow, path)

    def to_json(self, path: str | Path | None = None) -> str:
        d = _jsonable({"rows": [asdict(r) for r in self.rows], "spearman_rho": self.spearman_rho,
                       "spearman_p": self.spearman_p, "kendall_tau": self.kendall_tau,
                       "log_a1_pearson": self.log_a1_pearson, "kept_ours": self.kept_ours,
                       "kept_published": self.kept_published, "overlap": self.overlap,
                       "overlap_count": self.overlap_count, "jaccard": self.jaccard, "top_overlap": self.top_overlap,
                       "output": self.output, "meta": self.meta})
        s = json.dumps(d, indent=1)
        if path is not None:
            Path(path).write_text(s)
        return s


def compare_published(result: ScreenResult, published: Mapping[str, tuple[float, float]] | str | Path | None = None,
                      published_kept: Sequence[str] = PUBLISHED_KEPT) -> PublishedComparison:
    """Side by side with the published Table A1/A2: Spearman rank correlation and kept-set overlap."""
    from scipy import stats

    pub = load_published(published) if (published is None or isinstance(published, (str, Path))) else dict(published)
    bad = [n for n in published_kept if n not in INPUTS]
    if bad:
        raise SensitivityError(f"published_kept: unknown input(s) {bad}; allowed: {', '.join(INPUTS)}")
    ours = {r.name: r for r in result.rows}
    common = [n for n in pub if n in ours]
    if len(common) < 3:
        raise SensitivityError(f"only {len(common)} inputs in common with the published table; need >= 3")
    a1o = np.array([ours[n].a1_pct for n in common])
    a1p = np.array([pub[n][0] for n in common])
    rho, p = stats.spearmanr(a1o, a1p)
    tau = stats.kendalltau(a1o, a1p).statistic
    with np.errstate(divide="ignore"):
        la, lb = np.log10(np.maximum(a1o, 1e-300)), np.log10(np.maximum(a1p, 1e-300))
    lp = float(np.corrcoef(la, lb)[0, 1])
    rank_o = {n: i + 1 for i, n in enumerate(sorted(common, key=lambda n: -ours[n].a1_pct))}
    rank_p = {n: i + 1 for i, n in enumerate(sorted(common, key=lambda n: -pub[n][0]))}
    pk = [n for n in published_kept]
    rows = [ComparisonRow(n, ours[n].a1_pct, pub[n][0], ours[n].a2_pct, pub[n][1], rank_o[n], rank_p[n],
                          ours[n].kept, n in pk) for n in sorted(common, key=lambda n: rank_p[n])]
    ko = list(result.kept)
    ov = [n for n in pk if n in ko]
    union = set(ko) | set(pk)
    top = sorted(common, key=lambda n: rank_o[n])[:len(pk)]
    return PublishedComparison(rows, float(rho), float(p), float(tau), lp, ko, pk, ov,
                               len(ov) / len(union) if union else 1.0, [n for n in top if n in pk], result.output,
                               dict(result.meta))


# --------------------------------------------------------------------------------------------
# command line: `python -m racecar_sim_ros.analysis.sensitivity` (and `racecar_sim screen`)
# --------------------------------------------------------------------------------------------
def default_published_path() -> Path | None:
    """The shipped copy of Tables A1/A2 (config/reference/tableA1_A2.csv), else None (embedded copy)."""
    from racecar_sim_ros.model.params import config_path

    try:
        return config_path("reference/tableA1_A2.csv")
    except FileNotFoundError:
        return None

