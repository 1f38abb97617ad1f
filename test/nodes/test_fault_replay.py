"""Fault corpus (issue 16), replay: it never reports a success it did not have.

* `replay` said "published 15357 messages" with exit code 0 after its only subscriber was killed
  mid-stream: now a --wait-for topic that falls below --min-subscribers ends it with exit code 3
  and one line saying how many messages were published before.
* `--rate nan` was accepted: --rate (and --start-s, --wait-timeout-s) must be finite and >= 0.
* a rosbag2 folder (metadata.yaml + .mcap files) was "no such file": it is replayed, its files in
  the order the metadata lists them.
* messages were always re-sorted by log time, so out-of-order arrivals in a log never reached the
  filter: ``--order file`` replays them as they appear in the file.
"""
import signal
import time

import pytest

from conftest import require_rclpy, wait_until

require_rclpy()

from racecar_sim_ros.nodes.replay import Replayer  # noqa: E402
from replay_helpers import (BATTERY, listen, replay_into, run_replay, start_replay,  # noqa: E402
                            write_battery_log)

pytestmark = pytest.mark.timeout(180)


@pytest.mark.parametrize("args,fragment", [
    (["--rate", "nan"], "--rate 'nan': must be a finite number >= 0"),
    (["--rate", "inf"], "--rate 'inf': must be a finite number >= 0"),
    (["--rate", "-1"], "--rate '-1': must be a finite number >= 0"),
    (["--rate", "fast"], "--rate 'fast': not a number"),
    (["--start-s", "nan"], "--start-s 'nan'"),
    (["--wait-timeout-s", "0"], "--wait-timeout-s '0': must be a finite number > 0"),
    (["--min-subscribers", "0"], "--min-subscribers 0: must be >= 1"),
])
def test_bad_numbers_are_refused_naming_the_value(tmp_path, ros_env, args, fragment):
    log = write_battery_log(tmp_path / "log.mcap", [0, 10**6])
    r = run_replay(log, *args, env=ros_env, timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and fragment in lines[0], r.stderr
    assert "published" not in r.stdout


def test_bad_numbers_are_refused_in_process_too(tmp_path, ros_graph):
    log = write_battery_log(tmp_path / "log.mcap", [0, 10**6])
    for rate in (float("nan"), float("inf"), -0.5):
        with pytest.raises(ValueError, match="--rate"):
            Replayer(str(log), rate=rate, context=ros_graph.context)


def test_a_rosbag2_folder_is_replayed_in_the_order_of_its_files(tmp_path, ros_graph, ros_env):
    bag = tmp_path / "rosbag2_run"
    bag.mkdir()
    # the second file sorts first by name: the metadata's order counts
    write_battery_log(bag / "run_b.mcap", [k * 10**6 for k in range(100)])
    write_battery_log(bag / "run_a.mcap", [(100 + k) * 10**6 for k in range(100)], range(100, 200))
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n"
                                       "  relative_file_paths:\n    - run_b.mcap\n    - run_a.mcap\n")
    got = listen(ros_graph)
    rc, out, err = replay_into(ros_graph, got, 200, str(bag), "--rate", "0", "--order", "file", env=ros_env)
    assert rc == 0, err
    assert f"{BATTERY} 200" in out
    assert got == [float(k) for k in range(200)]  # run_b's 100, then run_a's 100
    # a folder that is not a rosbag2 folder: one line, exit 2
    (tmp_path / "plain").mkdir()
    r = run_replay(tmp_path / "plain", env=ros_env, timeout=60)
    assert r.returncode == 2 and "without metadata.yaml is not a rosbag2 folder" in r.stderr, r.stderr


def test_file_order_keeps_out_of_order_arrivals(tmp_path, ros_graph, ros_env):
    # a log written with the source's stamps: samples 3 and 4 arrived after 5 (file order), and
    # 8 after 9
    order = [0, 1, 2, 5, 3, 4, 6, 7, 9, 8, 10, 11]
    log = write_battery_log(tmp_path / "late.mcap", [k * 10**6 for k in order])
    got = listen(ros_graph)
    rc, _, err = replay_into(ros_graph, got, len(order), str(log), "--rate", "0", "--order", "file", env=ros_env)
    assert rc == 0, err
    assert got == [float(k) for k in range(len(order))]  # as written: the late ones late
    got.clear()
    rc, _, err = replay_into(ros_graph, got, len(order), str(log), "--rate", "0", env=ros_env)  # --order log
    assert rc == 0, err
    assert got == [float(order.index(k)) for k in range(len(order))]  # re-sorted by log time


def test_a_subscriber_killed_mid_stream_fails_the_replay(tmp_path, node_process, ros_env):
    n = 6000  # 12 s at 500 Hz, replayed in real time
    log = write_battery_log(tmp_path / "log.mcap", [k * 2 * 10**6 for k in range(n)])
    out = tmp_path / "only_subscriber.mcap"
    rec = node_process("recorder", str(out), "--topics", BATTERY, "--chunk-size-kib", "4")
    assert rec.wait_for_output(f"to {out}", timeout=60), rec.output()
    proc = start_replay(log, "--rate", "1", "--wait-for", BATTERY, "--min-subscribers", "1", env=ros_env)
    try:
        wait_until(lambda: (out.is_file() and out.stat().st_size > 24 * 1024) or proc.poll() is not None, 60, 0.05)
        assert proc.poll() is None, proc.communicate()
        assert out.stat().st_size > 24 * 1024, rec.output()  # chunks of messages written: mid-stream
        rec.proc.send_signal(signal.SIGKILL)
        rec.proc.wait(10)
        t_kill = time.monotonic()
        stdout, stderr = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    print(f"replay ended {time.monotonic() - t_kill:.1f} s after the SIGKILL: {stderr.strip()}")
    lines = stderr.strip().splitlines()
    assert proc.returncode == 3 and len(lines) == 1, stderr  # before: 0 and "published ... messages"
    assert f"replay: error: {BATTERY}: 0 subscriber(s) left of the 1 required" in lines[0]
    published = int(lines[0].split(" after ")[1].split(" of ")[0])
    assert 0 < published < n and f"of {n} messages were published" in lines[0]
    assert "published" not in stdout


def test_a_stop_request_is_not_a_success(tmp_path, ros_graph, ros_env):
    n = 3000
    log = write_battery_log(tmp_path / "log.mcap", [k * 2 * 10**6 for k in range(n)])
    got = listen(ros_graph)
    proc = start_replay(log, "--rate", "1", "--wait-for", BATTERY, env=ros_env)
    try:
        assert ros_graph.spin_until(lambda: len(got) >= 100, timeout=60)
        proc.send_signal(signal.SIGINT)
        assert ros_graph.spin_until(lambda: proc.poll() is not None, timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, stderr
    assert "replay: stopped by a signal after" in stderr and f"of {n} messages" in stderr
    assert "published" not in stdout
