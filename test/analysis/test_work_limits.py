"""Fault corpus (issue 25), work limits of the sensitivity methods and the model study.

Before: ``screen --monte-carlo 1000000000`` ran the whole screen and then died with a MemoryError
traceback (``Unable to allocate 216. GiB``); Morris, Sobol and the model-study fit took any number.
Now each is refused at once, in one line naming the option, the value and the limit, from the
limits in config/sensitivity.yaml (beside the optimiser's in config/optimization.yaml), the same
through the command line and the Python API.
"""
import numpy as np
import pytest

from racecar_sim_ros.analysis.model_study.fit import FitSettings
from racecar_sim_ros.analysis.sensitivity import (FunctionModel, ScreenLimits, SensitivityError, load_screen_limits,
                                                  monte_carlo, morris_screen, screen_limits, sobol_indices)
from racecar_sim_ros.analysis.sensitivity.limits import limits_from_dict
from racecar_sim_ros.cli.main import main
from racecar_sim_ros.model.errors import RacecarError


def _linear():
    return FunctionModel(lambda X: X @ np.array([1.0, 2.0]), ["a", "b"], x0=[1.0, 1.0], uncertainty=[0.1, 0.1])


@pytest.mark.parametrize("argv, needle", [
    (["screen", "--monte-carlo", "1000000000"], "--monte-carlo = 1,000,000,000 (Monte Carlo draws): over the limit"
                                                " of 100,000 (limits.monte_carlo_samples in config/sensitivity.yaml)"),
    (["screen", "--morris", "100000000"], "--morris = 100,000,000"),
    (["screen", "--sobol-max-runs", "99999999999"], "--sobol-max-runs = 99,999,999,999"),
    (["screen", "--sobol-max-runs", "1000", "--sobol-n", "1073741824"], "--sobol-n 1073741824: runs N (k + 2)"),
    (["model-study", "--starts", "1000000000"], "starts = 1,000,000,000 (fit start points): over the limit of 1,000"),
])
def test_the_command_line_refuses_at_once_in_one_line(argv, needle, capsys):
    assert main([*argv, "--no-progress"]) == 2
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert "Table A1" not in cap.out and "A1" not in cap.out  # refused before the screen ran


def test_the_python_api_has_the_same_limits():
    lim = screen_limits()
    assert lim == load_screen_limits()  # the shipped config/sensitivity.yaml
    model = _linear()
    with pytest.raises(SensitivityError, match=r"n_samples = 1,000,000,000 \(Monte Carlo draws\): over the limit of "
                                               f"{lim.monte_carlo_samples:,}"):
        monte_carlo(model, n_samples=10 ** 9)
    with pytest.raises(SensitivityError, match=f"trajectories = 100,000,000: over the limit of {lim.morris_trajectories:,}"):
        morris_screen(model, trajectories=10 ** 8)
    with pytest.raises(SensitivityError, match=f"max_runs = 1,000,000,000,000 .*over the limit of {lim.sobol_runs:,}"):
        sobol_indices(model, max_runs=10 ** 12)
    with pytest.raises(RacecarError, match="max_evals = 10,000,000"):
        FitSettings(max_evals=10 ** 7)


def test_the_limits_come_from_the_config_and_are_checked(tmp_path):
    cfg = tmp_path / "sensitivity.yaml"
    cfg.write_text("limits:\n  monte_carlo_samples: 50\n")
    lim = load_screen_limits(cfg)
    assert lim.monte_carlo_samples == 50 and lim.sobol_runs == ScreenLimits().sobol_runs
    model = _linear()
    with pytest.raises(SensitivityError, match="n_samples = 100 .*over the limit of 50"):
        monte_carlo(model, n_samples=100, limits=lim)
    res = monte_carlo(model, n_samples=50, limits=lim)  # at the limit: runs
    assert res.n_samples == 50
    for bad, needle in (({"limits": {"monte_carlo_samples": 0}}, "limits.monte_carlo_samples = 0"),
                        ({"limits": {"draws": 5}}, "unknown key(s) ['draws']"),
                        ({"limits": {"sobol_runs": 1.5}}, "limits.sobol_runs = 1.5")):
        with pytest.raises(SensitivityError) as e:
            limits_from_dict(bad, "x.yaml")
        assert needle in str(e.value) and "\n" not in str(e.value)
