"""Issues 23 and 25, replay: files from other writers, damaged files, channels of unavailable
types and log-time gaps (the real ``replay`` executable into a real rclpy subscriber).

* an MCAP without a summary was an ``UnboundLocalError`` traceback: replayed whole;
* a corrupted chunk was a ZstdError traceback after chunk 1 was already published: one line
  naming file, chunk and byte offset, exit 2, nothing published; ``--allow-truncated`` replays
  what came before;
* a schema that is not UTF-8: one line naming file and topic;
* one channel of a type not available here refused the whole file: skipped, counted, with the
  ``--topics`` hint, the rest replayed;
* a 10-day log-time gap at --rate 1 waited without a word: a note says so, ``--skip-gaps`` goes on.
"""
import signal

import numpy as np
import pytest

from conftest import require_rclpy

require_rclpy()

import mcap_corpus as corpus  # noqa: E402
from replay_helpers import BATTERY, listen, replay_into, run_replay, start_replay  # noqa: E402

pytestmark = pytest.mark.timeout(240)
N = 300


def voltages(n):
    """The voltages of the first n corpus messages, as the float32 field holds them."""
    return [float(np.float32(40.0 + k / 1000.0)) for k in range(n)]


def test_an_mcap_without_summary_is_replayed_whole(tmp_path, ros_graph, ros_env):
    path = corpus.write_mcap(tmp_path / "nosummary.mcap", N, **corpus.MCAP_WRITER_OPTIONS["no summary at all"])
    got = listen(ros_graph)
    rc, out, err = replay_into(ros_graph, got, N, path, "--rate", "0", env=ros_env)
    assert rc == 0, err
    assert f"{BATTERY} {N}" in out and got == voltages(N)
    assert "reading it linearly" in err


def test_a_corrupted_chunk_is_refused_before_anything_is_published(tmp_path, ros_graph, ros_env):
    good = corpus.write_mcap(tmp_path / "good.mcap", N)
    bad = tmp_path / "bad.mcap"
    off = corpus.corrupt_chunk(good, bad, k=2)
    got = listen(ros_graph)
    r = run_replay(bad, "--rate", "0", env=ros_env)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert str(bad) in lines[0] and f"at byte {off}" in lines[0] and "chunk" in lines[0], lines
    assert "--allow-truncated" in lines[0] and "published" not in r.stdout
    assert got == []
    before = sum(corpus.chunk_messages(good)[:2])
    rc, out, err = replay_into(ros_graph, got, before, bad, "--allow-truncated", "--rate", "0", env=ros_env)
    assert rc == 0, err
    # into the same subscriber: a message of the refused run, whenever it came, would be one too many here
    assert got == voltages(before) and f"{BATTERY} {before}" in out
    assert f"stopped at byte {off}" in err


def test_a_schema_that_is_not_utf8_is_one_line_naming_the_topic(tmp_path, ros_env):
    path = corpus.write_mcap(tmp_path / "latin.mcap", 10, schema="float32 voltage # \u00b0C".encode("latin-1"))
    r = run_replay(path, "--rate", "0", env=ros_env)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert str(path) in lines[0] and BATTERY in lines[0] and "not UTF-8" in lines[0], lines


def _with_unknown_channel(path, n):
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4096)
        w.start(profile="ros2", library="test corpus")
        sid = w.register_schema(corpus.TYPE, "ros2msg", corpus.schema_text().encode())
        cid = w.register_channel(BATTERY, "cdr", sid)
        other = w.register_channel("/team/telemetry", "cdr",
                                   w.register_schema("team_msgs/msg/Telemetry", "ros2msg", b"float64 x\n"))
        for seq, (ns, data) in enumerate(corpus.payloads(n)):
            w.add_message(cid, log_time=ns, data=data, publish_time=ns, sequence=seq)
            w.add_message(other, log_time=ns, data=b"\x00\x01\x00\x00" + bytes(8), publish_time=ns, sequence=seq)
        w.finish()
    return path


def test_a_channel_of_an_unavailable_type_is_skipped_and_counted(tmp_path, ros_graph, ros_env):
    path = _with_unknown_channel(tmp_path / "mixed.mcap", N)
    got = listen(ros_graph)
    rc, out, err = replay_into(ros_graph, got, N, path, "--rate", "0", env=ros_env)
    assert rc == 0, err
    assert got == voltages(N) and f"{BATTERY} {N}" in out
    assert f"skipped {N} messages on 1 topic(s)" in out
    assert f"skipping /team/telemetry (team_msgs/msg/Telemetry, {N} messages)" in err
    assert f"--topics {BATTERY}" in err


def _gap_log(tmp_path):
    """11 messages 1 ms apart, then the 12th ten days later."""
    from mcap.writer import Writer

    path = tmp_path / "gap.mcap"
    msgs = corpus.payloads(12)
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4096)
        w.start(profile="ros2", library="test corpus")
        cid = w.register_channel(BATTERY, "cdr", w.register_schema(corpus.TYPE, "ros2msg",
                                                                   corpus.schema_text().encode()))
        for seq, (ns, data) in enumerate(msgs):
            t = ns + (10 * 86400 * 10**9 if seq == 11 else 0)
            w.add_message(cid, log_time=t, data=data, publish_time=t, sequence=seq)
        w.finish()
    return path


def test_a_log_time_gap_is_noted_and_can_be_skipped(tmp_path, ros_graph, ros_env):
    path = _gap_log(tmp_path)
    got = listen(ros_graph)
    proc = start_replay(path, "--rate", "1", "--wait-for", BATTERY, env=ros_env)
    try:
        line = proc.stderr.readline()  # the note comes when the replay reaches the gap
        assert "log-time gap of 864000 s before message 12" in line and "waiting 864000 s" in line, line
        assert "--skip-gaps" in line
        proc.send_signal(signal.SIGINT)
        assert proc.wait(60) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=30)
    assert ros_graph.spin_until(lambda: len(got) >= 11, timeout=60)  # the 11 before the gap, not the 12th
    assert len(got) == 11
    got.clear()
    rc, out, err = replay_into(ros_graph, got, 12, path, "--skip-gaps", "--rate", "1", env=ros_env)
    assert rc == 0, err
    assert len(got) == 12 and "log-time gap of 864000 s before message 12" in err and "skipped (--skip-gaps)" in err
