"""Laps (model/laps.py, model/lapkernel.py; issue 28): the physics along a track.

A straight level track gives today's 100 m run; a circle's corner speed is sqrt(mu*g*R); a climb
of h is m*g*h of work against the grade; the lap's energy balance (battery = kinetic + potential
+ every loss + brakes) closes; the speed trace stays under, meets and brakes onto the limits of a
forward-backward quasi-steady-state calculation written here from the track's geometry alone (it
imports nothing of the lap code).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from racecar_sim_ros.model import Event, load_car, simulate
from racecar_sim_ros.model.laps import Driver, simulate_lap, speed_limits
from racecar_sim_ros.model.track import track_from_dict

CAR = load_car().params
G = 9.81
MTOT = CAR.m0 + CAR.m_f + CAR.m_b


def test_a_straight_level_track_reproduces_the_100_m_run():
    lap = simulate_lap(CAR, track_from_dict({"segments": [{"straight_m": 100}]}, "straight"))
    run = simulate(CAR, Event.distance(100))
    assert lap.reached and run.reached
    assert abs(lap.time - run.event_time) <= 1e-9
    assert lap.final_state["E_cons"] == pytest.approx(run.final_state["E_cons"], rel=1e-9)


@pytest.mark.parametrize("R", [5.0, 20.0, 80.0])
def test_the_corner_speed_of_a_level_circle_is_sqrt_mu_g_r(R):
    circle = track_from_dict({"closed": True, "segments": [{"arc_radius_m": R, "angle_deg": 360}]}, "circle")
    corner, braking = speed_limits(circle, CAR)
    np.testing.assert_allclose(corner, math.sqrt(CAR.mu_s * G * R), rtol=1e-6)
    np.testing.assert_allclose(braking, corner, rtol=1e-12)  # nothing to brake for on a constant radius


def test_a_climb_costs_m_g_h_of_work_and_the_balance_closes():
    h = 4.0
    flat = simulate_lap(CAR, track_from_dict({"segments": [{"straight_m": 200}]}, "flat"))
    climb = simulate_lap(CAR, track_from_dict({"segments": [{"straight_m": 200, "rise_m": h}]}, "climb"))
    assert flat.reached and climb.reached
    assert flat.balance["potential"] == 0.0
    assert climb.balance["potential"] == pytest.approx(MTOT * G * h, rel=1e-4)
    for lap in (flat, climb):
        assert abs(lap.balance["relative_error"]) < 1e-6
    assert climb.time > flat.time


@pytest.mark.parametrize("name, driver, dt", [("hilly", Driver(), 2e-2), ("eco_loop", Driver.eco(20, 30), 2e-2),
                                              ("oval", Driver(), 2e-2), ("slalom", Driver(), 5e-3),
                                              ("oval", Driver.eco(20, 30), 2e-2), ("slalom", Driver.eco(20, 30), 2e-2),
                                              ("hilly", Driver.eco(20, 30), 2e-2)])
def test_the_energy_balance_of_the_shipped_laps_closes(name, driver, dt):
    """The slalom at dt 5 ms was 2e-5 off (the oval 2.7e-6): the driver switches the throttle on
    and off at the corner limits (444 times on the slalom), and each switch's current transient
    was a step the straight-line energy check (1e-3 per step) let through. The eco driver's laps
    on the oval and the slalom were 1.0e-6 and 1.7e-6 off: their launch at that 1e-3."""
    from racecar_sim_ros.model.track import load_track

    lap = simulate_lap(CAR, load_track(name), driver, dt=dt)
    assert lap.reached, lap.reason
    b = lap.balance
    assert abs(b["relative_error"]) < 1e-6, b
    assert abs(b["potential"]) < 1e-3 * MTOT * G * 6  # a closed lap ends at its start height; the slalom is flat
    assert lap.lap_energies.sum() == pytest.approx(lap.energy, rel=1e-12)


@pytest.mark.parametrize("name", ["eco_loop", "slalom"])
def test_the_station_search_gives_np_interp_to_the_bit(name):
    """The lap reads the stations by a search from the last index (lapkernel.track_at), in the
    order a lap moves (forward in small steps, a closed track wrapping) and anywhere else."""
    from racecar_sim_ros.model import lapkernel as LK
    from racecar_sim_ros.model.track import load_track

    tr = load_track(name)
    L = tr.length
    rng = np.random.default_rng(3)
    forward = np.cumsum(rng.uniform(0.0, 0.4, 12000)) % (2.2 * L if tr.closed else L)
    xs = np.concatenate([forward, rng.uniform(-0.1 * L, 1.1 * L, 500), tr.s, [tr.s[0], tr.s[-1], L, 2 * L]])
    for Q in (tr.grade, tr.curvature):
        j = 0
        for x in xs:
            got, j = LK.track_at(tr.s, Q, L, tr.closed, x, j)
            want = np.interp(x - L * math.floor(x / L) if tr.closed else x, tr.s, Q)
            assert got == want, (x, got, want)


# --- the independent cross-check: a forward-backward quasi-steady-state profile from the geometry ---

STRAIGHT, RADIUS = 150.0, 8.0
HAIRPINS = {"closed": True, "segments": [{"straight_m": STRAIGHT}, {"arc_radius_m": RADIUS, "angle_deg": 180},
                                         {"straight_m": STRAIGHT}, {"arc_radius_m": RADIUS, "angle_deg": 180}]}


#: the driver brakes with 95 % of the grip (docs/laps.md: the braking curve's margin)
BRAKING_SHARE = 0.95


def _qss_braking_speed(x_to_corner, mu):
    """Speed (m/s) from which the car brakes to the hairpin's limit over x_to_corner (m) of level
    straight: v^2 = v_c^2 + 2*0.95*mu*g*x."""
    v_c = math.sqrt(mu * G * RADIUS)
    return np.sqrt(v_c * v_c + 2.0 * BRAKING_SHARE * mu * G * np.maximum(x_to_corner, 0.0))


def test_the_speed_trace_meets_the_corner_limits_and_brakes_where_an_independent_qss_profile_does():
    lap = simulate_lap(CAR, track_from_dict(HAIRPINS, "hairpins"), laps=1)
    assert lap.reached, lap.reason
    r = lap.rows
    s, v = r["s"], r["v"]
    mu = CAR.mu_s
    v_c = math.sqrt(mu * G * RADIUS)
    arc = math.pi * RADIUS
    first_arc = (s > STRAIGHT + 0.5) & (s < STRAIGHT + arc - 0.5)
    # in the hairpin the car runs at (not above) its corner limit
    assert np.max(v[first_arc]) <= v_c * (1 + 1e-3)
    assert np.min(v[first_arc]) >= 0.95 * v_c
    # on the straight before it: never above the independent braking curve
    on_straight = (s > 1.0) & (s < STRAIGHT)
    limit = _qss_braking_speed(STRAIGHT - s[on_straight], mu)
    assert np.all(v[on_straight] <= limit * (1 + 2e-3) + 0.02)
    # the braking point: where the accelerating trace meets that curve (forward meets backward)
    braking = on_straight & (r["brake"] > 0)
    assert braking.any()
    s_brake = s[np.argmax(braking)]
    accel = on_straight & (s < s_brake)
    gap = v[accel] - _qss_braking_speed(STRAIGHT - s[accel], mu)
    s_meet = np.interp(0.0, gap, s[accel])  # the gap rises to 0 at the meeting point
    assert s_brake == pytest.approx(s_meet, abs=1.0)


def test_the_grip_enters_the_right_hand_side_only_on_a_sliding_axle():
    """lapdrive.drive re-evaluates the step's start when a path input changed, but not for the
    friction circle's grip alone while both axles roll: the right-hand side reads mu_s and mu_c on
    a sliding axle (or the slip curve) only, and the switch functions read them from the vector."""
    from racecar_sim_ros.model import kernel as K
    from racecar_sim_ros.model.body import NPATH, X_COS, X_DUTY, X_SIN

    p = CAR.as_array()
    q = np.zeros(p.shape[0] + NPATH)
    q[:p.shape[0]] = p
    q[X_COS], q[X_DUTY], q[X_SIN] = math.sqrt(1.0 - 0.03 ** 2), 1.0, 0.03
    y = np.zeros(K.NS)
    y[K.S_V] = 6.0
    y[K.S_WF] = y[K.S_WB] = 6.0 / CAR.R
    y[K.S_I] = 150.0

    def rhs(mode_b, scale):
        qs = q.copy()
        qs[K.P_MUS] *= scale
        qs[K.P_MUC] *= scale
        md = np.array([K.GRIP, mode_b, 1.0, 1.0, K.FREE])
        dy, aux = np.zeros(K.NS), np.zeros(K.NAUX)
        K.eval_rhs(qs, 1.0, y, md, np.zeros(0), np.zeros(0), dy, aux)
        return np.concatenate([dy, aux])

    assert np.array_equal(rhs(K.GRIP, 1.0), rhs(K.GRIP, 0.7))
    assert not np.array_equal(rhs(K.SLIDE, 1.0), rhs(K.SLIDE, 0.7))


def test_the_eco_lap_converges_with_dt():
    """The eco driver switches burn -> coast where v reaches v_hi and coast -> burn where v falls
    to v_lo, located inside the step (a switch function, as the grip/slide switches): the lap's
    time and energy converge with dt (measured: 6.8e-4 s and 3.1e-6 between 20 and 2.5 ms, the coasts
    in steps of up to 4 dt; 3e-5 s and 2.2e-6 with the coasts at dt).
    Switching at the start of the step moved them irregularly by up to 0.6 s and 3e-3 (dt 20 / 10
    / 5 / 2.5 ms: 217.37 / 217.12 / 217.51 / 217.96 s)."""
    from racecar_sim_ros.model.track import load_track

    eco = load_track("eco_loop")
    laps = {dt: simulate_lap(CAR, eco, Driver.eco(20, 30), dt=dt) for dt in (2e-2, 1e-2, 5e-3, 2.5e-3)}
    assert all(lap.reached for lap in laps.values())
    # the coasts' steps are up to lapdrive.COAST_STEPS dt: fewer steps than the lap at dt would take
    assert len(laps[2e-2].rows["t"]) < laps[2e-2].time / 2e-2
    ref = laps[2.5e-3]
    for lap in laps.values():
        assert abs(lap.time - ref.time) < 1e-3
        assert lap.energy == pytest.approx(ref.energy, rel=2e-5)


def test_a_lap_of_more_steps_than_the_first_guess_keeps_every_row():
    """A narrow eco band switches at the motor current's time constant: on the oval at dt 50 ms it
    takes ~230,000 steps, more than the rows first made for it (4 per dt of t_max, ~106,000). Every
    row is kept (the run is made again with room), so the rows reach the lap's end and its energy."""
    from racecar_sim_ros.model.track import load_track
    lap = simulate_lap(CAR, load_track("oval"), Driver.eco(20.0, 20.01), dt=0.05)
    assert lap.reached
    rows = lap.rows
    assert len(rows["t"]) > 4 * int(3 * load_track("oval").length / 0.05) + 20000
    assert rows["t"][-1] == lap.time
    assert rows["E_cons"][-1] == lap.final_state["E_cons"]
    assert np.all(np.diff(rows["t"]) >= 0.0)
