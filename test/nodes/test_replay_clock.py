"""replay's /clock: one before every message by default, or at a rate of log time (--clock-hz, as
``ros2 bag play --clock HZ``) ending at the log's last time; the main job replays with 100 Hz."""
import pytest

from conftest import require_rclpy

require_rclpy()

from rosgraph_msgs.msg import Clock  # noqa: E402

from racecar_sim_ros.logs.topics import CLOCK, LOSSLESS  # noqa: E402
from racecar_sim_ros.nodes.infra.qos import qos  # noqa: E402
from replay_helpers import listen, replay_into, run_replay, write_battery_log  # noqa: E402

pytestmark = pytest.mark.timeout(180)
N = 1000  # a 1 kHz log of 1 s: log times 0, 1, ..., 999 ms


def _clocks(ros_graph):
    got = []
    ros_graph.node("clock_listener").create_subscription(
        Clock, CLOCK.name, lambda m: got.append(m.clock.sec * 10**9 + m.clock.nanosec), qos(LOSSLESS))
    return got


@pytest.mark.parametrize("hz,expected", [(None, N), ("100", 101), ("0", N)])
def test_clock_follows_every_message_or_the_given_rate_and_ends_at_the_last_log_time(tmp_path, ros_graph, ros_env,
                                                                                      hz, expected):
    log = write_battery_log(tmp_path / "log.mcap", [k * 10**6 for k in range(N)])
    got, clocks = listen(ros_graph), _clocks(ros_graph)
    args = [str(log), "--rate", "0", *(["--clock-hz", hz] if hz is not None else [])]
    rc, out, err = replay_into(ros_graph, got, N, *args, env=ros_env)
    assert rc == 0, err
    assert ros_graph.spin_until(lambda: len(clocks) >= expected, timeout=60), (len(clocks), expected)
    assert len(got) == N and len(clocks) == expected, (len(got), len(clocks))
    assert clocks == sorted(clocks) and clocks[0] == 0 and clocks[-1] == (N - 1) * 10**6
    if hz == "100":  # every 10 ms of log time, then the last time
        assert clocks[:-1] == [k * 10**7 for k in range(100)]


@pytest.mark.parametrize("value,fragment", [("nan", "--clock-hz 'nan': must be a finite number >= 0"),
                                            ("-5", "--clock-hz '-5': must be a finite number >= 0"),
                                            ("fast", "--clock-hz 'fast': not a number")])
def test_a_bad_clock_rate_is_one_line_naming_it(tmp_path, ros_env, value, fragment):
    log = write_battery_log(tmp_path / "log.mcap", [0, 10**6])
    r = run_replay(log, "--clock-hz", value, env=ros_env, timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and fragment in lines[0], r.stderr
