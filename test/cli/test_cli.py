"""The one `racecar_sim` command line (racecar_sim_ros/cli): one parser lists every subcommand,
each subcommand's --help works, the shared options have one spelling (old ones hidden aliases),
bad input is one line `racecar_sim <cmd>: error: ...` with exit code 2 and no traceback."""
import re
from pathlib import Path

import pytest

from racecar_sim_ros.cli.main import MODULES, build_parser, main

PKG = Path(__file__).resolve().parents[2] / "racecar_sim_ros"
SUBCOMMANDS = ["info", "simulate", "lap", "calibrate", "optimize", "screen", "compare-published", "explain-a1",
               "model-study",
               "import-log",
               "compare-log", "service-call", "main-job", "pit-env"]


def _error_line(capsys, command):
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"racecar_sim {command}: error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_help_lists_every_subcommand_from_one_parser(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    listed = re.findall(r"^ {4}(\S+)", out, re.M)
    assert listed == SUBCOMMANDS, out
    # every one from the modules' COMMANDS, each name once
    assert [c.name for m in MODULES for c in m.COMMANDS] == SUBCOMMANDS
    sub = [a for a in build_parser()._actions if a.dest == "command"]
    assert len(sub) == 1 and list(sub[0].choices) == SUBCOMMANDS


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_each_subcommand_help(command, capsys):
    with pytest.raises(SystemExit) as e:
        main([command, "--help"])
    out = capsys.readouterr().out
    assert e.value.code == 0 and out.startswith(f"usage: racecar_sim {command}")
    # one spelling each: the old ones are accepted but not shown
    assert "--quiet" not in out and not re.search(r"--dt\b(?!-)", out)


def test_old_flag_spellings_are_hidden_aliases():
    p = build_parser()
    assert p.parse_args(["simulate", "--distance-m", "100", "--dt", "0.004"]).dt_s == 0.004
    assert p.parse_args(["simulate", "--distance-m", "100", "--dt-s", "0.004"]).dt_s == 0.004
    assert p.parse_args(["screen", "--dt", "0.001"]).dt_s == 0.001
    assert p.parse_args(["optimize", "--dt", "0.001"]).dt_s == 0.001
    for cmd in (["calibrate"], ["compare-log", "x.mcap", "--out", "o"], ["screen"], ["optimize"], ["main-job"]):
        assert p.parse_args([*cmd, "--quiet"]).no_progress is True
        assert p.parse_args([*cmd, "--no-progress"]).no_progress is True
        assert p.parse_args(cmd).no_progress is False


@pytest.mark.parametrize("command", [["simulate", "--speed-kmh", "40"], ["optimize", "--no-progress"],
                                     ["screen", "--inputs", "U"], ["calibrate", "--no-progress"]])
def test_bad_set_is_one_line_and_exit_2(command, capsys):
    assert main([*command, "--set", "m0"]) == 2
    assert _error_line(capsys, command[0]).endswith("--set 'm0': expected NAME=VALUE")
    assert main([*command, "--set", "m0=heavy"]) == 2
    assert _error_line(capsys, command[0]).endswith("--set 'm0=heavy': value 'heavy' is not a number")


@pytest.mark.parametrize("command", [["simulate", "--distance-m", "100"], ["optimize", "--no-progress"],
                                     ["screen", "--inputs", "U"], ["lap", "--track", "oval"]])
def test_bad_car_file_is_one_line_naming_the_file(command, tmp_path, capsys):
    bad = tmp_path / "bad_car.yaml"
    bad.write_text("name: x\nparameters: [1, 2\n")  # not YAML
    assert main([*command, "--car", str(bad)]) == 2
    assert str(bad) in _error_line(capsys, command[0])
    bad.write_text("name: x\nparameters:\n  m0: {value: 250, unit: parsec}\n")  # YAML, not a car
    assert main([*command, "--car", str(bad)]) == 2
    assert str(bad) in _error_line(capsys, command[0])
    missing = tmp_path / "no_such_car.yaml"
    assert main([*command, "--car", str(missing)]) == 2
    assert str(missing) in _error_line(capsys, command[0])


def test_simulate_target_not_reached_is_exit_3(capsys):
    assert main(["simulate", "--speed-kmh", "300", "--t-max-s", "0.5"]) == 3
    assert "Traceback" not in capsys.readouterr().err


def test_one_entry_point():
    """No `python -m` entry points besides the nodes' own executables; argparse only in cli/ and
    the executables with command-line options (replay / recorder / suite / foxglove_bridge)."""
    mains, parsers = [], []
    for p in sorted(PKG.rglob("*.py")):
        text = p.read_text()
        rel = p.relative_to(PKG).as_posix()
        if re.search(r"""^if __name__ == ['"]__main__['"]""", text, re.M):
            mains.append(rel)
        if "ArgumentParser(" in text and not rel.startswith("cli/"):
            parsers.append(rel)
    assert all(m.startswith("nodes/") for m in mains), mains
    assert set(parsers) <= {"nodes/replay.py", "nodes/recorder.py", "nodes/suite.py", "nodes/foxglove_bridge.py"}, parsers
