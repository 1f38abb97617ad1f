"""The compiled lap: the longitudinal model's kernel (kernel.advance_with) along a track, with the
driver of :mod:`.lapdrive` run by the kernel's own step loop before every step (the path inputs
body.X_*: grade, brakes, throttle; the station searches start where the last one ended; the rows).
Everything else (switches, the current limiter, the integrator, the energy checks, the event at
the end) is kernel.advance's.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from racecar_sim_ros.model.body import NPATH, X_BRAKE, X_COS, X_DUTY, X_ETOL, X_SIN
from racecar_sim_ros.model.borrow import borrowed
from racecar_sim_ros.model.kernel import (ENERGY_TOL, EV_DISTANCE, M_EXP4, NAUX, NREC, NS, NWORK, R_RUNNING, S_S,
                                          W_AUX, W_CODE, W_METHOD, W_T, W_TEVENT, W_Y, advance_with, begin,
                                          step_buffers)
from racecar_sim_ros.model.lapdrive import (BRAKE_MARGIN, D_KAP, D_NROW, ECO, FULL, LAP_ENERGY_TOL,  # noqa: F401
                                            track_at, account_work, lap_context, put_row)
from racecar_sim_ros.model.params import G

#: columns of a lap's rows (one per step): rhs outputs are taken from the kernel's aux vector
LAP_COLUMNS = ("t", "s", "v", "I", "E_cons", "U_batt", "I_batt", "duty", "brake", "grade", "curvature",
               "E_grade", "E_brake", "E_batt")
NLC = len(LAP_COLUMNS)


@njit(cache=True, error_model="numpy")
def braking_curve(corner, k, gn, sin, ds, mu, closed, grip_share):
    """The backward pass of laps.speed_limits: from the end backwards (a closed track: twice
    round, so the first corner's limit reaches the last straight), v_i = min(corner_i,
    sqrt(v_{i+1}^2 + 2*a_i*ds_i)), a = grip_share*sqrt((mu*g_n)^2 - (v^2*kappa)^2) + g*sin."""
    vb = corner.copy()
    n = vb.shape[0]
    rounds = 2 if closed else 1
    nxt = vb[0] if closed else corner[n - 1]
    for _ in range(rounds):
        if closed:
            vb[n - 1] = min(corner[n - 1], nxt)
        for i in range(n - 2, -1, -1):
            v1 = vb[i + 1]
            lat = v1 * v1 * k[i + 1]
            a = grip_share * math.sqrt(max((mu * gn[i + 1]) ** 2 - lat * lat, 0.0)) + G * sin[i + 1]
            vb[i] = min(corner[i], math.sqrt(max(v1 * v1 + 2.0 * max(a, 0.0) * ds[i], 0.0)))
        nxt = vb[0]
    return vb


@njit(cache=True, error_model="numpy")
def start_lap(p, q, ws, mode):
    """Begin a lap of the car's parameter vector p: its lap parameter vector q (len(p) + NPATH; the
    level road at full throttle and the step's energy tolerance, the driver sets the rest before
    every step) and its work vector ws (standstill, the lap's integrator). The energy tolerance of
    a step: the lap's own from the start for the eco driver (its launch at the straight-line 1e-3
    left short eco laps' balances up to 1.7e-6 off), from the driver's first throttle switch for
    the full-throttle one (until then a straight run, to the bit). The one start of a lap, for
    :func:`run_lap` and the lockstep laps (laplanes)."""
    n = p.shape[0]
    q[:] = 0.0
    q[:n] = p
    q[X_COS] = 1.0; q[X_DUTY] = 1.0; q[X_ETOL] = LAP_ENERGY_TOL if mode == ECO else ENERGY_TOL
    empty = np.zeros(0)
    begin(q, empty, empty, empty, np.zeros((0, 4)), np.zeros((1, NREC)), 0, ws)
    ws[W_METHOD] = M_EXP4


@njit(cache=True, nogil=True, error_model="numpy")
def run_lap(p, S, SIN, KAP, VB, L_track, closed, distance, mode, v_lo, v_hi, dt, t_max, max_steps, rows):
    """One run of ``distance`` (m) along the track (stations S, sin of the grade SIN, curvature KAP,
    braking curve VB). rows (max_steps + 1, NLC) get one row per step (LAP_COLUMNS).
    Returns (code, event time, number of rows, final state (NS))."""
    q = np.zeros(p.shape[0] + NPATH)
    ws = np.zeros(NWORK)
    start_lap(p, q, ws, mode)
    empty = np.zeros(0); samples = np.zeros((0, 4)); rec = np.zeros((1, NREC))
    buf, keep = step_buffers()
    ctx = lap_context(p, S, SIN, KAP, VB, L_track, closed, distance, mode, v_lo, v_hi, dt, rows)
    # (on borrowed arrays, model/borrow.py: the driver's arguments and views without reference counts;
    # the lap ~4 % faster, to the bit)
    advance_with(borrowed(q), EV_DISTANCE, distance, t_max, dt, borrowed(empty), borrowed(empty), borrowed(empty),
                 borrowed(samples), 0.0, borrowed(rec), 0, borrowed(ws), max_steps, 1 << 40, 1 << 62, borrowed(buf),
                 borrowed(keep), borrowed(ctx))
    D = ctx[0]
    account_work(q, D, ws[W_Y + S_S])  # the last step's path work, to the end of the run
    put_row(rows, D, ws[W_T], ws[W_Y:W_Y + NS], ws[W_AUX:W_AUX + NAUX], q[X_DUTY], q[X_BRAKE], q[X_SIN], D[D_KAP])
    nrow = int(D[D_NROW])
    code = int(ws[W_CODE]) if ws[W_CODE] != R_RUNNING else R_RUNNING
    return code, ws[W_TEVENT], nrow, ws[W_Y:W_Y + NS].copy()


@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def run_laps(P, S, SIN, KAP, VB, L_track, closed, distance, mode, VLO, VHI, dt, t_max, max_steps):
    """:func:`run_lap` of every row of P (braking curve VB[i], eco speeds VLO[i], VHI[i]) on numba's
    threads, without rows: (codes, event times, final states)."""
    n = P.shape[0]
    codes = np.zeros(n, dtype=np.int64)
    times = np.zeros(n)
    finals = np.zeros((n, NS))
    for i in prange(n):
        rows = np.zeros((0, NLC))
        c, te, _, yf = run_lap(P[i], S, SIN, KAP, VB[i], L_track, closed, distance, mode, VLO[i], VHI[i], dt, t_max,
                               max_steps, rows)
        codes[i] = c
        times[i] = te
        finals[i, :] = yf
    return codes, times, finals
