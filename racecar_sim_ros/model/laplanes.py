"""The lockstep laps: :func:`lapkernel.run_laps`'s laps, LANES of them stepped together per thread.

:func:`run_laps_lanes` gives what :func:`lapkernel.run_laps` gives (codes, event times, final
states) for the same arguments, to rounding (test/model/test_laplanes.py). It is
:mod:`.lanes`'s lockstep loop with a driver: each lane keeps its own parameter vector q (the car's
parameters and the path slots body.X_*), its driver state (lapdrive.lap_context) and its work
vector, and every step of a lane is

- kernel.advance_with's loop top in the lane: the driver (lapdrive.set_inputs: track lookups,
  controls, path inputs; where an input changed, the step-start derivatives again, as
  lapdrive.drive evaluates them: of all such lanes at once, :func:`_reevaluate`), the run's end
  and budget, the switch functions at the step's start, the step's length (longest_step, the
  launch, the step control); then
- the common step of all lanes at once (lanes.step_lanes, lanes.eval_lanes with the path rows)
  and the scalar step's checks (:func:`_lap_checks`): a step that fails only the energy balance
  (balance.energy_ok with the lap's tolerance X_ETOL) is tried again shorter in the lane, by the
  kernel's own rule (balance.step_control, hold_after_failure: a lap's failed first try holds its
  steps, kernel.W_HOLD in the lane's work vector);
- or one step of the scalar kernel (kernel.advance_with, one step, from the lane's work vector):
  where a switch function turns negative inside the step (grip, limiter, tip-over, the eco
  driver's speed switch X_VSW/X_VDIR), the lap's distance is crossed, the common case does not
  hold (standstill, a sliding axle) or the run ends. It redoes the step from the same state with
  the same step control, so switches, their location, events and step control stay in
  :mod:`.kernel`.

Why: a batch of one lap per thread is bounded by the cores (2.3x one lap on 2 cores);
bench/bench_lap.py prints this batch against single laps and one thread against one lap.
The loop runs on borrowed arrays (:mod:`.borrow`): each lane's driver passes its parameter
vector, driver state and the track through functions that are not inlined, and the reference
counts of those arguments and views were ~1/4 of the batch's time. Each thread runs one block of
LANES lanes; a lane whose lap ends takes the batch's next row from a counter the threads share
(:mod:`.atomic`), so a thread on a busier core takes fewer laps.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from racecar_sim_ros.model.body import (X_BRAKE, X_COS, X_DUTY, X_ETOL, X_HMAX, X_S0, X_SIN, X_VDIR, X_VSW,
                                       X_WORK)
from racecar_sim_ros.model.kernel import (EV_DISTANCE, NAUX, NMODE, NREC, NS, NWORK, R_RUNNING, W_AUX, W_CODE, W_DY,
                                          W_HOLD, W_MD, W_T, W_TEVENT, W_Y, advance_with, close_run, eval_rhs,
                                          hopeless_code, longest_step, step_buffers)
from racecar_sim_ros.model.lanes import (E_AUX, E_BAD, I_T, I_Y, LANES, NEV, NIN, NPH, NQ, at, commit_lanes,
                                         common_start, eval_lanes, put, step_lanes, step_balance_ok, switches_hold,
                                         to_lanes, to_ws, lane_options_ok, put_level)
from racecar_sim_ros.model.balance import hold_after_failure, lap_tolerance, step_control
from racecar_sim_ros.model.atomic import fetch_add
from racecar_sim_ros.model.borrow import borrowed
from racecar_sim_ros.model.lapdrive import ND, lap_context, set_inputs
from racecar_sim_ros.model.lapkernel import NLC, start_lap
from racecar_sim_ros.model.params import G
from racecar_sim_ros.model.rhs import (A_TIP, P_I12, P_JB, P_JF, P_JR, P_LR, P_LS, P_M0, P_MB, P_MF,
                                       P_MUC, P_MUS, S_I, S_S, S_V, S_WB, S_WF)

#: the slots of a lap's parameter vector the driver sets before every step (into the lane's rows)
DRIVEN = (P_MUS, P_MUC, X_SIN, X_COS, X_BRAKE, X_DUTY, X_WORK, X_S0, X_ETOL, X_VSW, X_VDIR, X_HMAX)
#: tries of one step before the kernel gives up on it (kernel.advance_with: R_DIVERGED)
MAX_TRIES = 60
#: no switch budget in a lap (lapkernel.run_lap's)
MAX_SWITCHES = 1 << 40


@njit(inline="always", error_model="numpy")
def _q_to_in(q, IN, l):
    """The driven slots of lane l's parameter vector q into its input rows."""
    for k in DRIVEN:
        put(IN, k, l, q[k])


@njit(inline="always", error_model="numpy")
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


@njit(inline="always", error_model="numpy")
def _energy_ok(IN, Y, OUT, l):
    """balance.energy_ok of lane l's step Y -> OUT (lanes.step_balance_ok), with the path's work in
    the stored energies and the lap's tolerance X_ETOL."""
    return step_balance_ok(IN, Y, OUT, l, _stored(IN, Y, l), _stored(IN, OUT, l), at(IN, X_ETOL, l))


@njit(inline="always", error_model="numpy")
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


@njit(inline="always", error_model="numpy")
def _lane_ready(l, q, IN, DA, T, HCTL, STEP, H, dt, t_end, max_steps):
    """kernel.advance_with's loop top for lane l after its driver: the run's end and budget, the
    switch functions at the step's start, the step's length (into H[l]). Whether the lane takes
    the common step now; else the scalar kernel takes it (its own driver call then changes
    nothing: the driver's inputs are those of this state already)."""
    t = T[l]
    if t >= t_end - 1e-12 or STEP[l] >= max_steps or _fires(IN, DA, l, False):
        return False
    h = min(longest_step(q, dt), 2e-5 + 0.25 * t, HCTL[l])
    if t + h > t_end:
        h = t_end - t
    H[l] = h
    return True


@njit(cache=True, error_model="numpy")
def _reevaluate(lane, run, pend, scratch):
    """The step-start derivatives and outputs of the lanes whose driver changed an input (pend), as
    lapdrive.drive evaluates them: of all lanes at once (lanes.eval_lanes; one evaluation of every
    lane cost less than the scalar rhs.eval_rhs of the ~1/3 of the lanes whose grade changed), by
    rhs.eval_rhs in a lane where the common case does not hold there."""
    IN, Y, DA, DR, T = lane[0], lane[1], lane[2], lane[9], lane[10]
    Q, MD = run[1], run[3]
    ys, dys, auxs = scratch[0], scratch[1], scratch[2]
    for j in range(NS):
        for l in range(LANES):
            IN[(I_Y + j) * LANES + l] = Y[j * LANES + l]
    for l in range(LANES):
        IN[I_T * LANES + l] = T[l]
    eval_lanes(IN, DR, False)
    for l in range(LANES):
        if not pend[l]:
            continue
        if at(DR, E_BAD, l) == 0.0:
            for r in range(NEV):
                put(DA, r, l, at(DR, r, l))
            continue
        for j in range(NS):
            ys[j] = at(Y, j, l)
        eval_rhs(Q[l], T[l], ys, MD[l], ys[:0], ys[:0], dys, auxs)
        for j in range(NS):
            put(DA, j, l, dys[j])
        for j in range(NAUX):
            put(DA, E_AUX + j, l, auxs[j])


@njit(cache=True, error_model="numpy")
def _take_row(l, data, lane, run, flag, track, cfg):
    """Lane l takes the batch's next row (the counter data[3], shared by the threads; flag[0][l] =
    -1 once the rows are all taken) and begins its lap as lapkernel.run_lap does (lapkernel.start_lap:
    the parameter vector q, the work vector; the driver's state)."""
    P, VLO, VHI, NEXT = data
    IN = lane[0]
    WS, Q, DS = run[0], run[1], run[2]
    row, common = flag[0], flag[2]
    S, SIN, KAP, VB = track
    L_track, closed, distance, mode, dt = cfg[0], cfg[1], cfg[2], cfg[3], cfg[4]
    nxt = fetch_add(NEXT, 1)
    if nxt >= P.shape[0]:
        row[l] = -1
        return
    row[l] = nxt
    q = Q[l]
    start_lap(P[nxt], q, WS[l], mode)
    DS[l, :] = lap_context(P[nxt], S, SIN, KAP, VB[nxt], L_track, closed, distance, mode, VLO[nxt], VHI[nxt], dt,
                           np.zeros((0, NLC)))[0]
    for k in range(NQ):
        put(IN, k, l, q[k])
    common[l] = lane_options_ok(P[nxt])


@njit(cache=True, error_model="numpy")
def _finish_row(l, i, run, out):
    """Lane l's lap (row i) has ended (its code in its work vector): its whole balance checked
    (kernel.close_run), its results into the batch's arrays."""
    q, ws = run[1][l], run[0][l]
    codes, times, finals = out
    close_run(q, ws)
    codes[i] = int(ws[W_CODE]); times[i] = ws[W_TEVENT]; finals[i, :] = ws[W_Y:W_Y + NS]


@njit(cache=True, error_model="numpy")
def _scalar_step(l, i, common, run, track, scratch, cfg):
    """One step of the scalar kernel for lane l (row i; its whole lap where it can never take
    common steps); whether its lap has ended."""
    ws, q = run[0][l], run[1][l]
    if ws[W_CODE] != R_RUNNING:
        return True
    S, SIN, KAP, VB = track
    distance, dt, t_max, max_steps = cfg[2], cfg[4], cfg[5], cfg[6]
    ctx = (run[2][l], S, SIN, KAP, VB[i], scratch[3])
    empty, samples, rec = scratch[6], scratch[7], scratch[8]
    return advance_with(q, EV_DISTANCE, distance, t_max, dt, empty, empty, empty, samples, 0.0, rec, 0, ws, max_steps,
                        MAX_SWITCHES, 1 if common else 1 << 62, scratch[4], scratch[5], ctx)


@njit(cache=True, error_model="numpy")
def _ready_lanes(data, lane, run, flag, track, scratch, out, cfg):
    """kernel.advance_with's loop top in each lane with a row: its driver and its step's length, or
    scalar steps until it can take a common step or its lap ends (then it takes the next row); in
    passes until no lane waits for its derivatives at new path inputs (:func:`_reevaluate`).
    Returns the number of lanes that take the common step."""
    IN, Y, DA, T, H, HCTL, STEP = lane[0], lane[1], lane[2], lane[10], lane[11], lane[12], lane[13]
    WS, Q, DS, MD = run
    row, tries, common, inlane, fresh, act, pend = flag
    S, SIN, KAP, VB = track
    dt, t_max, max_steps = cfg[4], cfg[5], cfg[6]
    while True:
        running = 0
        npend = 0
        for l in range(LANES):
            act[l] = False
            while row[l] >= 0:
                if inlane[l] and not fresh[l]:  # (ready, or a failed step tried again shorter)
                    act[l] = True
                    running += 1
                    break
                i = row[l]
                ws = WS[l]
                q = Q[l]
                if not inlane[l] and common[l] and common_start(q, ws, t_max, max_steps, MAX_SWITCHES):
                    to_lanes(ws, l, Y, DA, T, HCTL, STEP, IN)
                    _q_to_in(q, IN, l)
                    MD[l, :] = ws[W_MD:W_MD + NMODE]
                    inlane[l] = True
                    fresh[l] = True
                if inlane[l] and fresh[l]:
                    fresh[l] = False
                    tries[l] = 0
                    changed = set_inputs(q, at(Y, S_S, l), at(Y, S_V, l), MD[l], DS[l], S, SIN, KAP, VB[i])
                    _q_to_in(q, IN, l)
                    if changed:  # (the derivatives at the new inputs: _reevaluate, beside the other lanes')
                        pend[l] = True
                        npend += 1
                        break
                    if not _lane_ready(l, q, IN, DA, T, HCTL, STEP, H, dt, t_max, max_steps):
                        to_ws(ws, l, Y, DA, T, HCTL, STEP)
                        inlane[l] = False
                if inlane[l]:
                    act[l] = True
                    running += 1
                    break
                if _scalar_step(l, i, common[l], run, track, scratch, cfg):
                    _finish_row(l, i, run, out)
                    _take_row(l, data, lane, run, flag, track, cfg)
        if npend == 0:
            return running
        _reevaluate(lane, run, pend, scratch)
        for l in range(LANES):
            if pend[l]:
                pend[l] = False
                if not _lane_ready(l, Q[l], IN, DA, T, HCTL, STEP, H, dt, t_max, max_steps):
                    to_ws(WS[l], l, Y, DA, T, HCTL, STEP)
                    inlane[l] = False


@njit(cache=True, error_model="numpy")
def _after_step(data, lane, run, flag, track, scratch, out, cfg):
    """Each lane after the common step: kept, kernel.advance_with's step control and (every 10th
    step) its hopeless check; failed its energy balance, tried again shorter by the kernel's rule
    (balance.step_control, hold_after_failure); the rest, the scalar kernel's step. A lane whose lap
    ends takes the next row."""
    IN, Y, DA, T, H, HCTL, STEP, ok = lane[0], lane[1], lane[2], lane[10], lane[11], lane[12], lane[13], lane[14]
    WS, Q = run[0], run[1]
    row, tries, inlane, fresh, act = flag[0], flag[1], flag[3], flag[4], flag[5]
    distance, t_max = cfg[2], cfg[5]
    for l in range(LANES):
        if not act[l]:
            continue
        done = False
        lap = lap_tolerance(at(IN, X_ETOL, l))
        if ok[l] > 0.5:
            # (STEP[l] counts the step just kept already)
            HCTL[l] = step_control(True, tries[l] == 0, H[l], HCTL[l], STEP[l] - 1.0 < WS[l, W_HOLD], lap)
            fresh[l] = True
            if int(STEP[l]) % 10 == 0:
                ws = WS[l]
                to_ws(ws, l, Y, DA, T, HCTL, STEP)
                code = hopeless_code(Q[l], EV_DISTANCE, distance, t_max, ws[W_T], ws[W_Y:W_Y + NS],
                                     ws[W_DY:W_DY + NS], ws[W_AUX:W_AUX + NAUX], True)
                if code != R_RUNNING:
                    ws[W_CODE] = code
                    inlane[l] = False
                    done = True
        elif ok[l] == 0.0 and tries[l] + 1 < MAX_TRIES:
            WS[l, W_HOLD] = hold_after_failure(tries[l] == 0, lap, at(IN, X_DUTY, l) > 0.0, STEP[l], WS[l, W_HOLD])
            H[l] = step_control(False, tries[l] == 0, H[l], HCTL[l], False, lap)
            tries[l] += 1
        else:
            to_ws(WS[l], l, Y, DA, T, HCTL, STEP)
            inlane[l] = False
            done = _scalar_step(l, row[l], True, run, track, scratch, cfg)
        if done:
            _finish_row(l, row[l], run, out)
            _take_row(l, data, lane, run, flag, track, cfg)


@njit(cache=True, error_model="numpy")
def _lap_block(data, lane, run, flag, track, scratch, out, cfg):
    """The batch's rows, LANES laps at a time (a lane whose lap ends takes the next row): the loop
    of :func:`_run_lap_block`, on its arrays (borrowed)."""
    P, IN, Y, DA, OUT, E2, E3, E4, EN, PH = data[0], lane[0], lane[1], lane[2], lane[3], lane[4], lane[5], lane[6], \
        lane[7], lane[8]
    T, H, HCTL, STEP, ok = lane[10], lane[11], lane[12], lane[13], lane[14]
    act = flag[5]
    for l in range(LANES):  # lanes without a row compute on the first row's numbers (finite, unused)
        for k in range(P.shape[1]):
            put(IN, k, l, P[0, k])
        put_level(IN, l)
    for l in range(LANES):
        _take_row(l, data, lane, run, flag, track, cfg)
    while True:
        if _ready_lanes(data, lane, run, flag, track, scratch, out, cfg) == 0:
            return
        # the common step of every lane (idle ones compute on their last numbers)
        step_lanes(IN, Y, DA, T, H, E2, E3, E4, OUT, PH, EN, False)
        _lap_checks(IN, Y, OUT, EN, E2, E3, E4, act, cfg[2], ok)
        commit_lanes(ok, Y, OUT, DA, EN, T, H, HCTL, STEP, False)
        _after_step(data, lane, run, flag, track, scratch, out, cfg)


@njit(cache=True, error_model="numpy")
def _run_lap_block(P, NEXT, S, SIN, KAP, VB, L_track, closed, distance, mode, VLO, VHI, dt, t_max, max_steps, codes,
                   times, finals):
    """One thread's lockstep laps: rows of P taken from the shared counter NEXT until none is left.
    A lane's state lives in the lane rows while it takes common steps (flag inlane[l]) and in its
    work vector while the scalar kernel steps it; fresh[l]: its driver has not run for its next
    step yet; tries[l]: the failed tries of its present step; pend[l]: its derivatives wait for the
    new path inputs' (:func:`_reevaluate`).
    The block's arrays, in tuples: lane rows (lanes.py's layout), each lane's run (work vector,
    parameter vector, driver state, modes), flags, the track, scratch vectors."""
    n = NEV * LANES
    lane = (np.zeros(NIN * LANES), np.zeros(NS * LANES), np.zeros(n), np.zeros(NS * LANES), np.zeros(n), np.zeros(n),
            np.zeros(n), np.zeros(n), np.zeros(NPH * LANES), np.zeros(n), np.zeros(LANES), np.zeros(LANES),
            np.zeros(LANES), np.zeros(LANES), np.zeros(LANES))  # IN Y DA OUT E2 E3 E4 EN PH DR T H HCTL STEP ok
    run = (np.zeros((LANES, NWORK)), np.zeros((LANES, NQ)), np.zeros((LANES, ND)), np.zeros((LANES, NMODE)))
    no = np.zeros(LANES, dtype=np.bool_)
    flag = (np.full(LANES, -1), np.zeros(LANES, np.int64), no.copy(), no.copy(), no.copy(), no.copy(), no.copy())
    buf, keep = step_buffers()  # the scalar steps' scratch vectors, made once per block
    scratch = (np.zeros(NS), np.zeros(NS), np.zeros(NAUX), np.zeros((0, NLC)), buf, keep, np.zeros(0), np.zeros((0, 4)),
               np.zeros((1, NREC)))  # ys dys auxs no_rows buf keep empty samples rec
    cfg = (L_track, closed, distance, mode, dt, t_max, max_steps)
    # the loop works on borrowed arrays: without them, the reference counts of the views and
    # arguments of every lane's driver were ~1/4 of the batch's time (model/borrow.py); the
    # threads share the track and the rows' braking curves (borrowed: no counter to contend for)
    _lap_block(borrowed((P, VLO, VHI, NEXT)), borrowed(lane), borrowed(run), borrowed(flag),
               borrowed((S, SIN, KAP, VB)), borrowed(scratch), borrowed((codes, times, finals)), cfg)


@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def run_laps_lanes(P, S, SIN, KAP, VB, L_track, closed, distance, mode, VLO, VHI, dt, t_max, max_steps, n_threads):
    """lapkernel.run_laps in lockstep: one block per thread (n_threads: numba's thread count, passed
    in; fewer where there are fewer than LANES rows a thread), LANES laps in flight per block, the
    rows taken from one counter the blocks share (atomic.fetch_add: a thread on a busier core takes
    fewer laps). Returns (codes, event times, final states)."""
    n = P.shape[0]
    codes = np.zeros(n, dtype=np.int64)
    times = np.zeros(n)
    finals = np.zeros((n, NS))
    NEXT = np.zeros(1, dtype=np.int64)
    nb = max(1, min(n_threads, n // LANES))
    for b in prange(nb):
        _run_lap_block(P, NEXT, S, SIN, KAP, VB, L_track, closed, distance, mode, VLO, VHI, dt, t_max, max_steps,
                       codes, times, finals)
    return codes, times, finals
