"""The car body's mechanics, written once (docs: docs/model.md, equations 1-8 and 11).

:func:`body_slope` and :func:`body_pass` (the acceleration, tyre, normal and bearing forces at
given drive and modes; :func:`solve_body` iterates them for the scalar path),
:func:`write_motion_rates`, :func:`write_loss_rates` (the state derivatives and loss rates) and
:func:`write_body_outputs`, :func:`write_motor_outputs` (the output slots, rhs.OUTPUT_NAMES) are
inlined (numba ``inline="always"``) into both the scalar right-hand side :func:`rhs.eval_rhs` and the
lane loop :func:`lanes.eval_lanes`: every rate and output slot is written here, once. The lanes
pass constant modes (both axles GRIP) and a fixed bearing iteration count, so the compiler folds
the branches away and the lane loop stays branch-free; a new force is written here, once.

The writers take plain numbers that the caller has computed (no min, max or conditional
expression among the arguments) and use no min or max themselves (a positive part is
:func:`forward`, branch-free): with a call to min or max inside an inlined writer or in its
arguments, LLVM no longer vectorised the lane loop (measured: 0 packed AVX2 operations instead
of ~430; test/model/test_lanes.py checks that the loop vectorises).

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
#: brakes up to the step's start (J), the distance there (m) and the relative energy residual a
#: step may have (balance.energy_ok)
X_SIN, X_COS, X_BRAKE, X_DUTY, X_WORK, X_S0, X_ETOL = range(len(PARAM_NAMES), len(PARAM_NAMES) + 7)
#: the path's speed switch (switching.switch_g's switch 4, located inside the step like the
#: grip/slide switches): it fires where X_VDIR*(X_VSW - v) turns negative (X_VDIR 0: never); the
#: longest step (s) the path allows now (kernel.longest_step; 0: dt)
X_VSW, X_VDIR, X_HMAX = X_ETOL + 1, X_ETOL + 2, X_ETOL + 3
NPATH = X_HMAX + 1 - len(PARAM_NAMES)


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


@njit(inline="always")
def step_energy_tol(p, default):
    """The relative energy residual a step of parameter vector p may have: a path's own
    (X_ETOL), or default for the car's parameters alone."""
    if p.shape[0] > X_ETOL:
        return p[X_ETOL]
    return default


#: axle modes: GRIP (omega*R = v), SLIDE (tyre force = mu*F_n*sign; also the slip curve's form)
GRIP, SLIDE = 0, 1


@njit(inline="always", fastmath=True, error_model="numpy")
def body_slope(mode_f, mode_b, muc, sg_f, sg_b, Jbe, mtot, Jf, invR, murf, murb, wm0l):
    """c1, the slope of the residual r(a) = mtot*a - Ftf(a) - Ftb(a) + Fair (+ F_path), which is
    affine in a for fixed bearing torques (weight transfer moves rolling and sliding forces; the
    wheels' inertias). c1 <= 0: no stable solution (the car tips over)."""
    c1 = mtot
    if mode_f == GRIP:
        c1 -= -Jf * invR * invR + murf * wm0l
    else:
        c1 -= -muc * sg_f * wm0l
    if mode_b == GRIP:
        c1 -= -murb * wm0l - Jbe * invR * invR
    else:
        c1 -= muc * sg_b * wm0l
    return c1


@njit(inline="always", fastmath=True, error_model="numpy")
def body_pass(mode_f, mode_b, muc, sg_f, sg_b, drive, Jbe, Jf, R, invR, murf, murb, mf, mb, wm0l,
              Nf0, Nb0, Fair, F_path, gn, half_d_mu, invc1, Mbf, Mbb):
    """One pass of the body's solution at the bearing torques (Mbf, Mbb): the acceleration a solved
    exactly, every force at it, and the bearing torques of eq. 8 at those forces.
    Along a path: F_path (N) resists the motion besides the drag (grade m*g*sin + brakes), gn is
    the gravity normal to the road (m/s^2: g*cos of the grade; G on the level).
    Returns (a, num, Ftf, Ftb, Nf, Nb, Fnf, Fnb, Mrf, Mrb, af, ab, Tf, Tb, Mbf_new, Mbb_new)."""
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
    a = num * invc1
    # all forces at a
    Nf = Nf0 - wm0l * a
    Nb = Nb0 + wm0l * a
    Fnf = Nf + mf * gn
    Fnb = Nb + mb * gn
    Mrf = murf * Fnf * R
    Mrb = murb * Fnb * R
    if mode_f == GRIP:
        af = a * invR
        Ftf = -(Jf * af + Mrf + Mbf) * invR
    else:
        Ftf = muc * Fnf * sg_f
        af = (-Ftf * R - Mrf - Mbf) * (1.0 / Jf)
    if mode_b == GRIP:
        ab = a * invR
        Ftb = (drive - Mrb - Mbb - Jbe * ab) * invR
    else:
        Ftb = muc * Fnb * sg_b
        ab = (drive - Ftb * R - Mrb - Mbb) * (1.0 / Jbe)
    Tf = Ftf - mf * a  # horizontal shaft loads on the body (eq. 5, 6)
    Tb = Ftb - mb * a
    Mbf_n = half_d_mu * math.sqrt(Tf * Tf + Nf * Nf)  # eq. 8
    Mbb_n = half_d_mu * math.sqrt(Tb * Tb + Nb * Nb)
    return a, num, Ftf, Ftb, Nf, Nb, Fnf, Fnb, Mrf, Mrb, af, ab, Tf, Tb, Mbf_n, Mbb_n


@njit(inline="always", fastmath=True, error_model="numpy")
def solve_body(mode_f, mode_b, muc, sg_f, sg_b, drive, Jbe, mtot, Jf, R, invR, murf, murb, mf, mb, wm0l,
               Nf0, Nb0, Fair, F_path, gn, half_d_mu):
    """The body's solution of the scalar right-hand side: :func:`body_pass` until the bearing
    torques change by less than 1e-11 N*m (at most 8 passes; the lane loop takes a fixed number of
    passes instead: a loop that may end early does not vectorise). c1 <= 0: a = 0.
    Returns (c1, a, num, Ftf, Ftb, Nf, Nb, Fnf, Fnb, Mrf, Mrb, af, ab, Tf, Tb, Mbf, Mbb)."""
    c1 = body_slope(mode_f, mode_b, muc, sg_f, sg_b, Jbe, mtot, Jf, invR, murf, murb, wm0l)
    invc1 = 1.0 / c1 if c1 > 0.0 else 0.0
    Mbf = 0.0; Mbb = 0.0; a = 0.0; num = 0.0
    Ftf = 0.0; Ftb = 0.0; Nf = 0.0; Nb = 0.0; Fnf = 0.0; Fnb = 0.0; Mrf = 0.0; Mrb = 0.0
    af = 0.0; ab = 0.0; Tf = 0.0; Tb = 0.0
    for it in range(8):
        (a, num, Ftf, Ftb, Nf, Nb, Fnf, Fnb, Mrf, Mrb, af, ab, Tf, Tb, Mbf_n,
         Mbb_n) = body_pass(mode_f, mode_b, muc, sg_f, sg_b, drive, Jbe, Jf, R, invR, murf, murb, mf, mb, wm0l,
                            Nf0, Nb0, Fair, F_path, gn, half_d_mu, invc1, Mbf, Mbb)
        conv = abs(Mbf_n - Mbf) + abs(Mbb_n - Mbb) < 1e-11
        Mbf = Mbf_n
        Mbb = Mbb_n
        if conv:
            break
    return c1, a, num, Ftf, Ftb, Nf, Nb, Fnf, Fnb, Mrf, Mrb, af, ab, Tf, Tb, Mbf, Mbb


@njit(inline="always", fastmath=True, error_model="numpy")
def forward(x):
    """max(x, 0) without a branch or a call (0.5*(x + |x|): the same number for every finite x
    below 8e307), which keeps the lane loop vectorised where max did not."""
    return 0.5 * (x + abs(x))


@njit(inline="always", fastmath=True, error_model="numpy")
def write_motion_rates(A, base, stride, l, v, a, af, ab, dI, Ut, I):
    """The derivatives of s, v, omega_f, omega_b, I and the supplied energy (eq. 11), rhs.STATE_NAMES.
    (The writers take plain numbers, at most 30: CPython passes a longer call as *args, which numba
    does not inline, and tuples of numbers kept the lane loop from vectorising.)"""
    A[(base + 0) * stride + l] = v
    A[(base + 1) * stride + l] = a
    A[(base + 2) * stride + l] = af
    A[(base + 3) * stride + l] = ab
    A[(base + 4) * stride + l] = dI
    A[(base + 5) * stride + l] = Ut * I


@njit(inline="always", fastmath=True, error_model="numpy")
def write_loss_rates(A, base, stride, l, mode_f, mode_b, I, Rm, Ubr, Mres, Mm, e, etaJ, Jr, i12, ab, v, wf, wb, wm,
                     Mrf, Mrb, Mbf, Mbb, Fair, Ftf, Ftb, R, batt_loss):
    """The loss rates (W), rhs.STATE_NAMES 6..14. The Coulomb torques work against forward rotation
    (speeds below zero are RK4 stage overshoots that the step end clamps: they dissipate nothing);
    the chain loses (1 - e)*M_eff*omega_m; a sliding tyre's force works against its slip speed."""
    am = i12 * ab
    wfp = forward(wf); wbp = forward(wb); wmp = forward(wm)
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
def write_body_outputs(A, base, stride, l, t, s, v, a, wf, wb, af, ab, Ftf, Ftb, Fnf, Fnb, Tf, Tb, Nf, Nb, Mrf, Mrb,
                       Mbf, Mbb, R, sl_f, sl_b):
    """Outputs 0..23 of rhs.OUTPUT_NAMES (t .. sliding_b) into their slots."""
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
    A[(base + 22) * stride + l] = sl_f
    A[(base + 23) * stride + l] = sl_b


@njit(inline="always", fastmath=True, error_model="numpy")
def write_motor_outputs(A, base, stride, l, Fair, I, Mm, wm, E, Ut, dI, stuck, limited, dI_free, Ub, Ib, tip):
    """Outputs 24..35 of rhs.OUTPUT_NAMES (F_air .. I_batt), then the tip-over margin (slot 36)."""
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
