"""Numba kernels of the longitudinal model (docs: shared/docs/model.md, equations 1-11).

Everything here works on the packed parameter vector (order :data:`params.PARAM_NAMES`) and a
state vector (order :data:`STATE_NAMES`), so that one run and a batch of thousands share the same
compiled code. The integrator is classical RK4 with a fixed step; grip/slide switches are located
by bisection inside the step (events, no chattering); event times (target speed, distance) are
found by cubic Hermite interpolation inside the step, not rounded to it.

Modes per axle: 0 = GRIP (omega*R = v), 1 = SLIDE (tyre force = mu_c*F_n against the slip).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from racecar_sim_ros.model.params import IDX, PARAM_NAMES, G

#: The packed parameter order the compiled (and disk-cached) kernels were written for. Numba's
#: cache only notices changes of THIS file: if params.PARAM_NAMES changes, change this tuple too
#: (which invalidates the cache) -- the assertion below refuses to run stale machine code.
KERNEL_PARAM_ORDER = (
    "l_f", "l_b", "w", "m0", "m_f", "m_b", "J_f", "J_b", "J_r", "i12", "eta", "R", "C", "A", "mu_roll_f",
    "mu_roll_b", "mu_bearing", "d", "U", "U_brush", "R_r", "R_s", "R_wire", "M_res", "rho_air", "L_sr", "L_s",
    "L_r", "mu_s", "mu_c", "R_batt", "I_max", "eta_rotor", "drag_at_cog", "h_air")
if tuple(PARAM_NAMES) != KERNEL_PARAM_ORDER:  # pragma: no cover - a development error
    raise ImportError("params.PARAM_NAMES differs from kernel.KERNEL_PARAM_ORDER: update kernel.py "
                      "(its disk-cached machine code would read the wrong parameters)")
G_KERNEL = 9.81
assert G == G_KERNEL, "params.G changed: update kernel.G_KERNEL (cached machine code)"

# --- parameter indices (module constants are frozen into the compiled code) -----------------
P_LF, P_LB, P_W, P_M0, P_MF, P_MB = IDX["l_f"], IDX["l_b"], IDX["w"], IDX["m0"], IDX["m_f"], IDX["m_b"]
P_JF, P_JB, P_JR, P_I12, P_ETA, P_R = IDX["J_f"], IDX["J_b"], IDX["J_r"], IDX["i12"], IDX["eta"], IDX["R"]
P_C, P_A, P_MURF, P_MURB, P_MUBR, P_D = IDX["C"], IDX["A"], IDX["mu_roll_f"], IDX["mu_roll_b"], IDX["mu_bearing"], IDX["d"]
P_U, P_UBR, P_RR, P_RS, P_RW, P_MRES = IDX["U"], IDX["U_brush"], IDX["R_r"], IDX["R_s"], IDX["R_wire"], IDX["M_res"]
P_RHO, P_LSR, P_LS, P_LR, P_MUS, P_MUC = IDX["rho_air"], IDX["L_sr"], IDX["L_s"], IDX["L_r"], IDX["mu_s"], IDX["mu_c"]
P_RBATT, P_IMAX = IDX["R_batt"], IDX["I_max"]
P_ETAJ, P_DRAGCOG, P_HAIR = IDX["eta_rotor"], IDX["drag_at_cog"], IDX["h_air"]

#: state vector: kinematics, current, energy and the integrated losses (all J)
STATE_NAMES = ("s", "v", "omega_f", "omega_b", "I", "E_cons",
               "E_ohmic", "E_brush", "E_res", "E_chain", "E_roll", "E_bear", "E_air", "E_slip", "E_batt")
NS = len(STATE_NAMES)
S_S, S_V, S_WF, S_WB, S_I, S_E = 0, 1, 2, 3, 4, 5

#: every output of model.md, one column each. U_term and I are at the motor terminals (after the
#: controller: with the current limiter active an ideal chopper lowers the motor voltage);
#: U_batt and I_batt are the battery terminals (what a logger on the pack measures).
OUTPUT_NAMES = ("t", "s", "v", "a", "omega_f", "omega_b", "alpha_f", "alpha_b", "F_tf", "F_tb",
                "F_nf", "F_nb", "T_f", "T_b", "N_f", "N_b", "M_roll_f", "M_roll_b", "M_bear_f",
                "M_bear_b", "slip_f", "slip_b", "sliding_f", "sliding_b", "F_air", "I", "M_motor",
                "omega_motor", "E_cons", "U_term", "dI_dt", "stuck", "current_limited", "dI_dt_free", "U_batt", "I_batt")
OUTPUT_UNITS = ("s", "m", "m/s", "m/s^2", "rad/s", "rad/s", "rad/s^2", "rad/s^2", "N", "N",
                "N", "N", "N", "N", "N", "N", "N*m", "N*m", "N*m", "N*m", "m/s", "m/s", "1", "1",
                "N", "A", "N*m", "rad/s", "J", "V", "A/s", "1", "1", "A/s", "V", "A")
NOUT = len(OUTPUT_NAMES)

# event kinds
EV_SPEED, EV_DISTANCE, EV_DURATION = 0, 1, 2
# result codes
R_REACHED, R_TMAX, R_CANNOT, R_STUCK = 0, 1, 2, 3

GRIP, SLIDE = 0, 1
FREE, LIMITED = 0, 1  # current limiter of the controller


@njit(cache=True)
def supply_voltage(p, t, I, u_t, u_v):
    """Terminal voltage: Thevenin battery (U - R_batt*I), or measured U(t) interpolated."""
    if u_t.shape[0] == 0:
        return p[P_U] - p[P_RBATT] * I
    if u_t.shape[0] == 1:
        return u_v[0]
    return np.interp(t, u_t, u_v)


@njit(cache=True, fastmath=True)
def _eval(p, t, y, md, u_t, u_v, dy, aux):
    """Right-hand side. Fills dy (len NS) and aux (len NOUT, the outputs at this state).

    The body acceleration a is implicit (weight transfer moves the normal forces, which move the
    rolling, bearing and sliding forces); for fixed bearing torques everything is linear in a,
    so a is solved exactly and the (tiny) bearing torques are iterated to convergence.
    """
    mode_f = int(md[0]); mode_b = int(md[1]); sg_f = md[2]; sg_b = md[3]; mode_c = int(md[4])
    lf = p[P_LF]; lb = p[P_LB]; w = p[P_W]; m0 = p[P_M0]; mf = p[P_MF]; mb = p[P_MB]
    Jf = p[P_JF]; Jr = p[P_JR]; i12 = p[P_I12]; eta = p[P_ETA]; R = p[P_R]
    # rear wheel + reflected rotor inertia (model.md eq. 6; choice: eta scales it, eta_rotor = 1)
    etaJ = p[P_ETAJ] * eta + (1.0 - p[P_ETAJ])
    Jbe = p[P_JB] + etaJ * i12 * i12 * Jr
    # height of the drag force above the shafts (choice: at the centre of mass, drag_at_cog = 1)
    h_air = w if p[P_DRAGCOG] >= 0.5 else p[P_HAIR]
    l = lf + lb
    invl = 1.0 / l
    invR = 1.0 / R
    v = y[S_V]; wf = y[S_WF]; wb = y[S_WB]
    I = y[S_I]
    if I < 0.0:
        I = 0.0
    # --- electrical (eq. 9, 10) ---
    invL = 1.0 / (p[P_LS] + p[P_LR])
    Rm = p[P_RS] + p[P_RR] + p[P_RW]
    wm = i12 * wb
    Ut = supply_voltage(p, t, I, u_t, u_v)
    Ubr = p[P_UBR]
    emf = p[P_LSR] * wm * I
    dI = (Ut - Ubr - Rm * I - emf) * invL
    if I <= 0.0 and dI < 0.0:
        dI = 0.0  # series motor current never reverses; brush drop only conducts forward
        Ubr = 0.0 if Ut < Ubr else Ubr
    dI_free = dI
    limited = 0.0
    if mode_c == LIMITED:
        # ideal chopper holds the current at I_max: the motor sees the voltage that keeps dI = 0
        I = p[P_IMAX]
        emf = p[P_LSR] * wm * I
        dI_free = (Ut - p[P_UBR] - Rm * I - emf) * invL
        Ubr = p[P_UBR]
        dI = 0.0
        Ut = Ubr + Rm * I + emf
        limited = 1.0
    Mm = p[P_LSR] * I * I
    # --- mechanics: Coulomb terms oppose forward motion; 'stuck' handled below ---
    Fair = 0.5 * p[P_RHO] * p[P_C] * p[P_A] * v * abs(v)
    Mres = p[P_MRES]
    drive = eta * i12 * (Mm - Mres)  # torque the chain puts on the rear axle
    mtot = m0 + mf + mb
    half_d_mu = 0.5 * p[P_D] * p[P_MUBR]
    mus = p[P_MUS]; muc = p[P_MUC]
    Mbf = 0.0; Mbb = 0.0
    a = 0.0
    Ftf = 0.0; Ftb = 0.0; Nf = 0.0; Nb = 0.0; Fnf = 0.0; Fnb = 0.0; Mrf = 0.0; Mrb = 0.0
    af = 0.0; ab = 0.0; Tf = 0.0; Tb = 0.0
    # r(a) = mtot*a - Ftf(a) - Ftb(a) + Fair is affine in a for fixed bearing torques, with the
    # slope c1 below (weight transfer moves rolling and sliding forces; inertias of the wheels)
    wm0l = w * m0 * invl
    c1 = mtot
    if mode_f == GRIP:
        c1 -= -Jf * invR * invR + p[P_MURF] * wm0l
    else:
        c1 -= -muc * sg_f * wm0l
    if mode_b == GRIP:
        c1 -= -p[P_MURB] * wm0l - Jbe * invR * invR
    else:
        c1 -= muc * sg_b * wm0l
    invc1 = 1.0 / c1
    invJf = 1.0 / Jf
    invJbe = 1.0 / Jbe
    Nf0 = (m0 * G * lb - h_air * Fair) * invl
    Nb0 = (m0 * G * lf + h_air * Fair) * invl
    for it in range(8):
        # residual at a = 0 with the present bearing torques
        if mode_f == GRIP:
            Ftf0 = -(p[P_MURF] * (Nf0 + mf * G) * R + Mbf) * invR
        else:
            Ftf0 = muc * (Nf0 + mf * G) * sg_f
        if mode_b == GRIP:
            Ftb0 = (drive - p[P_MURB] * (Nb0 + mb * G) * R - Mbb) * invR
        else:
            Ftb0 = muc * (Nb0 + mb * G) * sg_b
        a_new = (Ftf0 + Ftb0 - Fair) * invc1
        # all forces at a_new
        Nf = Nf0 - wm0l * a_new
        Nb = Nb0 + wm0l * a_new
        Fnf = Nf + mf * G
        Fnb = Nb + mb * G
        Mrf = p[P_MURF] * Fnf * R
        Mrb = p[P_MURB] * Fnb * R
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
        if conv:
            break
    # static friction: at standstill the resistances hold the car instead of pushing it back
    stuck = 0.0
    if v <= 0.0 and a < 0.0 and mode_b == GRIP and mode_f == GRIP:
        stuck = 1.0
        a = 0.0; af = 0.0; ab = 0.0
        Tf = 0.0; Tb = 0.0
        Ftf = 0.0; Ftb = 0.0
        Nf = Nf0
        Nb = Nb0
        Fnf = Nf + mf * G
        Fnb = Nb + mb * G
        Mrf = 0.0; Mrb = 0.0; Mbf = 0.0; Mbb = 0.0; Mres = 0.0
    if mode_b == SLIDE and wb <= 0.0 and ab < 0.0:
        ab = 0.0
    if mode_f == SLIDE and wf <= 0.0 and af < 0.0:
        af = 0.0
    # --- derivatives ---
    dy[S_S] = v
    dy[S_V] = a
    dy[S_WF] = af
    dy[S_WB] = ab
    dy[S_I] = dI
    dy[S_E] = Ut * I  # eq. 11
    am = i12 * ab
    dy[6] = Rm * I * I
    dy[7] = Ubr * I
    dy[8] = Mres * wm
    dy[9] = ((1.0 - eta) * (Mm - Mres) - (1.0 - etaJ) * Jr * am) * wm
    dy[10] = Mrf * wf + Mrb * wb
    dy[11] = Mbf * wf + Mbb * wb
    dy[12] = Fair * v
    dy[13] = Ftf * (R * wf - v) + Ftb * (R * wb - v)
    # battery side: with the limiter, an ideal chopper draws the motor power P from the battery,
    # P = (U - R_batt*I_b)*I_b (Thevenin) or P = U_meas*I_b (measured terminal voltage)
    Ib = I
    Ub = Ut
    if limited > 0.0:
        P = Ut * I
        if u_t.shape[0] == 0:
            Ub0 = p[P_U]
            Rb = p[P_RBATT]
            disc = Ub0 * Ub0 - 4.0 * Rb * P
            if Rb > 0.0 and disc >= 0.0:
                Ib = (Ub0 - math.sqrt(disc)) / (2.0 * Rb)
            else:
                Ib = P / Ub0
            Ub = Ub0 - Rb * Ib
        else:
            Ub = supply_voltage(p, t, I, u_t, u_v)
            Ib = P / Ub if Ub > 0.0 else 0.0
    dy[14] = p[P_RBATT] * Ib * Ib if u_t.shape[0] == 0 else 0.0
    # --- outputs ---
    aux[0] = t; aux[1] = y[S_S]; aux[2] = v; aux[3] = a; aux[4] = wf; aux[5] = wb
    aux[6] = af; aux[7] = ab; aux[8] = Ftf; aux[9] = Ftb; aux[10] = Fnf; aux[11] = Fnb
    aux[12] = Tf; aux[13] = Tb; aux[14] = Nf; aux[15] = Nb; aux[16] = Mrf; aux[17] = Mrb
    aux[18] = Mbf; aux[19] = Mbb; aux[20] = R * wf - v; aux[21] = R * wb - v
    aux[22] = float(mode_f); aux[23] = float(mode_b); aux[24] = Fair; aux[25] = I; aux[26] = Mm
    aux[27] = wm; aux[28] = y[S_E]; aux[29] = Ut; aux[30] = dI; aux[31] = stuck; aux[32] = limited; aux[33] = dI_free
    aux[34] = Ub; aux[35] = Ib



#: columns of a record row: t, the state, then the discrete modes MODE_NAMES
MODE_NAMES = ("mode_f", "mode_b", "sign_f", "sign_b", "mode_current")
NMODE = len(MODE_NAMES)
NREC = 1 + NS + NMODE


@njit(cache=True)
def _switch_g(p, aux, md, sw):
    """Switching function of switch sw (0 front axle, 1 rear axle, 2 current limiter).

    It turns negative when the mode must change. GRIP: margin mu_s*F_n - |F_t| of the needed tyre
    force. SLIDE: slip speed times its sign. FREE: I_max - I. LIMITED: dI/dt the motor would have
    without the limiter (the limiter lets go when the current would fall by itself).
    """
    if sw == 2:
        if md[4] == FREE:
            return p[P_IMAX] - aux[25]
        return aux[33]
    if sw == 0:
        F = aux[8]; Fn = aux[10]; slip = aux[20]
    else:
        F = aux[9]; Fn = aux[11]; slip = aux[21]
    if md[sw] == GRIP:
        return p[P_MUS] * Fn - abs(F)
    return slip * md[2 + sw]


@njit(cache=True)
def _apply_switch(p, t, y, md, sw, u_t, u_v, dy, aux):
    """Change the mode of switch sw at state y (in place), keeping the state consistent."""
    if sw == 2:
        if md[4] == FREE:
            md[4] = LIMITED
            y[S_I] = p[P_IMAX]
        else:
            md[4] = FREE
        return
    if md[sw] == GRIP:
        _eval(p, t, y, md, u_t, u_v, dy, aux)
        md[2 + sw] = 1.0 if aux[8 + sw] >= 0.0 else -1.0
        md[sw] = SLIDE
        return
    # slip speed reached zero: roll again if static friction can hold, else slide the other way
    y[S_WF + sw] = y[S_V] / p[P_R]
    md[sw] = GRIP
    _eval(p, t, y, md, u_t, u_v, dy, aux)
    if _switch_g(p, aux, md, sw) < 0.0:
        md[2 + sw] = 1.0 if aux[8 + sw] >= 0.0 else -1.0
        md[sw] = SLIDE


@njit(cache=True)
def _rk4(p, t, y, h, md, u_t, u_v, k1, out, k2, k3, k4, tmp, aux):
    """One RK4 step from (t, y) with given k1 = f(t, y); result in out."""
    n = y.shape[0]
    for j in range(n):
        tmp[j] = y[j] + 0.5 * h * k1[j]
    _eval(p, t + 0.5 * h, tmp, md, u_t, u_v, k2, aux)
    for j in range(n):
        tmp[j] = y[j] + 0.5 * h * k2[j]
    _eval(p, t + 0.5 * h, tmp, md, u_t, u_v, k3, aux)
    for j in range(n):
        tmp[j] = y[j] + h * k3[j]
    _eval(p, t + h, tmp, md, u_t, u_v, k4, aux)
    for j in range(n):
        out[j] = y[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    _enforce_invariants(p, out, md)


@njit(cache=True)
def _enforce_invariants(p, y, md):
    """No car, wheel or current runs backwards (Coulomb terms at standstill, diode-like brushes);
    rolling wheels turn at v/R; a limited current is I_max."""
    for j in (S_V, S_WF, S_WB, S_I):
        if y[j] < 0.0:
            y[j] = 0.0
    if md[0] == GRIP:
        y[S_WF] = y[S_V] / p[P_R]
    if md[1] == GRIP:
        y[S_WB] = y[S_V] / p[P_R]
    if md[4] == LIMITED:
        y[S_I] = p[P_IMAX]


@njit(cache=True)
def _hermite(y0, d0, y1, d1, h, th):
    """Cubic Hermite value at fraction th of a step of length h."""
    h00 = (1 + 2 * th) * (1 - th) ** 2
    h10 = th * (1 - th) ** 2
    h01 = th * th * (3 - 2 * th)
    h11 = th * th * (th - 1)
    return h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1


@njit(cache=True)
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


@njit(cache=True)
def _clamp_interpolated(p, y, md, y0, y1):
    """An interpolated state keeps the invariants of the integrated ones, and its distance lies
    between the step's ends."""
    y[S_S] = min(max(y[S_S], y0[S_S]), y1[S_S])
    _enforce_invariants(p, y, md)


@njit(cache=True)
def _record(rec, n_rec, t, y, md):
    rec[n_rec, 0] = t
    for j in range(NS):
        rec[n_rec, 1 + j] = y[j]
    for j in range(NMODE):
        rec[n_rec, 1 + NS + j] = md[j]


@njit(cache=True)
def _record_interpolated(p, rec, n_rec, t_row, t0, h, y0, d0, y1, d1, md, ybuf):
    """Record row n_rec at t_row inside the step [t0, t0 + h] from its Hermite cubic."""
    th = (t_row - t0) / h if h > 0 else 1.0
    for j in range(NS):
        ybuf[j] = _hermite(y0[j], d0[j], y1[j], d1[j], h, th)
    _clamp_interpolated(p, ybuf, md, y0, y1)
    _record(rec, n_rec, t_row, ybuf, md)


@njit(cache=True)
def _sample(samples, k, y):
    samples[k, 0] = y[S_V]; samples[k, 1] = y[S_S]; samples[k, 2] = y[S_I]; samples[k, 3] = y[S_E]


@njit(cache=True)
def integrate(p, kind, target, t_max, dt, u_t, u_v, sample_t, samples, record_dt, rec, rec_cap):
    """Integrate one run.

    kind/target: EV_SPEED (m/s), EV_DISTANCE (m), EV_DURATION (s). t_max: give up after (s).
    sample_t (sorted, s): times at which v, s, I, E_cons are written to samples[k, 0:4] (Hermite).
    rec (rec_cap x NREC): rows [t, state, modes] at t = 0, k*record_dt (Hermite-interpolated inside
    the step) and the end of the run (the event time); record_dt = 0: every step and every switch.
    Returns (code, event_time, n_rec, final_state(NS), n_switches).
    """
    y = np.zeros(NS); dy = np.zeros(NS); yn = np.zeros(NS); dyn = np.zeros(NS)
    k2 = np.zeros(NS); k3 = np.zeros(NS); k4 = np.zeros(NS); tmp = np.zeros(NS)
    aux = np.zeros(NOUT); aux_n = np.zeros(NOUT)
    ytry = np.zeros(NS); dtry = np.zeros(NS); auxt = np.zeros(NOUT)
    md = np.zeros(NMODE)
    md[2] = 1.0; md[3] = 1.0
    yprev = np.zeros(NS); dprev = np.zeros(NS); yrec = np.zeros(NS); mdprev = np.zeros(NMODE)
    t = 0.0
    t_next_rec = record_dt
    n_switch = 0
    _eval(p, t, y, md, u_t, u_v, dy, aux)
    n_rec = 0
    if rec_cap > 0:
        _record(rec, 0, t, y, md)
        n_rec = 1
    ns_t = sample_t.shape[0]
    isamp = 0
    while isamp < ns_t and sample_t[isamp] <= 0.0:
        _sample(samples, isamp, y)
        isamp += 1
    code = R_TMAX
    t_event = math.nan
    step = 0
    t_end = t_max if kind != EV_DURATION else min(target, t_max)
    while t < t_end - 1e-12:
        # a mode that is already inconsistent at the start of the step switches at once
        for _ in range(4):
            changed = False
            for sw in range(3):
                if _switch_g(p, aux, md, sw) < 0.0:
                    _apply_switch(p, t, y, md, sw, u_t, u_v, dy, aux)
                    _eval(p, t, y, md, u_t, u_v, dy, aux)
                    n_switch += 1
                    changed = True
            if not changed:
                break
        # short steps through the launch (stuck -> rolling, current rise), then dt
        h = min(dt, 2e-5 + 0.25 * t)
        if md[4] == FREE:
            # keep RK4 well inside its stability region for the electrical mode (time constant
            # L/(R + L_sr*omega_m), a few ms): matters only for cars with tiny inductance
            lam = (p[P_RS] + p[P_RR] + p[P_RW] + (p[P_RBATT] if u_t.shape[0] == 0 else 0.0)
                   + p[P_LSR] * p[P_I12] * y[S_WB]) / (p[P_LS] + p[P_LR])
            if h * lam > 1.5:
                h = 1.5 / lam
        if t + h > t_end:
            h = t_end - t
        _rk4(p, t, y, h, md, u_t, u_v, dy, yn, k2, k3, k4, tmp, aux)
        _eval(p, t + h, yn, md, u_t, u_v, dyn, aux_n)
        # --- mode switches: locate (bisection on the step length) the first that fires ---
        first_sw = -1
        first_h = h
        for sw in range(3):
            if _switch_g(p, aux_n, md, sw) < 0.0:
                lo = 0.0; hi = h
                for _ in range(50):
                    mid = 0.5 * (lo + hi)
                    _rk4(p, t, y, mid, md, u_t, u_v, dy, ytry, k2, k3, k4, tmp, auxt)
                    _eval(p, t + mid, ytry, md, u_t, u_v, dtry, auxt)
                    if _switch_g(p, auxt, md, sw) < 0.0:
                        hi = mid
                    else:
                        lo = mid
                    if hi - lo < 1e-12:
                        break
                if first_sw < 0 or hi < first_h:
                    first_sw = sw
                    first_h = hi
        if first_sw >= 0:
            h = first_h
            _rk4(p, t, y, h, md, u_t, u_v, dy, yn, k2, k3, k4, tmp, aux)
            _eval(p, t + h, yn, md, u_t, u_v, dyn, aux_n)
        for j in range(NS):
            yprev[j] = y[j]
            dprev[j] = dy[j]
        for j in range(NMODE):
            mdprev[j] = md[j]
        # --- samples inside [t, t+h] (Hermite on each state with the derivatives at both ends) ---
        while isamp < ns_t and sample_t[isamp] <= t + h:
            th = (sample_t[isamp] - t) / h if h > 0 else 1.0
            samples[isamp, 0] = _hermite(y[S_V], dy[S_V], yn[S_V], dyn[S_V], h, th)
            samples[isamp, 1] = _hermite(y[S_S], dy[S_S], yn[S_S], dyn[S_S], h, th)
            samples[isamp, 2] = _hermite(y[S_I], dy[S_I], yn[S_I], dyn[S_I], h, th)
            samples[isamp, 3] = _hermite(y[S_E], dy[S_E], yn[S_E], dyn[S_E], h, th)
            isamp += 1
        # --- target events ---
        done = False
        if kind == EV_SPEED and yn[S_V] >= target and y[S_V] < target:
            th = _cross_fraction(y[S_V], dy[S_V], yn[S_V], dyn[S_V], h, target)
            t_event = t + th * h
            code = R_REACHED
            done = True
        elif kind == EV_DISTANCE and yn[S_S] >= target and y[S_S] < target:
            th = _cross_fraction(y[S_S], dy[S_S], yn[S_S], dyn[S_S], h, target)
            t_event = t + th * h
            code = R_REACHED
            done = True
        t = t + h
        for j in range(NS):
            y[j] = yn[j]
            dy[j] = dyn[j]
        for j in range(NOUT):
            aux[j] = aux_n[j]
        if first_sw >= 0 and not done:
            _apply_switch(p, t, y, md, first_sw, u_t, u_v, dy, aux)
            _eval(p, t, y, md, u_t, u_v, dy, aux)
            n_switch += 1
        step += 1
        if rec_cap > 0:
            if record_dt > 0.0:
                # uniform rows: the record times inside (t - h, t], from the step's Hermite cubic
                t_stop = t_event if done else t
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
                _record(rec, n_rec, t, y, md)
                n_rec += 1
        if done:
            break
        if kind == EV_DURATION and t >= t_end - 1e-12:
            code = R_REACHED
            t_event = t
            break
        # --- hopeless runs end early: the acceleration only falls from here (a duration runs on) ---
        if kind != EV_DURATION and t > 1.0 and step % 100 == 0:
            a = dy[S_V]
            rest = t_max - t
            if aux[31] > 0.5 and y[S_V] <= 0.0 and abs(dy[S_I]) < 1e-3:
                code = R_STUCK
                break
            if kind == EV_SPEED and a >= 0.0 and target - y[S_V] > a * rest and a < 1e-3:
                code = R_CANNOT
                break
            if kind == EV_DISTANCE and a < 1e-3 and target - y[S_S] > (y[S_V] + max(a, 0.0) * rest) * rest:
                code = R_CANNOT
                break
    # a run that ended early still ends its signals with its final state
    if rec_cap > 0 and record_dt > 0.0 and n_rec < rec_cap and code in (R_CANNOT, R_STUCK) \
            and t > rec[n_rec - 1, 0] + 1e-12:
        _record(rec, n_rec, t, y, md)
        n_rec += 1
    # samples beyond the end of the run keep the final state
    while isamp < ns_t:
        _sample(samples, isamp, y)
        isamp += 1
    return code, t_event, n_rec, y, n_switch


@njit(cache=True)
def outputs_from_records(p, rec, n_rec, u_t, u_v):
    """All outputs (OUTPUT_NAMES) for each recorded row."""
    out = np.zeros((n_rec, NOUT))
    dy = np.zeros(NS)
    aux = np.zeros(NOUT)
    y = np.zeros(NS)
    for k in range(n_rec):
        for j in range(NS):
            y[j] = rec[k, 1 + j]
        _eval(p, rec[k, 0], y, rec[k, 1 + NS:], u_t, u_v, dy, aux)
        out[k, :] = aux
    return out


def _integrate_batch(P, kind, target, t_max, dt, u_t, u_v, sample_t):
    """Many parameter vectors (rows of P) in parallel; event times, codes, final states, samples."""
    n = P.shape[0]
    codes = np.zeros(n, dtype=np.int64)
    times = np.full(n, np.nan)
    finals = np.zeros((n, NS))
    samples = np.zeros((n, sample_t.shape[0], 4))
    switches = np.zeros(n, dtype=np.int64)
    for i in prange(n):
        rec = np.zeros((1, NREC))
        c, te, nr, yf, nsw = integrate(P[i], kind, target, t_max, dt, u_t, u_v, sample_t, samples[i], 0.0, rec, 0)
        codes[i] = c
        times[i] = te
        finals[i, :] = yf
        switches[i] = nsw
    return codes, times, finals, samples, switches


#: many runs in parallel (numba threads over the rows) ...
integrate_batch = njit(cache=True, parallel=True)(_integrate_batch)
#: ... and the same body on one thread (small batches: threads cost more than they give)
integrate_batch_serial = njit(cache=True)(_integrate_batch)
