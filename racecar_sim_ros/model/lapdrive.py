"""The lap's driver, run by the kernel's step loop (kernel.advance_with) before every step.

Before each step the driver reads the track where the car is: the grade (at the step's predicted
midpoint), the curvature (the friction circle leaves mu*sqrt(1 - (a_y/(mu*g_n))^2) of the grip to
the tyres' longitudinal forces: mu_s and mu_c are scaled by it) and the braking curve of the
forward-backward speed profile one step ahead (model/laps.py). Above the braking curve the motor
is off and the brakes take the speed down the curve; below it the driver is the full-throttle
one (mode FULL) or burns to v_hi and coasts to v_lo (mode ECO). It sets the path inputs (body.X_*)
and, where one changed, the derivatives and outputs at the step's start, and writes the lap's row.
The eco driver's switches are located, not sampled: the driver sets the speed the step must end at
(body.X_VSW, X_VDIR: v_hi while burning, v_lo while coasting; the kernel's switch 4), so a step
ends where v crosses it and the next one starts on the other throttle (a band v_hi = v_lo, a
constant speed, switches at the steps' starts: located, its switches would chatter at the motor
current's time constant). While coasting the steps may be up to COAST_STEPS * dt (body.X_HMAX).

:func:`path_step` is what the kernel calls: the driver for a lap's context (:func:`lap_context`),
nothing for ``None`` (a straight run: the kernel's loop compiles without it). The driver runs inside
the kernel's loop, not between calls of it: one call per step cost the lap ~0.7 us a step (its
arguments and scratch vectors), half the step itself. :func:`set_inputs` and the helpers it calls
are inlined into their callers (``inline="always"``: the lockstep laps call it in every lane at
every step; the calls with their array arguments were ~6 % of the lanes' time, A/B).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import overload

from racecar_sim_ros.model.body import GRIP, X_BRAKE, X_COS, X_DUTY, X_ETOL, X_HMAX, X_S0, X_SIN, X_VDIR, X_VSW, X_WORK
from racecar_sim_ros.model.params import G
from racecar_sim_ros.model.rhs import P_M0, P_MB, P_MF, P_MUC, P_MUS, S_S, S_V, eval_rhs

FULL, ECO = 0, 1
#: the eco driver's coasts take steps of up to COAST_STEPS * dt: the motor off and its current
#: decayed, the switch to burn located, the dynamics are smooth (the grade is read at the midpoint
#: of such a step). The eco loop at dt 20 ms: 7725 steps instead of 15001, 6.8e-4 s and 3e-6 of
#: the energy from the lap at 2.5 ms (8: 6549 steps, 2.1e-3 s)
COAST_STEPS = 4
#: the driver brakes where the speed is within this of the braking curve (m/s)
BRAKE_MARGIN = 0.01
#: relative energy residual a lap's step may have from the driver's first throttle switch on
#: (balance.energy_ok; before it, as on a straight run, ENERGY_TOL = 1e-3: a straight lap is
#: today's run to the bit). The motor current's transient after a switch (tau ~1.4 ms on the
#: Table 1 car) in a step of dt left ~1e-3 of the step's energy unbalanced, which ENERGY_TOL let
#: through: on the slalom at dt 5 ms the driver switches 444 times at the corner limits, and the
#: lap's balance was 2e-5 off (the tolerance only for 10 time constants after each switch left
#: the oval at 4e-6)
LAP_ENERGY_TOL = 1e-7
#: the driver's state (one float vector, the first of the lap's context): the station searches'
#: starts, burning (1/0), the work against grade and brakes so far (J), rows written, the mode,
#: the eco speeds (m/s), the run's distance (m), dt (s), the total mass (kg), the car's mu_s and
#: mu_c, the track's length (m), closed (1/0), the last curvature read (1/m)
(D_JS, D_JK, D_JB, D_BURN, D_EGRADE, D_EBRAKE, D_NROW, D_MODE, D_VLO, D_VHI, D_DIST, D_DT, D_MTOT, D_MUS, D_MUC,
 D_LEN, D_CLOSED, D_KAP) = range(18)
ND = 18


@njit(inline="always", cache=True, error_model="numpy")
def track_at(S, Q, L, closed, s, j):
    """(station quantity Q at distance s, its station index) for a lap that moves along the track:
    the search starts at the last index j. np.interp's value, to the bit (its formula and edge
    cases, numba's np_interp_impl_inner), without its binary search and its arrays (a closed
    track wraps)."""
    if closed and (s >= L or s < 0.0):  # (within [0, L) the wrap is s itself, to the bit: no division)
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
def lap_context(p, S, SIN, KAP, VB, L_track, closed, distance, mode, v_lo, v_hi, dt, rows):
    """The context :func:`path_step` drives a lap with: (driver state, stations S, sin of the grade
    SIN, curvature KAP, braking curve VB, rows (one per step, lapkernel.LAP_COLUMNS))."""
    D = np.zeros(ND)
    D[D_BURN] = 1.0; D[D_MODE] = mode; D[D_VLO] = v_lo; D[D_VHI] = v_hi; D[D_DIST] = distance; D[D_DT] = dt
    D[D_MTOT] = p[P_M0] + p[P_MF] + p[P_MB]; D[D_MUS] = p[P_MUS]; D[D_MUC] = p[P_MUC]; D[D_LEN] = L_track
    D[D_CLOSED] = 1.0 if closed else 0.0
    return D, S, SIN, KAP, VB, rows


@njit(inline="always", cache=True, error_model="numpy")
def account_work(q, D, s):
    """The path forces of the last step did their work over its distance (to s): into the driver's
    sums and the balance's X_WORK (the work done so far enters the balance only, not the derivatives)."""
    ds = s - q[X_S0]
    mtot = D[D_MTOT]
    D[D_EGRADE] += mtot * G * q[X_SIN] * ds
    D[D_EBRAKE] += q[X_BRAKE] * ds
    q[X_WORK] = q[X_WORK] + (mtot * G * q[X_SIN] + q[X_BRAKE]) * ds
    q[X_S0] = s


@njit(inline="always", cache=True, error_model="numpy")
def _controls(D, v, vb):
    """(duty, brake force (N) before the grip cap, the direction and speed (m/s) of the step's
    speed switch: body.X_VDIR, X_VSW) of the driver at speed v under braking speed vb."""
    if v >= vb - BRAKE_MARGIN and v > 0.0:
        dt = D[D_DT]
        return 0.0, max(D[D_MTOT] * (v * v - vb * vb) / (2.0 * max(v * dt, 1e-6)), 0.0), 0.0, 0.0
    if D[D_MODE] == ECO:
        burning = D[D_BURN] > 0.5
        if burning and v >= D[D_VHI]:
            burning = False
        elif not burning and v <= D[D_VLO]:
            burning = True
        D[D_BURN] = 1.0 if burning else 0.0
        if D[D_VHI] <= D[D_VLO]:
            return (1.0 if burning else 0.0), 0.0, 0.0, 0.0
        if burning:  # ends where v rises to v_hi
            return 1.0, 0.0, 1.0, D[D_VHI]
        return 0.0, 0.0, -1.0, D[D_VLO]  # ... falls to v_lo
    return 1.0, 0.0, 0.0, 0.0


@njit(cache=True, error_model="numpy")
def drive(q, t, y, dy, aux, md, ctx):
    """The driver before the step from (t, y): path inputs into q, dy and aux at them, the row."""
    D, S, SIN, KAP, VB, rows = ctx
    if set_inputs(q, y[S_S], y[S_V], md, D, S, SIN, KAP, VB):
        eval_rhs(q, t, y, md, S[:0], S[:0], dy, aux)  # the derivatives and outputs at the new path inputs
    put_row(rows, D, t, y, aux, q[X_DUTY], q[X_BRAKE], q[X_SIN], D[D_KAP])


@njit(inline="always", cache=True, error_model="numpy")
def set_inputs(q, s, v, md, D, S, SIN, KAP, VB):
    """The driver's path inputs into q at distance s and speed v (modes md), its state D moved on;
    whether an input the right-hand side reads changed (then the step-start derivatives and
    outputs are stale: :func:`drive` re-evaluates them, the lockstep laps too, model/laplanes.py)."""
    account_work(q, D, s)
    dt = D[D_DT]; L_track = D[D_LEN]; closed = D[D_CLOSED] > 0.5; mus = D[D_MUS]
    kap, jk = track_at(S, KAP, L_track, closed, s, int(D[D_JK]))
    s_ahead = s + v * dt
    vb, jb = track_at(S, VB, L_track, closed, s_ahead, int(D[D_JB]))
    if s_ahead >= D[D_DIST]:
        vb = math.inf  # past the line: no braking for a corner beyond it
    duty, need, vdir, vsw = _controls(D, v, vb)
    h_max = dt
    if vdir < 0.0:  # a coast's longer step, where the car cannot reach the braking curve in it
        s_far = s + v * COAST_STEPS * dt
        vb_far, _ = track_at(S, VB, L_track, closed, s_far, jb)
        if s_far >= D[D_DIST] or min(vb, vb_far) - BRAKE_MARGIN > v:
            h_max = COAST_STEPS * dt
    q[X_VDIR] = vdir; q[X_VSW] = vsw; q[X_HMAX] = h_max
    sin_g, js = track_at(S, SIN, L_track, closed, s + 0.5 * v * h_max, int(D[D_JS]))
    cos_g = math.sqrt(1.0 - sin_g * sin_g)
    D[D_JS] = js; D[D_JK] = jk; D[D_JB] = jb; D[D_KAP] = kap
    # friction circle: the grip left for the longitudinal tyre forces
    u = v * v * abs(kap) / (mus * G * cos_g)
    f = math.sqrt(max(1.0 - u * u, 1e-6))
    brake = min(need, D[D_MTOT] * mus * f * G * cos_g)
    if duty != q[X_DUTY]:
        q[X_ETOL] = LAP_ENERGY_TOL
    # the grip (mu_s, mu_c) enters the right-hand side only on a sliding axle or the slip curve
    # (rolling axles: only the switch functions read it, from q): no new evaluation for it there
    changed = (q[X_SIN] != sin_g or q[X_BRAKE] != brake or q[X_DUTY] != duty
               or (q[P_MUS] != mus * f and (md[0] != GRIP or md[1] != GRIP)))
    q[X_SIN] = sin_g; q[X_COS] = cos_g; q[X_BRAKE] = brake; q[X_DUTY] = duty
    q[P_MUS] = mus * f; q[P_MUC] = D[D_MUC] * f
    return changed


@njit(cache=True, error_model="numpy")
def put_row(rows, D, t, y, aux, duty, brake, sin_g, kap):
    """The lap's next row (lapkernel.LAP_COLUMNS) from the state y and outputs aux at t, while the
    rows have room (D_NROW counts those written)."""
    k = int(D[D_NROW])
    if k < rows.shape[0]:
        rows[k, 0] = t; rows[k, 1] = y[S_S]; rows[k, 2] = y[S_V]; rows[k, 3] = aux[25]; rows[k, 4] = y[5]
        rows[k, 5] = aux[34]; rows[k, 6] = aux[35]; rows[k, 7] = duty; rows[k, 8] = brake; rows[k, 9] = sin_g
        rows[k, 10] = kap; rows[k, 11] = D[D_EGRADE]; rows[k, 12] = D[D_EBRAKE]; rows[k, 13] = y[14]
        D[D_NROW] = k + 1


def path_step(q, t, y, dy, aux, md, ctx):
    """Before each step of kernel.advance_with: :func:`drive` for a lap's context, nothing for None."""


@overload(path_step)
def _path_step(q, t, y, dy, aux, md, ctx):
    if isinstance(ctx, types.NoneType):
        def nothing(q, t, y, dy, aux, md, ctx):
            return None
        return nothing

    def lap(q, t, y, dy, aux, md, ctx):
        drive(q, t, y, dy, aux, md, ctx)
    return lap
