"""What a worker runs for :class:`~.models.CarModel`: the picklable run spec, the batch task and
the crossing interpolation of the trace outputs (speed at a distance, energy until the event)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from racecar_sim_ros.analysis.sensitivity.settings import SensitivityError
from racecar_sim_ros.model import kernel as K
from racecar_sim_ros.model.sim import Event, MeasuredVoltage, simulate_batch


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs to turn parameter rows into outputs (picklable)."""

    output: str
    ev_kind: str
    ev_target: float
    ev_tmax: float
    dt: float  # s
    supply_t: np.ndarray | None  # s
    supply_u: np.ndarray | None  # V
    t_star: float  # s
    band_t: np.ndarray  # s
    with_band: bool
    cross_var: str | None  # "v" or "s" for trace outputs, None: quantity at t*
    cross_target: float  # m/s or m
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


def car_task(spec: RunSpec, P: np.ndarray, scale: float) -> np.ndarray:
    """Outputs (n, 1 + nb) of parameter rows P with the measured supply scaled by ``scale``."""
    supply = None
    if spec.supply_t is not None:
        supply = MeasuredVoltage(spec.supply_t, spec.supply_u * scale, 0.0)
    bt = spec.band_t if spec.with_band else np.zeros(0)
    Y = np.full((P.shape[0], 1 + bt.size), np.nan)
    if spec.output == "speed_at_t_star":
        b = simulate_batch(P, Event.duration(spec.t_star), supply, spec.dt, sample_t=np.append(bt, spec.t_star))
        v = b.sample("v")
        Y[:, 0] = v[:, -1]
        Y[:, 1:] = v[:, :bt.size]
    elif spec.output == "event_time":
        b = simulate_batch(P, Event(spec.ev_kind, spec.ev_target, spec.ev_tmax), supply, spec.dt)
        Y[:, 0] = np.where(b.reached, b.event_time, np.nan)
        if bt.size:
            Y[:, 1:] = simulate_batch(P, Event.duration(spec.t_star), supply, spec.dt, sample_t=bt).sample("v")
    else:
        _trace_outputs(spec, P, supply, bt, Y)
    return Y


def _trace_outputs(spec: RunSpec, P: np.ndarray, supply: MeasuredVoltage | None, bt: np.ndarray,
                   Y: np.ndarray) -> None:
    """Fill Y for the trace outputs: a duration run sampled densely, the crossing located by local
    cubics; rows that ran the whole trace without crossing run again, twice as long (to t_limit)."""
    T = spec.trace_T
    todo = np.arange(P.shape[0])
    first = True
    while todo.size:
        grid = np.arange(0.0, T + 0.5 * spec.dense_dt, spec.dense_dt)
        st = np.unique(np.concatenate((bt, grid, [spec.t_star])))
        gi = np.searchsorted(st, grid)
        b = simulate_batch(P[todo], Event.duration(T), supply, spec.dt, sample_t=st)
        if first and bt.size:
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
