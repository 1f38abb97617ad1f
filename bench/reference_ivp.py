"""A straightforward, independent implementation of model.md with scipy's solve_ivp (RK45).

Written plainly from the equations (pure Python right-hand side, the implicit acceleration solved
by fixed-point iteration, grip/slide and current-limit switches as terminal events, a restart of
the integrator after every switch). It is the baseline of bench/bench_core.py and the cross-check
of test/test_model.py: the compiled core must agree with it.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

G = 9.81


class ReferenceModel:
    def __init__(self, p):
        self.p = p  # a CarParams

    def forces(self, y, mode):
        """Derivatives and the switching quantities at state y = [s, v, wf, wb, I] in mode."""
        p = self.p
        s, v, wf, wb, I = y
        I = max(I, 0.0)
        grip_f, grip_b, sign_f, sign_b, limited = mode
        l = p.l_f + p.l_b
        L = p.L_s + p.L_r
        Rm = p.R_s + p.R_r + p.R_wire
        wm = p.i12 * wb
        if limited:
            I = p.I_max
            u = p.U_brush + Rm * I + p.L_sr * wm * I
            dI = 0.0
            dI_free = (p.U - p.R_batt * I - p.U_brush - Rm * I - p.L_sr * wm * I) / L
        else:
            u = p.U - p.R_batt * I
            dI = (u - p.U_brush - Rm * I - p.L_sr * wm * I) / L
            if I <= 0 and dI < 0:
                dI = 0.0
            dI_free = dI
        M_motor = p.L_sr * I * I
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
            if grip_f:
                F_tf = -(p.J_f * a / p.R + Mr_f + Mb_f) / p.R
                alpha_f = a / p.R
            else:
                F_tf = p.mu_c * Fn_f * sign_f
                alpha_f = (-F_tf * p.R - Mr_f - Mb_f) / p.J_f
            if grip_b:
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
        d = np.array([v, a, alpha_f, alpha_b, dI])
        sw = (p.mu_s * Fn_f - abs(F_tf) if grip_f else (p.R * wf - v) * sign_f,
              p.mu_s * Fn_b - abs(F_tb) if grip_b else (p.R * wb - v) * sign_b,
              dI_free if limited else p.I_max - I)
        return d, sw, (F_tf, F_tb)

    def run(self, kind: str, target: float, t_max: float = 60.0, rtol: float = 1e-8, atol: float = 1e-10):
        """Event time of 'speed' (m/s) or 'distance' (m); returns (t_event, n_rhs_evaluations, n_switches)."""
        y = np.zeros(5)
        t = 0.0
        mode = [True, True, 1.0, 1.0, False]
        nfev = 0
        nsw = 0
        idx = 1 if kind == "speed" else 0
        while t < t_max:
            m = tuple(mode)

            def rhs(_t, yy):
                return self.forces(yy, m)[0]

            def ev_target(_t, yy):
                return yy[idx] - target
            ev_target.terminal = True
            ev_target.direction = 1
            evs = [ev_target]
            for k in range(3):
                def g(_t, yy, k=k):
                    return self.forces(yy, m)[1][k]
                g.terminal = True
                g.direction = -1
                evs.append(g)
            if math.isinf(self.p.I_max):
                evs.pop()
            sol = solve_ivp(rhs, (t, t_max), y, method="RK45", rtol=rtol, atol=atol, events=evs)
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
            if k == 2:
                mode[4] = not mode[4]
                if mode[4]:
                    y[4] = self.p.I_max
            elif mode[k]:
                F = self.forces(y, tuple(mode))[2][k]
                mode[k] = False
                mode[2 + k] = 1.0 if F >= 0 else -1.0
            else:
                mode[k] = True
                y[2 + k] = y[1] / self.p.R
                if self.forces(y, tuple(mode))[1][k] < 0:
                    F = self.forces(y, tuple(mode))[2][k]
                    mode[k] = False
                    mode[2 + k] = 1.0 if F >= 0 else -1.0
        return math.nan, nfev, nsw
