"""The objective: batched simulations of one task, with counts, cache, history and progress."""
from __future__ import annotations

import math
import time
from typing import Sequence

import numpy as np

from racecar_sim_ros.analysis.optimize.checks import as_params, check_names
from racecar_sim_ros.analysis.optimize.limits import CHECK_SECONDS, Cancel, cancel_check
from racecar_sim_ros.analysis.optimize.results import History, Progress, ProgressCallback, SearchCancelled
from racecar_sim_ros.analysis.optimize.task import OptimizationError, Task
from racecar_sim_ros.model import kernel as K
from racecar_sim_ros.model.params import IDX, PAIR, Car, CarParams
from racecar_sim_ros.model.sim import DEFAULT_DT, REASONS, Event, MeasuredVoltage, check_dt, simulate_batch


def run_rows(P: np.ndarray, event: Event, supply: MeasuredVoltage | None, dt: float,
              sample_t: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """(codes, event times, final speeds, sampled speeds or None) of the rows of P
    (:func:`simulate_batch`, which runs small batches on one thread)."""
    b = simulate_batch(P, event, supply, dt, sample_t=sample_t)
    return b.codes, b.event_time, b.final_value("v"), (b.sample("v") if sample_t is not None else None)


class Objective:
    """Batched objective of one task: rows of parameter values -> the value to MINIMISE.

    Call with an (n,) array (one parameter) or an (n, d) array (``names``); returns (n,) with
    times (s) or negated speeds (-m/s); ``inf`` where the event is not reached. Counts
    evaluations and simulations, records the history, caches repeated points and reports progress
    once per call. New points are simulated in sub-batches of about
    :data:`~racecar_sim_ros.analysis.optimize.limits.CHECK_SECONDS` each; ``cancel`` is checked
    before every sub-batch. The internal cancel exception is raised when ``cancel`` is set or the
    progress callback returns True (:attr:`cancelled` says which).
    """

    def __init__(self, params: CarParams | Car, task: Task, names: Sequence[str] = ("i12",),
                 supply: MeasuredVoltage | None = None, dt: float = DEFAULT_DT,
                 progress: ProgressCallback | None = None, method: str = "exact",
                 cancel: Cancel | None = None) -> None:
        self.params = as_params(params)
        self.task = task
        self.names = check_names(names)
        if supply is not None and not isinstance(supply, MeasuredVoltage):
            raise OptimizationError(f"supply must be None (Thevenin battery) or MeasuredVoltage, got {type(supply).__name__}")
        self.supply = supply
        self.dt = check_dt(dt, OptimizationError)
        self.progress = progress
        self._cancel = cancel_check(cancel)
        self.cancelled = ""  # who stopped the search ("" = nobody)
        self._rows = 1  # rows of the next sub-batch (adapted to CHECK_SECONDS of work)
        self.method = method
        self.phase = "grid"
        self.planned: int | None = None  # expected evaluations (for the progress fraction)
        self.evaluations = 0
        self.simulations = 0
        self.t0 = time.perf_counter()
        self._hx: list[np.ndarray] = []
        self._hf: list[float] = []
        self._hbx: list[np.ndarray] = []
        self._hbf: list[float] = []
        self._hph: list[str] = []
        self._cache: dict[tuple[float, ...], float] = {}
        self.best_x: np.ndarray | None = None
        self.best_f = math.inf  # internal (minimisation) value
        self.last_codes: dict[int, int] = {}  # result code -> count over all runs
        self.max_final_speed = 0.0  # m/s, highest final speed of runs that did not reach the target
        base = self.params.as_array()
        self._base = base
        self._cols = [IDX["mu_s"] if n == PAIR else IDX[n] for n in self.names]
        self._pair_ratio = base[IDX["mu_c"]] / base[IDX["mu_s"]]

    @property
    def dim(self) -> int:
        return len(self.names)

    def present(self) -> np.ndarray:
        return np.array([self.params.get(n) for n in self.names])

    def matrix(self, X: np.ndarray) -> np.ndarray:
        P = np.repeat(self._base[None, :], X.shape[0], axis=0)
        for j, (n, c) in enumerate(zip(self.names, self._cols)):
            P[:, c] = X[:, j]
            if n == PAIR:
                P[:, IDX["mu_c"]] = X[:, j] * self._pair_ratio
        return P

    def _simulate(self, X: np.ndarray) -> np.ndarray:
        """Internal objective (minimise) of each row of X (n, d), no caching."""
        P = self.matrix(X)
        f = np.full(X.shape[0], np.inf)
        ok = np.ones(X.shape[0], bool)
        ok &= P[:, IDX["mu_c"]] <= P[:, IDX["mu_s"]]  # kinetic friction must not exceed static
        ok &= (P[:, IDX["L_s"]] + P[:, IDX["L_r"]]) > 0
        if not np.any(ok):
            return f
        Pk = np.ascontiguousarray(P[ok])
        ev = self.task.event()
        codes, times, vfin, _ = run_rows(Pk, ev, self.supply, self.dt)
        reached = codes == K.R_REACHED
        self.simulations += Pk.shape[0]
        for c, n in zip(*np.unique(codes, return_counts=True)):
            self.last_codes[int(c)] = self.last_codes.get(int(c), 0) + int(n)
        if np.any(~reached):
            self.max_final_speed = max(self.max_final_speed, float(np.max(vfin[~reached])))
        kind = self.task.kind
        if kind in ("time_to_speed", "time_over_distance"):
            val = np.where(reached, times, np.inf)
        elif kind == "speed_at_time":
            val = -vfin  # the run ends exactly at the target time (the last step is shortened)
        else:  # speed_at_distance: the batch gives the state at the end of the step, not at the event
            val = np.full(Pk.shape[0], np.inf)
            r = reached
            if np.any(r):
                te = times[r]
                # second pass sampled at each row's event time (cubic Hermite in the kernel)
                order = np.argsort(te)
                st = te[order]
                _, _, _, v = run_rows(np.ascontiguousarray(Pk[r]), Event.duration(float(st[-1]) + 2 * self.dt),
                                       self.supply, self.dt, sample_t=st)
                self.simulations += int(np.sum(r))
                inv = np.empty_like(order)
                inv[order] = np.arange(order.size)
                val[r] = -v[np.arange(order.size), inv]
        f[ok] = val
        f[np.isnan(f)] = np.inf
        return f

    def __call__(self, X: np.ndarray | Sequence[float]) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim == 1:
            X = X[:, None] if self.dim == 1 else X[None, :]
        if X.ndim != 2 or X.shape[1] != self.dim:
            raise OptimizationError(f"objective: points must have {self.dim} column(s) ({', '.join(self.names)}), got shape {X.shape}")
        keys = [tuple(float(v) for v in row) for row in X]
        todo = [i for i, k in enumerate(keys) if k not in self._cache]
        # unique new rows only
        seen: dict[tuple[float, ...], int] = {}
        uniq = []
        for i in todo:
            if keys[i] not in seen:
                seen[keys[i]] = len(uniq)
                uniq.append(i)
        if uniq:
            fu = self._simulate_in_steps(X[uniq], [keys[i] for i in uniq])
            self._report(X[uniq], fu)
        return np.array([self._cache[k] for k in keys])

    def _simulate_in_steps(self, X: np.ndarray, keys: list[tuple[float, ...]]) -> np.ndarray:
        """Simulate the new rows X in sub-batches (cache and history filled as they come), checking
        the caller's cancel before each; a sub-batch is sized from the time per row of the last."""
        f = np.empty(X.shape[0])
        i = 0
        while i < X.shape[0]:
            if self._cancel is not None and self._cancel():
                self.cancelled = "cancelled by the caller"
                raise SearchCancelled()
            k = min(self._rows, X.shape[0] - i)
            t = time.perf_counter()
            f[i:i + k] = self._simulate(X[i:i + k])
            per_row = (time.perf_counter() - t) / k
            self._rows = max(1, min(2 * k, int(CHECK_SECONDS / per_row) if per_row > 0 else 2 * k))
            for j in range(i, i + k):
                self._cache[keys[j]] = float(f[j])
                self._record(X[j], float(f[j]))
            i += k
        return f

    def _record(self, x: np.ndarray, f: float) -> None:
        self.evaluations += 1
        if f < self.best_f or self.best_x is None:
            self.best_f = f
            self.best_x = x.copy()
        nat = self.task.natural
        self._hx.append(x.copy())
        self._hf.append(nat(f))
        self._hbx.append(self.best_x.copy())
        self._hbf.append(nat(self.best_f))
        self._hph.append(self.phase)

    def _xval(self, x: np.ndarray) -> float | tuple[float, ...]:
        return float(x[0]) if self.dim == 1 else tuple(float(v) for v in x)

    def fraction(self) -> float:
        if not self.planned:
            return 0.0
        return min(0.99, self.evaluations / self.planned)

    def _report(self, X: np.ndarray, f: np.ndarray, phase: str | None = None, fraction: float | None = None) -> None:
        if self.progress is None:
            return
        k = int(np.argmin(f)) if f.size else 0
        nat = self.task.natural
        p = Progress(self.method, phase or self.phase, self.evaluations,
                     self._xval(X[k]) if f.size else math.nan, float(nat(f[k])) if f.size else math.nan,
                     self._xval(self.best_x) if self.best_x is not None else math.nan, float(nat(self.best_f)),
                     self.fraction() if fraction is None else fraction, time.perf_counter() - self.t0, self.names)
        if self.progress(p):
            self.cancelled = "cancelled by the progress callback"
            raise SearchCancelled()

    def cancel_message(self) -> str:
        """``success=False`` message of a cancelled search (starts with "cancelled")."""
        return f"{self.cancelled or 'cancelled'} after {self.evaluations} evaluations"

    def done(self) -> None:
        """Final progress report (fraction 1)."""
        if self.progress is not None and self.best_x is not None:
            try:
                self._report(self.best_x[None, :], np.array([self.best_f]), phase="done", fraction=1.0)
            except SearchCancelled:
                pass

    def history(self) -> History:
        n = len(self._hf)
        d = self.dim
        x = np.array(self._hx).reshape(n, d) if n else np.zeros((0, d))
        bx = np.array(self._hbx).reshape(n, d) if n else np.zeros((0, d))
        if d == 1:
            x = x[:, 0]
            bx = bx[:, 0]
        return History(self.names, x, np.array(self._hf, dtype=float), bx, np.array(self._hbf, dtype=float),
                       list(self._hph))

    def failure_reason(self, lo: float | None = None, hi: float | None = None) -> str:
        """Why no point reached the target (from the result codes of every run)."""
        names = {**REASONS, K.R_TMAX: f"not reached within t_max = {self.task.t_max:g} s",
                 K.R_CANNOT: "the car settles below the target"}  # every end of a run, worded for a search
        parts = [f"{names[c]} ({n} run(s))" for c, n in sorted(self.last_codes.items())
                 if c in names and c != K.R_REACHED]
        where = f" for any {self.names[0]} in [{lo:g}, {hi:g}]" if lo is not None else " at any evaluated point"
        s = f"{self.task.describe()}: the target cannot be reached{where}"
        if parts:
            s += ": " + "; ".join(parts)
        if self.max_final_speed > 0:
            s += f"; highest final speed {self.max_final_speed * 3.6:.1f} km/h"
        return s


def best_in_bounds(obj: Objective, lo: float, hi: float) -> tuple[float, float]:
    best_x, best_f = math.nan, math.inf
    for k, fv in obj._cache.items():
        if lo <= k[0] <= hi and fv < best_f:
            best_x, best_f = k[0], fv
    return best_x, best_f
