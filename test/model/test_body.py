"""The rate and output slots of model/body.py's writers, by name, in both callers.

rhs.eval_rhs and the lane evaluation (lanes.eval_lanes) write their slots through the same writers,
so comparing the two cannot catch a slot that both put in the wrong place. Here every slot is
checked against its own definition (model.md), from the state, the parameters and the other named
outputs: a swapped or misplaced slot fails by name.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from racecar_sim_ros.model import kernel as K
from racecar_sim_ros.model import lanes as LN
from racecar_sim_ros.model import load_car
from racecar_sim_ros.model.params import IDX, G
from racecar_sim_ros.model.rhs import A_TIP, OUTPUT_NAMES, STATE_NAMES

CAR = load_car().params.as_array()


def check_slots(p, t, y, dy, aux, *, limited: bool, sliding_b: bool):
    """Every named rate and output of (dy, aux) at state y against its definition."""
    o = dict(zip(OUTPUT_NAMES, aux))
    r = dict(zip(STATE_NAMES, dy))
    par = {k: p[i] for k, i in IDX.items()}
    close = lambda a, b, name: np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9, err_msg=name)  # noqa: E731
    for k, j in (("t", None), ("s", K.S_S), ("v", K.S_V), ("omega_f", K.S_WF), ("omega_b", K.S_WB),
                 ("E_cons", K.S_E)):
        close(o[k], t if j is None else y[j], k)
    v, wf, wb = y[K.S_V], y[K.S_WF], y[K.S_WB]
    close(o["I"], par["I_max"] if limited else y[K.S_I], "I")
    I = o["I"]
    close(o["current_limited"], 1.0 if limited else 0.0, "current_limited")
    close(o["sliding_f"], 0.0, "sliding_f")
    close(o["sliding_b"], 1.0 if sliding_b else 0.0, "sliding_b")
    close(o["stuck"], 0.0, "stuck")
    close(o["slip_f"], par["R"] * wf - v, "slip_f")
    close(o["slip_b"], par["R"] * wb - v, "slip_b")
    close(o["F_air"], 0.5 * par["rho_air"] * par["C"] * par["A"] * v * abs(v), "F_air")
    close(o["omega_motor"], par["i12"] * wb, "omega_motor")
    close(o["M_motor"], par["L_sr"] * I * I, "M_motor")
    close(o["F_nf"], o["N_f"] + par["m_f"] * G, "F_nf")
    close(o["F_nb"], o["N_b"] + par["m_b"] * G, "F_nb")
    close(o["T_f"], o["F_tf"] - par["m_f"] * o["a"], "T_f")
    close(o["T_b"], o["F_tb"] - par["m_b"] * o["a"], "T_b")
    close(o["M_roll_f"], par["mu_roll_f"] * o["F_nf"] * par["R"], "M_roll_f")
    close(o["M_roll_b"], par["mu_roll_b"] * o["F_nb"] * par["R"], "M_roll_b")
    half_d_mu = 0.5 * par["d"] * par["mu_bearing"]
    np.testing.assert_allclose(o["M_bear_f"], half_d_mu * math.hypot(o["T_f"], o["N_f"]), rtol=1e-8, err_msg="M_bear_f")
    np.testing.assert_allclose(o["M_bear_b"], half_d_mu * math.hypot(o["T_b"], o["N_b"]), rtol=1e-8, err_msg="M_bear_b")
    mtot = par["m0"] + par["m_f"] + par["m_b"]
    np.testing.assert_allclose(mtot * o["a"], o["F_tf"] + o["F_tb"] - o["F_air"], rtol=1e-9, atol=1e-9, err_msg="a")
    close(o["U_batt"], par["U"] - par["R_batt"] * o["I_batt"], "U_batt")
    if not limited:
        close(o["I_batt"], I, "I_batt")
        close(o["U_term"], o["U_batt"], "U_term")
        close(o["dI_dt_free"], o["dI_dt"], "dI_dt_free")
    else:
        close(o["dI_dt"], 0.0, "dI_dt")
        close(o["U_term"] * I, o["U_batt"] * o["I_batt"], "U_term")  # the ideal chopper passes the power
    close(aux[A_TIP], min(o["F_nf"], o["F_nb"]), "tip-over margin")
    # the rates
    close(r["s"], v, "ds/dt")
    close(r["v"], o["a"], "dv/dt")
    close(r["omega_f"], o["alpha_f"], "domega_f/dt")
    close(r["omega_b"], o["alpha_b"], "domega_b/dt")
    close(r["I"], o["dI_dt"], "dI/dt")
    close(r["E_cons"], o["U_term"] * I, "dE_cons/dt")
    close(r["E_ohmic"], (par["R_s"] + par["R_r"] + par["R_wire"]) * I * I, "dE_ohmic/dt")
    close(r["E_brush"], par["U_brush"] * I, "dE_brush/dt")
    wmp = max(o["omega_motor"], 0.0)
    close(r["E_res"], par["M_res"] * wmp, "dE_res/dt")
    etaJ = par["eta_rotor"] * par["eta"] + 1.0 - par["eta_rotor"]
    chain = ((1.0 - par["eta"]) * (o["M_motor"] - par["M_res"])
             - (1.0 - etaJ) * par["J_r"] * par["i12"] * o["alpha_b"]) * wmp
    close(r["E_chain"], chain, "dE_chain/dt")
    close(r["E_roll"], o["M_roll_f"] * max(wf, 0.0) + o["M_roll_b"] * max(wb, 0.0), "dE_roll/dt")
    close(r["E_bear"], o["M_bear_f"] * max(wf, 0.0) + o["M_bear_b"] * max(wb, 0.0), "dE_bear/dt")
    close(r["E_air"], o["F_air"] * v, "dE_air/dt")
    close(r["E_slip"], o["F_tb"] * o["slip_b"] if sliding_b else 0.0, "dE_slip/dt")
    close(r["E_batt"], par["R_batt"] * o["I_batt"] ** 2, "dE_batt/dt")


def state(v, I, slip_b=0.0, s=12.0, E=4e3):
    y = np.zeros(K.NS)
    y[K.S_S] = s; y[K.S_V] = v; y[K.S_WF] = v / CAR[K.P_R]; y[K.S_WB] = (v + slip_b) / CAR[K.P_R]
    y[K.S_I] = I; y[K.S_E] = E
    return y


@pytest.mark.parametrize("limited", [False, True])
@pytest.mark.parametrize("sliding_b", [False, True])
def test_each_slot_of_the_scalar_right_hand_side_holds_its_quantity(limited, sliding_b):
    y = state(2.0 if limited else 6.0, 120.0, slip_b=0.8 if sliding_b else 0.0)  # (the limiter holds at low speed)
    md = np.zeros(K.NMODE)
    K.initial_modes(CAR, md)
    md[1] = 1.0 if sliding_b else 0.0
    md[3] = 1.0
    md[4] = K.LIMITED if limited else K.FREE
    if limited:
        y[K.S_I] = CAR[K.P_IMAX]
    dy = np.zeros(K.NS); aux = np.zeros(K.NAUX)
    K.eval_rhs(CAR, 1.5, y, md, np.zeros(0), np.zeros(0), dy, aux)
    check_slots(CAR, 1.5, y, dy, aux, limited=limited, sliding_b=sliding_b)


@pytest.mark.parametrize("level", [True, False])  # a straight batch's lanes, a lap's (the level road in its rows)
@pytest.mark.parametrize("limited", [False, True])
def test_each_slot_of_the_lane_evaluation_holds_its_quantity(limited, level):
    y = state(2.0, CAR[K.P_IMAX]) if limited else state(6.0, 120.0)
    IN = np.zeros(LN.NIN * LN.LANES); E = np.zeros(LN.NEV * LN.LANES)
    for l in range(LN.LANES):
        IN[l::LN.LANES][:LN.NPAR] = CAR
        LN.put_level(IN, l)
        IN[(LN.I_Y * LN.LANES + l)::LN.LANES][:K.NS] = y
        IN[LN.I_T * LN.LANES + l] = 1.5
        IN[LN.I_LIM * LN.LANES + l] = 1.0 if limited else 0.0
    LN.eval_lanes(IN, E, level)
    lane = E[5::LN.LANES]
    assert lane[LN.E_BAD] == 0.0
    check_slots(CAR, 1.5, y, lane[:K.NS], lane[LN.E_AUX:LN.E_AUX + K.NAUX], limited=limited, sliding_b=False)
