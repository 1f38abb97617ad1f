"""Fault corpus (issue 16): the main job checks the car, the log and its options before it starts
any process; a bad one is one line naming the file (and key, value, range) and exit code 2."""
from pathlib import Path

import pytest

from racecar_sim_ros.cli.main import main
from racecar_sim_ros.model.params import default_car_path

REPO = Path(__file__).resolve().parents[2]


def _bad_car(tmp_path, old, new):
    text = default_car_path().read_text()
    assert old in text
    p = tmp_path / "car.yaml"
    p.write_text(text.replace(old, new, 1))
    return p


def _cases(tmp_path):
    not_mcap = tmp_path / "log.mcap"
    not_mcap.write_bytes(b"\x00\x01 not an mcap at all" * 10)
    return [
        (["--car", str(_bad_car(tmp_path, "m0:", "m0_typo:"))], ["car.yaml", "m0"]),
        (["--car", str(tmp_path / "missing.yaml")], ["missing.yaml"]),
        (["--log", str(not_mcap)], ["log.mcap", "not an MCAP file"]),
        (["--log", str(tmp_path / "nothing.mcap")], ["nothing.mcap", "no such file"]),
        (["--rate", "nan"], ["--rate nan", "finite number >= 0"]),
        (["--rate", "-1"], ["--rate -1", "finite number >= 0"]),
    ]


@pytest.mark.parametrize("k", range(6))
def test_bad_input_is_one_line_before_anything_starts(k, tmp_path, capsys):
    args, fragments = _cases(tmp_path)[k]
    rc = main(["main-job", "--out", str(tmp_path / "out"), *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, err
    assert len(err) == 1 and err[0].startswith("racecar_sim main-job: error: "), err
    assert all(f in err[0] for f in fragments), err[0]
    assert "Traceback" not in err[0]
    assert not (tmp_path / "out" / "logs").exists(), "a process was started before the inputs were checked"
