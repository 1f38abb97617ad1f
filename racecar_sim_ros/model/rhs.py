"""The right-hand side of the longitudinal model (docs: docs/model.md, equations 1-11).

The packed layouts the kernels share (parameters, state, outputs, event kinds, result codes) and
:func:`eval_rhs`, the derivatives and outputs at one state. The stepping (integrator, switches,
events, batches) is in :mod:`racecar_sim_ros.model.kernel`.

Everything here works on the packed parameter vector (order :data:`params.PARAM_NAMES`) and a
state vector (order :data:`STATE_NAMES`), so that one run and a batch share the same compiled code.

Modes per axle: 0 = GRIP (omega*R = v), 1 = SLIDE (tyre force = mu_c*F_n against the slip),
2 = CURVE (tyre option slip_curve: F = mu(kappa)*F_n, the wheel speed a free state; no switches).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from racecar_sim_ros.model import jitcache  # noqa: F401 - before any @njit: the cache folder
from racecar_sim_ros.model.body import (GRIP, SLIDE, X_DUTY, path_forces, path_work, solve_body, write_body_outputs,
                                       write_loss_rates, write_motion_rates, write_motor_outputs)
from racecar_sim_ros.model.params import IDX, PARAM_NAMES, G

#: The packed parameter order the kernels were written for (the P_* indices below): if
#: params.PARAM_NAMES changes, change this tuple and the code that reads the new entries.
KERNEL_PARAM_ORDER = (
    "l_f", "l_b", "w", "m0", "m_f", "m_b", "J_f", "J_b", "J_r", "i12", "eta", "R", "C", "A", "mu_roll_f",
    "mu_roll_b", "mu_bearing", "d", "U", "U_brush", "R_r", "R_s", "R_wire", "M_res", "rho_air", "L_sr", "L_s",
    "L_r", "mu_s", "mu_c", "R_batt", "I_max", "eta_rotor", "drag_at_cog", "h_air",
    "brush_model", "saturation_model", "battery_model", "launch_model",
    "I_brush", "I_brush_ref", "I_sat", "I_U_ref", "I_ramp", "T_throttle", "tyre_model", "slip_stiffness")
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
# model options (structure.py): flags (0 = model.md) and their free parameters
P_BRM, P_SATM, P_BATM, P_LAUM = IDX["brush_model"], IDX["saturation_model"], IDX["battery_model"], IDX["launch_model"]
P_IBR, P_IBRREF, P_ISAT, P_IUREF, P_IRAMP, P_TTHR = (IDX["I_brush"], IDX["I_brush_ref"], IDX["I_sat"],
                                                      IDX["I_U_ref"], IDX["I_ramp"], IDX["T_throttle"])
P_TYRE, P_KSLIP = IDX["tyre_model"], IDX["slip_stiffness"]

#: state vector: kinematics, current, energy and the integrated losses (all J)
STATE_NAMES = ("s", "v", "omega_f", "omega_b", "I", "E_cons",
               "E_ohmic", "E_brush", "E_res", "E_chain", "E_roll", "E_bear", "E_air", "E_slip", "E_batt")
NS = len(STATE_NAMES)
S_S, S_V, S_WF, S_WB, S_I, S_E = 0, 1, 2, 3, 4, 5
SAMPLED = (S_V, S_S, S_I, S_E)  #: the states of a batch's samples (sim.BatchResult.SAMPLE_NAMES)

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
#: internal slots after the outputs in the kernels' aux vectors: the tip-over margin (N)
A_TIP = NOUT
NAUX = NOUT + 1

# event kinds
EV_SPEED, EV_DISTANCE, EV_DURATION = 0, 1, 2
# result codes (reasons: sim.REASONS); R_RUNNING: the run goes on (between slices of advance)
R_REACHED, R_TMAX, R_CANNOT, R_STUCK, R_BUDGET, R_TIPPED, R_NO_CURRENT, R_DIVERGED = 0, 1, 2, 3, 4, 5, 6, 7
R_UNBALANCED = 8  #: the whole run's energy balance does not close (kernel.close_run)
R_RUNNING = -1

CURVE = 2  #: (GRIP = 0, SLIDE = 1: body.py)
#: slip regularisation at standstill (m/s, tyre option slip_curve): kappa = (omega*R - v)/max(|v|,
#: V_SLIP_EPS); below it the slip speed itself (per 0.5 m/s) is the measure of slip, so the force
#: stays finite and smooth through the launch (the common fix of the 0/0 slip at standstill; Pacejka
#: treats low speeds with a relaxation length instead. 0.5 m/s: a walking pace, far below the targets)
V_SLIP_EPS = 0.5
#: current limiter of the controller: FREE, LIMITED (held at I_max), RAMPING (the soft start's
#: rising limit I_ramp*t, launch option current_ramp; it ends at I_max/I_ramp, a switch)
FREE, LIMITED, RAMPING = 0, 1, 2


# --- the model options (structure.py; equations, sources and parameters documented there) ----

@njit(cache=True, error_model="numpy")
def choice(flag):
    """The choice number of an option flag: the nearest whole number (0 = the model.md model)."""
    return math.floor(flag + 0.5)


@njit(cache=True, error_model="numpy")
def battery_emf(p):
    """EMF V_batt of the Thevenin battery (V). Option 'battery': emf (U itself, model.md) or
    terminal (U is the terminal voltage measured at the current I_U_ref: V_batt = U + R_batt*I_U_ref)."""
    if choice(p[P_BATM]) == 1.0:
        return p[P_U] + p[P_RBATT] * p[P_IUREF]
    return p[P_U]


@njit(cache=True, error_model="numpy")
def supply_voltage(p, t, I, u_t, u_v):
    """Battery terminal voltage at battery current I: Thevenin (V_batt - R_batt*I), or measured U(t)."""
    if u_t.shape[0] == 0:
        if choice(p[P_BATM]) == 1.0:
            return battery_emf(p) - p[P_RBATT] * I
        return p[P_U] - p[P_RBATT] * I
    if u_t.shape[0] == 1:
        return u_v[0]
    return np.interp(t, u_t, u_v)


@njit(cache=True, error_model="numpy")
def brush_voltage(p, I):
    """(U_b, dU_b/dI) at motor current I >= 0. Option 'brush': constant U_brush (model.md),
    saturating U_brush*(1 - exp(-I/I_brush)), linear U_brush*I/I_brush_ref."""
    f = choice(p[P_BRM])
    if f == 1.0:
        e = math.exp(-I / p[P_IBR])
        return p[P_UBR] * (1.0 - e), p[P_UBR] * e / p[P_IBR]
    if f == 2.0:
        k = p[P_UBR] / p[P_IBRREF]
        return k * I, k
    return p[P_UBR], 0.0


@njit(cache=True, error_model="numpy")
def field_flux(p, I):
    """(phi, dphi/dI) at motor current I >= 0: the normalised flux of the series field (A; the
    flux linkage of the mutual inductance is L_sr*phi). Option 'saturation': none (phi = I),
    froelich (I/(1 + I/I_sat)), tanh (I_sat*tanh(I/I_sat))."""
    f = choice(p[P_SATM])
    if f == 1.0:
        x = 1.0 + I / p[P_ISAT]
        return I / x, 1.0 / (x * x)
    if f == 2.0:
        th = math.tanh(I / p[P_ISAT])
        return p[P_ISAT] * th, 1.0 - th * th
    return I, 1.0


@njit(cache=True, error_model="numpy")
def dynamic_inductance(p, I):
    """L_d = dpsi/dI of the series circuit (H): L_s*phi'(I) + L_r (the armature's own flux crosses
    the air gap in the quadrature axis: unsaturated)."""
    return p[P_LS] * field_flux(p, I)[1] + p[P_LR]


@njit(cache=True, error_model="numpy")
def magnetic_energy(p, I):
    """W(I) = integral of i dpsi = integral_0^I i*L_d(i) di (J), closed form for each phi."""
    I = max(I, 0.0)
    f = choice(p[P_SATM])
    if f == 0.0:
        return 0.5 * (p[P_LS] + p[P_LR]) * I * I
    Is = p[P_ISAT]
    x = I / Is
    if f == 1.0:  # int_0^x u/(1+u)^2 du = ln(1+x) - x/(1+x)
        wphi = Is * Is * (math.log1p(x) - x / (1.0 + x))
    else:  # int_0^x u*sech^2(u) du = x*tanh(x) - ln(cosh(x)); ln cosh x = ln(1 + 2 sinh^2(x/2)) keeps its
        # digits at small x (x + ln(1 + e^-2x) - ln 2 lost them all: 1e-4 J of noise per A^2*1e-12 of I_sat^2,
        # which at I_sat = 1e6 A failed every launch step's energy check), the second form beyond x = 20
        if x < 20.0:
            sh = math.sinh(0.5 * x)
            lncosh = math.log1p(2.0 * sh * sh)
        else:
            lncosh = x + math.log1p(math.exp(-2.0 * x)) - math.log(2.0)
        wphi = Is * Is * (x * math.tanh(x) - lncosh)
    return p[P_LS] * wphi + 0.5 * p[P_LR] * I * I


@njit(cache=True, error_model="numpy")
def throttle(p, t):
    """Duty of the driver's throttle (option 'launch' = throttle_ramp: min(1, t/T_throttle); else 1;
    along a path: the lap driver's, body.X_DUTY)."""
    if p.shape[0] > X_DUTY:
        return p[X_DUTY]
    if choice(p[P_LAUM]) == 2.0 and t < p[P_TTHR]:
        return t / p[P_TTHR]
    return 1.0


@njit(cache=True, error_model="numpy")
def current_limit(p, t):
    """(I_lim, dI_lim/dt) of the controller at time t (option 'launch' = current_ramp: the limit
    rises as I_ramp*t up to I_max; else the constant I_max)."""
    if choice(p[P_LAUM]) == 1.0:
        r = p[P_IRAMP] * t
        if r < p[P_IMAX]:
            return r, p[P_IRAMP]
    return p[P_IMAX], 0.0


@njit(cache=True, error_model="numpy")
def next_kink(p, t):
    """The first time after t (s) where the supply's forcing has a kink (inf: none): the end of
    the throttle ramp (launch option throttle_ramp). A step that lands on it keeps its order."""
    if choice(p[P_LAUM]) == 2.0 and t < p[P_TTHR]:
        return p[P_TTHR]
    return math.inf


@njit(cache=True, error_model="numpy")
def ramp_end(p):
    """Time (s) at which the soft start's limit reaches I_max (0 without the soft start: the limit
    is I_max from the start; inf with a soft start and no I_max)."""
    if choice(p[P_LAUM]) == 1.0:
        return p[P_IMAX] / p[P_IRAMP]
    return 0.0


@njit(cache=True, error_model="numpy")
def tyre_curve(p, kappa):
    """(mu, dmu/dkappa) of the slip curve (tyre option slip_curve, structure.TYRE): Pacejka's magic
    formula with E = 0, mu = D*sin(C*atan(B*kappa)), D = mu_s, C = 2 - (2/pi)*asin(mu_c/mu_s) (so
    mu -> mu_c at large slip), B = slip_stiffness/(C*D) (the slope at kappa = 0). Odd in kappa."""
    D = p[P_MUS]
    C = 2.0 - (2.0 / math.pi) * math.asin(min(p[P_MUC] / D, 1.0))
    B = p[P_KSLIP] / (C * D)
    x = B * kappa
    th = C * math.atan(x)
    return D * math.sin(th), D * math.cos(th) * C * B / (1.0 + x * x)


@njit(cache=True, error_model="numpy")
def tyre_slip(v, omega, R):
    """(kappa, dkappa/d(omega*R - v) at fixed v) of a wheel: kappa = (omega*R - v)/max(|v|, V_SLIP_EPS)."""
    den = max(abs(v), V_SLIP_EPS)
    return (omega * R - v) / den, 1.0 / den


@njit(cache=True, error_model="numpy")
def slip_rates(p, y, a):
    """Decay rates (1/s) of the slip speeds s = omega*R - v of the two axles on the slip curve, at
    state y and body acceleration a: -ds'/ds = dF/ds*(R^2/J + 1/m_tot), dF/ds = F_n*mu'(kappa)/
    max(|v|, v_eps) (F_n with the static load, the drag's and a's weight transfer; the rear J with the
    reflected rotor). The stiff eigenvalues of the wheels (J*v/(R^2*dF/dkappa) ~ 0.1 ms at launch);
    a falling curve past the peak gives 0 (not stiff)."""
    R = p[P_R]; v = y[S_V]
    l = p[P_LF] + p[P_LB]
    h_air = p[P_W] if p[P_DRAGCOG] >= 0.5 else p[P_HAIR]
    Fair = 0.5 * p[P_RHO] * p[P_C] * p[P_A] * v * abs(v)
    mtot = p[P_M0] + p[P_MF] + p[P_MB]
    Fnf = (p[P_M0] * G * p[P_LB] - h_air * Fair - p[P_W] * p[P_M0] * a) / l + p[P_MF] * G
    Fnb = (p[P_M0] * G * p[P_LF] + h_air * Fair + p[P_W] * p[P_M0] * a) / l + p[P_MB] * G
    Jbe = p[P_JB] + (p[P_ETAJ] * p[P_ETA] + 1.0 - p[P_ETAJ]) * p[P_I12] * p[P_I12] * p[P_JR]
    kf, dkf = tyre_slip(v, y[S_WF], R)
    kb, dkb = tyre_slip(v, y[S_WB], R)
    lf = max(Fnf, 0.0) * tyre_curve(p, kf)[1] * dkf * (R * R / p[P_JF] + 1.0 / mtot)
    lb = max(Fnb, 0.0) * tyre_curve(p, kb)[1] * dkb * (R * R / Jbe + 1.0 / mtot)
    return max(lf, 0.0), max(lb, 0.0)


@njit(cache=True, fastmath=True, error_model="numpy")
def eval_rhs(p, t, y, md, u_t, u_v, dy, aux):
    """Right-hand side. Fills dy (len NS) and aux (len NAUX: the outputs at this state, then A_TIP).

    The body acceleration a is implicit (weight transfer moves the normal forces, which move the
    rolling, bearing and sliding forces); for fixed bearing torques everything is linear in a,
    so a is solved exactly and the (tiny) bearing torques are iterated to convergence.

    The body's mechanics, the rates and the output slots are :mod:`.body`'s, shared with the lane
    loop :func:`lanes.eval_lanes` (the lockstep batch): written once.
    """
    mode_f = int(md[0]); mode_b = int(md[1]); sg_f = md[2]; sg_b = md[3]; mode_c = int(md[4])
    muc = p[P_MUC]
    curve = mode_f == CURVE
    if curve:
        # tyre option slip_curve: F = mu(kappa)*F_n is computed by the sliding axle's formulas
        # muc*F_n*sg with muc = 1 and sg = mu(kappa) (the same expressions: the grip/slide model
        # compiles to the same arithmetic, bit for bit)
        muc = 1.0
        sg_f = tyre_curve(p, tyre_slip(y[S_V], y[S_WF], p[P_R])[0])[0]
        sg_b = tyre_curve(p, tyre_slip(y[S_V], y[S_WB], p[P_R])[0])[0]
        mode_f = SLIDE; mode_b = SLIDE
    lf = p[P_LF]; lb = p[P_LB]; w = p[P_W]; m0 = p[P_M0]; mf = p[P_MF]; mb = p[P_MB]
    Jf = p[P_JF]; Jr = p[P_JR]; i12 = p[P_I12]; eta = p[P_ETA]; R = p[P_R]
    # height of the drag force above the shafts (choice: at the centre of mass, drag_at_cog = 1)
    h_air = w if p[P_DRAGCOG] >= 0.5 else p[P_HAIR]
    l = lf + lb
    invl = 1.0 / l
    invR = 1.0 / R
    v = y[S_V]; wf = y[S_WF]; wb = y[S_WB]
    I = y[S_I]
    if I < 0.0:
        I = 0.0
    # --- electrical (eq. 9, 10 and the options of structure.py) ---
    # the series motor's flux phi(I): torque L_sr*phi*I and back-EMF L_sr*phi*omega_m, dynamic
    # inductance L_d(I) (saturation option); a throttle duty D < 1 (launch option) is an ideal
    # chopper: the motor sees D*U_b and the battery gives the current D*I
    phi, dphi = field_flux(p, I)
    invL = 1.0 / (p[P_LS] * dphi + p[P_LR])
    Rm = p[P_RS] + p[P_RR] + p[P_RW]
    wm = i12 * wb
    D = throttle(p, t)
    Ut = supply_voltage(p, t, I, u_t, u_v) if D >= 1.0 else D * supply_voltage(p, t, D * I, u_t, u_v)
    Ubr, dUbr = brush_voltage(p, I)
    emf = p[P_LSR] * wm * phi
    dI = (Ut - Ubr - Rm * I - emf) * invL
    if I <= 0.0 and dI < 0.0:
        dI = 0.0  # series motor current never reverses; brush drop only conducts forward
        Ubr = 0.0 if Ut < Ubr else Ubr
    dI_free = dI
    limited = 0.0
    if mode_c != FREE:
        # ideal chopper holds the current at the limit (I_max, or the rising limit of a soft start):
        # the motor sees the voltage that makes dI/dt the limit's rate
        I = p[P_IMAX]
        dI = 0.0
        if mode_c == RAMPING:
            I = p[P_IRAMP] * t
            dI = p[P_IRAMP]
        if choice(p[P_LAUM]) == 1.0:  # (a hard limit: the state's current is I_max already)
            Ut = supply_voltage(p, t, I, u_t, u_v)
        phi, dphi = field_flux(p, I)
        Ld = p[P_LS] * dphi + p[P_LR]
        invL = 1.0 / Ld
        emf = p[P_LSR] * wm * phi
        Ubr, dUbr = brush_voltage(p, I)
        dI_free = (Ut - Ubr - Rm * I - emf) * invL
        Ut = Ubr + Rm * I + emf
        if dI != 0.0:
            Ut += Ld * dI
        limited = 1.0
    Mm = p[P_LSR] * phi * I
    # --- mechanics: Coulomb terms oppose forward motion; 'stuck' handled below ---
    Fair = 0.5 * p[P_RHO] * p[P_C] * p[P_A] * v * abs(v)
    Mres = p[P_MRES]
    X = Mm - Mres  # net rotor torque before its inertia, N*m
    mtot = m0 + mf + mb
    half_d_mu = 0.5 * p[P_D] * p[P_MUBR]
    mus = p[P_MUS]
    wm0l = w * m0 * invl
    invJf = 1.0 / Jf
    # along a path (body.path_forces): the grade's and the brakes' force, the load on the slope and
    # the grade's weight transfer (its component acts at the centre of mass, like the inertia)
    F_path, gn, sin_g = path_forces(p, mtot)
    m0gn = m0 * G if gn == G else m0 * gn
    shift = 0.0 if sin_g == 0.0 else w * m0 * G * sin_g
    Nf0 = (m0gn * lb - h_air * Fair - shift) * invl
    Nb0 = (m0gn * lf + h_air * Fair + shift) * invl
    a = 0.0; num = 0.0; c1 = 1.0; e = eta; etaJ = 1.0; Jbe = 1.0; drive = 0.0
    Ftf = 0.0; Ftb = 0.0; Nf = 0.0; Nb = 0.0; Fnf = 0.0; Fnb = 0.0; Mrf = 0.0; Mrb = 0.0
    af = 0.0; ab = 0.0; Tf = 0.0; Tb = 0.0; Mbf = 0.0; Mbb = 0.0
    # The chain passes the torque M_eff = X - eta_rotor*J_r*alpha_m with efficiency e: eta when
    # power flows to the wheel (M_eff >= 0), 1/eta when the wheel drives the rotor, so that the
    # chain loss (1 - e)*M_eff*omega_m is never negative. Branch 0 assumes forward flow.
    for branch in range(2):
        e = eta if branch == 0 else 1.0 / eta
        # rear wheel + reflected rotor inertia (model.md eq. 6; choice: eta scales it, eta_rotor = 1)
        etaJ = p[P_ETAJ] * e + (1.0 - p[P_ETAJ])
        Jbe = p[P_JB] + etaJ * i12 * i12 * Jr
        drive = e * i12 * X  # torque the chain puts on the rear axle
        (c1, a, num, Ftf, Ftb, Nf, Nb, Fnf, Fnb, Mrf, Mrb, af, ab, Tf, Tb, Mbf,
         Mbb) = solve_body(mode_f, mode_b, muc, sg_f, sg_b, drive, Jbe, mtot, Jf, R, invR, p[P_MURF], p[P_MURB],
                           mf, mb, wm0l, Nf0, Nb0, Fair, F_path, gn, half_d_mu)
        if eta >= 1.0 or X - p[P_ETAJ] * Jr * i12 * ab >= 0.0:
            break
    # static friction: at standstill the resistances hold the car instead of pushing it back
    # (stuck: both axles rolling, all held; a sliding axle keeps its tyre force on its wheel)
    stuck = 0.0
    held = v <= 0.0 and num < 0.0
    if held:
        stuck = 1.0 if (mode_b == GRIP and mode_f == GRIP) else 0.0
        a = 0.0
        Nf = Nf0
        Nb = Nb0
        Fnf = Nf + mf * gn
        Fnb = Nb + mb * gn
        if mode_f == GRIP:
            af = 0.0; Ftf = 0.0; Mrf = 0.0; Mbf = 0.0
        else:
            Ftf = muc * Fnf * sg_f
            Mrf = p[P_MURF] * Fnf * R
            af = (-Ftf * R - Mrf - Mbf) * invJf
        if mode_b == GRIP:
            ab = 0.0; Ftb = 0.0; Mrb = 0.0; Mbb = 0.0
        else:
            Ftb = muc * Fnb * sg_b
            Mrb = p[P_MURB] * Fnb * R
            ab = (drive - Ftb * R - Mrb - Mbb) * (1.0 / Jbe)
        Tf = Ftf; Tb = Ftb
        if stuck > 0.0:
            Mres = 0.0
        if choice(p[P_LAUM]) == 2.0 and t < p[P_TTHR]:
            stuck = 0.0  # held only until the opening throttle lifts the drive: not stuck for good
    if mode_b == SLIDE and wb <= 0.0 and ab < 0.0:
        ab = 0.0
    if mode_f == SLIDE and wf <= 0.0 and af < 0.0:
        af = 0.0
    # battery side: with the limiter, an ideal chopper draws the motor power P from the battery,
    # P = (U - R_batt*I_b)*I_b (Thevenin) or P = U_meas*I_b (measured terminal voltage)
    Ib = I
    Ub = Ut
    if D < 1.0 and limited == 0.0:
        Ib = D * I
        Ub = supply_voltage(p, t, Ib, u_t, u_v)
    if limited > 0.0:
        P = Ut * I
        if u_t.shape[0] == 0:
            Ub0 = battery_emf(p)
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
    # --- derivatives and outputs (body.py: the same slots as the lane loop's) ---
    batt_loss = p[P_RBATT] * Ib * Ib if u_t.shape[0] == 0 else 0.0
    write_motion_rates(dy, 0, 1, 0, v, a, af, ab, dI, Ut, I)
    write_loss_rates(dy, 0, 1, 0, mode_f, mode_b, I, Rm, Ubr, Mres, Mm, e, etaJ, Jr, i12, ab, v, wf, wb, wm,
                     Mrf, Mrb, Mbf, Mbb, Fair, Ftf, Ftb, R, batt_loss)
    # tip-over margin: the smaller tyre normal force; negative (-1) when the car moves in a mode
    # whose acceleration is ill-posed (c1 <= 0: it pitches up until a wheel lifts)
    tip = min(Fnf, Fnb) if (c1 > 0.0 or held) else -1.0
    sl_f = float(mode_f); sl_b = float(mode_b)
    write_body_outputs(aux, 0, 1, 0, t, y[S_S], v, a, wf, wb, af, ab, Ftf, Ftb, Fnf, Fnb, Tf, Tb, Nf, Nb, Mrf, Mrb,
                       Mbf, Mbb, R, sl_f, sl_b)
    write_motor_outputs(aux, 0, 1, 0, Fair, I, Mm, wm, y[S_E], Ut, dI, stuck, limited, dI_free, Ub, Ib, tip)
    if curve:  # sliding: past the peak of the slip curve (its force falls with the slip)
        aux[22] = 1.0 if tyre_curve(p, tyre_slip(v, wf, R)[0])[1] < 0.0 else 0.0
        aux[23] = 1.0 if tyre_curve(p, tyre_slip(v, wb, R)[0])[1] < 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def stored_energy(p, y):
    """Kinetic + rotational + magnetic energy of state y (J), as in sim.energy_balance; along a
    path also the work done against the grade and the brakes (body.path_work)."""
    i12 = p[P_I12]
    mtot = p[P_M0] + p[P_MF] + p[P_MB]
    if choice(p[P_SATM]) == 0.0:
        st = 0.5 * (mtot * y[S_V] * y[S_V] + p[P_JF] * y[S_WF] * y[S_WF]
                    + (p[P_JB] + p[P_JR] * i12 * i12) * y[S_WB] * y[S_WB] + (p[P_LS] + p[P_LR]) * y[S_I] * y[S_I])
    else:
        st = 0.5 * (mtot * y[S_V] * y[S_V] + p[P_JF] * y[S_WF] * y[S_WF]
                    + (p[P_JB] + p[P_JR] * i12 * i12) * y[S_WB] * y[S_WB]) + magnetic_energy(p, y[S_I])
    return st + path_work(p, mtot, y[S_S])


@njit(cache=True, error_model="numpy")
def electrical_rate_at(p, t, y, battery):
    """:func:`electrical_rate` at time t: a throttle duty D(t) < 1 (launch option throttle_ramp; a
    lap's driver, body.X_DUTY: 0 while coasting) puts only D^2*R_batt of the battery in the motor's
    loop. (A lap's coasts had the battery's R_batt in the rate: the exponential step then took the
    current's fall after the throttle's switch as 1.4x as fast as it is: the default car at 20 km/h,
    498 against 348 1/s.)"""
    if battery:
        D = throttle(p, t)
        if D < 1.0:
            I = max(y[S_I], 0.0)
            dphi = field_flux(p, I)[1]
            dUbr = brush_voltage(p, I)[1]
            return (p[P_RS] + p[P_RR] + p[P_RW] + D * D * p[P_RBATT] + dUbr
                    + p[P_LSR] * p[P_I12] * y[S_WB] * dphi) / (p[P_LS] * dphi + p[P_LR])
    return electrical_rate(p, y, battery)


@njit(cache=True, error_model="numpy")
def electrical_rate(p, y, battery):
    """Decay rate (1/s) of the motor current at state y, -d(dI/dt)/dI: the stiff eigenvalue that
    bounds explicit steps (battery: the Thevenin R_batt is in the loop). With the options: the brush
    voltage's slope dU_b/dI, the back-EMF's L_sr*phi'(I)*omega_m and the dynamic inductance L_d(I)
    (an upper bound: saturation's falling L_d only slows the decay)."""
    I = max(y[S_I], 0.0)
    dphi = field_flux(p, I)[1]
    dUbr = brush_voltage(p, I)[1]
    return (p[P_RS] + p[P_RR] + p[P_RW] + (p[P_RBATT] if battery else 0.0) + dUbr
            + p[P_LSR] * p[P_I12] * y[S_WB] * dphi) / (p[P_LS] * dphi + p[P_LR])
