"""The lockstep laps: :func:`lapkernel.run_laps`'s laps, LANES of them stepped together per thread.

:func:`run_laps_lanes` gives what :func:`lapkernel.run_laps` gives (codes, event times, final
states) for the same arguments, to rounding (test/model/test_laplanes.py). It is
:mod:`.lanes`'s lockstep loop with a driver: each lane keeps its own parameter vector q (the car's
parameters and the path slots body.X_*), its driver state (lapdrive.lap_context) and its work
vector, and every step of a lane is

- kernel.advance_with's loop top in the lane: the driver (lapdrive.set_inputs: track lookups,
  controls, path inputs; where an input changed, the step-start derivatives again by
  rhs.eval_rhs, as lapdrive.drive does), the run's end and budget, the switch functions at the
  step's start, the step's length (longest_step, the launch, the step control); then
- the common step of all lanes at once (lanes.step_lanes, lanes.eval_lanes with the path rows)
  and the scalar step's checks (:func:`_lap_checks`): a step that fails only the energy balance
  (balance.energy_ok with the lap's tolerance X_ETOL) is tried again shorter in the lane, by the
  kernel's own rule (balance.step_control: a lap's failed first try holds its steps, kernel.W_HOLD
  in the lane's work vector);
- or one step of the scalar kernel (kernel.advance_with, one step, from the lane's work vector):
  where a switch function turns negative inside the step (grip, limiter, tip-over, the eco
  driver's speed switch X_VSW/X_VDIR), the lap's distance is crossed, the common case does not
  hold (standstill, a sliding axle) or the run ends. It redoes the step from the same state with
  the same step control, so switches, their location, events and step control stay in
  :mod:`.kernel`.

Why: a batch of one lap per thread is bounded by the cores (2.3x one lap on 2 cores);
bench/bench_lap.py prints this batch against single laps and one thread against one lap.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from racecar_sim_ros.model.body import (X_BRAKE, X_COS, X_DUTY, X_ETOL, X_HMAX, X_S0, X_SIN, X_VDIR, X_VSW,
                                       X_WORK)
from racecar_sim_ros.model.kernel import (ENERGY_TOL, EV_DISTANCE, M_EXP4, NAUX, NMODE, NREC, NS, NWORK, R_RUNNING,
                                          W_AUX, W_CODE, W_DY, W_HOLD, W_MD, W_METHOD, W_T, W_TEVENT, W_Y, advance_with,
                                          begin, close_run, eval_rhs, hopeless_code, longest_step, step_buffers)
from racecar_sim_ros.model.lanes import (E_AUX, E_BAD, LANES, NEV, NIN, NPH,
                                         NQ, at, blocks, commit_lanes, common_start, put, step_lanes,
                                         step_balance_ok, switches_hold, to_lanes, to_ws, lane_options_ok, put_level)
from racecar_sim_ros.model.balance import LAP_HOLD_STEPS, step_control
from racecar_sim_ros.model.lapdrive import ECO, LAP_ENERGY_TOL, ND, lap_context, set_inputs
from racecar_sim_ros.model.lapkernel import NLC
from racecar_sim_ros.model.params import G
from racecar_sim_ros.model.rhs import (A_TIP, P_I12, P_JB, P_JF, P_JR, P_LR, P_LS, P_M0, P_MB, P_MF,
                                       P_MUC, P_MUS, S_I, S_S, S_V, S_WB, S_WF)

#: the slots of a lap's parameter vector the driver sets before every step (into the lane's rows)
DRIVEN = (P_MUS, P_MUC, X_SIN, X_COS, X_BRAKE, X_DUTY, X_WORK, X_S0, X_ETOL, X_VSW, X_VDIR, X_HMAX)
#: tries of one step before the kernel gives up on it (kernel.advance_with: R_DIVERGED)
MAX_TRIES = 60
#: the fewest laps a block is given while there are more laps than threads x LANES (lanes.blocks): a
#: block's last round leaves lanes idle while its longest laps finish (256 laps in 4 blocks of 64:
#: 3.7x single laps; in 2 of 128: 4.0x)
LAP_ROWS_PER_BLOCK = 8 * LANES
#: no switch budget in a lap (lapkernel.run_lap's)
MAX_SWITCHES = 1 << 40


@njit(cache=True, error_model="numpy")
def _q_to_in(q, IN, l):
    """The driven slots of lane l's parameter vector q into its input rows."""
    for k in DRIVEN:
        put(IN, k, l, q[k])


@njit(cache=True, error_model="numpy")
def _stored(IN, Y, l):
    """rhs.stored_energy of lane l's state in rows Y, its arithmetic (the model.md options), with
    the path's work (body.path_work)."""
    i12 = at(IN, P_I12, l)
    mtot = at(IN, P_M0, l) + at(IN, P_MF, l) + at(IN, P_MB, l)
    v = at(Y, S_V, l); wf = at(Y, S_WF, l); wb = at(Y, S_WB, l); I = at(Y, S_I, l)
    st = 0.5 * (mtot * v * v + at(IN, P_JF, l) * wf * wf + (at(IN, P_JB, l) + at(IN, P_JR, l) * i12 * i12) * wb * wb
                + (at(IN, P_LS, l) + at(IN, P_LR, l)) * I * I)
    return st + (at(IN, X_WORK, l) + (mtot * G * at(IN, X_SIN, l) + at(IN, X_BRAKE, l))
                 * (at(Y, S_S, l) - at(IN, X_S0, l)))


@njit(cache=True, error_model="numpy")
def _energy_ok(IN, Y, OUT, l):
    """balance.energy_ok of lane l's step Y -> OUT (lanes.step_balance_ok), with the path's work in
    the stored energies and the lap's tolerance X_ETOL."""
    return step_balance_ok(IN, Y, OUT, l, _stored(IN, Y, l), _stored(IN, OUT, l), at(IN, X_ETOL, l))


@njit(cache=True, error_model="numpy")
def _fires(IN, A, l, inside):
    """Whether a switch function of lane l (switching.switch_g of GRIP, GRIP, FREE/LIMITED) is
    negative at the outputs in rows A; inside a step also the tip-over margin and the path's
    speed switch (body.X_VSW, X_VDIR)."""
    if not switches_hold(IN, A, l):
        return True
    if not inside:
        return False
    vdir = at(IN, X_VDIR, l)
    return at(A, E_AUX + A_TIP, l) < 0.0 or (vdir != 0.0 and vdir * (at(IN, X_VSW, l) - at(A, E_AUX + 2, l)) < 0.0)


@njit(cache=True, error_model="numpy")
def _lap_checks(IN, Y, OUT, EN, E2, E3, E4, act, distance, ok):
    """ok[l] of lane l's common step Y -> OUT: 1 kept (as kernel.advance_with keeps it), 0 the
    energy balance fails (the kernel halves the step), -1 the scalar kernel redoes it (the common
    case failed at a stage, a switch fires inside it, it crosses the lap's distance; an idle lane)."""
    for l in range(LANES):
        if not act[l] or at(E2, E_BAD, l) + at(E3, E_BAD, l) + at(E4, E_BAD, l) + at(EN, E_BAD, l) != 0.0:
            ok[l] = -1.0
        elif not _energy_ok(IN, Y, OUT, l):
            ok[l] = 0.0
        elif _fires(IN, EN, l, True) or (at(OUT, S_S, l) >= distance and at(Y, S_S, l) < distance):
            ok[l] = -1.0
        else:
            ok[l] = 1.0


@njit(cache=True, error_model="numpy")
def _drive_lane(l, q, md, ctx, IN, Y, DA, T, HCTL, STEP, H, ys, dys, auxs, dt, t_end, max_steps):
    """kernel.advance_with's loop top for lane l (its state in the lane rows): the driver, the run's
    end and budget, the switch functions at the step's start, the step's length (into H[l]).
    Whether the lane takes the common step now; else the scalar kernel takes it (its own driver
    call then changes nothing: the driver's inputs are those of this state already)."""
    D, S, SIN, KAP, VB, _ = ctx
    changed = set_inputs(q, at(Y, S_S, l), at(Y, S_V, l), md, D, S, SIN, KAP, VB)
    _q_to_in(q, IN, l)
    if changed:  # the derivatives and outputs at the new path inputs, as lapdrive.drive evaluates them
        for j in range(NS):
            ys[j] = at(Y, j, l)
        eval_rhs(q, T[l], ys, md, S[:0], S[:0], dys, auxs)
        for j in range(NS):
            put(DA, j, l, dys[j])
        for j in range(NAUX):
            put(DA, E_AUX + j, l, auxs[j])
    t = T[l]
    if t >= t_end - 1e-12 or STEP[l] >= max_steps or _fires(IN, DA, l, False):
        return False
    h = min(longest_step(q, dt), 2e-5 + 0.25 * t, HCTL[l])
    if t + h > t_end:
        h = t_end - t
    H[l] = h
    return True


@njit(cache=True, error_model="numpy")
def _take_row(P, l, nxt, lo, hi, row, common, Q, WS, DS, IN, S, SIN, KAP, VB, L_track, closed, distance, mode, VLO,
              VHI, dt):
    """Lane l takes row nxt of block lo..hi-1 (VB: its rows' braking curves; row[l] = -1 once the
    block's rows are all taken) and
    begins its lap as lapkernel.run_lap does: the parameter vector q (the level road at full
    throttle, the lap's energy tolerance as run_lap sets it), the work
    vector, the driver's state. Returns the next row."""
    if nxt >= hi:
        row[l] = -1
        return nxt + 1
    row[l] = nxt
    n = P.shape[1]
    q = Q[l]
    q[:] = 0.0
    q[:n] = P[nxt]
    q[X_COS] = 1.0; q[X_DUTY] = 1.0; q[X_ETOL] = LAP_ENERGY_TOL if mode == ECO else ENERGY_TOL
    empty = np.zeros(0)
    begin(q, empty, empty, empty, np.zeros((0, 4)), np.zeros((1, NREC)), 0, WS[l])
    WS[l, W_METHOD] = M_EXP4
    DS[l, :] = lap_context(P[nxt], S, SIN, KAP, VB[nxt - lo], L_track, closed, distance, mode, VLO[nxt], VHI[nxt], dt,
                           np.zeros((0, NLC)))[0]
    for k in range(NQ):
        put(IN, k, l, q[k])
    common[l] = lane_options_ok(P[nxt])
    return nxt + 1


@njit(cache=True, error_model="numpy")
def _finish_row(q, ws, i, codes, times, finals):
    """A lane's lap has ended (its code in ws): its whole balance checked (kernel.close_run), its
    results into the batch's arrays."""
    close_run(q, ws)
    codes[i] = int(ws[W_CODE]); times[i] = ws[W_TEVENT]; finals[i, :] = ws[W_Y:W_Y + NS]


@njit(cache=True, error_model="numpy")
def _scalar_step(q, ws, ctx, common, distance, t_max, dt, max_steps, buf, keep):
    """One step of the scalar kernel for a lane (its whole lap where it can never take common
    steps); whether its lap has ended."""
    if ws[W_CODE] != R_RUNNING:
        return True
    empty = np.zeros(0)
    return advance_with(q, EV_DISTANCE, distance, t_max, dt, empty, empty, empty, np.zeros((0, 4)), 0.0,
                        np.zeros((1, NREC)), 0, ws, max_steps, MAX_SWITCHES, 1 if common else 1 << 62, buf, keep, ctx)


@njit(cache=True, error_model="numpy")
def _run_lap_block(P, lo, hi, S, SIN, KAP, VB, L_track, closed, distance, mode, VLO, VHI, dt, t_max, max_steps,
                   codes, times, finals):
    """Rows lo..hi-1 of P, LANES laps at a time (a lane whose lap ends takes the next row). A lane's
    state lives in the lane rows while it takes common steps (inlane[l]) and in its work vector
    while the scalar kernel steps it; fresh[l]: its driver has not run for its next step yet;
    tries[l]: the failed tries of its present step."""
    WS = np.zeros((LANES, NWORK)); Q = np.zeros((LANES, NQ)); DS = np.zeros((LANES, ND)); MD = np.zeros((LANES, NMODE))
    row = np.full(LANES, -1); common = np.zeros(LANES, dtype=np.bool_); inlane = np.zeros(LANES, dtype=np.bool_)
    fresh = np.zeros(LANES, dtype=np.bool_); act = np.zeros(LANES, dtype=np.bool_); tries = np.zeros(LANES, np.int64)
    IN = np.zeros(NIN * LANES); Y = np.zeros(NS * LANES); DA = np.zeros(NEV * LANES); OUT = np.zeros(NS * LANES)
    E2 = np.zeros(NEV * LANES); E3 = np.zeros(NEV * LANES); E4 = np.zeros(NEV * LANES); EN = np.zeros(NEV * LANES)
    PH = np.zeros(NPH * LANES); T = np.zeros(LANES); H = np.zeros(LANES); HCTL = np.zeros(LANES)
    STEP = np.zeros(LANES); ok = np.zeros(LANES)
    ys = np.zeros(NS); dys = np.zeros(NS); auxs = np.zeros(NAUX); no_rows = np.zeros((0, NLC))
    buf, keep = step_buffers()  # the scalar steps' scratch vectors, made once per block
    # the block's own copies of the track and of its rows' braking curves: every step makes views of
    # them (the driver's context), whose reference counts, on arrays shared by the threads, made
    # the threads contend for their counters (2 threads: 1.2x one)
    S = S.copy(); SIN = SIN.copy(); KAP = KAP.copy(); VB = VB[lo:hi].copy()
    for l in range(LANES):  # lanes without a row compute on the first row's numbers (finite, unused)
        for k in range(P.shape[1]):
            put(IN, k, l, P[lo, k])
        put_level(IN, l)
    nxt = lo
    for l in range(LANES):
        nxt = _take_row(P, l, nxt, lo, hi, row, common, Q, WS, DS, IN, S, SIN, KAP, VB, L_track, closed, distance, mode,
                        VLO, VHI, dt)
    while True:
        # --- each lane: its driver and its step's length, or scalar steps until it can take one or ends ---
        running = 0
        for l in range(LANES):
            act[l] = False
            while row[l] >= 0:
                if inlane[l] and not fresh[l]:  # (a halved step, tried again)
                    act[l] = True
                    running += 1
                    break
                i = row[l]
                ws = WS[l]
                q = Q[l]
                ctx = (DS[l], S, SIN, KAP, VB[i - lo], no_rows)
                if not inlane[l] and common[l] and common_start(q, ws, t_max, max_steps, MAX_SWITCHES):
                    to_lanes(ws, l, Y, DA, T, HCTL, STEP, IN)
                    _q_to_in(q, IN, l)
                    MD[l, :] = ws[W_MD:W_MD + NMODE]
                    inlane[l] = True
                    fresh[l] = True
                if inlane[l] and fresh[l]:
                    fresh[l] = False
                    tries[l] = 0
                    if not _drive_lane(l, q, MD[l], ctx, IN, Y, DA, T, HCTL, STEP, H, ys, dys, auxs, dt, t_max,
                                       max_steps):
                        to_ws(ws, l, Y, DA, T, HCTL, STEP)
                        inlane[l] = False
                if inlane[l]:
                    act[l] = True
                    running += 1
                    break
                if _scalar_step(q, ws, ctx, common[l], distance, t_max, dt, max_steps, buf, keep):
                    _finish_row(q, ws, i, codes, times, finals)
                    nxt = _take_row(P, l, nxt, lo, hi, row, common, Q, WS, DS, IN, S, SIN, KAP, VB, L_track, closed,
                                    distance, mode, VLO, VHI, dt)
        if running == 0:
            break
        # --- the common step of every lane (idle ones compute on their last numbers) ---
        step_lanes(IN, Y, DA, T, H, E2, E3, E4, OUT, PH, EN, False)
        _lap_checks(IN, Y, OUT, EN, E2, E3, E4, act, distance, ok)
        commit_lanes(ok, Y, OUT, DA, EN, T, H, HCTL, STEP, False)
        # --- kept: the step control and the hopeless check; failed: tried again; the rest: scalar ---
        for l in range(LANES):
            if not act[l]:
                continue
            done = False
            if ok[l] > 0.5:
                # (kernel.advance_with's step control; STEP[l] counts the step just kept already)
                HCTL[l] = step_control(True, tries[l] == 0, H[l], HCTL[l], STEP[l] - 1.0 < WS[l, W_HOLD],
                                       at(IN, X_ETOL, l) < ENERGY_TOL)
                fresh[l] = True
                if int(STEP[l]) % 10 == 0:
                    ws = WS[l]
                    q = Q[l]
                    to_ws(ws, l, Y, DA, T, HCTL, STEP)
                    code = hopeless_code(q, EV_DISTANCE, distance, t_max, ws[W_T], ws[W_Y:W_Y + NS],
                                         ws[W_DY:W_DY + NS], ws[W_AUX:W_AUX + NAUX], True)
                    if code != R_RUNNING:
                        ws[W_CODE] = code
                        inlane[l] = False
                        done = True
            elif ok[l] == 0.0 and tries[l] + 1 < MAX_TRIES:
                lap = at(IN, X_ETOL, l) < ENERGY_TOL
                if tries[l] == 0 and lap and at(IN, X_DUTY, l) > 0.0:
                    WS[l, W_HOLD] = STEP[l] + LAP_HOLD_STEPS
                H[l] = step_control(False, tries[l] == 0, H[l], HCTL[l], False, lap)
                tries[l] += 1
            else:
                to_ws(WS[l], l, Y, DA, T, HCTL, STEP)
                inlane[l] = False
                ctx = (DS[l], S, SIN, KAP, VB[row[l] - lo], no_rows)
                done = _scalar_step(Q[l], WS[l], ctx, True, distance, t_max, dt, max_steps, buf, keep)
            if done:
                _finish_row(Q[l], WS[l], row[l], codes, times, finals)
                nxt = _take_row(P, l, nxt, lo, hi, row, common, Q, WS, DS, IN, S, SIN, KAP, VB, L_track, closed,
                                distance, mode, VLO, VHI, dt)


@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def run_laps_lanes(P, S, SIN, KAP, VB, L_track, closed, distance, mode, VLO, VHI, dt, t_max, max_steps, n_threads):
    """lapkernel.run_laps in lockstep: blocks of rows in parallel (n_threads: numba's thread count,
    passed in; blocks as lanes.integrate_batch_lanes makes them), LANES laps in flight per block.
    Returns (codes, event times, final states)."""
    n = P.shape[0]
    codes = np.zeros(n, dtype=np.int64)
    times = np.zeros(n)
    finals = np.zeros((n, NS))
    nb, per = blocks(n, n_threads, LAP_ROWS_PER_BLOCK)
    for b in prange(nb):
        lo = b * per
        hi = min(n, lo + per)
        if lo < hi:
            _run_lap_block(P, lo, hi, S, SIN, KAP, VB, L_track, closed, distance, mode, VLO, VHI, dt, t_max,
                           max_steps, codes, times, finals)
    return codes, times, finals
