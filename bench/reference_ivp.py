"""A straightforward, independent implementation of model.md with scipy's solve_ivp (RK45).

Written plainly from the equations (pure Python right-hand side, the implicit acceleration solved
by fixed-point iteration, grip/slide and current-limit switches as terminal events, a restart of
the integrator after every switch). It is the baseline of bench/bench_core.py and the cross-check
of test/model/test_model.py: the compiled core must agree with it.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

G = 9.81


class ReferenceModel:
    """The model options of model/structure.py are written here from their documented formulas
    (structure.py's Choice docs), not from the numba code: brush U_b(I), saturation phi(I) with the
    dynamic inductance L_s*phi'(I) + L_r, the battery EMF, the launch ramps, the tyre's slip curve
    (Pacejka's magic formula with E = 0; solved with LSODA, the wheels being stiff: Radau and BDF stumble on
    the Coulomb torques that hold a wheel at rest at the launch)."""

    #: slip regularisation at standstill (m/s), structure.py's tyre option
    V_EPS = 0.5

    def __init__(self, p):
        self.p = p  # a CarParams

    # --- the options ---
    def brush(self, I):
        p = self.p
        if round(p.brush_model) == 1:
            return p.U_brush * (1.0 - math.exp(-I / p.I_brush))
        if round(p.brush_model) == 2:
            return p.U_brush * I / p.I_brush_ref
        return p.U_brush

    def flux(self, I):
        """(phi, dphi/dI) of the series field."""
        p = self.p
        if round(p.saturation_model) == 1:  # Froelich: phi = I_sat*I/(I_sat + I)
            return p.I_sat * I / (p.I_sat + I), (p.I_sat / (p.I_sat + I)) ** 2
        if round(p.saturation_model) == 2:
            return p.I_sat * math.tanh(I / p.I_sat), 1.0 / math.cosh(I / p.I_sat) ** 2
        return I, 1.0

    def emf_battery(self):
        p = self.p
        return p.U + p.R_batt * p.I_U_ref if round(p.battery_model) == 1 else p.U

    def duty(self, t):
        p = self.p
        return min(1.0, t / p.T_throttle) if round(p.launch_model) == 2 else 1.0

    def limit(self, t):
        """(I_lim, dI_lim/dt) of the controller."""
        p = self.p
        if round(p.launch_model) == 1 and p.I_ramp * t < p.I_max:
            return p.I_ramp * t, p.I_ramp
        return p.I_max, 0.0

    def curve(self):
        return round(getattr(self.p, "tyre_model", 0.0)) == 1

    def mu(self, omega, v):
        """Friction factor of the slip curve at wheel speed omega, body speed v."""
        p = self.p
        kappa = (omega * p.R - v) / max(abs(v), self.V_EPS)
        C = 1.0 + (1.0 - 2.0 / math.pi * math.asin(p.mu_c / p.mu_s))  # Pacejka: C = 1 + (1 - 2/pi asin(y_a/D))
        B = p.slip_stiffness / (C * p.mu_s)  # BCD = slope at zero slip
        return p.mu_s * math.sin(C * math.atan(B * kappa))

    def forces(self, y, mode, t=0.0):
        """Derivatives and the switching quantities at state y = [s, v, wf, wb, I] in mode at time t."""
        p = self.p
        s, v, wf, wb, I = y
        I = max(I, 0.0)
        grip_f, grip_b, sign_f, sign_b, limited = mode
        l = p.l_f + p.l_b
        Rm = p.R_s + p.R_r + p.R_wire
        wm = p.i12 * wb
        D = self.duty(t)
        I_lim, rate = self.limit(t)
        if limited:
            I = I_lim
        phi, dphi = self.flux(I)
        L = p.L_s * dphi + p.L_r
        u_driver = D * (self.emf_battery() - p.R_batt * D * I)  # ideal chopper of duty D
        if limited:
            dI = rate
            dI_free = (u_driver - self.brush(I) - Rm * I - p.L_sr * wm * phi) / L
        else:
            dI = (u_driver - self.brush(I) - Rm * I - p.L_sr * wm * phi) / L
            if I <= 0 and dI < 0:
                dI = 0.0
            dI_free = dI
        M_motor = p.L_sr * phi * I
        F_air = 0.5 * p.rho_air * p.C * p.A * v * abs(v)
        m_tot = p.m0 + p.m_f + p.m_b
        Jb_eff = p.J_b + p.eta * p.i12 ** 2 * p.J_r
        a = 0.0
        T_f = T_b = 0.0
        for _ in range(200):  # fixed point on the body acceleration
            N_f = (p.m0 * G * p.l_b - p.w * (p.m0 * a + F_air)) / l
            N_b = (p.m0 * G * p.l_f + p.w * (p.m0 * a + F_air)) / l
            Fn_f, Fn_b = N_f + p.m_f * G, N_b + p.m_b * G
            Mr_f, Mr_b = p.mu_roll_f * Fn_f * p.R, p.mu_roll_b * Fn_b * p.R
            Mb_f = p.mu_bearing * p.d / 2 * math.hypot(T_f, N_f)
            Mb_b = p.mu_bearing * p.d / 2 * math.hypot(T_b, N_b)
            drive = p.eta * p.i12 * (M_motor - p.M_res)
            if self.curve():  # slip curve: both wheels free, F = mu(kappa)*F_n
                F_tf, F_tb = self.mu(wf, v) * Fn_f, self.mu(wb, v) * Fn_b
                alpha_f = (-F_tf * p.R - Mr_f - Mb_f) / p.J_f
                alpha_b = (drive - F_tb * p.R - Mr_b - Mb_b) / Jb_eff
            elif grip_f:
                F_tf = -(p.J_f * a / p.R + Mr_f + Mb_f) / p.R
                alpha_f = a / p.R
            else:
                F_tf = p.mu_c * Fn_f * sign_f
                alpha_f = (-F_tf * p.R - Mr_f - Mb_f) / p.J_f
            if self.curve():
                pass
            elif grip_b:
                F_tb = (drive - Mr_b - Mb_b - Jb_eff * a / p.R) / p.R
                alpha_b = a / p.R
            else:
                F_tb = p.mu_c * Fn_b * sign_b
                alpha_b = (drive - F_tb * p.R - Mr_b - Mb_b) / Jb_eff
            a_new = (F_tf + F_tb - F_air) / m_tot
            T_f, T_b = F_tf - p.m_f * a_new, F_tb - p.m_b * a_new
            if abs(a_new - a) < 1e-13:
                a = a_new
                break
            a = a_new
        if v <= 0 and a < 0 and grip_f and grip_b:  # static friction holds the car
            a = alpha_f = alpha_b = 0.0
        if self.curve():  # a wheel at rest stays there while its net torque is backwards (Coulomb torques)
            alpha_f = 0.0 if wf <= 0 and alpha_f < 0 else alpha_f
            alpha_b = 0.0 if wb <= 0 and alpha_b < 0 else alpha_b
        d = np.array([v, a, alpha_f, alpha_b, dI])
        sw = (p.mu_s * Fn_f - abs(F_tf) if grip_f else (p.R * wf - v) * sign_f,
              p.mu_s * Fn_b - abs(F_tb) if grip_b else (p.R * wb - v) * sign_b,
              dI_free - rate if limited else I_lim - I)
        return d, sw, (F_tf, F_tb)

    def run(self, kind: str, target: float, t_max: float = 60.0, rtol: float = 1e-8, atol: float = 1e-10):
        """Event time of 'speed' (m/s) or 'distance' (m); returns (t_event, n_rhs_evaluations, n_switches)."""
        y = np.zeros(5)
        t = 0.0
        mode = [not self.curve(), not self.curve(), 1.0, 1.0, False]
        nfev = 0
        nsw = 0
        idx = 1 if kind == "speed" else 0
        while t < t_max:
            m = tuple(mode)

            def rhs(tt, yy):
                return self.forces(yy, m, tt)[0]

            def ev_target(_t, yy):
                return yy[idx] - target
            ev_target.terminal = True
            ev_target.direction = 1
            evs = [ev_target]
            for k in range(3):
                if k < 2 and self.curve():
                    def g(tt, yy):  # no grip/slide switch on the slip curve
                        return 1.0
                else:
                    def g(tt, yy, k=k):
                        return self.forces(yy, m, tt)[1][k]
                g.terminal = True
                g.direction = -1
                evs.append(g)
            if math.isinf(self.p.I_max) and round(self.p.launch_model) != 1:
                evs.pop()
            elif round(self.p.launch_model) == 1 and m[4]:  # the soft start's limit reaches I_max: a switch
                t_end_ramp = self.p.I_max / self.p.I_ramp

                def ramp_end(tt, yy):
                    return t_end_ramp - tt
                ramp_end.terminal = True
                ramp_end.direction = -1
                if t < t_end_ramp:
                    evs.append(ramp_end)
            sol = solve_ivp(rhs, (t, t_max), y, method="LSODA" if self.curve() else "RK45", rtol=rtol, atol=atol,
                            events=evs)
            nfev += sol.nfev
            if sol.t_events[0].size:
                return float(sol.t_events[0][0]), nfev, nsw
            fired = [k for k in range(1, len(evs)) if sol.t_events[k].size]
            if not fired:
                return math.nan, nfev, nsw
            k = min(fired, key=lambda j: sol.t_events[j][0]) - 1
            t = float(sol.t_events[k + 1][0])
            y = sol.y_events[k + 1][0].copy()
            nsw += 1
            if k == 3:  # ramp end: the limit holds I_max from here (limit() knows it by the time)
                y[4] = self.p.I_max
            elif k == 2:
                mode[4] = not mode[4]
                if mode[4]:
                    y[4] = self.limit(t)[0]
            elif mode[k]:
                F = self.forces(y, tuple(mode), t)[2][k]
                mode[k] = False
                mode[2 + k] = 1.0 if F >= 0 else -1.0
            else:
                mode[k] = True
                y[2 + k] = y[1] / self.p.R
                if self.forces(y, tuple(mode), t)[1][k] < 0:
                    F = self.forces(y, tuple(mode), t)[2][k]
                    mode[k] = False
                    mode[2 + k] = 1.0 if F >= 0 else -1.0
        return math.nan, nfev, nsw
