"""The energy balance's checks: of one step (the integrator keeps a step only where it balances, and
takes the next step's length from it: :func:`step_control`) and of a whole run.

A step balances where supplied = stored + lost to within ENERGY_TOL of the energy it moves (a
lap's own tolerance: body.step_energy_tol) and no loss falls; a run closes where its whole balance
does to BALANCE_TOL with every loss >= 0. The kernel and the lockstep laps share the step control
(its functions are inlined into their callers: the lockstep laps run them in every lane at every step).
"""
from __future__ import annotations

import math

from numba import njit

from racecar_sim_ros.model.body import step_energy_tol
from racecar_sim_ros.model.rhs import P_ETA, S_E, stored_energy

#: relative energy residual allowed in one step (the default car stays below 2e-4 at its launch)
ENERGY_TOL = 1e-3


@njit(cache=True, error_model="numpy")
def energy_ok(p, y0, y1):
    """Whether the step y0 -> y1 keeps the energy balance: supplied = stored + lost, to within
    ENERGY_TOL of the energy it moves (a lap's own tolerance: body.step_energy_tol; plus
    rounding), and no loss falls by more than ENERGY_TOL of
    it (a stiff step can balance a negative loss against stored energy it invented: issue 24's
    slip curve; the chain's loss is negative by definition where eta > 1, the screen's +5 % of
    Table 1's 0.97 in a matrix row). False for non-finite states."""
    dE = y1[S_E] - y0[S_E]
    st1 = stored_energy(p, y1)
    ds = st1 - stored_energy(p, y0)
    res = dE - ds
    act = abs(dE) + abs(ds)
    fall = 0.0
    for j in range(6, 14):  # E_ohmic .. E_slip
        d = y1[j] - y0[j]
        res -= d
        act += abs(d)
        if j != 9 or p[P_ETA] <= 1.0:
            fall = min(fall, d)
    tol = step_energy_tol(p, ENERGY_TOL)
    return math.isfinite(act) and abs(res) <= tol * act + 1e-12 * (abs(y1[S_E]) + st1) \
        and fall >= -ENERGY_TOL * act


#: a lap's step control (a step tolerance below ENERGY_TOL, body.step_energy_tol) after a failed
#: first try: the retry is LAP_RETRY of it (for a try grown by 1.25 from a kept length: that length
#: again), and while the motor is driven the next LAP_HOLD_STEPS kept steps do not grow. An eco
#: burn's steps are bound by the lap's tolerance: growing by 1.25 after every kept step and halving
#: after every failed one, they ran a saw tooth between 0.45 and 0.9 of the longest step that
#: balances, with a failed try every fifth step (eco loop: 1354 failed tries a lap; 8 held steps:
#: slower through a burn's current rise, 3 no better than 4)
LAP_RETRY = 0.8
LAP_HOLD_STEPS = 4


@njit(inline="always", cache=True, error_model="numpy")
def step_control(ok, first, h, h_ctl, held=False, lap=False):
    """The step control after a try of length h: a kept step's next step control (a first try lets
    the next grow by 1.25, unless held; a kept retry sets it to its length), or a failed step's next
    try (half; a lap's failed first try: LAP_RETRY of it).
    (A continuous control from the residual's order took the eco loop from 7725 to 6901 steps,
    but its step lengths carry the residual's rounding, so the lockstep laps, whose arithmetic is
    the kernel's only to rounding, parted from the kernel's laps by 1.6e-7 over a lap; a control
    from the residual quantised to 2^(1/4) parted them as far.)"""
    if ok:
        if not first:
            return h
        return h_ctl if held else h_ctl * 1.25
    return (LAP_RETRY if first and lap else 0.5) * h


@njit(inline="always", cache=True, error_model="numpy")
def lap_tolerance(tol):
    """Whether a step's energy tolerance tol is a lap's own (below the straight runs' ENERGY_TOL):
    then the lap's step control applies (:func:`step_control`'s lap, :func:`hold_after_failure`)."""
    return tol < ENERGY_TOL


@njit(inline="always", cache=True, error_model="numpy")
def hold_after_failure(first, lap, driven, step, hold):
    """The step count before which a lap's step control does not grow (kernel.W_HOLD) after a failed
    try, step: the steps kept so far. A lap's failed first try while the motor is driven (the lap's
    tolerance binds there: a step grown again fails again) holds the next LAP_HOLD_STEPS steps;
    else hold stays."""
    if first and lap and driven:
        return step + LAP_HOLD_STEPS
    return hold


#: relative error of the whole run's balance (stored + lost against supplied) a finished run may
#: have; beyond it, or with a loss below zero, the run ends with R_UNBALANCED instead of its code
BALANCE_TOL = 1e-3


@njit(cache=True, error_model="numpy")
def run_balance_ok(p, y):
    """Whether state y (from standstill at t = 0) closes the whole run's energy balance: every
    loss >= 0 (to rounding; the chain's where eta <= 1, see :func:`energy_ok`) and |supplied - stored - lost| <= BALANCE_TOL of the supplied energy
    (plus 1e-12 of the energies, rounding; a car that drew nothing closes with nothing lost)."""
    E = y[S_E]
    st = stored_energy(p, y)
    lost = 0.0
    for j in range(6, 14):
        if not (y[j] >= -1e-12 * (abs(E) + st)) and (j != 9 or p[P_ETA] <= 1.0):
            return False
        lost += y[j]
    res = E - st - lost
    return math.isfinite(res) and abs(res) <= BALANCE_TOL * abs(E) + 1e-12 * (abs(E) + st + lost)
