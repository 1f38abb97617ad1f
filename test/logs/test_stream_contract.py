"""logs.stream_contract without ROS: the rows pushed as a source reads them (LiveStream, the bridge)
give the messages the file's streams give (import-log), however the rows are cut into reads."""
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from racecar_sim_ros.logs.stream_contract import LiveStream, Rows, StreamPlan, stamps_ns, streams

T0_NS = 1_750_000_000_000_000_000


def _log(n: int, period: float, gaps: list[int]):
    t = np.arange(n) * period
    for g in gaps:
        t[g % n:] += 3.5 * period  # a step off the period: a new segment
    return t, 48.0 - 1e-3 * np.arange(n), 5.0 + 1e-2 * np.arange(n)


def _file_messages(t, u, i, period, high_rate_hz, batch_s):
    def blocks():
        yield Rows(t, u, i, None, stamps_ns(t, T0_NS))

    plan = StreamPlan(blocks, period, 1 / period > high_rate_hz, 1, "U", "logger", True, False, batch_s)
    out, _ = streams(plan)
    return sorted((m for s in out for m in s), key=lambda m: (m[2], m[0]))


def _live_messages(t, u, i, period, high_rate_hz, batch_s, cuts):
    live = LiveStream(period, high_rate_hz, batch_s, "logger", "U", True)
    ns = stamps_ns(t, T0_NS)
    edges = [0, *sorted(set(cuts)), t.size]
    got = [m for a, b in zip(edges[:-1], edges[1:]) for m in live.push(ns[a:b], u[a:b], i[a:b])]
    got += list(live.flush())
    return sorted(got, key=lambda m: (m[2], m[0]))


def _comparable(msgs):
    return [(ns, order, topic, repr(m)) for ns, order, topic, m in msgs]


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 400), nb=st.integers(1, 50), gaps=st.lists(st.integers(0, 399), max_size=3),
       cuts=st.lists(st.integers(1, 399), max_size=8))
def test_batches_pushed_read_by_read_are_the_files_batches(n, nb, gaps, cuts):
    period = 1e-4
    t, u, i = _log(n, period, gaps)
    want = _file_messages(t, u, i, period, 2000.0, nb * period)
    got = _live_messages(t, u, i, period, 2000.0, nb * period, [c for c in cuts if c < n])
    assert _comparable(got) == _comparable(want)
    assert sum(len(m[3]["samples"]) for m in got if "samples" in m[3]) == n  # nothing held back


def test_per_sample_rows_give_one_battery_state_each_with_the_files_fields():
    period = 0.01
    t, u, i = _log(30, period, [])
    got = _live_messages(t, u, i, period, 2000.0, 0.1, [7, 19])
    assert len(got) == 30 and {m[2] for m in got} == {"/racecar/battery"}
    assert [m[0] for m in got] == stamps_ns(t, T0_NS).tolist()
    assert [m[3]["current"] for m in got] == [-x for x in i.tolist()]  # BatteryState: negative when discharging
