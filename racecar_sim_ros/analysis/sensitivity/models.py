"""Models the analyses work on: the :class:`Model` interface, :class:`FunctionModel` (an analytic
function, used to check the methods against known derivatives) and :class:`CarModel` (the
simulated car: Table 1 inputs in SI -> the output y and the speed band along the nominal run).

In the measured-voltage case (``supply=MeasuredVoltage(...)``) U's nominal value is the
time-weighted mean of the series over [0, t*], its uncertainty the measurement uncertainty, and
perturbing U scales the whole series; rows of one U scale run as one batch call (one supply).
"""
from __future__ import annotations

import math
from contextlib import contextmanager
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from racecar_sim_ros.analysis.executor import Executor, get_executor, split_rows
from racecar_sim_ros.analysis.sensitivity.limits import screen_limits
from racecar_sim_ros.analysis.sensitivity.runs import RunSpec, car_task
from racecar_sim_ros.analysis.sensitivity.settings import (OutputSpec, SensitivityError, check_delta,
                                                           check_choice, check_inputs, is_int, is_number)
from racecar_sim_ros.model.params import ALL_SPECS, Car, CarParams, INPUTS, PAIR, input_vector_index
from racecar_sim_ros.model.sim import DEFAULT_DT, Event, MeasuredVoltage, simulate_batch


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

    def inner_limits(self, eps: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of the allowed ranges with open finite ends moved inwards by eps x max(1, |end|)."""
        lo, hi, lo_open, hi_open = self.limits()
        with np.errstate(invalid="ignore"):
            nudge_lo = np.where(lo_open & np.isfinite(lo), eps * np.maximum(1, np.abs(lo)), 0.0)
            nudge_hi = np.where(hi_open & np.isfinite(hi), eps * np.maximum(1, np.abs(hi)), 0.0)
        return lo + nudge_lo, hi - nudge_hi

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


def _spec_limits(name: str) -> tuple[float, float, bool, bool]:
    syms = ("mu_s", "mu_c") if name == PAIR else (name,)
    s = ALL_SPECS[syms[0]]
    return s.lo, s.hi, s.lo_open, s.hi_open


def _reason(code: int) -> str:
    from racecar_sim_ros.model.sim import REASONS

    return REASONS.get(code, f"code {code}")


def _check_settings(n_band: Any, chunk_rows: Any, dense_dt: Any, margin: Any, u_levels: Any) -> None:
    for nm, val, ok in (("n_band", n_band, is_int(n_band) and 4 <= n_band <= 100000),
                        ("chunk_rows", chunk_rows, isinstance(chunk_rows, int) and chunk_rows >= 1),
                        ("dense_dt", dense_dt, isinstance(dense_dt, (int, float)) and 1e-4 <= dense_dt <= 0.1),
                        ("margin", margin, isinstance(margin, (int, float)) and 0 < margin <= 10),
                        ("u_levels", u_levels, isinstance(u_levels, int) and 2 <= u_levels <= 100000)):
        if not ok:
            raise SensitivityError(f"{nm} = {val!r} is not allowed (n_band in [4, 1e5], chunk_rows >= 1, "
                                   "dense_dt in [1e-4, 0.1] s, margin in (0, 10], u_levels in [2, 1e5])")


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
        self.names = check_inputs(inputs)
        _check_settings(n_band, chunk_rows, dense_dt, margin, u_levels)
        screen_limits().check("band_points", "n_band", n_band, "points of the speed band")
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
        self.t_star = self._nominal_time()
        self.band_t = np.linspace(self.t_star / n_band, self.t_star, n_band)
        self._set_inputs(uncertainty, u_levels)
        self._set_trace(margin)
        ev = self.event
        self._spec = dict(output=self.output.kind, ev_kind=ev.kind, ev_target=float(ev.target), ev_tmax=float(ev.t_max),
                          dt=self.dt, supply_t=None if supply is None else supply.t,
                          supply_u=None if supply is None else supply.u, t_star=self.t_star, band_t=self.band_t,
                          cross_var=self._cross_var, cross_target=self._cross_target, quantity=self._quantity,
                          trace_T=self._trace_T, dense_dt=float(dense_dt), t_limit=float(max(ev.t_max, self._trace_T)))
        self._cols = {n: input_vector_index(n) for n in self.names}

    # --- construction steps ------------------------------------------------------------------
    def _nominal_time(self) -> float:
        """t* (s): the nominal event time (a duration event's target); checks the measured supply covers it."""
        ev, supply = self.event, self.supply
        if ev.kind == "duration":
            t_star = float(ev.target)
        else:
            b = simulate_batch(self.p0[None, :], ev, supply, self.dt)
            self.n_runs += 1
            if not b.reached[0]:
                raise SensitivityError(f"the nominal run does not complete the event {ev.describe()}: "
                                       f"{_reason(int(b.codes[0]))}; the filtering process needs a nominal run that does")
            t_star = float(b.event_time[0])
        if supply is not None and supply.t[-1] < t_star - 1e-9:
            raise SensitivityError(f"measured voltage covers t = {supply.t[0]:g} .. {supply.t[-1]:g} s but the nominal "
                                   f"run lasts {t_star:g} s; give a series that covers the run")
        if supply is not None and supply.t[0] > 1e-9:
            self.notes.append(f"measured voltage starts at t = {supply.t[0]:g} s; the first sample is held before it")
        return t_star

    def _set_inputs(self, uncertainty: Mapping[str, float] | None, u_levels: int) -> None:
        """x0, uncertainty and discrete_levels of the inputs (the measured U: the mean of the series
        over the run and the measurement uncertainty)."""
        car, supply = self.car, self.supply
        unc = dict(car.uncertainty)
        if uncertainty is not None:
            bad = [k for k in uncertainty if k not in INPUTS]
            if bad:
                raise SensitivityError(f"uncertainty: unknown input(s) {bad}; allowed: {', '.join(INPUTS)}")
            for k, v in uncertainty.items():
                if not is_number(v) or not (math.isfinite(v) and v >= 0):
                    raise SensitivityError(f"uncertainty of {k} = {v!r} must be a finite number >= 0 ({ALL_SPECS.get(k, ALL_SPECS['mu_s']).unit})")
                unc[k] = float(v)
        self.u_mean = None
        if supply is not None:
            from racecar_sim_ros.measured import time_weighted_mean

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

    def _set_trace(self, margin: float) -> None:
        """Where the trace outputs read y: the crossing variable ("v", "s" or None: at t*), its
        target, the quantity ("v" or "E_cons") and the first trace's duration (s)."""
        ev, supply = self.event, self.supply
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
        spec = RunSpec(with_band=with_band, **self._spec)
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
        results = self.executor.map(car_task, tasks, on_done=cb)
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


_MODEL_KW = ("event", "output", "supply", "inputs", "uncertainty", "dt", "n_band", "executor", "chunk_rows",
             "dense_dt", "margin", "u_levels")


def as_model(model: Any, model_kw: dict) -> tuple[Model, bool]:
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


class Session:
    """A model in use by one analysis: counts the runs made since it began."""

    def __init__(self, model: Model, created: bool) -> None:
        self.model = model
        self._before = 0 if created else getattr(model, "n_runs", 0)

    def runs(self, default: int) -> int:
        """Model runs since the session began (``default`` for a model that does not count)."""
        return int(getattr(self.model, "n_runs", default)) - self._before


@contextmanager
def session(model: Any, model_kw: dict) -> Iterator[Session]:
    """The model of a Car (closed at the end) or the given Model (left open), as a :class:`Session`."""
    m, created = as_model(model, model_kw)
    try:
        yield Session(m, created)
    finally:
        if created:
            m.close()


def span_bounds(model: Model, span: str, delta: float) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Uniform bounds per input: "uncertainty" = x0 +- sqrt(3) u (the Table 1 standard deviation),
    "delta" = x0 (1 +- delta); clipped to the physical range. Inputs without uncertainty use delta."""
    check_choice("span", span, {"uncertainty": "x0 +- sqrt(3) u", "delta": "x0 (1 +- delta)"})
    delta = check_delta(delta)
    x0 = np.asarray(model.x0, float)
    unc = np.asarray(model.uncertainty, float)
    half = np.where((span == "uncertainty") & (unc > 0), math.sqrt(3.0) * unc, delta * np.abs(x0))
    lo, hi = x0 - half, x0 + half
    inner_lo, inner_hi = model.inner_limits()
    notes = []
    for j, n in enumerate(model.names):
        a, b = inner_lo[j], inner_hi[j]
        if lo[j] < a or hi[j] > b:
            notes.append(f"{n}: range [{lo[j]:.6g}, {hi[j]:.6g}] clipped to the physical range")
            lo[j], hi[j] = max(lo[j], a), min(hi[j], b)
        if not hi[j] > lo[j]:
            raise SensitivityError(f"{n}: empty range after clipping to its physical range")
    return lo, hi, notes


def output_values(model: Model, X: np.ndarray, progress: Callable[[int], None] | None, method: str) -> np.ndarray:
    """The output y (n,) of the input rows X, without the band; every run must give one."""
    y = model.evaluate(X, with_band=False, progress=progress)[:, 0]
    if not np.all(np.isfinite(y)):
        raise SensitivityError(f"{int((~np.isfinite(y)).sum())} {method} runs could not compute {model.output_name}")
    return y
