"""Lap tasks (issue 28): the gear ratio for lap time and for energy per lap, the eco-marathon
strategy, the filtering process on lap outputs, and ``racecar_sim lap`` (the same answers, a
bad track refused in one line, the PNG written)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from racecar_sim_ros.analysis.optimize.laps import optimize_eco, optimize_lap
from racecar_sim_ros.analysis.sensitivity.laps import lap_model
from racecar_sim_ros.analysis.sensitivity.screen import screen
from racecar_sim_ros.cli.main import main
from racecar_sim_ros.model import load_car
from racecar_sim_ros.model.laps import Driver, simulate_lap, simulate_laps
from racecar_sim_ros.model.track import load_track

CAR = load_car()
ECO = load_track("eco_loop")


def test_the_batch_of_laps_gives_the_single_laps_results():
    ratios = [3.2, 4.0, 4.8]
    b = simulate_laps(CAR.params, ECO, Driver.eco(20, 30), ratios)
    for k, r in enumerate(ratios):
        one = simulate_lap(CAR.params.replace(i12=r), ECO, Driver.eco(20, 30))
        assert b["time"][k] == one.time and b["energy"][k] == pytest.approx(one.energy, rel=1e-12)


def test_on_the_eco_loop_the_least_energy_gear_ratio_is_not_the_fastest_and_both_are_reported():
    fast = optimize_lap(CAR.params, ECO, "lap_time", n_grid=9)
    frugal = optimize_lap(CAR.params, ECO, "lap_energy", n_grid=9)
    assert abs(fast.i12 - frugal.i12) > 0.25
    assert fast.time < frugal.time and frugal.energy < fast.energy
    for a in (fast, frugal):
        assert math.isfinite(a.time) and math.isfinite(a.energy)
        lap = simulate_lap(CAR.params.replace(i12=a.i12), ECO)
        assert lap.time == pytest.approx(a.time, rel=1e-9) and lap.energy == pytest.approx(a.energy, rel=1e-9)


def test_the_eco_marathon_answer_keeps_the_time_limit_and_beats_full_throttle_on_energy():
    limit = 230.0
    a = optimize_eco(CAR.params, ECO, 1, limit, maxiter=3, popsize=4)
    assert a.time <= limit and a.driver.kind == "eco" and a.driver.v_lo_kmh <= a.driver.v_hi_kmh
    full = simulate_lap(CAR.params.replace(i12=a.i12), ECO)
    assert a.energy < 0.8 * full.energy


def test_the_eco_search_keeps_its_bands_at_least_half_a_km_h_wide():
    """Burn speeds clipped at the range's top used to leave bands of a few hundredths of a km/h,
    laps of 10^5..10^6 steps (the eco loop at 0.01 km/h: 643,000); the coast speed now keeps room
    below the top. A range narrower than the narrowest band is refused in one line."""
    seen = []
    a = optimize_eco(CAR.params, ECO, 1, 400.0, speeds_kmh=(20.0, 21.0), maxiter=1, popsize=3,
                     progress=lambda p: seen.append(p.current_x))
    bands = [hi - lo for _, lo, hi in seen]
    assert min(bands) >= 0.5 - 1e-9, bands
    assert a.driver.v_hi_kmh - a.driver.v_lo_kmh >= 0.5 - 1e-3
    with pytest.raises(Exception, match=r"speeds_kmh = \(20.0, 20.3\) are not allowed; allowed 0 < low, low \+ 0.5"):
        optimize_eco(CAR.params, ECO, 1, 400.0, speeds_kmh=(20.0, 20.3))


def test_the_filtering_process_runs_on_the_energy_per_lap():
    model = lap_model(CAR, ECO, Driver.eco(20, 30), inputs=["m0", "U", "C", "mu_roll_b", "J_r"])
    res = screen(model, delta=0.05)
    ranked = [row.name for row in res.rows]
    assert set(ranked) == {"m0", "U", "C", "mu_roll_b", "J_r"}
    assert ranked.index("m0") < ranked.index("J_r")  # the mass moves the energy per lap, the rotor hardly


def test_racecar_sim_lap_prints_the_laps_and_writes_the_plot(tmp_path, capsys):
    assert main(["lap", "--track", "oval", "--laps", "2", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    lap = simulate_lap(CAR.params, load_track("oval"), laps=2)
    assert lap.summary() in out and "lap 2:" in out and "balance error" in out
    assert (tmp_path / "lap.png").stat().st_size > 10_000
    rows = np.genfromtxt(tmp_path / "lap.csv", delimiter=",", names=True)
    assert rows["s"][-1] == pytest.approx(2 * lap.track.length)


def test_racecar_sim_lap_optimize_gives_the_library_answer(capsys):
    assert main(["lap", "--track", "eco_loop", "--optimize", "lap_energy"]) == 0
    out = capsys.readouterr().out.strip()
    assert out == optimize_lap(CAR.params, ECO, "lap_energy").describe()


def test_a_bad_track_is_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "t.yaml"
    bad.write_text("segments: [{straight_m: 0}]\n")
    assert main(["lap", "--track", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("racecar_sim lap: error: ") and "segments[0].straight_m = 0" in err and "\n" not in err
