"""The lockstep batch: LANES parameter sets stepped together, the common step vectorised across them.

:func:`integrate_batch_lanes` gives what :func:`kernel.integrate_batch` gives (codes, event times,
final states, samples, switches), to rounding (test/model/test_lanes.py). Each thread takes a block of
rows and keeps LANES of them in flight; a lane whose run ends takes the block's next row. Every
step of every lane is either

- the common step, computed for all lanes at once (:func:`step_lanes`, :func:`eval_lanes`):
  both axles GRIP, the current FREE (exponential RK4) or LIMITED (classical RK4, as the scalar
  kernel takes it), the model.md options, the Thevenin battery, the exponential integrator; or
- one step of the scalar kernel (:func:`kernel.advance_with` with a one-evaluation slice, in
  scratch vectors made once per block) from the lane's own work vector: for everything else, and
  whenever the common step of a lane does not pass a check the scalar step makes (energy
  balance, a switch function turned negative, the event inside the step; a car held at
  standstill is the common case).
  That lane's step is then redone by the scalar kernel from the same state.

So switches, events, step control and the options stay in one place, :mod:`.kernel`; this module
carries only the common case's electrical specialisation. The body's mechanics, every force
(body_slope, body_pass), and every rate and output slot (body.write_*) are :mod:`.body`'s,
inlined into both this lane loop (constant modes: the branches fold away) and
:func:`rhs.eval_rhs`, so the two write the same slots by construction.

Layout: every lane array is one flat float64 vector of rows of LANES values (row r of lane l at
``r * LANES + l``): the compiler then sees accesses a whole row apart, and vectorises the lane
loops (AVX2: measured ~4x per evaluation against the same loop over 2-D arrays, which LLVM
refused for "too many memory checks"). One input block per evaluation (parameters, state, time,
limiter flag: :data:`I_Y` ...) and one output block (derivatives, outputs, the common-case flag).
The input block's parameter rows are a lap's parameter vector, its path slots included, so the
lockstep laps (:mod:`.laplanes`) step in the same loop.

Why: a batch that is one scalar run per thread is bounded by the cores (issue 12: 2.3x one run
on 2 cores). ``bench/bench_core.py`` prints the lockstep batch against both.
"""
from __future__ import annotations

import math

import numpy as np
from numba import literally, njit, prange

from racecar_sim_ros.model.body import (NPATH, X_BRAKE, X_COS, X_DUTY, X_SIN, body_pass, body_slope,
                                       write_body_outputs, write_loss_rates, write_motion_rates, write_motor_outputs)
from racecar_sim_ros.model.kernel import (ENERGY_TOL, M_EXP4, NREC, NWORK, W_AUX, W_CODE, W_DY, W_HCTL, W_ISAMP, W_MD,
                                          W_METHOD, W_NSW, W_STEP, W_T, W_TEVENT, W_Y, batch_arrays, in_step,
                                          hopeless_code, phi123, put_sample, switch_g, advance_with, begin, close_run,
                                          step_buffers)
from racecar_sim_ros.model.params import PARAM_NAMES
from racecar_sim_ros.model.rhs import (A_TIP, EV_DURATION, EV_SPEED, FREE, GRIP, LIMITED, NAUX, NS, P_A, P_BATM,
                                       P_BRM, P_C, P_D, P_DRAGCOG, P_ETA, P_ETAJ, P_HAIR, P_I12, P_IMAX, P_JB, P_JF,
                                       P_JR, P_LAUM, P_LB, P_LF, P_LR, P_LS, P_LSR, P_M0, P_MB, P_MF, P_MRES, P_MUBR,
                                       P_MURB, P_MURF, P_MUS, P_R, P_RBATT, P_RHO, P_RR, P_RS, P_RW, P_SATM, P_TYRE, P_U,
                                       P_UBR, P_W, R_RUNNING, SAMPLED, S_E, S_I, S_S, S_V, S_WB, S_WF, G, choice)

#: parameter sets in flight per thread (the length of every lane row)
LANES = 16
#: fixed bearing-torque iterations of the common step (rhs.eval_rhs iterates to 1e-11 N*m; each
#: iteration shrinks the change by ~1e-5 on cars like the published one, so it stops after 3)
BEARING_ITERATIONS = 4
NPAR = len(PARAM_NAMES)
#: rows of an evaluation's input block: a lap's parameter vector 0..NQ-1 (the car's parameters, then
#: the path slots body.X_*: a straight batch's are the level road at full throttle, :func:`put_level`),
#: then the state, the time, the limiter flag
NQ = NPAR + NPATH
I_Y = NQ
I_T = I_Y + NS
I_LIM = I_T + 1
NIN = I_LIM + 1
#: rows of an evaluation's output block: derivatives 0..NS-1, the outputs (rhs.OUTPUT_NAMES, A_TIP),
#: the flag "not the common case here" (1: the lane's step goes to the scalar kernel), the flag
#: "power flows back through the chain" (rhs.eval_rhs's branch 1: the chain's efficiency 1/eta)
E_AUX = NS
E_BAD = E_AUX + NAUX
E_BACK = E_BAD + 1
NEV = E_BACK + 1
#: rows of the step's coefficients (_phis, step_lanes)
NPH = 12


@njit(inline="always")
def at(A, row, l):
    """Row row of lane l in lane array A."""
    return A[row * LANES + l]


@njit(inline="always")
def put(A, row, l, value):
    """Row row of lane l in lane array A set to value."""
    A[row * LANES + l] = value


@njit(cache=True, error_model="numpy")
def put_level(IN, l):
    """Lane l's path inputs in input block IN: the level road at full throttle (a straight run's)."""
    for k in range(NPAR, NQ):
        put(IN, k, l, 0.0)
    put(IN, X_COS, l, 1.0)
    put(IN, X_DUTY, l, 1.0)


@njit(cache=True, error_model="numpy")
def lane_options_ok(p):
    """Whether the model options of parameter vector p are the model.md ones (the common step's)."""
    return (choice(p[P_BRM]) == 0.0 and choice(p[P_SATM]) == 0.0 and choice(p[P_BATM]) == 0.0
            and choice(p[P_LAUM]) == 0.0 and choice(p[P_TYRE]) == 0.0)


@njit(cache=True, fastmath=True, error_model="numpy")
def eval_lanes(IN, E, level):
    """rhs.eval_rhs of every lane in the common case (both axles GRIP, model.md options, Thevenin
    battery; input row I_LIM = 1 where the current is LIMITED; the path inputs body.X_SIN, X_COS,
    X_BRAKE, X_DUTY from their rows; ``level``: the level road at full throttle, whatever the rows
    say), from input block IN into output block E. Row E_BAD is 1 where
    the common case does not hold at this state (an ill-posed acceleration; a car held at standstill,
    the launch before the motor lifts it, is the common case: rhs.eval_rhs's held numbers).
    Where power flows back through the chain (a coast: row E_BACK), the chain's efficiency is 1/eta
    there, rhs.eval_rhs's second branch: a lap's pass solves both branches and keeps the one that
    holds (coasts are common, ~40 % of a lap's lanes); a straight batch, where they are rare,
    evaluates the lanes a second time with 1/eta where E_BACK is set."""
    literally(level)
    _eval_pass(IN, E, True, level)
    back = 0.0
    for l in range(LANES):
        back += at(E, E_BACK, l)
    if level and back > 0.0:  # (the second pass into a block of its own, kept where E_BACK is set: a lane's numbers
        # do not depend on its neighbours)
        E1 = np.empty(NEV * LANES)
        E1[E_BACK * LANES:(E_BACK + 1) * LANES] = E[E_BACK * LANES:(E_BACK + 1) * LANES]
        _eval_pass(IN, E1, False, level)
        for r in range(NEV):
            for l in range(LANES):
                E[r * LANES + l] = E1[r * LANES + l] if E[E_BACK * LANES + l] > 0.5 else E[r * LANES + l]


@njit(cache=True, fastmath=True, error_model="numpy")
def _eval_pass(IN, E, first, level):
    """One pass of :func:`eval_lanes` over the lanes: the first with the chain's eta (setting
    E_BACK), or the second with 1/eta where E_BACK is set. The forces and the slots are body.py's,
    as rhs.eval_rhs's; the path force and the gravity normal to the road are the path rows' (the
    level road: 0 and G). (One loop over the lanes with no call left in it: LLVM vectorises it;
    ``first`` and ``level`` are compile-time constants: the first pass is the forward branch's
    arithmetic alone, and on the level road at full throttle (a straight batch: ``level``) the path
    inputs are constants, so its numbers are those of the lane loop before the path, to the bit: a
    choice between the duty's two forms let LLVM rewrite the shared expression, an ulp away.)"""
    literally(first)
    literally(level)
    for l in range(LANES):
        lf = at(IN, P_LF, l); lb = at(IN, P_LB, l); w = at(IN, P_W, l); m0 = at(IN, P_M0, l)
        mf = at(IN, P_MF, l); mb = at(IN, P_MB, l); Jf = at(IN, P_JF, l); Jr = at(IN, P_JR, l)
        i12 = at(IN, P_I12, l); eta = at(IN, P_ETA, l); R = at(IN, P_R, l); etaj = at(IN, P_ETAJ, l)
        murf = at(IN, P_MURF, l); murb = at(IN, P_MURB, l)
        h_air = w if at(IN, P_DRAGCOG, l) >= 0.5 else at(IN, P_HAIR, l)
        invl = 1.0 / (lf + lb)
        invR = 1.0 / R
        v = at(IN, I_Y + S_V, l); wf = at(IN, I_Y + S_WF, l); wb = at(IN, I_Y + S_WB, l)
        lim = at(IN, I_LIM, l) > 0.5
        # --- electrical: phi = I, constant brush drop, supply U - R_batt*I (rhs.supply_voltage); a
        # throttle duty D < 1 is an ideal chopper: the motor sees D*U_b, the battery gives D*I ---
        Iy = max(at(IN, I_Y + S_I, l), 0.0)
        Rm = at(IN, P_RS, l) + at(IN, P_RR, l) + at(IN, P_RW, l)
        invL = 1.0 / (at(IN, P_LS, l) + at(IN, P_LR, l))
        Lsr = at(IN, P_LSR, l); Ubr = at(IN, P_UBR, l); U = at(IN, P_U, l); Rb = at(IN, P_RBATT, l)
        duty = 1.0 if level else at(IN, X_DUTY, l)
        wm = i12 * wb
        Il = at(IN, P_IMAX, l)
        full = duty >= 1.0
        Us_full = U - Rb * Iy
        Us_part = duty * (U - Rb * (duty * Iy))
        Us = Us_full if full else Us_part
        dIf = (Us - Ubr - Rm * Iy - Lsr * wm * Iy) * invL
        dIl = (Us - Ubr - Rm * Il - Lsr * wm * Il) * invL
        zero = Iy <= 0.0 and dIf < 0.0  # the series motor's current never reverses
        dIf = 0.0 if zero else dIf
        # LIMITED: the chopper holds I_max; the motor sees the voltage that keeps it there
        I = Il if lim else Iy
        dI = 0.0 if lim else dIf
        dI_free = dIl if lim else dIf
        Ut = (Ubr + Rm * Il + Lsr * wm * Il) if lim else Us
        Mm = Lsr * I * I
        # --- mechanics: both axles rolling; the chain's efficiency e: eta (power flows forward), or
        # 1/eta in the second pass where it flows back (rhs.eval_rhs's branches 0 and 1) ---
        Fair = 0.5 * at(IN, P_RHO, l) * at(IN, P_C, l) * at(IN, P_A, l) * v * abs(v)
        Mres = at(IN, P_MRES, l)
        X = Mm - Mres
        mtot = m0 + mf + mb
        half_d_mu = 0.5 * at(IN, P_D, l) * at(IN, P_MUBR, l)
        wm0l = w * m0 * invl
        # along a path (body.path_forces): the grade's and the brakes' force, the load on the slope and
        # the grade's weight transfer
        sin_g = 0.0 if level else at(IN, X_SIN, l)
        gn = G * (1.0 if level else at(IN, X_COS, l))
        F_path = mtot * G * sin_g + (0.0 if level else at(IN, X_BRAKE, l))
        shift = w * m0 * G * sin_g
        Nf0 = (m0 * gn * lb - h_air * Fair - shift) * invl
        Nb0 = (m0 * gn * lf + h_air * Fair + shift) * invl
        rev = (not first) and at(E, E_BACK, l) > 0.5
        e = 1.0 / eta if rev else eta
        etaJ = etaj * e + (1.0 - etaj)
        Jbe = at(IN, P_JB, l) + etaJ * i12 * i12 * Jr
        drive = e * i12 * X
        c1 = body_slope(GRIP, GRIP, 0.0, 0.0, 0.0, Jbe, mtot, Jf, invR, murf, murb, wm0l)
        bad = c1 <= 0.0
        invc1 = 1.0 / c1
        Mbf = 0.0; Mbb = 0.0; num = 0.0; a = 0.0; af = 0.0; ab = 0.0
        Ftf = 0.0; Ftb = 0.0; Nf = 0.0; Nb = 0.0; Fnf = 0.0; Fnb = 0.0; Mrf = 0.0; Mrb = 0.0; Tf = 0.0; Tb = 0.0
        for it in range(BEARING_ITERATIONS):
            (a, num, Ftf, Ftb, Nf, Nb, Fnf, Fnb, Mrf, Mrb, af, ab, Tf, Tb, Mbf,
             Mbb) = body_pass(GRIP, GRIP, 0.0, 0.0, 0.0, drive, Jbe, Jf, R, invR, murf, murb, mf, mb, wm0l,
                              Nf0, Nb0, Fair, F_path, gn, half_d_mu, invc1, Mbf, Mbb)
        fwd = eta >= 1.0 or X - etaj * Jr * i12 * ab >= 0.0
        if not level:  # a lap's coasts: the second branch in the same pass, kept where power flows back
            e1 = 1.0 / eta
            etaJ1 = etaj * e1 + (1.0 - etaj)
            Jbe1 = at(IN, P_JB, l) + etaJ1 * i12 * i12 * Jr
            c1b = body_slope(GRIP, GRIP, 0.0, 0.0, 0.0, Jbe1, mtot, Jf, invR, murf, murb, wm0l)
            invc1b = 1.0 / c1b
            Mbf1 = 0.0; Mbb1 = 0.0; num1 = 0.0; a1 = 0.0; af1 = 0.0; ab1 = 0.0; Ftf1 = 0.0; Ftb1 = 0.0
            Nf1 = 0.0; Nb1 = 0.0; Fnf1 = 0.0; Fnb1 = 0.0; Mrf1 = 0.0; Mrb1 = 0.0; Tf1 = 0.0; Tb1 = 0.0
            for it in range(BEARING_ITERATIONS):
                (a1, num1, Ftf1, Ftb1, Nf1, Nb1, Fnf1, Fnb1, Mrf1, Mrb1, af1, ab1, Tf1, Tb1, Mbf1,
                 Mbb1) = body_pass(GRIP, GRIP, 0.0, 0.0, 0.0, e1 * i12 * X, Jbe1, Jf, R, invR, murf, murb, mf, mb,
                                   wm0l, Nf0, Nb0, Fair, F_path, gn, half_d_mu, invc1b, Mbf1, Mbb1)
            a = a if fwd else a1; num = num if fwd else num1; Ftf = Ftf if fwd else Ftf1
            Ftb = Ftb if fwd else Ftb1; Nf = Nf if fwd else Nf1; Nb = Nb if fwd else Nb1
            Fnf = Fnf if fwd else Fnf1; Fnb = Fnb if fwd else Fnb1; Mrf = Mrf if fwd else Mrf1
            Mrb = Mrb if fwd else Mrb1; af = af if fwd else af1; ab = ab if fwd else ab1; Tf = Tf if fwd else Tf1
            Tb = Tb if fwd else Tb1; Mbf = Mbf if fwd else Mbf1; Mbb = Mbb if fwd else Mbb1
            e = e if fwd else e1; etaJ = etaJ if fwd else etaJ1
            bad = bad if fwd else c1b <= 0.0
        # held at standstill (rhs.eval_rhs's static friction, both axles GRIP: stuck, the resistances
        # hold the car): nothing moves, the tyres carry no force, the normal forces are the static ones
        held = v <= 0.0 and num < 0.0
        a = 0.0 if held else a
        Nf = Nf0 if held else Nf; Nb = Nb0 if held else Nb
        Fnf = (Nf0 + mf * gn) if held else Fnf; Fnb = (Nb0 + mb * gn) if held else Fnb
        af = 0.0 if held else af; ab = 0.0 if held else ab
        Ftf = 0.0 if held else Ftf; Ftb = 0.0 if held else Ftb
        Mrf = 0.0 if held else Mrf; Mrb = 0.0 if held else Mrb
        Mbf = 0.0 if held else Mbf; Mbb = 0.0 if held else Mbb
        Tf = 0.0 if held else Tf; Tb = 0.0 if held else Tb
        Mres_w = 0.0 if held else Mres
        stuck = 1.0 if held else 0.0
        # battery side: the limiter's ideal chopper draws the motor power P = (U - R_batt*I_b)*I_b
        P = Ut * I
        disc = U * U - 4.0 * Rb * P
        Ibl = (U - math.sqrt(max(disc, 0.0))) / (2.0 * Rb) if (Rb > 0.0 and disc >= 0.0) else P / U
        Ibf = I if full else duty * I
        Ib = Ibl if lim else Ibf
        # --- derivatives and outputs: body.py's writers, as rhs.eval_rhs writes them (plain numbers) ---
        batt_loss = Rb * Ib * Ib
        limited = 1.0 if lim else 0.0
        Ubf = Ut if full else U - Rb * Ibf
        Ub = (U - Rb * Ibl) if lim else Ubf
        tip = min(Fnf, Fnb)
        write_motion_rates(E, 0, LANES, l, v, a, ab, ab, dI, Ut, I)
        write_loss_rates(E, 0, LANES, l, GRIP, GRIP, I, Rm, Ubr, Mres_w, Mm, e, etaJ, Jr, i12, ab, v, wf, wb, wm,
                         Mrf, Mrb, Mbf, Mbb, Fair, Ftf, Ftb, R, batt_loss)
        write_body_outputs(E, E_AUX, LANES, l, at(IN, I_T, l), at(IN, I_Y + S_S, l), v, a, wf, wb, ab, ab, Ftf, Ftb,
                           Fnf, Fnb, Tf, Tb, Nf, Nb, Mrf, Mrb, Mbf, Mbb, R, 0.0, 0.0)
        write_motor_outputs(E, E_AUX, LANES, l, Fair, I, Mm, wm, at(IN, I_Y + S_E, l), Ut, dI, stuck, limited, dI_free,
                            Ub, Ib, tip)
        put(E, E_BAD, l, 1.0 if bad else 0.0)
        put(E, E_BACK, l, (0.0 if fwd else 1.0) if first else at(E, E_BACK, l))


@njit(cache=True, fastmath=True, error_model="numpy")
def _stage(IN, Y0, K, H, f, T, fT):
    """Input rows of a stage: state Y0 + f*H*K, time T + fT*H (the current's row is set after)."""
    for j in range(NS):
        for l in range(LANES):
            IN[(I_Y + j) * LANES + l] = Y0[j * LANES + l] + f * H[l] * K[j * LANES + l]
    for l in range(LANES):
        IN[I_T * LANES + l] = T[l] + fT * H[l]


@njit(cache=True, error_model="numpy")
def step_lanes(IN, Y0, K1, T, H, E2, E3, E4, OUT, PH, EN, level):
    """kernel._rk4 of every lane from (T, Y0) with K1 = f(T, Y0) (rows of NS) and steps H: the
    exponential RK4 on the current (lam = rhs.electrical_rate at the midpoint), classical RK4 for
    a LIMITED current (lam = 0: its current stays I_max exactly); the new state in OUT, with
    kernel.enforce_invariants of two rolling axles. Stage outputs in E2, E3, E4 (their E_BAD
    rows say whether the common case held at each stage; a lane with lam <= 0 gets E2's E_BAD), the
    evaluation at the step's end in EN (the input block then holds the step's end).
    level: :func:`eval_lanes`'s (a straight batch's level road)."""
    literally(level)
    _stage(IN, Y0, K1, H, 0.5, T, 0.5)
    _phis(IN, H, PH)
    _current_stage(IN, Y0, K1, H, PH, E2, E3, 2)
    eval_lanes(IN, E2, level)
    for l in range(LANES):
        if at(PH, 11, l) > 0.0:
            put(E2, E_BAD, l, 1.0)
    _stage(IN, Y0, E2, H, 0.5, T, 0.5)
    _current_stage(IN, Y0, K1, H, PH, E2, E3, 3)
    eval_lanes(IN, E3, level)
    _stage(IN, Y0, E3, H, 1.0, T, 1.0)
    _current_stage(IN, Y0, K1, H, PH, E2, E3, 4)
    eval_lanes(IN, E4, level)
    _finish_step(IN, Y0, K1, H, PH, E2, E3, E4, OUT)
    # the derivatives and outputs at the step's end (the next step's K1 where it is kept)
    for j in range(NS):
        for l in range(LANES):
            IN[(I_Y + j) * LANES + l] = OUT[j * LANES + l]
    for l in range(LANES):
        IN[I_T * LANES + l] = T[l] + H[l]
    eval_lanes(IN, EN, level)


@njit(cache=True, error_model="numpy")
def _phis(IN, H, PH):
    """The step's rate and phi functions of every lane into PH (rows: lam e1 e2 h1 h2 p1 p2 p3, the
    three stage currents, then 1 where lam <= 0: the scalar step takes classical RK4 there):
    kernel.phi123's numbers, its closed forms computed across the lanes (exp itself has no vector
    form here), its series only in the lanes with |z| < 1."""
    for l in range(LANES):
        lam = 0.0
        put(PH, 11, l, 0.0)
        if at(IN, I_LIM, l) < 0.5:
            D = at(IN, X_DUTY, l)  # (rhs.electrical_rate_at: the chopper puts D^2*R_batt in the loop)
            lam = (at(IN, P_RS, l) + at(IN, P_RR, l) + at(IN, P_RW, l) + D * D * at(IN, P_RBATT, l)
                   + at(IN, P_LSR, l) * at(IN, P_I12, l) * at(IN, I_Y + S_WB, l)) / (at(IN, P_LS, l) + at(IN, P_LR, l))
            if lam <= 0.0:
                put(PH, 11, l, 1.0)
                lam = 0.0
        z = -lam * H[l]
        put(PH, 0, l, lam); put(PH, 1, l, math.exp(z)); put(PH, 2, l, math.exp(0.5 * z))
    for l in range(LANES):  # kernel.phi123 beyond |z| = 1
        z = -at(PH, 0, l) * H[l]
        h1 = (at(PH, 2, l) - 1.0) / (0.5 * z)
        p1 = (at(PH, 1, l) - 1.0) / z
        p2 = (p1 - 1.0) / z
        put(PH, 3, l, h1); put(PH, 4, l, (h1 - 1.0) / (0.5 * z))
        put(PH, 5, l, p1); put(PH, 6, l, p2); put(PH, 7, l, (p2 - 0.5) / z)
    for l in range(LANES):
        z = -at(PH, 0, l) * H[l]
        if abs(0.5 * z) < 1.0:
            h1, h2, _ = phi123(0.5 * z, at(PH, 2, l))
            put(PH, 3, l, h1); put(PH, 4, l, h2)
        if abs(z) < 1.0:
            p1, p2, p3 = phi123(z, at(PH, 1, l))
            put(PH, 5, l, p1); put(PH, 6, l, p2); put(PH, 7, l, p3)


@njit(cache=True, fastmath=True, error_model="numpy")
def _current_stage(IN, Y0, K1, H, PH, E2, E3, stage):
    """The current's row of stage 2, 3 or 4 of Krogstad's scheme (kernel._rk4), N = f + lam*I."""
    for l in range(LANES):
        lam = at(PH, 0, l); h = H[l]; I0 = at(Y0, S_I, l)
        n1 = at(K1, S_I, l) + lam * I0
        if stage == 2:
            x = at(PH, 2, l) * I0 + h * 0.5 * at(PH, 3, l) * n1
        elif stage == 3:
            n2 = at(E2, S_I, l) + lam * at(PH, 8, l)
            x = at(PH, 2, l) * I0 + h * ((0.5 * at(PH, 3, l) - at(PH, 4, l)) * n1 + at(PH, 4, l) * n2)
        else:
            n3 = at(E3, S_I, l) + lam * at(PH, 9, l)
            x = at(PH, 1, l) * I0 + h * ((at(PH, 5, l) - 2.0 * at(PH, 6, l)) * n1 + 2.0 * at(PH, 6, l) * n3)
        if at(IN, I_LIM, l) < 0.5:  # (a LIMITED current: the stage's own I_max, as classical RK4 leaves it)
            put(IN, I_Y + S_I, l, x)
        put(PH, 6 + stage, l, at(IN, I_Y + S_I, l))  # the stage's current, for its N = f + lam*I


@njit(cache=True, fastmath=True, error_model="numpy")
def _finish_step(IN, Y0, K1, H, PH, E2, E3, E4, OUT):
    """The step's end: classical RK4 weights, the current's exponential weights, the invariants."""
    for j in range(NS):
        for l in range(LANES):
            OUT[j * LANES + l] = Y0[j * LANES + l] + H[l] / 6.0 * (
                K1[j * LANES + l] + 2.0 * E2[j * LANES + l] + 2.0 * E3[j * LANES + l] + E4[j * LANES + l])
    for l in range(LANES):
        lam = at(PH, 0, l); I0 = at(Y0, S_I, l)
        p1 = at(PH, 5, l); p2 = at(PH, 6, l); p3 = at(PH, 7, l)
        n1 = at(K1, S_I, l) + lam * I0
        n2 = at(E2, S_I, l) + lam * at(PH, 8, l)
        n3 = at(E3, S_I, l) + lam * at(PH, 9, l)
        n4 = at(E4, S_I, l) + lam * at(PH, 10, l)
        lim = at(IN, I_LIM, l) > 0.5
        if not lim:
            put(OUT, S_I, l, at(PH, 1, l) * I0 + H[l] * ((p1 - 3.0 * p2 + 4.0 * p3) * n1
                                                           + (2.0 * p2 - 4.0 * p3) * (n2 + n3) + (4.0 * p3 - p2) * n4))
        # kernel.enforce_invariants: nothing runs backwards, both axles roll, a limited current is I_max
        for j in (S_V, S_WF, S_WB, S_I):
            if at(OUT, j, l) < 0.0:
                put(OUT, j, l, 0.0)
        put(OUT, S_WF, l, at(OUT, S_V, l) / at(IN, P_R, l))
        put(OUT, S_WB, l, at(OUT, S_V, l) / at(IN, P_R, l))
        if lim:
            put(OUT, S_I, l, at(IN, P_IMAX, l))


@njit(cache=True, error_model="numpy")
def _finish_row(p, ws, i, samples, sample_t, codes, times, finals, switches):
    """A lane's run has ended (its code in ws): its whole balance checked (kernel.close_run), its
    samples beyond the end keep the final state (as kernel.advance does), its results into the
    batch's arrays."""
    close_run(p, ws)
    y = ws[W_Y:W_Y + NS].copy()
    isamp = int(ws[W_ISAMP])
    while isamp < sample_t.shape[0]:
        put_sample(samples[i], isamp, y)
        isamp += 1
    ws[W_ISAMP] = isamp
    codes[i] = int(ws[W_CODE]); times[i] = ws[W_TEVENT]; finals[i, :] = y; switches[i] = int(ws[W_NSW])


@njit(cache=True, error_model="numpy")
def common_start(p, ws, t_end, max_steps, max_switches):
    """Whether a lane whose state is in its work vector (after a scalar step) can take the common
    step now: modes (GRIP, GRIP, FREE or LIMITED), no switch function already negative, the run
    and its budget not at their end."""
    md = ws[W_MD:W_MD + 5]
    if md[0] != GRIP or md[1] != GRIP or (md[4] != FREE and md[4] != LIMITED):
        return False
    if ws[W_CODE] != R_RUNNING or ws[W_T] >= t_end - 1e-12 or ws[W_STEP] >= max_steps or ws[W_NSW] >= max_switches:
        return False
    aux = ws[W_AUX:W_AUX + NAUX]
    for sw in range(3):
        if switch_g(p, aux, md, sw) < 0.0:
            return False
    return True


@njit(inline="always")
def step_balance_ok(IN, Y, OUT, l, st0, st1, tol):
    """balance.energy_ok of lane l's step Y -> OUT, its arithmetic, from the stored energies st0 and
    st1 at its ends, with the relative tolerance tol (the lockstep laps: their path's own)."""
    dE = at(OUT, S_E, l) - at(Y, S_E, l)
    ds = st1 - st0
    res = dE - ds
    act = abs(dE) + abs(ds)
    fall = 0.0
    for j in range(6, 14):
        d = at(OUT, j, l) - at(Y, j, l)
        res -= d
        act += abs(d)
        if j != 9 or at(IN, P_ETA, l) <= 1.0:  # (balance.energy_ok: the chain's loss with eta > 1)
            fall = min(fall, d)
    return math.isfinite(act) and abs(res) <= tol * act + 1e-12 * (abs(at(OUT, S_E, l)) + st1) \
        and fall >= -ENERGY_TOL * act


@njit(inline="always")
def switches_hold(IN, A, l):
    """Whether no switch function of lane l's common case is negative at the outputs in rows A
    (switching.switch_g of GRIP, GRIP and FREE/LIMITED: both tyres within their grip, the limiter's)."""
    mus = at(IN, P_MUS, l)
    g2 = at(A, E_AUX + 33, l) if at(IN, I_LIM, l) > 0.5 else at(IN, P_IMAX, l) - at(A, E_AUX + 25, l)
    return (mus * at(A, E_AUX + 10, l) - abs(at(A, E_AUX + 8, l)) >= 0.0
            and mus * at(A, E_AUX + 11, l) - abs(at(A, E_AUX + 9, l)) >= 0.0 and g2 >= 0.0)


@njit(cache=True, error_model="numpy")
def _checks_lanes(IN, Y, OUT, EN, E2, E3, E4, ok, kind, target):
    """Where each lane's common step passes the scalar step's checks (ok[l] = 1): the energy balance
    (balance.energy_ok with rhs.stored_energy of the model.md options), no switch function negative at
    the step's end (switching.switch_g of GRIP, GRIP, FREE/LIMITED and the tip-over margin), no
    target crossed inside the step, the common case at every stage."""
    jt = S_V if kind == EV_SPEED else S_S
    for l in range(LANES):
        i12 = at(IN, P_I12, l)
        mtot = at(IN, P_M0, l) + at(IN, P_MF, l) + at(IN, P_MB, l)
        Jf = at(IN, P_JF, l); Jbr = at(IN, P_JB, l) + at(IN, P_JR, l) * i12 * i12
        Ld = at(IN, P_LS, l) + at(IN, P_LR, l)
        st0 = 0.5 * (mtot * at(Y, S_V, l) ** 2 + Jf * at(Y, S_WF, l) ** 2 + Jbr * at(Y, S_WB, l) ** 2
                     + Ld * at(Y, S_I, l) ** 2)
        st1 = 0.5 * (mtot * at(OUT, S_V, l) ** 2 + Jf * at(OUT, S_WF, l) ** 2 + Jbr * at(OUT, S_WB, l) ** 2
                     + Ld * at(OUT, S_I, l) ** 2)
        good = step_balance_ok(IN, Y, OUT, l, st0, st1, ENERGY_TOL)
        good = good and switches_hold(IN, EN, l) and at(EN, E_AUX + A_TIP, l) >= 0.0
        if kind != EV_DURATION:
            good = good and not (at(OUT, jt, l) >= target and at(Y, jt, l) < target)
        good = good and at(E2, E_BAD, l) + at(E3, E_BAD, l) + at(E4, E_BAD, l) + at(EN, E_BAD, l) == 0.0
        ok[l] = 1.0 if good else 0.0


@njit(cache=True, error_model="numpy")
def _samples_in_step(ws, samples, sample_t, l, t, h, Y, DA, OUT, EN):
    """kernel.advance's samples inside the kept step [t, t + h] of lane l (kernel.in_step on each
    sampled state with the derivatives at both ends)."""
    isamp = int(ws[W_ISAMP])
    while isamp < sample_t.shape[0] and sample_t[isamp] <= t + h:
        th = (sample_t[isamp] - t) / h if h > 0 else 1.0
        for c, j in enumerate(SAMPLED):
            samples[isamp, c] = in_step(j, at(Y, j, l), at(DA, j, l), at(OUT, j, l), at(EN, j, l), h, th)
        isamp += 1
    ws[W_ISAMP] = isamp


@njit(cache=True, error_model="numpy")
def commit_lanes(ok, Y, OUT, DA, EN, T, H, HCTL, STEP, grow=True):
    """Kept lanes (ok[l] = 1) move to the step's end: state, derivatives and outputs, t, the step
    control (kernel.advance: a first-try step lets the next grow by 1.25; grow False: the caller
    sets it, the lockstep laps by balance.step_control), the step count. (Lane by lane, the kept
    lanes only: the lockstep laps, where ~1 lane in 8 fails a try, ran 4-8 % faster than with a
    select of every row across the lanes.)"""
    for l in range(LANES):
        if ok[l] > 0.5:
            for j in range(NS):
                Y[j * LANES + l] = OUT[j * LANES + l]
            for j in range(NEV):
                DA[j * LANES + l] = EN[j * LANES + l]
            T[l] = T[l] + H[l]
            if grow:
                HCTL[l] = HCTL[l] * 1.25
            STEP[l] = STEP[l] + 1.0


@njit(cache=True, error_model="numpy")
def to_lanes(ws, l, Y, DA, T, HCTL, STEP, IN):
    """A lane's state from its work vector into the lane rows."""
    for j in range(NS):
        Y[j * LANES + l] = ws[W_Y + j]; DA[j * LANES + l] = ws[W_DY + j]
    for j in range(NAUX):
        DA[(E_AUX + j) * LANES + l] = ws[W_AUX + j]
    T[l] = ws[W_T]; HCTL[l] = ws[W_HCTL]; STEP[l] = ws[W_STEP]
    IN[I_LIM * LANES + l] = 1.0 if ws[W_MD + 4] == LIMITED else 0.0


@njit(cache=True, error_model="numpy")
def to_ws(ws, l, Y, DA, T, HCTL, STEP):
    """A lane's state from the lane rows back into its work vector (the rest of it did not change:
    common steps switch no mode and pass no sample)."""
    for j in range(NS):
        ws[W_Y + j] = Y[j * LANES + l]; ws[W_DY + j] = DA[j * LANES + l]
    for j in range(NAUX):
        ws[W_AUX + j] = DA[(E_AUX + j) * LANES + l]
    ws[W_T] = T[l]; ws[W_HCTL] = HCTL[l]; ws[W_STEP] = STEP[l]


@njit(cache=True, error_model="numpy")
def _begin_lane(P, i, l, WS, IN, u_t, u_v, sample_t, samples, rec, method):
    """Begin row i's run in lane l (its work vector, its parameter rows); whether its steps can be
    common ones (the exponential integrator, the Thevenin battery, the model.md options)."""
    begin(P[i], u_t, u_v, sample_t, samples[i], rec, 0, WS[l])
    WS[l, W_METHOD] = method
    for k in range(NPAR):
        IN[k * LANES + l] = P[i, k]
    return method == M_EXP4 and u_t.shape[0] == 0 and lane_options_ok(P[i])


@njit(cache=True, error_model="numpy")
def _take_row(P, l, nxt, hi, row, common, WS, IN, u_t, u_v, sample_t, samples, rec, method):
    """Lane l takes row nxt of its block and begins its run (row[l] = -1 once the block's rows are
    all taken); returns the next row."""
    if nxt < hi:
        row[l] = nxt
        common[l] = _begin_lane(P, nxt, l, WS, IN, u_t, u_v, sample_t, samples, rec, method)
    else:
        row[l] = -1
    return nxt + 1


@njit(cache=True, error_model="numpy")
def _run_block(P, lo, hi, kind, target, t_max, dt, u_t, u_v, sample_t, max_steps, max_switches, method,
               codes, times, finals, samples, switches):
    """Rows lo..hi-1 of P, LANES at a time (a lane whose run ends takes the next row). A lane's
    state lives in the lane rows while it takes common steps (inlane[l]) and in its work vector
    while the scalar kernel steps it."""
    WS = np.zeros((LANES, NWORK)); row = np.full(LANES, -1); common = np.zeros(LANES, dtype=np.bool_)
    inlane = np.zeros(LANES, dtype=np.bool_); act = np.zeros(LANES, dtype=np.bool_)
    IN = np.zeros(NIN * LANES); Y = np.zeros(NS * LANES); DA = np.zeros(NEV * LANES); OUT = np.zeros(NS * LANES)
    E2 = np.zeros(NEV * LANES); E3 = np.zeros(NEV * LANES); E4 = np.zeros(NEV * LANES); EN = np.zeros(NEV * LANES)
    PH = np.zeros(NPH * LANES); T = np.zeros(LANES); H = np.zeros(LANES); HCTL = np.zeros(LANES)
    STEP = np.zeros(LANES); ok = np.zeros(LANES)
    rec = np.zeros((1, NREC))
    buf, keep = step_buffers()  # the scalar steps' scratch vectors, made once per block
    t_end = t_max if kind != EV_DURATION else min(target, t_max)
    ns_t = sample_t.shape[0]
    for l in range(LANES):  # lanes without a row compute on the first row's numbers (finite, unused)
        for k in range(NPAR):
            IN[k * LANES + l] = P[lo, k]
        put_level(IN, l)
    nxt = lo
    for l in range(LANES):
        nxt = _take_row(P, l, nxt, hi, row, common, WS, IN, u_t, u_v, sample_t, samples, rec, method)
    while True:
        # --- each lane: its common step's length, or scalar steps until it can take one or ends ---
        running = 0
        for l in range(LANES):
            act[l] = False
            while row[l] >= 0:
                i = row[l]
                ws = WS[l]
                if not inlane[l] and common[l] and common_start(P[i], ws, t_end, max_steps, max_switches):
                    to_lanes(ws, l, Y, DA, T, HCTL, STEP, IN)
                    inlane[l] = True
                if inlane[l]:
                    # kernel.advance's step: short through the launch, the step control, the end
                    h = min(dt, 2e-5 + 0.25 * T[l], HCTL[l])
                    if T[l] + h > t_end:
                        h = t_end - T[l]
                    if T[l] < t_end - 1e-12 and STEP[l] < max_steps:
                        H[l] = h
                        act[l] = True
                        running += 1
                        break
                    to_ws(ws, l, Y, DA, T, HCTL, STEP)
                    inlane[l] = False
                # one scalar step (a lane that can never take a common step: its whole run)
                slice_evals = 1 if common[l] else 1 << 62
                if ws[W_CODE] != R_RUNNING or advance_with(P[i], kind, target, t_max, dt, u_t, u_v, sample_t,
                                                           samples[i], 0.0, rec, 0, ws, max_steps, max_switches,
                                                           slice_evals, buf, keep, None):
                    _finish_row(P[i], ws, i, samples, sample_t, codes, times, finals, switches)
                    nxt = _take_row(P, l, nxt, hi, row, common, WS, IN, u_t, u_v, sample_t, samples, rec, method)
        if running == 0:
            break
        # --- the common step of every lane (inactive ones compute on their last numbers) ---
        step_lanes(IN, Y, DA, T, H, E2, E3, E4, OUT, PH, EN, True)
        _checks_lanes(IN, Y, OUT, EN, E2, E3, E4, ok, kind, target)
        for l in range(LANES):
            if not act[l]:
                ok[l] = 0.0
            elif ok[l] > 0.5 and ns_t > 0:
                _samples_in_step(WS[l], samples[row[l]], sample_t, l, T[l], H[l], Y, DA, OUT, EN)
        commit_lanes(ok, Y, OUT, DA, EN, T, H, HCTL, STEP)
        # --- a lane that failed a check: the scalar kernel redoes its step; hopeless runs end ---
        for l in range(LANES):
            if not act[l]:
                continue
            i = row[l]
            ws = WS[l]
            done = False
            if ok[l] < 0.5:
                to_ws(ws, l, Y, DA, T, HCTL, STEP)
                inlane[l] = False
                done = advance_with(P[i], kind, target, t_max, dt, u_t, u_v, sample_t, samples[i], 0.0, rec, 0, ws,
                                    max_steps, max_switches, 1, buf, keep, None)
            elif kind != EV_DURATION and int(STEP[l]) % 10 == 0:
                to_ws(ws, l, Y, DA, T, HCTL, STEP)
                code = hopeless_code(P[i], kind, target, t_max, ws[W_T], ws[W_Y:W_Y + NS], ws[W_DY:W_DY + NS],
                                 ws[W_AUX:W_AUX + NAUX], True)
                if code != R_RUNNING:
                    ws[W_CODE] = code
                    inlane[l] = False
                    done = True
            if done:
                _finish_row(P[i], ws, i, samples, sample_t, codes, times, finals, switches)
                nxt = _take_row(P, l, nxt, hi, row, common, WS, IN, u_t, u_v, sample_t, samples, rec, method)


#: blocks per thread of a parallel lockstep batch (load balance: blocks end at different times)
BLOCKS_PER_THREAD = 4
#: the fewest rows a block is given while there are more rows than threads x LANES
ROWS_PER_BLOCK = 4 * LANES


@njit(cache=True, error_model="numpy")
def blocks(n, n_threads, rows_per_block):
    """(blocks, rows per block) of a lockstep batch of n rows: blocks of at least rows_per_block rows
    (lanes refill from their block: fewer idle lanes at its end), at most BLOCKS_PER_THREAD per
    thread, and one per thread wherever there are rows for it."""
    nb = max(1, min(BLOCKS_PER_THREAD * n_threads, n // rows_per_block), min(n_threads, n // LANES))
    return nb, (n + nb - 1) // nb


@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def integrate_batch_lanes(P, kind, target, t_max, dt, u_t, u_v, sample_t, max_steps, max_switches, method,
                          n_threads):
    """kernel.integrate_batch in lockstep: blocks of rows in parallel (n_threads: numba's thread
    count, passed in), LANES rows in flight per block."""
    n = P.shape[0]
    codes, times, finals, samples, switches = batch_arrays(n, sample_t.shape[0])
    nb, per = blocks(n, n_threads, ROWS_PER_BLOCK)
    for b in prange(nb):
        lo = b * per
        hi = min(n, lo + per)
        if lo < hi:
            _run_block(P, lo, hi, kind, target, t_max, dt, u_t, u_v, sample_t, max_steps, max_switches, method,
                       codes, times, finals, samples, switches)
    return codes, times, finals, samples, switches
