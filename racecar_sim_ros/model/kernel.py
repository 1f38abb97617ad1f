"""Numba kernels of the longitudinal model: the stepping around :mod:`.rhs` (its right-hand side).

Everything here works on the packed parameter vector (order :data:`params.PARAM_NAMES`) and a
state vector (order :data:`rhs.STATE_NAMES`), so that one run and a batch of thousands share the same
compiled code. The integrator is an exponential RK4 (:func:`_rk4`: the motor current's fast
relaxation taken exactly, classical RK4 for the other states; method M_RK4 is classical RK4
throughout) with the longest step dt (a lap's eco coast: its own, :func:`longest_step`), refined
through the launch and shortened where a step would break the energy balance; grip/slide switches
(and a lap's eco burn/coast speeds) are located inside the step (Illinois) (events; a slide is
only entered where it is consistent, so modes never chatter); event times (target
speed, distance) are found by cubic Hermite interpolation inside the step, not rounded to it.
Every run ends: at its target, at t_max, with a reason (tips over, stuck ...) or at its step
budget; :func:`advance` runs it in slices so that Python (Ctrl-C) regains control between them.

Modes per axle: 0 = GRIP (omega*R = v), 1 = SLIDE (tyre force = mu_c*F_n against the slip).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from racecar_sim_ros.model.balance import (ENERGY_TOL, energy_ok, hold_after_failure, lap_tolerance,  # noqa: F401
                                           run_balance_ok, step_control)
from racecar_sim_ros.model.body import X_HMAX, step_energy_tol
from racecar_sim_ros.model.lapdrive import path_step
from racecar_sim_ros.model.rhs import *  # noqa: F401,F403 - the shared layouts (K.R_REACHED, K.OUTPUT_NAMES ...)
from racecar_sim_ros.model.rhs import (eval_rhs, stored_energy, electrical_rate, electrical_rate_at,  # noqa: F401
                                       next_kink, slip_rates, throttle)
from racecar_sim_ros.model.switching import (MODE_NAMES, NMODE, NREC, apply_switch, enforce_invariants,  # noqa: F401
                                             switch_g, try_slide, initial_modes)

#: integrators (:func:`_rk4`): exponential RK4 on the current (default), classical RK4 (reference)
M_EXP4, M_RK4 = 0, 1
#: longest step (s) with the tyre option slip_curve (its stiff wheels cost the step accuracy)
CURVE_DT = 5e-3
#: after a path's speed switch (the eco driver's burn/coast) the step control starts again from
#: PATH_RESTART of the motor current's time constant (1/rhs.electrical_rate): the throttle's switch
#: at the next step starts a transient on that scale. The first try after a switch was the last
#: phase's step (up to 80 ms in a coast), halved ~10 times down to ~0.1 ms, 32 times a lap
PATH_RESTART = 0.05


@njit(cache=True, error_model="numpy")
def phi123(z, e):
    """phi_1, phi_2, phi_3 of z (phi_k(z) = sum_j z^j / (j + k)!) given e = exp(z), which every
    caller has computed for its step already: series near 0, closed forms in e beyond."""
    if abs(z) < 1.0:
        p1 = 0.0; p2 = 0.0; p3 = 0.0
        term = 1.0  # z^j / j!
        for j in range(18):
            p1 += term / (j + 1)
            p2 += term / ((j + 1) * (j + 2))
            p3 += term / ((j + 1) * (j + 2) * (j + 3))
            term *= z / (j + 1)
        return p1, p2, p3
    p1 = (e - 1.0) / z
    p2 = (p1 - 1.0) / z
    p3 = (p2 - 0.5) / z
    return p1, p2, p3


@njit(cache=True, error_model="numpy")
def _put_exp(p, tmp, lam, x):
    """Put the exponential components x = (I, s_f, s_b) into the classical RK4 stage tmp, keeping
    its momentum P = m_tot*v + (J_f*omega_f + J_be*omega_b)/R: the wheel speeds follow from the slip
    speeds s = omega*R - v and v from P (the tyre forces cancel in P' (the body's and the wheels'
    shares), so P is slow and classical RK4 suits it, as v itself would not: v' = F/m_tot with F on
    the stiff slip)."""
    R = p[P_R]
    if lam[0] > 0.0:
        tmp[S_I] = x[0]
    Jf = p[P_JF]
    Jbe = p[P_JB] + (p[P_ETAJ] * p[P_ETA] + 1.0 - p[P_ETAJ]) * p[P_I12] * p[P_I12] * p[P_JR]
    mtot = p[P_M0] + p[P_MF] + p[P_MB]
    P = mtot * tmp[S_V] + (Jf * tmp[S_WF] + Jbe * tmp[S_WB]) / R
    v = (P - (Jf * x[1] + Jbe * x[2]) / (R * R)) / (mtot + (Jf + Jbe) / (R * R))
    tmp[S_V] = v
    tmp[S_WF] = (x[1] + v) / R
    tmp[S_WB] = (x[2] + v) / R


@njit(cache=True, error_model="numpy")
def _exp_parts(p, y, k, lam, x, nk):
    """The components x = (I, s_f, s_b) of y and their non-linear parts N = f + lam*x (f from k)."""
    R = p[P_R]
    x[0] = y[S_I]; x[1] = R * y[S_WF] - y[S_V]; x[2] = R * y[S_WB] - y[S_V]
    nk[0] = k[S_I] + lam[0] * x[0]
    nk[1] = R * k[S_WF] - k[S_V] + lam[1] * x[1]
    nk[2] = R * k[S_WB] - k[S_V] + lam[2] * x[2]


@njit(cache=True, error_model="numpy")
def _rk4_curve(p, t, y, h, md, u_t, u_v, k1, out, k2, k3, k4, tmp, aux):
    """:func:`_rk4`'s Krogstad step for the tyre option slip_curve: the linear part is diagonal in
    (I, s_f, s_b), the current and the slip speeds s = omega*R - v of both axles, with the rates
    lam = (rhs.electrical_rate_at when FREE, rhs.slip_rates) frozen at the step's midpoint. The wheels
    on the slip curve are stiff (J*v/(R^2*dF/dkappa) ~ 0.1 ms at launch): in slip speeds the stiffness
    is one diagonal term per axle (the body's own coupling, 1/m_tot against R^2/J, is in the rate),
    and the body's speed comes from the slow momentum P (:func:`_put_exp`), which gets classical RK4
    as every other state. A rate 0 is
    classical RK4 for that component (Krogstad's weights at z = 0)."""
    n = y.shape[0]
    for j in range(n):
        tmp[j] = y[j] + 0.5 * h * k1[j]
    lam = np.zeros(3)
    if md[4] == FREE:
        lam[0] = max(electrical_rate_at(p, t + 0.5 * h, tmp, u_t.shape[0] == 0), 0.0)
    lam[1], lam[2] = slip_rates(p, tmp, k1[S_V])
    e1 = np.empty(3); e2 = np.empty(3); h1 = np.empty(3); h2 = np.empty(3)
    p1 = np.empty(3); p2 = np.empty(3); p3 = np.empty(3)
    for c in range(3):
        z = -lam[c] * h
        e1[c] = math.exp(z); e2[c] = math.exp(0.5 * z)
        h1[c], h2[c], _ = phi123(0.5 * z, e2[c])
        p1[c], p2[c], p3[c] = phi123(z, e1[c])
    x0 = np.empty(3); n1 = np.empty(3); n2 = np.empty(3); n3 = np.empty(3); n4 = np.empty(3)
    xs = np.empty(3); xd = np.empty(3)
    _exp_parts(p, y, k1, lam, x0, n1)
    # stage 2 (tmp = y + h/2 k1 already)
    for c in range(3):
        xs[c] = e2[c] * x0[c] + h * 0.5 * h1[c] * n1[c]
    _put_exp(p, tmp, lam, xs)
    eval_rhs(p, t + 0.5 * h, tmp, md, u_t, u_v, k2, aux)
    _exp_parts(p, tmp, k2, lam, xd, n2)
    for j in range(n):
        tmp[j] = y[j] + 0.5 * h * k2[j]
    for c in range(3):
        xs[c] = e2[c] * x0[c] + h * ((0.5 * h1[c] - h2[c]) * n1[c] + h2[c] * n2[c])
    _put_exp(p, tmp, lam, xs)
    eval_rhs(p, t + 0.5 * h, tmp, md, u_t, u_v, k3, aux)
    _exp_parts(p, tmp, k3, lam, xd, n3)
    for j in range(n):
        tmp[j] = y[j] + h * k3[j]
    for c in range(3):
        xs[c] = e1[c] * x0[c] + h * ((p1[c] - 2.0 * p2[c]) * n1[c] + 2.0 * p2[c] * n3[c])
    _put_exp(p, tmp, lam, xs)
    eval_rhs(p, t + h, tmp, md, u_t, u_v, k4, aux)
    _exp_parts(p, tmp, k4, lam, xd, n4)
    for j in range(n):
        out[j] = y[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    for c in range(3):
        xs[c] = e1[c] * x0[c] + h * ((p1[c] - 3.0 * p2[c] + 4.0 * p3[c]) * n1[c]
                                     + (2.0 * p2[c] - 4.0 * p3[c]) * (n2[c] + n3[c]) + (4.0 * p3[c] - p2[c]) * n4[c])
    _put_exp(p, out, lam, xs)
    enforce_invariants(p, out, md)


@njit(cache=True, error_model="numpy")
def _rk4(p, t, y, h, md, u_t, u_v, k1, out, k2, k3, k4, tmp, aux, method):
    """One step from (t, y) with given k1 = f(t, y); result in out.

    Exponential RK4 (Krogstad 2005, J. Comput. Phys. 203; stiff order 3, where Cox & Matthews'
    ETDRK4 lost two orders here: 3e-4 s against 2e-6 s at 10 ms) with the linear part -lam*I on the
    motor current only: lam = rhs.electrical_rate, the current's decay rate (a few
    ms time constant that would otherwise bound explicit steps to ~1.5/lam). The current equation
    is linear in I (lam is exact for the Thevenin battery; it is frozen at the step's midpoint, the rest is
    in the non-linear part), so its fast relaxation is integrated exactly and the step follows
    the slow mechanics. Every other state gets classical RK4: ETDRK4 with lam = 0 is exactly
    RK4, which is also what a LIMITED current (dI = 0) gets. method M_RK4: classical RK4 throughout
    (the integrator before 0.3, kept as the reference of bench/bench_core.py). With the tyre option
    slip_curve the exponential part is diagonal over the current and the two slip speeds
    (:func:`_rk4_curve`).
    """
    if md[0] == CURVE and method == M_EXP4:
        _rk4_curve(p, t, y, h, md, u_t, u_v, k1, out, k2, k3, k4, tmp, aux)
        return
    n = y.shape[0]
    lam = 0.0
    if md[4] == FREE and method == M_EXP4:
        # frozen at the step's midpoint (the rate moves with the rotor speed during the step)
        for j in range(n):
            tmp[j] = y[j] + 0.5 * h * k1[j]
        lam = electrical_rate_at(p, t + 0.5 * h, tmp, u_t.shape[0] == 0)
    if lam <= 0.0:  # classical RK4
        for j in range(n):
            tmp[j] = y[j] + 0.5 * h * k1[j]
        eval_rhs(p, t + 0.5 * h, tmp, md, u_t, u_v, k2, aux)
        for j in range(n):
            tmp[j] = y[j] + 0.5 * h * k2[j]
        eval_rhs(p, t + 0.5 * h, tmp, md, u_t, u_v, k3, aux)
        for j in range(n):
            tmp[j] = y[j] + h * k3[j]
        eval_rhs(p, t + h, tmp, md, u_t, u_v, k4, aux)
        for j in range(n):
            out[j] = y[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        enforce_invariants(p, out, md)
        return
    # the current: u' = L u + N(u) with L = -lam; N = f + lam*I (k's below hold f, N = k + lam*I).
    # Krogstad's stages (stiff order 3; Hochbruck & Ostermann 2005, Table 5.2):
    # U2 = e^{z/2} u + h/2 phi1(z/2) N1, U3 = e^{z/2} u + h[(phi1(z/2)/2 - phi2(z/2)) N1 + phi2(z/2) N2],
    # U4 = e^z u + h[(phi1(z) - 2 phi2(z)) N1 + 2 phi2(z) N3]
    z = -lam * h
    e1 = math.exp(z); e2 = math.exp(0.5 * z)
    h1, h2, _ = phi123(0.5 * z, e2)
    p1, p2, p3 = phi123(z, e1)
    I0 = y[S_I]
    n1 = k1[S_I] + lam * I0
    for j in range(n):
        tmp[j] = y[j] + 0.5 * h * k1[j]
    tmp[S_I] = e2 * I0 + h * 0.5 * h1 * n1
    eval_rhs(p, t + 0.5 * h, tmp, md, u_t, u_v, k2, aux)
    n2 = k2[S_I] + lam * tmp[S_I]
    for j in range(n):
        tmp[j] = y[j] + 0.5 * h * k2[j]
    tmp[S_I] = e2 * I0 + h * ((0.5 * h1 - h2) * n1 + h2 * n2)
    eval_rhs(p, t + 0.5 * h, tmp, md, u_t, u_v, k3, aux)
    n3 = k3[S_I] + lam * tmp[S_I]
    for j in range(n):
        tmp[j] = y[j] + h * k3[j]
    tmp[S_I] = e1 * I0 + h * ((p1 - 2.0 * p2) * n1 + 2.0 * p2 * n3)
    eval_rhs(p, t + h, tmp, md, u_t, u_v, k4, aux)
    n4 = k4[S_I] + lam * tmp[S_I]
    for j in range(n):
        out[j] = y[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    out[S_I] = e1 * I0 + h * ((p1 - 3.0 * p2 + 4.0 * p3) * n1 + (2.0 * p2 - 4.0 * p3) * (n2 + n3)
                             + (4.0 * p3 - p2) * n4)
    enforce_invariants(p, out, md)


@njit(cache=True, error_model="numpy")
def _hermite(y0, d0, y1, d1, h, th):
    """Cubic Hermite value at fraction th of a step of length h."""
    h00 = (1 + 2 * th) * (1 - th) ** 2
    h10 = th * (1 - th) ** 2
    h01 = th * th * (3 - 2 * th)
    h11 = th * th * (th - 1)
    return h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1


@njit(cache=True, error_model="numpy")
def in_step(j, y0, d0, y1, d1, h, th):
    """State j at fraction th of a step: the Hermite cubic, kept inside the step's envelope where
    the cubic cannot follow the physics. The distance and the energies only grow: between their
    ends. The current and the wheel speeds are fast states (a tiny inductance, a stiff slip curve:
    the derivatives at the ends say nothing of the step between them, and the cubic overshot I_max
    by 4000 % at L = 1 nH): between their ends too. The body's speed is slow: the cubic."""
    v = _hermite(y0, d0, y1, d1, h, th)
    if j == S_V:
        return v
    return min(max(v, min(y0, y1)), max(y0, y1))


@njit(cache=True, error_model="numpy")
def _interpolate_state(y0, d0, y1, d1, h, th, out):
    """The state at fraction th of a step (:func:`in_step` for each component) into out."""
    for j in range(NS):
        out[j] = in_step(j, y0[j], d0[j], y1[j], d1[j], h, th)


@njit(cache=True, error_model="numpy")
def _cross_fraction(y0, d0, y1, d1, h, target):
    """Fraction th in [0, 1] where the Hermite cubic through the step reaches target (bisection + secant)."""
    lo = 0.0; hi = 1.0
    flo = y0 - target
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        fm = _hermite(y0, d0, y1, d1, h, mid) - target
        if (fm < 0.0) == (flo < 0.0):
            lo = mid; flo = fm
        else:
            hi = mid
        if hi - lo < 1e-13:
            break
    return 0.5 * (lo + hi)


@njit(cache=True, error_model="numpy")
def _record(p, rec, n_rec, t, y, md):
    """Row n_rec of the record: t, the state (its current as reported: :func:`_reported`), the modes."""
    rec[n_rec, 0] = t
    for j in range(NS):
        rec[n_rec, 1 + j] = y[j]
    rec[n_rec, 1 + S_I] = _reported(p, t, y[S_I])
    for j in range(NMODE):
        rec[n_rec, 1 + NS + j] = md[j]


@njit(cache=True, error_model="numpy")
def _record_interpolated(p, rec, n_rec, t_row, t0, h, y0, d0, y1, d1, md, ybuf):
    """Record row n_rec at t_row inside the step [t0, t0 + h] from its Hermite cubic (keeping the
    invariants of the integrated states, the distance between the step's ends)."""
    th = (t_row - t0) / h if h > 0 else 1.0
    _interpolate_state(y0, d0, y1, d1, h, th, ybuf)
    enforce_invariants(p, ybuf, md)
    _record(p, rec, n_rec, t_row, ybuf, md)


@njit(cache=True, error_model="numpy")
def _reported(p, t, I):
    """The motor current a row or a sample reports: the limiter acts at its crossing, so a state
    between the located crossing (to 1e-12 s) and the switch, whose current a tiny inductance
    takes far past the limit in that time (478 A against I_max 235.1 A at L = 1e-300 H), reports
    the limit."""
    return min(I, current_limit(p, t)[0])


@njit(cache=True, error_model="numpy")
def put_sample(samples, k, y):
    for c, j in enumerate(SAMPLED):
        samples[k, c] = y[j]


#: The resumable state of one run between slices of :func:`advance` (one float64 vector):
#: scalars, then the state y, its derivative dy, the aux vector and the modes at time W_T.
#: W_HOLD: the step count before which a lap's step control does not grow (balance.step_control).
W_T, W_TREC, W_NSW, W_NREC, W_ISAMP, W_STEP, W_CODE, W_TEVENT, W_HCTL, W_METHOD, W_HOLD = range(11)
W_Y = 11
W_DY = W_Y + NS
W_AUX = W_DY + NS
W_MD = W_AUX + NAUX
NWORK = W_MD + NMODE
#: RHS evaluations per slice of :func:`advance` (a few tens of ms): Python regains control
#: (Ctrl-C) between slices
SLICE_EVALS = 200_000


@njit(inline="always", cache=True, error_model="numpy")
def longest_step(p, dt):
    """The longest step (s): dt, or the path's own (body.X_HMAX: a lap's eco coast) where it set one."""
    if p.shape[0] > X_HMAX and p[X_HMAX] > 0.0:
        return p[X_HMAX]
    return dt


@njit(cache=True, error_model="numpy")
def close_run(p, ws):
    """A run that has ended (ws[W_CODE] set) keeps its code only when its whole balance closes
    (:func:`run_balance_ok`); else its code becomes R_UNBALANCED (a numerical failure stays one)."""
    code = ws[W_CODE]
    if code != R_RUNNING and code != R_DIVERGED and not run_balance_ok(p, ws[W_Y:W_Y + NS]):
        ws[W_CODE] = R_UNBALANCED


@njit(cache=True, nogil=True, error_model="numpy")  # entry point: releases the GIL (worker threads run in parallel)
def begin(p, u_t, u_v, sample_t, samples, rec, rec_cap, ws):
    """Start a run in the work vector ws (len NWORK): standstill, the first row and samples."""
    ws[:] = 0.0
    y = np.zeros(NS); dy = np.zeros(NS); aux = np.zeros(NAUX); md = np.zeros(NMODE)
    initial_modes(p, md)
    eval_rhs(p, 0.0, y, md, u_t, u_v, dy, aux)
    ws[W_DY:W_DY + NS] = dy; ws[W_AUX:W_AUX + NAUX] = aux; ws[W_MD:W_MD + NMODE] = md
    if rec_cap > 0:
        _record(p, rec, 0, 0.0, y, md)
        ws[W_NREC] = 1.0
    isamp = 0
    while isamp < sample_t.shape[0] and sample_t[isamp] <= 0.0:
        put_sample(samples, isamp, y)
        isamp += 1
    ws[W_ISAMP] = isamp; ws[W_CODE] = R_RUNNING; ws[W_TEVENT] = math.nan; ws[W_HCTL] = math.inf


#: the switch location's bracket (s): the step ends at most this after the switch function's root
LOCATE_TOL = 1e-12


@njit(cache=True, error_model="numpy")
def _locate(p, t, y, dy, h, md, u_t, u_v, sw, g_h, ytry, dtry, k2, k3, k4, tmp, auxt, method):
    """The first time in (0, h] where switch sw fires (its function g_h < 0 at h, >= 0 at 0): the
    Illinois variant of regula falsi on the step length, a bracket [lo, hi] with g(lo) >= 0 > g(hi)
    narrowed to LOCATE_TOL; returns (hi, evaluations). Each trial point keeps LOCATE_TOL/2 from the
    bracket's ends, so once the estimate has converged the next trial closes the bracket from the
    other side. ~6 trials where bisection took 35 (the same root to LOCATE_TOL)."""
    eval_rhs(p, t, y, md, u_t, u_v, dtry, auxt)  # g at the step's start (the stages overwrote its aux)
    lo = 0.0; hi = h; g_lo = switch_g(p, auxt, md, sw); g_hi = g_h; n = 1
    side = 0
    margin = 0.5 * LOCATE_TOL
    for _ in range(100):
        if hi - lo < LOCATE_TOL:
            break
        x = 0.5 * (lo + hi)
        if g_lo > 0.0 and g_hi < 0.0 and math.isfinite(g_lo - g_hi):
            x = lo + (hi - lo) * (g_lo / (g_lo - g_hi))
        x = min(max(x, lo + margin), hi - margin)
        _rk4(p, t, y, x, md, u_t, u_v, dy, ytry, k2, k3, k4, tmp, auxt, method)
        eval_rhs(p, t + x, ytry, md, u_t, u_v, dtry, auxt)
        n += 5
        g = switch_g(p, auxt, md, sw)
        if g < 0.0:
            hi = x; g_hi = g
            if side == -1:
                g_lo *= 0.5  # (Illinois: the end kept twice counts half, so the estimate moves to it)
            side = -1
        else:
            lo = x; g_lo = g
            if side == 1:
                g_hi *= 0.5
            side = 1
    return hi, n


@njit(cache=True, error_model="numpy")
def _restore(p, t, y, ybuf, md, mdbuf, u_t, u_v, dy, aux):
    """Put state and modes back to (ybuf, mdbuf), with their derivatives and outputs."""
    y[:] = ybuf; md[:] = mdbuf
    eval_rhs(p, t, y, md, u_t, u_v, dy, aux)


@njit(cache=True, error_model="numpy")
def _settle_modes(p, t, y, dy, aux, md, u_t, u_v, ybuf, mdbuf):
    """Apply the switches whose functions are negative at (t, y), up to 4 rounds.

    Returns the number of mode changes, or -1 when a new mode lifts a wheel (or has no stable
    solution): the car tips over, and y, md, dy, aux are put back to the last consistent mode.
    """
    ybuf[:] = y; mdbuf[:] = md
    n = 0
    for _ in range(4):
        changed = 0
        for sw in range(3):
            if switch_g(p, aux, md, sw) < 0.0:
                c = apply_switch(p, t, y, md, sw, u_t, u_v, dy, aux)
                eval_rhs(p, t, y, md, u_t, u_v, dy, aux)
                changed += c
                if switch_g(p, aux, md, 3) < 0.0:
                    _restore(p, t, y, ybuf, md, mdbuf, u_t, u_v, dy, aux)
                    return -1
        n += changed
        if changed == 0:
            break
    return n


@njit(cache=True, error_model="numpy")
def hopeless_code(p, kind, target, t_max, t, y, dy, aux, steady_supply):
    """Result code of a run that cannot reach its target any more (the acceleration only falls
    from here), or R_RUNNING. Before t = 1 s only a car held at standstill by a settled current
    of a steady supply (the Thevenin battery) counts."""
    a = dy[S_V]
    rest = t_max - t
    if aux[31] > 0.5 and y[S_V] <= 0.0 and abs(dy[S_I]) < 1e-3 and (t > 1.0 or steady_supply):
        return R_NO_CURRENT if (y[S_I] <= 0.0 and aux[29] <= p[P_UBR]) else R_STUCK
    if t <= 1.0:
        return R_RUNNING
    if kind == EV_SPEED and a >= 0.0 and target - y[S_V] > a * rest and a < 1e-3:
        return R_CANNOT
    if kind == EV_DISTANCE and a < 1e-3 and target - y[S_S] > (y[S_V] + max(a, 0.0) * rest) * rest:
        return R_CANNOT
    return R_RUNNING


@njit(cache=True, error_model="numpy")
def step_buffers():
    """The scratch vectors of :func:`advance_with` (state, stages, outputs, modes) and its keep
    flags: a caller that steps a run one step at a time (the lap) makes them once per run."""
    b = (np.zeros(NS), np.zeros(NS), np.zeros(NAUX), np.zeros(NMODE), np.zeros(NS), np.zeros(NS), np.zeros(NS),
         np.zeros(NS), np.zeros(NS), np.zeros(NS), np.zeros(NAUX), np.zeros(NS), np.zeros(NS), np.zeros(NAUX),
         np.zeros(NS), np.zeros(NS), np.zeros(NS), np.zeros(NMODE), np.zeros(NMODE))
    return b, np.zeros(5, dtype=np.bool_)


@njit(cache=True, nogil=True, error_model="numpy")  # entry point: releases the GIL (worker threads run in parallel)
def advance(p, kind, target, t_max, dt, u_t, u_v, sample_t, samples, record_dt, rec, rec_cap, ws,
            max_steps, max_switches, slice_evals):
    """Integrate the run held in ws (see :func:`begin`) for about slice_evals RHS evaluations.

    kind/target: EV_SPEED (m/s), EV_DISTANCE (m), EV_DURATION (s). t_max: give up after (s).
    sample_t (sorted, s): times at which v, s, I, E_cons are written to samples[k, 0:4] (Hermite).
    rec (rec_cap x NREC): rows [t, state, modes] at t = 0, k*record_dt (Hermite-interpolated inside
    the step) and the end of the run (the event time); record_dt = 0: every step and every switch.
    Budget: after max_steps steps or max_switches mode switches the run ends with R_BUDGET.
    Returns True when the run has ended (its code in ws[W_CODE]), False to be called again.
    """
    b, keep = step_buffers()
    return advance_with(p, kind, target, t_max, dt, u_t, u_v, sample_t, samples, record_dt, rec, rec_cap, ws,
                        max_steps, max_switches, slice_evals, b, keep, None)


@njit(cache=True, nogil=True, error_model="numpy")
def advance_with(p, kind, target, t_max, dt, u_t, u_v, sample_t, samples, record_dt, rec, rec_cap, ws,
                 max_steps, max_switches, slice_evals, b, keep, path):
    """:func:`advance` in the scratch vectors b and flags keep of :func:`step_buffers` (zeroed here:
    the same numbers as fresh ones), with lapdrive.path_step(path) before every step (a lap's
    driver; None: nothing)."""
    for x in b:
        x[:] = 0.0
    keep[:] = False  # keep[3] (tip-over) and keep[4] (the path's speed switch) stay False
    y, dy, aux, md, yn, dyn, k2, k3, k4, tmp, aux_n, ytry, dtry, auxt, yprev, dprev, yrec, mdprev, mdtry = b
    # contiguous copies (views into ws would compile the hot path for strided arrays)
    y[:] = ws[W_Y:W_Y + NS]; dy[:] = ws[W_DY:W_DY + NS]; aux[:] = ws[W_AUX:W_AUX + NAUX]
    md[:] = ws[W_MD:W_MD + NMODE]
    t = ws[W_T]; t_next_rec = ws[W_TREC] if ws[W_TREC] > 0.0 else record_dt
    n_switch = int(ws[W_NSW]); n_rec = int(ws[W_NREC]); isamp = int(ws[W_ISAMP]); step = int(ws[W_STEP])
    t_event = ws[W_TEVENT]; h_ctl = ws[W_HCTL]; method = int(ws[W_METHOD]); hold = ws[W_HOLD]
    ns_t = sample_t.shape[0]
    t_end = t_max if kind != EV_DURATION else min(target, t_max)
    code = R_RUNNING
    n_eval = 0
    while n_eval < slice_evals:
        path_step(p, t, y, dy, aux, md, path)
        if t >= t_end - 1e-12:
            code = R_REACHED if kind == EV_DURATION else R_TMAX
            t_event = t if kind == EV_DURATION else math.nan
            break
        if step >= max_steps or n_switch >= max_switches:
            code = R_BUDGET
            break
        # a mode that is already inconsistent at the start of the step switches at once; a switch
        # whose function stays negative after that keeps its mode for this step (try_slide)
        for sw in range(3):
            keep[sw] = switch_g(p, aux, md, sw) < 0.0
        if keep[0] or keep[1] or keep[2]:
            nc = _settle_modes(p, t, y, dy, aux, md, u_t, u_v, yprev, mdprev)
            if nc < 0:
                if rec_cap > 0 and record_dt <= 0.0 and n_rec > 0 and rec[n_rec - 1, 0] == t:
                    _record(p, rec, n_rec - 1, t, y, md)  # the row of every step: its consistent mode
                code = R_TIPPED
                break
            n_switch += nc
            for sw in range(3):
                keep[sw] = switch_g(p, aux, md, sw) < 0.0
        # short steps through the launch (stuck -> rolling, current rise), then dt
        h = min(longest_step(p, dt), 2e-5 + 0.25 * t)
        if method == M_RK4 and md[4] == FREE:
            # classical RK4 must stay inside its stability region for the electrical mode
            lam = electrical_rate(p, y, u_t.shape[0] == 0)
            if h * lam > 1.5:
                h = 1.5 / lam
        if method == M_RK4 and md[0] == CURVE:  # ... and for the wheels on the slip curve
            lf, lb = slip_rates(p, y, dy[S_V])
            if h * max(lf, lb) > 1.5:
                h = 1.5 / max(lf, lb)
        if h > h_ctl:
            h = h_ctl
        if choice(p[P_TYRE]) == 1.0 and h > CURVE_DT:
            h = CURVE_DT  # the slip curve's wheels: 1e-4 s at 20 ms, 8e-6 s at 5 ms (goal 1e-4 s)
        t_kink = next_kink(p, t)  # a step ends on a kink of the forcing (the throttle ramp's end)
        if t + h > t_kink > t + 1e-12:
            h = t_kink - t
        if t + h > t_end:
            h = t_end - t
        # a step is taken when it keeps the energy balance; a failing one is shortened (stiff or
        # unresolved dynamics), and the next steps grow back to dt
        ok = False
        # a lap's own tolerance has its own step control (balance.step_control): a failed first try
        # while the motor is driven holds the steps for LAP_HOLD_STEPS (the tolerance binds there)
        lap = lap_tolerance(step_energy_tol(p, ENERGY_TOL))
        for k in range(60):
            _rk4(p, t, y, h, md, u_t, u_v, dy, yn, k2, k3, k4, tmp, aux, method)
            eval_rhs(p, t + h, yn, md, u_t, u_v, dyn, aux_n)
            n_eval += 5
            ok = energy_ok(p, y, yn)
            if ok:
                h_ctl = step_control(True, k == 0, h, h_ctl, step < hold, lap)
                break
            hold = hold_after_failure(k == 0, lap, throttle(p, t) > 0.0, step, hold)
            h = step_control(False, k == 0, h, h_ctl, False, lap)
        if not ok:
            code = R_DIVERGED  # the run ends in its last state that kept the balance
            break
        # --- mode switches and tip-over: locate the first that fires ---
        first_sw = -1
        first_h = h
        for sw in range(5):  # (4: a path's speed switch, the eco driver's burn/coast; no mode to change)
            g_sw = switch_g(p, aux_n, md, sw) if not keep[sw] else 0.0
            if g_sw < 0.0:
                hi, nb = _locate(p, t, y, dy, h, md, u_t, u_v, sw, g_sw, ytry, dtry, k2, k3, k4, tmp, auxt, method)
                n_eval += nb
                if first_sw < 0 or hi < first_h:
                    first_sw = sw; first_h = hi
        if first_sw >= 0:
            h = first_h
            _rk4(p, t, y, h, md, u_t, u_v, dy, yn, k2, k3, k4, tmp, aux, method)
            eval_rhs(p, t + h, yn, md, u_t, u_v, dyn, aux_n)
            n_eval += 5
            # the step to the switch and the switch's own jump (the limiter sets I_lim, a rolling
            # wheel v/R) keep the balance, or the switch was located in an unresolved step (a stiff
            # one's invented state crossed it: issue 24's slip curve "tipped" at 1197 m/s, its
            # current jumped 128 -> 235 A): the step again, half as long
            ok = energy_ok(p, y, yn)
            if ok and first_sw < 3:
                ytry[:] = yn; mdtry[:] = md
                apply_switch(p, t + h, ytry, mdtry, first_sw, u_t, u_v, dtry, auxt)
                ok = energy_ok(p, y, ytry)
            if not ok and first_h > 1e-12:
                h_ctl = 0.5 * first_h
                eval_rhs(p, t, y, md, u_t, u_v, dy, aux)  # (the stages used aux as scratch)
                continue
        yprev[:] = y; dprev[:] = dy; mdprev[:] = md
        # --- samples inside [t, t+h] (Hermite on each state with the derivatives at both ends) ---
        while isamp < ns_t and sample_t[isamp] <= t + h:
            th = (sample_t[isamp] - t) / h if h > 0 else 1.0
            for c, j in enumerate(SAMPLED):
                samples[isamp, c] = in_step(j, y[j], dy[j], yn[j], dyn[j], h, th)
            samples[isamp, 2] = _reported(p, sample_t[isamp], samples[isamp, 2])
            isamp += 1
        # --- target events ---
        done = False
        jt = S_V if kind == EV_SPEED else S_S
        if kind != EV_DURATION and yn[jt] >= target and y[jt] < target:
            t_event = t + _cross_fraction(y[jt], dy[jt], yn[jt], dyn[jt], h, target) * h
            code = R_REACHED
            done = True
        t = t + h
        y[:] = yn; dy[:] = dyn; aux[:] = aux_n
        if not done:
            if first_sw == 3:
                code = R_TIPPED  # a tyre's normal force reached zero: the wheels lift off
                done = True
            elif first_sw == 4:  # the path's speed switch: the driver switches the throttle at the next step
                rate = electrical_rate(p, y, u_t.shape[0] == 0)
                if rate > 0.0:
                    h_ctl = min(h_ctl, PATH_RESTART / rate)
            elif 0 <= first_sw < 3:
                ytry[:] = y
                c = apply_switch(p, t, y, md, first_sw, u_t, u_v, dy, aux)
                eval_rhs(p, t, y, md, u_t, u_v, dy, aux)
                n_switch += c
                if switch_g(p, aux, md, 3) < 0.0:  # the new mode lifts a wheel: end in the old one
                    _restore(p, t, y, ytry, md, mdprev, u_t, u_v, dy, aux)
                    n_switch -= c
                    code = R_TIPPED
                    done = True
        step += 1
        if rec_cap > 0:
            if record_dt > 0.0:
                # uniform rows: the record times inside (t - h, t], from the step's Hermite cubic
                t_stop = t_event if code == R_REACHED else t
                while n_rec < rec_cap and t_next_rec <= t_stop + 1e-12:
                    _record_interpolated(p, rec, n_rec, t_next_rec, t - h, h, yprev, dprev, yn, dyn, mdprev, yrec)
                    n_rec += 1
                    t_next_rec = n_rec * record_dt
                last_t = rec[n_rec - 1, 0]
                end_now = done or t >= t_end - 1e-12
                if end_now and n_rec < rec_cap and t_stop > last_t + 1e-12:
                    _record_interpolated(p, rec, n_rec, t_stop, t - h, h, yprev, dprev, yn, dyn, mdprev, yrec)
                    n_rec += 1
            elif n_rec < rec_cap:  # every step
                _record(p, rec, n_rec, t, y, md)
                n_rec += 1
        if done:
            if code == R_REACHED:
                # the run ends AT its event: the final state (energies, speed at the distance ...)
                # from the step's Hermite cubics, not the step end up to dt later
                th = (t_event - (t - h)) / h if h > 0 else 1.0
                _interpolate_state(yprev, dprev, yn, dyn, h, th, y)
                enforce_invariants(p, y, md)
                t = t_event
                eval_rhs(p, t, y, md, u_t, u_v, dy, aux)
            break
        # --- hopeless runs end early (a duration runs on) ---
        if kind != EV_DURATION and step % 10 == 0:
            code = hopeless_code(p, kind, target, t_max, t, y, dy, aux, u_t.shape[0] == 0)
            if code != R_RUNNING:
                break
    ws[W_T] = t; ws[W_TREC] = t_next_rec; ws[W_NSW] = n_switch; ws[W_NREC] = n_rec
    ws[W_ISAMP] = isamp; ws[W_STEP] = step; ws[W_TEVENT] = t_event; ws[W_CODE] = code; ws[W_HCTL] = h_ctl
    ws[W_HOLD] = hold
    ws[W_Y:W_Y + NS] = y; ws[W_DY:W_DY + NS] = dy; ws[W_AUX:W_AUX + NAUX] = aux; ws[W_MD:W_MD + NMODE] = md
    if code == R_RUNNING:
        return False
    close_run(p, ws)
    # a run that ended early still ends its signals with its final state
    if rec_cap > 0 and record_dt > 0.0 and n_rec < rec_cap and code != R_REACHED and code != R_TMAX \
            and t > rec[n_rec - 1, 0] + 1e-12:
        _record(p, rec, n_rec, t, y, md)
        ws[W_NREC] = n_rec + 1
    # samples beyond the end of the run keep the final state
    while isamp < ns_t:
        put_sample(samples, isamp, y)
        isamp += 1
    ws[W_ISAMP] = isamp
    return True


@njit(cache=True, error_model="numpy")
def integrate(p, kind, target, t_max, dt, u_t, u_v, sample_t, samples, record_dt, rec, rec_cap,
              max_steps, max_switches, method):
    """Integrate one run in one call (arguments: :func:`advance`).

    Returns (code, event_time, n_rec, final_state(NS), n_switches).
    """
    ws = np.zeros(NWORK)
    begin(p, u_t, u_v, sample_t, samples, rec, rec_cap, ws)
    ws[W_METHOD] = method
    while not advance(p, kind, target, t_max, dt, u_t, u_v, sample_t, samples, record_dt, rec, rec_cap, ws,
                      max_steps, max_switches, 1 << 62):
        pass
    return int(ws[W_CODE]), ws[W_TEVENT], int(ws[W_NREC]), ws[W_Y:W_Y + NS].copy(), int(ws[W_NSW])


@njit(cache=True, nogil=True, error_model="numpy")  # entry point: releases the GIL (worker threads run in parallel)
def outputs_from_records(p, rec, n_rec, u_t, u_v):
    """All outputs (OUTPUT_NAMES) for each recorded row."""
    out = np.zeros((n_rec, NOUT)); dy = np.zeros(NS); aux = np.zeros(NAUX); y = np.zeros(NS)
    for k in range(n_rec):
        for j in range(NS):
            y[j] = rec[k, 1 + j]
        eval_rhs(p, rec[k, 0], y, rec[k, 1 + NS:], u_t, u_v, dy, aux)
        out[k, :] = aux[:NOUT]
    return out


@njit(cache=True, error_model="numpy")
def _batch_row(i, P, kind, target, t_max, dt, u_t, u_v, sample_t, max_steps, max_switches, method,
               codes, times, finals, samples, switches):
    """Row i of a batch: one run of P[i], its results into the batch's arrays."""
    rec = np.zeros((1, NREC))
    c, te, nr, yf, nsw = integrate(P[i], kind, target, t_max, dt, u_t, u_v, sample_t, samples[i], 0.0, rec, 0,
                                   max_steps, max_switches, method)
    codes[i] = c; times[i] = te; finals[i, :] = yf; switches[i] = nsw


@njit(cache=True, error_model="numpy")
def batch_arrays(n, n_samples):
    """The result arrays of a batch of n runs: codes, event times (nan), final states, samples, switches."""
    return (np.zeros(n, dtype=np.int64), np.full(n, np.nan), np.zeros((n, NS)), np.zeros((n, n_samples, 4)),
            np.zeros(n, dtype=np.int64))


# The parallel and the serial batch are two functions, not one body compiled twice: numba's disk
# cache keys an entry by the function's name and line, not by its parallel flag, so one body
# compiled both ways loads whichever was cached first for both (measured: the "parallel" batch
# ran on one thread whenever a serial batch had been compiled first).
@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def integrate_batch(P, kind, target, t_max, dt, u_t, u_v, sample_t, max_steps, max_switches, method):
    """Many parameter vectors (rows of P) in parallel (numba threads over the rows); event times,
    codes, final states, samples."""
    n = P.shape[0]
    codes, times, finals, samples, switches = batch_arrays(n, sample_t.shape[0])
    for i in prange(n):
        _batch_row(i, P, kind, target, t_max, dt, u_t, u_v, sample_t, max_steps, max_switches, method,
                   codes, times, finals, samples, switches)
    return codes, times, finals, samples, switches


@njit(cache=True, nogil=True, error_model="numpy")
def integrate_batch_serial(P, kind, target, t_max, dt, u_t, u_v, sample_t, max_steps, max_switches, method):
    """:func:`integrate_batch` on one thread (small batches: threads cost more than they give)."""
    n = P.shape[0]
    codes, times, finals, samples, switches = batch_arrays(n, sample_t.shape[0])
    for i in range(n):
        _batch_row(i, P, kind, target, t_max, dt, u_t, u_v, sample_t, max_steps, max_switches, method,
                   codes, times, finals, samples, switches)
    return codes, times, finals, samples, switches
