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

#: axle modes: GRIP (omega*R = v), SLIDE (tyre force = mu*F_n*sign; also the slip curve's form)
GRIP, SLIDE = 0, 1


@njit(inline="always", fastmath=True, error_model="numpy")
def solve_body(mode_f, mode_b, muc, sg_f, sg_b, drive, Jbe, mtot, Jf, R, invR, murf, murb, mf, mb, wm0l,
               Nf0, Nb0, Fair, half_d_mu, n_iter, converge):
    """Body acceleration and forces for the rear axle's drive torque (N*m) and the axle modes.

    r(a) = mtot*a - Ftf(a) - Ftb(a) + Fair is affine in a for fixed bearing torques, slope c1
    (weight transfer moves rolling and sliding forces; the wheels' inertias), so a is solved
    exactly and the bearing torques (eq. 8) are iterated: n_iter times, or until they change by
    less than 1e-11 N*m (converge). c1 <= 0: no stable solution (the car tips over), a = 0.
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
            Ftf0 = -(murf * (Nf0 + mf * G) * R + Mbf) * invR
        else:
            Ftf0 = muc * (Nf0 + mf * G) * sg_f
        if mode_b == GRIP:
            Ftb0 = (drive - murb * (Nb0 + mb * G) * R - Mbb) * invR
        else:
            Ftb0 = muc * (Nb0 + mb * G) * sg_b
        num = Ftf0 + Ftb0 - Fair
        a_new = num * invc1
        # all forces at a_new
        Nf = Nf0 - wm0l * a_new
        Nb = Nb0 + wm0l * a_new
        Fnf = Nf + mf * G
        Fnb = Nb + mb * G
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
def write_rates(A, base, stride, l, mode_f, mode_b, v, a, af, ab, dI, Ut, I, Rm, Ubr, Mres, Mm, e, etaJ, Jr, i12,
                wf, wb, wm, Mrf, Mrb, Mbf, Mbb, Fair, Ftf, Ftb, R, batt_loss):
    """The derivatives of the state (rhs.STATE_NAMES): kinematics, current, supplied energy (eq. 11)
    and the loss rates (W). The Coulomb torques work against forward rotation (speeds below zero are
    RK4 stage overshoots that the step end clamps: they dissipate nothing); the chain loses
    (1 - e)*M_eff*omega_m; a sliding tyre's force works against its slip speed."""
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
def write_outputs(A, base, stride, l, t, s, v, a, wf, wb, af, ab, Ftf, Ftb, Fnf, Fnb, Tf, Tb, Nf, Nb, Mrf, Mrb,
                  Mbf, Mbb, R, mode_f, mode_b, Fair, I, Mm, wm, E, Ut, dI, stuck, limited, dI_free, Ub, Ib, tip):
    """The outputs at one state, one named slot each (rhs.OUTPUT_NAMES), then the tip-over margin."""
    A[(base + 0) * stride + l] = t
    A[(base + 1) * stride + l] = s
    A[(base + 2) * stride + l] = v
    A[(base + 3) * stride + l] = a
    A[(base + 4) * stride + l] = wf
    A[(base + 5) * stride + l] = wb
    A[(base + 6) * stride + l] = af
    A[(base + 7) * stride + l] = ab
    A[(base + 8) * stride + l] = Ftf
    A[(base + 9) * stride + l] = Ftb
    A[(base + 10) * stride + l] = Fnf
    A[(base + 11) * stride + l] = Fnb
    A[(base + 12) * stride + l] = Tf
    A[(base + 13) * stride + l] = Tb
    A[(base + 14) * stride + l] = Nf
    A[(base + 15) * stride + l] = Nb
    A[(base + 16) * stride + l] = Mrf
    A[(base + 17) * stride + l] = Mrb
    A[(base + 18) * stride + l] = Mbf
    A[(base + 19) * stride + l] = Mbb
    A[(base + 20) * stride + l] = R * wf - v
    A[(base + 21) * stride + l] = R * wb - v
    A[(base + 22) * stride + l] = float(mode_f)
    A[(base + 23) * stride + l] = float(mode_b)
    A[(base + 24) * stride + l] = Fair
    A[(base + 25) * stride + l] = I
    A[(base + 26) * stride + l] = Mm
    A[(base + 27) * stride + l] = wm
    A[(base + 28) * stride + l] = E
    A[(base + 29) * stride + l] = Ut
    A[(base + 30) * stride + l] = dI
    A[(base + 31) * stride + l] = stuck
    A[(base + 32) * stride + l] = limited
    A[(base + 33) * stride + l] = dI_free
    A[(base + 34) * stride + l] = Ub
    A[(base + 35) * stride + l] = Ib
    A[(base + 36) * stride + l] = tip
