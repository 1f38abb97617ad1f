"""Calibration of R_batt / I_max: recovery of known values, the published comparison, bad input."""
import math

import numpy as np
import pytest
import yaml

from racecar_sim_ros.cli.main import main as cli_main
from racecar_sim_ros.model import Event, ParameterError, load_car, simulate
from racecar_sim_ros.analysis.calibration import (Target, calibrate, evaluate_targets, published_targets,
                                              targets_from_dict)

CAR = load_car().params


def test_recovers_a_known_battery_resistance_from_event_times():
    truth = CAR.replace(R_batt=0.05, I_max=math.inf)
    t40 = simulate(truth, Event.speed_kmh(40)).event_time
    t100 = simulate(truth.replace(i12=4.5), Event.distance(100)).event_time
    targets = [Target("event_time", Event.speed_kmh(40), t40, i12=4.0, label="t40 at 4.0", scale=0.01),
               Target("event_time", Event.distance(100), t100, i12=4.5, label="t100 at 4.5", scale=0.01)]
    res = calibrate(CAR.replace(I_max=math.inf), targets, fit=("R_batt",))
    print(res.table())
    assert res.values["R_batt"] == pytest.approx(0.05, abs=2e-4)
    assert all(abs(r["residual"]) < 2e-3 for r in res.rows)


def test_recovers_resistance_and_current_limit_from_a_noisy_speed_trace(tmp_path):
    truth = CAR.replace(R_batt=0.04, I_max=200.0)
    r = simulate(truth, Event.duration(8.0), record_dt=0.1)
    v = r["v"] + np.random.default_rng(7).normal(0, 0.05, r["v"].size)  # 0.05 m/s logger noise
    csv = tmp_path / "trace.csv"
    np.savetxt(csv, np.column_stack([r.t, v]), delimiter=",", header="t_s,v_mps", comments="")
    (tmp_path / "targets.yaml").write_text(yaml.safe_dump(
        {"targets": [{"kind": "speed_trace", "duration_s": 8.0, "csv": "trace.csv", "scale": 0.05}]}))
    targets = targets_from_dict(yaml.safe_load((tmp_path / "targets.yaml").read_text()), base_dir=tmp_path)
    res = calibrate(CAR, targets)
    print(res.table())
    assert res.values["R_batt"] == pytest.approx(0.04, abs=3e-3)
    assert res.values["I_max"] == pytest.approx(200.0, abs=3.0)
    assert res.rows[0]["model"] < 0.06  # RMS speed error at the noise level


def test_published_comparison_with_the_shipped_calibrated_car():
    rows = evaluate_targets(CAR, published_targets())
    print("\n{:34s} {:>10s} {:>10s} {:>10s}".format("published figure", "paper", "ours", "residual"))
    for r in rows:
        print(f"{r['label']:34s} {r['target']:10.3f} {r['model']:10.3f} {r['residual']:+10.3f}")
    by = {r["label"]: r for r in rows}
    # what the calibrated model reaches (README "Calibration"); never tuned Table 1 values
    assert abs(by["t at optimum 0->40 km/h (s)"]["residual"]) < 0.06
    assert abs(by["i12 optimum 0->40 km/h"]["residual"]) < 0.2
    assert abs(by["i12 optimum 100 m"]["residual"]) < 0.2
    assert 0.1 < by["100 m loss at i12=3.0 (s)"]["model"] < 0.3
    assert 0.03 < by["100 m loss at i12=5.0 (s)"]["model"] < 0.3
    # the 100 m race itself: about 10 s, about 55 km/h at the line
    r = simulate(CAR, Event.distance(100))
    assert 9.0 < r.event_time < 11.0 and 50 < r["v"][-1] * 3.6 < 60


def test_bad_calibration_requests():
    with pytest.raises(ParameterError, match="never tuned"):
        calibrate(CAR, fit=("m0",))
    with pytest.raises(ParameterError, match="bounds"):
        calibrate(CAR, fit=("R_batt",), bounds={"R_batt": (0.2, 0.1)})
    with pytest.raises(ParameterError, match="target kind"):
        Target("lap_time", Event.distance(100), 10.0)
    with pytest.raises(ParameterError, match="exactly one of"):
        targets_from_dict({"targets": [{"kind": "event_time", "value": 4.0}]})
    with pytest.raises(ParameterError, match="unknown key"):
        targets_from_dict({"targets": [{"kind": "event_time", "speed_kmh": 40, "value": 4.0, "colour": 1}]})


def test_cli_simulate_writes_csv_and_png(tmp_path, capsys):
    rc = cli_main(["simulate", "--distance-m", "100", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "100 m:" in out and "balance error" in out
    data = np.genfromtxt(tmp_path / "run.csv", delimiter=",", names=True)
    assert data.shape[0] > 100
    assert (tmp_path / "run.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli_main(["simulate", "--speed-kmh", "40", "--set", "m0=-1"]) == 2
    assert "m0" in capsys.readouterr().err
