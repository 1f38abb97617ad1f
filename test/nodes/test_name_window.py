"""The duplicate-name window of a node's start (nodes/infra/runner.py NameGuard): 3 s, or what
RACECAR_NAME_CHECK_WINDOW_S says on a graph known to be private (the main job sets 0.5 s for its
children on its own host-only domain); a bad value is a one-line refusal before the node acts."""
import subprocess

import pytest

from conftest import installed_executable, require_rclpy

require_rclpy()

from racecar_sim_ros.nodes.infra.runner import NAME_CHECK_ENV, STARTUP_WINDOW_S, startup_window_s  # noqa: E402
from racecar_sim_ros.nodes.infra.runner import StartupError  # noqa: E402

pytestmark = pytest.mark.timeout(120)


@pytest.mark.parametrize("value", ["abc", "0", "-1", "nan", "1e9"])
def test_a_bad_window_is_refused_in_one_line_naming_the_variable(ros_env, value):
    env = dict(ros_env, **{NAME_CHECK_ENV: value})
    r = subprocess.run([str(installed_executable("sim_node"))], env=env, capture_output=True, text=True, timeout=90)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1, r.stderr
    assert lines[0] == f"sim_node: error: {NAME_CHECK_ENV} = {value!r}: allowed a number of seconds 0.1 .. 60"
    assert "run 1" not in r.stdout + r.stderr  # it refused before it acted


def test_the_window_is_the_default_unless_the_variable_sets_it(monkeypatch):
    monkeypatch.delenv(NAME_CHECK_ENV, raising=False)
    assert startup_window_s() == STARTUP_WINDOW_S == 3.0
    monkeypatch.setenv(NAME_CHECK_ENV, "0.5")
    assert startup_window_s() == 0.5
    monkeypatch.setenv(NAME_CHECK_ENV, "0.05")
    with pytest.raises(StartupError, match="0.1 .. 60"):
        startup_window_s()
