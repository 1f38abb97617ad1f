"""Mode switches of the model: the switching functions and the consistent change of a mode.

Modes per axle: 0 = GRIP (omega*R = v), 1 = SLIDE (tyre force = mu_c*F_n against the slip), 2 = CURVE
(tyre option slip_curve: F = mu(kappa)*F_n for good, no switch);
the controller's current limiter: FREE, LIMITED or RAMPING (a soft start's rising limit). The integrator (:mod:`.kernel`) locates where a
switching function turns negative and calls :func:`apply_switch` there; :func:`enforce_invariants`
keeps a state consistent with its modes after every step.
"""
from __future__ import annotations

from numba import njit

from racecar_sim_ros.model.body import X_VDIR, X_VSW
from racecar_sim_ros.model.rhs import (A_TIP, CURVE, FREE, GRIP, LIMITED, NS, P_IMAX, P_IRAMP, P_LAUM,  # noqa: F401
                                       P_MUS, P_R, P_TYRE, RAMPING, S_I, S_V, S_WB, S_WF, SLIDE, eval_rhs, choice,
                                       current_limit, ramp_end)


#: columns of a record row: t, the state, then the discrete modes MODE_NAMES
MODE_NAMES = ("mode_f", "mode_b", "sign_f", "sign_b", "mode_current")
NMODE = len(MODE_NAMES)
NREC = 1 + NS + NMODE


@njit(cache=True, error_model="numpy")
def switch_g(p, aux, md, sw):
    """Switching function of switch sw (0 front axle, 1 rear axle, 2 current limiter, 3 tip-over,
    4 the path's speed switch).

    It turns negative when the mode must change. GRIP: margin mu_s*F_n - |F_t| of the needed tyre
    force. SLIDE: slip speed times its sign. FREE: I_lim(t) - I (I_max, or the rising limit of the
    soft start). LIMITED: dI/dt the motor would have without the limiter (the limiter lets go when
    the current would fall by itself). RAMPING: that dI/dt minus the ramp's rate, or the time left
    until the ramp reaches I_max (then LIMITED), whichever is smaller. Tip-over (it
    ends the run): the smaller tyre normal force, or -1 where the acceleration is ill-posed.
    Path speed (a lap's eco driver sets body.X_VSW, X_VDIR before each step; no mode of its own:
    the step ends at the crossing and the driver switches the throttle there): X_VDIR*(X_VSW - v).
    """
    if sw == 3:
        return aux[A_TIP]
    if sw == 4:
        if p.shape[0] > X_VDIR and p[X_VDIR] != 0.0:
            return p[X_VDIR] * (p[X_VSW] - aux[2])
        return 1.0
    if sw == 2:
        if md[4] == FREE:
            return current_limit(p, aux[0])[0] - aux[25]  # (I_max unless the soft start is on)
        if md[4] == RAMPING:  # ends where the motor falls behind the rising limit, or at I_max
            return min(aux[33] - p[P_IRAMP], (ramp_end(p) - aux[0]) * p[P_IRAMP])
        return aux[33]
    if md[sw] == CURVE:
        return 1.0  # the slip curve has no grip/slide switch
    if sw == 0:
        F = aux[8]; Fn = aux[10]; slip = aux[20]
    else:
        F = aux[9]; Fn = aux[11]; slip = aux[21]
    if md[sw] == GRIP:
        return p[P_MUS] * Fn - abs(F)
    return slip * md[2 + sw]


@njit(cache=True, error_model="numpy")
def initial_modes(p, md):
    """The modes at the start of a run (md zeroed): both axles GRIP with a forward slide sign, or
    CURVE with the tyre option slip_curve; the current FREE."""
    md[2] = 1.0; md[3] = 1.0
    if choice(p[P_TYRE]) == 1.0:
        md[0] = CURVE; md[1] = CURVE


@njit(cache=True, error_model="numpy")
def try_slide(p, t, y, md, sw, u_t, u_v, dy, aux):
    """GRIP -> SLIDE of axle sw (aux: its state rolling) in the direction of the needed tyre force.

    Only a consistent slide is taken: its slip speed must grow in its own direction (or the car
    tips over in it, which ends the run). Otherwise (mu_c ~ mu_s at the friction limit, rounding)
    the axle keeps rolling, which never chatters. Returns True when the axle slides.
    """
    sign = 1.0 if aux[8 + sw] >= 0.0 else -1.0
    old = md[2 + sw]
    md[sw] = SLIDE; md[2 + sw] = sign
    eval_rhs(p, t, y, md, u_t, u_v, dy, aux)
    if (p[P_R] * aux[6 + sw] - aux[3]) * sign > 0.0 or aux[A_TIP] < 0.0:
        return True
    md[sw] = GRIP; md[2 + sw] = old
    eval_rhs(p, t, y, md, u_t, u_v, dy, aux)
    return False


@njit(cache=True, error_model="numpy")
def apply_switch(p, t, y, md, sw, u_t, u_v, dy, aux):
    """Change the mode of switch sw at state y (in place), keeping the state consistent.

    Returns 1 when a mode changed, 0 when the axle keeps its mode (see try_slide).
    """
    if sw == 2:
        if md[4] == FREE:
            md[4] = RAMPING if t < ramp_end(p) else LIMITED
            y[S_I] = p[P_IRAMP] * t if md[4] == RAMPING else p[P_IMAX]
        elif md[4] == RAMPING and t >= ramp_end(p):  # the soft start's limit reached I_max
            md[4] = LIMITED
            y[S_I] = p[P_IMAX]
        else:
            md[4] = FREE
        return 1
    if md[sw] == GRIP:
        eval_rhs(p, t, y, md, u_t, u_v, dy, aux)
        return 1 if try_slide(p, t, y, md, sw, u_t, u_v, dy, aux) else 0
    # slip speed reached zero: roll again if static friction can hold, else slide the other way
    old = md[2 + sw]
    y[S_WF + sw] = y[S_V] / p[P_R]
    md[sw] = GRIP
    eval_rhs(p, t, y, md, u_t, u_v, dy, aux)
    if switch_g(p, aux, md, sw) < 0.0:
        try_slide(p, t, y, md, sw, u_t, u_v, dy, aux)
    return 0 if (md[sw] == SLIDE and md[2 + sw] == old) else 1


@njit(cache=True, error_model="numpy")
def enforce_invariants(p, y, md):
    """No car, wheel or current runs backwards (Coulomb terms at standstill, diode-like brushes);
    rolling wheels turn at v/R; a limited current is I_max (a ramping one integrates its rate)."""
    for j in (S_V, S_WF, S_WB, S_I):
        if y[j] < 0.0:
            y[j] = 0.0
    if md[0] == GRIP:
        y[S_WF] = y[S_V] / p[P_R]
    if md[1] == GRIP:
        y[S_WB] = y[S_V] / p[P_R]
    if md[4] == LIMITED:
        y[S_I] = p[P_IMAX]
