"""The compiled lap: the longitudinal model's kernel (kernel.advance_with, one step at a time, in
scratch vectors made once per lap) driven along a track, with the path inputs (grade, brakes,
throttle: body.X_*) set before every step, read from the stations by a search that starts where
the last one ended.

Before each step the driver reads the track where the car is: the grade (at the step's predicted
midpoint), the curvature (the friction circle leaves mu*sqrt(1 - (a_y/(mu*g_n))^2) of the grip to
the tyres' longitudinal forces: mu_s and mu_c are scaled by it) and the braking curve of the
forward-backward speed profile one step ahead (model/laps.py). Above the braking curve the motor
is off and the brakes take the speed down the curve; below it the driver is the full-throttle
one (mode FULL) or burns to v_hi and coasts to v_lo (mode ECO). Everything else (switches, the
current limiter, the integrator, the energy checks, the event at the end) is kernel.advance's.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from racecar_sim_ros.model.body import NPATH, X_BRAKE, X_COS, X_DUTY, X_ETOL, X_S0, X_SIN, X_WORK
from racecar_sim_ros.model.kernel import (ENERGY_TOL, EV_DISTANCE, M_EXP4, NAUX, NMODE, NREC, NS, NWORK, P_M0, P_MB,
                                          P_MF, P_MUC, P_MUS, R_RUNNING, S_S, S_V, W_AUX, W_CODE, W_DY, W_MD, W_METHOD,
                                          W_T, W_TEVENT, W_Y, _eval, advance_with, begin, step_buffers)
from racecar_sim_ros.model.params import G

FULL, ECO = 0, 1
#: columns of a lap's rows (one per step): rhs outputs are taken from the kernel's aux vector
LAP_COLUMNS = ("t", "s", "v", "I", "E_cons", "U_batt", "I_batt", "duty", "brake", "grade", "curvature",
               "E_grade", "E_brake", "E_batt")
NLC = len(LAP_COLUMNS)
#: the driver brakes where the speed is within this of the braking curve (m/s)
BRAKE_MARGIN = 0.01
#: relative energy residual a lap's step may have from the driver's first throttle switch on
#: (kernel._energy_ok; before it, as on a straight run, ENERGY_TOL = 1e-3: a straight lap is
#: today's run to the bit). The motor current's transient after a switch (tau ~1.4 ms on the
#: Table 1 car) in a step of dt left ~1e-3 of the step's energy unbalanced, which ENERGY_TOL let
#: through: on the slalom at dt 5 ms the driver switches 444 times at the corner limits, and the
#: lap's balance was 2e-5 off (the tolerance only for 10 time constants after each switch left
#: the oval at 4e-6)
LAP_ENERGY_TOL = 1e-7


@njit(cache=True, error_model="numpy")
def _track_at(S, Q, L, closed, s, j):
    """(station quantity Q at distance s, its station index) for a lap that moves along the track:
    the search starts at the last index j. np.interp's value, to the bit (its formula and edge
    cases, numba's np_interp_impl_inner), without its binary search and its arrays (a closed
    track wraps)."""
    if closed:
        s = s - L * math.floor(s / L)
    n = S.shape[0]
    if s > S[n - 1]:
        return Q[n - 1], j
    if s < S[0]:
        return Q[0], j
    while j + 1 < n and S[j + 1] <= s:
        j += 1
    while j > 0 and S[j] > s:
        j -= 1
    if j == n - 1 or S[j] == s:
        return Q[j], j
    slope = (Q[j + 1] - Q[j]) / (S[j + 1] - S[j])
    x = slope * (s - S[j]) + Q[j]
    if math.isnan(x):
        x = slope * (s - S[j + 1]) + Q[j + 1]
        if math.isnan(x) and Q[j] == Q[j + 1]:
            x = Q[j]
    return x, j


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


@njit(cache=True, nogil=True, error_model="numpy")
def run_lap(p, S, SIN, KAP, VB, L_track, closed, distance, mode, v_lo, v_hi, dt, t_max, max_steps, rows):
    """One run of ``distance`` (m) along the track (stations S, sin of the grade SIN, curvature KAP,
    braking curve VB). rows (max_steps + 1, NLC) get one row per step (LAP_COLUMNS).
    Returns (code, event time, number of rows, final state (NS))."""
    n = p.shape[0]
    q = np.zeros(n + NPATH)
    q[:n] = p
    q[X_COS] = 1.0; q[X_DUTY] = 1.0; q[X_ETOL] = ENERGY_TOL
    mus = p[P_MUS]; muc = p[P_MUC]; mtot = p[P_M0] + p[P_MF] + p[P_MB]
    ws = np.zeros(NWORK)
    empty = np.zeros(0); samples = np.zeros((0, 4)); rec = np.zeros((1, NREC))
    y = np.zeros(NS); dy = np.zeros(NS); aux = np.zeros(NAUX); md = np.zeros(NMODE)
    begin(q, empty, empty, empty, samples, rec, 0, ws)
    ws[W_METHOD] = M_EXP4
    buf, keep = step_buffers()
    js = 0; jk = 0; jb = 0  # the station search's starts (the car moves on: a few steps each)
    burning = True
    e_grade = 0.0; e_brake = 0.0
    nrow = 0
    while True:
        s = ws[W_Y + S_S]; v = ws[W_Y + S_V]; t = ws[W_T]
        # the path forces of the last step did their work over its distance
        ds = s - q[X_S0]
        e_grade += mtot * G * q[X_SIN] * ds
        e_brake += q[X_BRAKE] * ds
        q[X_WORK] = q[X_WORK] + (mtot * G * q[X_SIN] + q[X_BRAKE]) * ds
        q[X_S0] = s
        sin_g, js = _track_at(S, SIN, L_track, closed, s + 0.5 * v * dt, js)
        cos_g = math.sqrt(1.0 - sin_g * sin_g)
        kap, jk = _track_at(S, KAP, L_track, closed, s, jk)
        # friction circle: the grip left for the longitudinal tyre forces
        u = v * v * abs(kap) / (mus * G * cos_g)
        f = math.sqrt(max(1.0 - u * u, 1e-6))
        s_ahead = s + v * dt
        vb, jb = _track_at(S, VB, L_track, closed, s_ahead, jb)
        if s_ahead >= distance:
            vb = math.inf  # past the line: no braking for a corner beyond it
        brake = 0.0
        duty = 1.0
        if v >= vb - BRAKE_MARGIN and v > 0.0:
            duty = 0.0
            need = mtot * (v * v - vb * vb) / (2.0 * max(v * dt, 1e-6))
            brake = min(max(need, 0.0), mtot * mus * f * G * cos_g)
        elif mode == ECO:
            if burning and v >= v_hi:
                burning = False
            elif not burning and v <= v_lo:
                burning = True
            duty = 1.0 if burning else 0.0
        if duty != q[X_DUTY]:
            q[X_ETOL] = LAP_ENERGY_TOL
        # (the work done so far enters the balance only, not the derivatives)
        changed = q[X_SIN] != sin_g or q[X_BRAKE] != brake or q[X_DUTY] != duty or q[P_MUS] != mus * f
        q[X_SIN] = sin_g; q[X_COS] = cos_g; q[X_BRAKE] = brake; q[X_DUTY] = duty
        q[P_MUS] = mus * f; q[P_MUC] = muc * f
        if changed:
            # the derivatives and outputs at the new path inputs (the step's first stage)
            y[:] = ws[W_Y:W_Y + NS]; md[:] = ws[W_MD:W_MD + NMODE]
            _eval(q, t, y, md, empty, empty, dy, aux)
            ws[W_DY:W_DY + NS] = dy; ws[W_AUX:W_AUX + NAUX] = aux
        else:
            aux[:] = ws[W_AUX:W_AUX + NAUX]
        if nrow < rows.shape[0]:
            r = rows[nrow]
            r[0] = t; r[1] = s; r[2] = v; r[3] = aux[25]; r[4] = ws[W_Y + 5]; r[5] = aux[34]; r[6] = aux[35]
            r[7] = duty; r[8] = brake; r[9] = sin_g; r[10] = kap; r[11] = e_grade; r[12] = e_brake
            r[13] = ws[W_Y + 14]
            nrow += 1
        if advance_with(q, EV_DISTANCE, distance, t_max, dt, empty, empty, empty, samples, 0.0, rec, 0, ws,
                        max_steps, 1 << 40, 1, buf, keep):
            break
    # the last step's path work, to the end of the run
    ds = ws[W_Y + S_S] - q[X_S0]
    e_grade += mtot * G * q[X_SIN] * ds
    e_brake += q[X_BRAKE] * ds
    if nrow < rows.shape[0]:
        r = rows[nrow]
        r[0] = ws[W_T]; r[1] = ws[W_Y + S_S]; r[2] = ws[W_Y + S_V]; r[3] = ws[W_AUX + 25]; r[4] = ws[W_Y + 5]
        r[5] = ws[W_AUX + 34]; r[6] = ws[W_AUX + 35]; r[7] = q[X_DUTY]; r[8] = q[X_BRAKE]; r[9] = q[X_SIN]
        r[10] = kap; r[11] = e_grade; r[12] = e_brake; r[13] = ws[W_Y + 14]
        nrow += 1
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
