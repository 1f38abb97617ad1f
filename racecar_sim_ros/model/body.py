"""The car body's mechanics, written once (docs: docs/model.md, equations 1-8 and 11).

:func:`solve_body` (the acceleration, tyre, normal and bearing forces at given drive and modes),
:func:`write_rates` (the state derivatives and loss rates) and :func:`write_outputs` (the named
output slots, rhs.OUTPUT_NAMES) are inlined (numba ``inline="always"``) into both the scalar
right-hand side :func:`rhs._eval` and the lane loop :func:`lanes._eval_lanes`. The lanes pass
constant modes (both axles GRIP) and a fixed bearing iteration count, so the compiler folds the
branches away and the lane loop stays branch-free; a new force is written here, once.

Output and rate arrays are addressed as ``A[(base + k) * stride + l]``: the scalar aux/dy vectors
(base 0, stride 1, l 0) and the lanes' row-major blocks (stride LANES, lane l).
"""
from __future__ import annotations

import math

from numba import njit

from racecar_sim_ros.model import jitcache  # noqa: F401 - before any @njit: the cache folder
from racecar_sim_ros.model.params import G
from racecar_sim_ros.model.params import PARAM_NAMES

#: a lap's path inputs, after the car's parameters in a longer parameter vector (model/lap.py sets
#: them before every step; a vector of the car's parameters alone is the level straight): sin and
#: cos of the grade, the brake force (N), the throttle duty (0..1), the work done against grade and
#: brakes up to the step's start (J) and the distance there (m)
X_SIN, X_COS, X_BRAKE, X_DUTY, X_WORK, X_S0 = range(len(PARAM_NAMES), len(PARAM_NAMES) + 6)
NPATH = 6


@njit(inline="always")
def path_forces(p, mtot):
    """(F_path, gravity normal to the road, sin of the grade) of parameter vector p: the grade's and
    the brakes' force (N) along a path, or (0, G, 0) for the car's parameters alone."""
    if p.shape[0] > X_S0:
        return mtot * G * p[X_SIN] + p[X_BRAKE], G * p[X_COS], p[X_SIN]
    return 0.0, G, 0.0


@njit(inline="always")
def path_work(p, mtot, s):
    """Work (J) done against the grade and the brakes from the start to distance s (0 off a path):
    the balance counts it beside the stored energies (the force is constant over a step)."""
    if p.shape[0] > X_S0:
        return p[X_WORK] + (mtot * G * p[X_SIN] + p[X_BRAKE]) * (s - p[X_S0])
    return 0.0

#: axle modes: GRIP (omega*R = v), SLIDE (tyre force = mu*F_n*sign; also the slip curve's form)
GRIP, SLIDE = 0, 1


@njit(inline="always", fastmath=True, error_model="numpy")
def solve_body(mode_f, mode_b, muc, sg_f, sg_b, drive, Jbe, mtot, Jf, R, invR, murf, murb, mf, mb, wm0l,
               Nf0, Nb0, Fair, F_path, gn, half_d_mu, n_iter, converge):
    """Body acceleration and forces for the rear axle's drive torque (N*m) and the axle modes.

    r(a) = mtot*a - Ftf(a) - Ftb(a) + Fair is affine in a for fixed bearing torques, slope c1
    (weight transfer moves rolling and sliding forces; the wheels' inertias), so a is solved
    exactly and the bearing torques (eq. 8) are iterated: n_iter times, or until they change by
    less than 1e-11 N*m (converge). c1 <= 0: no stable solution (the car tips over), a = 0.
    Along a path: F_path (N) resists the motion besides the drag (grade m*g*sin + brakes), gn is
    the gravity normal to the road (m/s^2: g*cos of the grade; G on the level).
    Returns (c1, a, num, Ftf, Ftb, Nf, Nb, Fnf, Fnb, Mrf, Mrb, af, ab, Tf, Tb, Mbf, Mbb).
    """
    c1 = mtot
    if mode_f == GRIP:
        c1 -= -Jf * invR * invR + murf * wm0l
    else:
        c1 -= -muc * sg_f * wm0l
    if mode_b == GRIP:
        c1 -= -murb * wm0l - Jbe * invR * invR
    else:
        c1 -= muc * sg_b * wm0l
    invc1 = 1.0 / c1 if c1 > 0.0 else 0.0
    invJf = 1.0 / Jf
    invJbe = 1.0 / Jbe
    Mbf = 0.0; Mbb = 0.0; a = 0.0; num = 0.0
    Ftf = 0.0; Ftb = 0.0; Nf = 0.0; Nb = 0.0; Fnf = 0.0; Fnb = 0.0; Mrf = 0.0; Mrb = 0.0
    af = 0.0; ab = 0.0; Tf = 0.0; Tb = 0.0
    for it in range(n_iter):
        # residual at a = 0 with the present bearing torques
        if mode_f == GRIP:
            Ftf0 = -(murf * (Nf0 + mf * gn) * R + Mbf) * invR
        else:
            Ftf0 = muc * (Nf0 + mf * gn) * sg_f
        if mode_b == GRIP:
            Ftb0 = (drive - murb * (Nb0 + mb * gn) * R - Mbb) * invR
        else:
            Ftb0 = muc * (Nb0 + mb * gn) * sg_b
        num = Ftf0 + Ftb0 - Fair - F_path
        a_new = num * invc1
        # all forces at a_new
        Nf = Nf0 - wm0l * a_new
        Nb = Nb0 + wm0l * a_new
        Fnf = Nf + mf * gn
        Fnb = Nb + mb * gn
        Mrf = murf * Fnf * R
        Mrb = murb * Fnb * R
        if mode_f == GRIP:
            af = a_new * invR
            Ftf = -(Jf * af + Mrf + Mbf) * invR
        else:
            Ftf = muc * Fnf * sg_f
            af = (-Ftf * R - Mrf - Mbf) * invJf
        if mode_b == GRIP:
            ab = a_new * invR
            Ftb = (drive - Mrb - Mbb - Jbe * ab) * invR
        else:
            Ftb = muc * Fnb * sg_b
            ab = (drive - Ftb * R - Mrb - Mbb) * invJbe
        Tf = Ftf - mf * a_new  # horizontal shaft loads on the body (eq. 5, 6)
        Tb = Ftb - mb * a_new
        Mbf_n = half_d_mu * math.sqrt(Tf * Tf + Nf * Nf)  # eq. 8
        Mbb_n = half_d_mu * math.sqrt(Tb * Tb + Nb * Nb)
        conv = abs(Mbf_n - Mbf) + abs(Mbb_n - Mbb) < 1e-11
        Mbf = Mbf_n
        Mbb = Mbb_n
        a = a_new
        if converge and conv:
            break
    return c1, a, num, Ftf, Ftb, Nf, Nb, Fnf, Fnb, Mrf, Mrb, af, ab, Tf, Tb, Mbf, Mbb


@njit(inline="always", fastmath=True, error_model="numpy")
def write_rates(A, base, stride, l, mode_f, mode_b, kin, elec, mech):
    """The derivatives of the state (rhs.STATE_NAMES): kinematics, current, supplied energy (eq. 11)
    and the loss rates (W). The Coulomb torques work against forward rotation (speeds below zero are
    RK4 stage overshoots that the step end clamps: they dissipate nothing); the chain loses
    (1 - e)*M_eff*omega_m; a sliding tyre's force works against its slip speed.
    kin = (v, a, af, ab, wf, wb, wm), elec = (dI, Ut, I, Rm, Ubr, battery loss rate),
    mech = (Mres, Mm, e, etaJ, Jr, i12, Mrf, Mrb, Mbf, Mbb, Fair, Ftf, Ftb, R): tuples, as a call
    of more than 30 arguments is not one numba inlines (CPython passes them as *args)."""
    v, a, af, ab, wf, wb, wm = kin
    dI, Ut, I, Rm, Ubr, batt_loss = elec
    Mres, Mm, e, etaJ, Jr, i12, Mrf, Mrb, Mbf, Mbb, Fair, Ftf, Ftb, R = mech
    A[(base + 0) * stride + l] = v
    A[(base + 1) * stride + l] = a
    A[(base + 2) * stride + l] = af
    A[(base + 3) * stride + l] = ab
    A[(base + 4) * stride + l] = dI
    A[(base + 5) * stride + l] = Ut * I
    am = i12 * ab
    wfp = max(wf, 0.0); wbp = max(wb, 0.0); wmp = max(wm, 0.0)
    A[(base + 6) * stride + l] = Rm * I * I
    A[(base + 7) * stride + l] = Ubr * I
    A[(base + 8) * stride + l] = Mres * wmp
    A[(base + 9) * stride + l] = ((1.0 - e) * (Mm - Mres) - (1.0 - etaJ) * Jr * am) * wmp
    A[(base + 10) * stride + l] = Mrf * wfp + Mrb * wbp
    A[(base + 11) * stride + l] = Mbf * wfp + Mbb * wbp
    A[(base + 12) * stride + l] = Fair * v
    A[(base + 13) * stride + l] = ((Ftf * (R * wf - v) if mode_f == SLIDE else 0.0)
                                   + (Ftb * (R * wb - v) if mode_b == SLIDE else 0.0))
    A[(base + 14) * stride + l] = batt_loss


@njit(inline="always", fastmath=True, error_model="numpy")
def write_outputs(A, base, stride, l, out):
    """The outputs at one state into their named slots (rhs.OUTPUT_NAMES, then the tip-over margin):
    out is the tuple of the 37 values in that order (see :func:`output_values`)."""
    A[(base + 0) * stride + l] = out[0]
    A[(base + 1) * stride + l] = out[1]
    A[(base + 2) * stride + l] = out[2]
    A[(base + 3) * stride + l] = out[3]
    A[(base + 4) * stride + l] = out[4]
    A[(base + 5) * stride + l] = out[5]
    A[(base + 6) * stride + l] = out[6]
    A[(base + 7) * stride + l] = out[7]
    A[(base + 8) * stride + l] = out[8]
    A[(base + 9) * stride + l] = out[9]
    A[(base + 10) * stride + l] = out[10]
    A[(base + 11) * stride + l] = out[11]
    A[(base + 12) * stride + l] = out[12]
    A[(base + 13) * stride + l] = out[13]
    A[(base + 14) * stride + l] = out[14]
    A[(base + 15) * stride + l] = out[15]
    A[(base + 16) * stride + l] = out[16]
    A[(base + 17) * stride + l] = out[17]
    A[(base + 18) * stride + l] = out[18]
    A[(base + 19) * stride + l] = out[19]
    A[(base + 20) * stride + l] = out[20]
    A[(base + 21) * stride + l] = out[21]
    A[(base + 22) * stride + l] = out[22]
    A[(base + 23) * stride + l] = out[23]
    A[(base + 24) * stride + l] = out[24]
    A[(base + 25) * stride + l] = out[25]
    A[(base + 26) * stride + l] = out[26]
    A[(base + 27) * stride + l] = out[27]
    A[(base + 28) * stride + l] = out[28]
    A[(base + 29) * stride + l] = out[29]
    A[(base + 30) * stride + l] = out[30]
    A[(base + 31) * stride + l] = out[31]
    A[(base + 32) * stride + l] = out[32]
    A[(base + 33) * stride + l] = out[33]
    A[(base + 34) * stride + l] = out[34]
    A[(base + 35) * stride + l] = out[35]
    A[(base + 36) * stride + l] = out[36]


@njit(inline="always", fastmath=True, error_model="numpy")
def output_values(t, s, v, a, wf, wb, af, ab, forces, mode_f, mode_b, Fair, I, Mm, wm, E, Ut, dI, stuck, limited,
                  dI_free, Ub, Ib, tip, R):
    """The tuple :func:`write_outputs` writes; forces = (Ftf, Ftb, Fnf, Fnb, Tf, Tb, Nf, Nb, Mrf, Mrb, Mbf, Mbb)."""
    Ftf, Ftb, Fnf, Fnb, Tf, Tb, Nf, Nb, Mrf, Mrb, Mbf, Mbb = forces
    return (t, s, v, a, wf, wb, af, ab, Ftf, Ftb, Fnf, Fnb, Tf, Tb, Nf, Nb, Mrf, Mrb, Mbf, Mbb, R * wf - v, R * wb - v,
            float(mode_f), float(mode_b), Fair, I, Mm, wm, E, Ut, dI, stuck, limited, dI_free, Ub, Ib, tip)
