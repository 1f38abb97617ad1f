"""The estimate series a voltage stream holds: bounded by max_estimates, exact within it, and
24 B per estimate (filter_node's memory no longer grows ~60 B per raw sample of a long log)."""
import tracemalloc
from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from racecar_sim_ros.measured import VoltageFilter, VoltageSeriesError, estimates_supply
from racecar_sim_ros.measured.estimates import EstimateBuffer


def _long_stream(n: int, per_message: int, seed: int = 0):
    """A generated 1 kHz battery log (ns, V): idle, a launch sag, recovery, with noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=np.int64) * 1_000_000
    u = 48.0 - 3.0 * ((t // 1_000_000_000) % 20 >= 10) + 0.02 * rng.standard_normal(n)
    for i in range(0, n, per_message):
        yield t[i:i + per_message], u[i:i + per_message]


def test_a_long_stream_holds_at_most_max_estimates_and_the_newest_exactly():
    flt = VoltageFilter(max_estimates=500)
    emitted, held_max = [], 0
    for t, u in _long_stream(300_000, 250):
        emitted.extend(flt.add(t, u))
        held_max = max(held_max, len(flt.estimates))
        assert flt.estimates._t.size <= 2 * 500  # the arrays behind it, too
    assert len(emitted) == 30_000 and held_max == 500
    assert flt.estimates.dropped == len(emitted) - 500
    t_ns, v, u = flt.estimate_arrays()
    tail = emitted[-500:]
    assert t_ns.tolist() == [e.t_ns for e in tail]
    assert v.tolist() == [e.voltage for e in tail] and u.tolist() == [e.uncertainty for e in tail]
    assert flt.mean_voltage() == float(np.mean([e.voltage for e in tail]))
    sup, want = flt.supply(), estimates_supply(t_ns, v, u)[0]
    assert np.array_equal(sup.t, want.t) and np.array_equal(sup.u, want.u)


def test_within_max_estimates_the_series_is_every_estimate_published():
    """What the screens use is exactly the estimate series the node published (the default cap:
    a 2-hour 1 kHz log's 720,000 estimates fit)."""
    flt = VoltageFilter()
    emitted = []
    for t, u in _long_stream(60_000, 333, seed=1):
        emitted.extend(flt.add(t, u))
    assert len(flt.estimates) == len(emitted) == 6000 and flt.estimates.dropped == 0
    assert [(e.t_ns, e.voltage, e.uncertainty) for e in flt.estimates] == \
        [(e.t_ns, e.voltage, e.uncertainty) for e in emitted]
    assert flt.estimates[-1].t_ns == emitted[-1].t_ns and flt.estimates[0].voltage == emitted[0].voltage
    assert flt.mean_voltage() == float(np.mean([e.voltage for e in emitted]))
    assert VoltageFilter().max_estimates >= 2 * 3600 * 100  # 2 h of estimates at the default 10 ms


def test_memory_per_sample_of_a_long_stream_is_a_few_bytes():
    """400,000 samples (40,000 estimates) through the default filter: the memory it keeps grows by
    the estimate arrays only (24 B per estimate, grown by doubling), not by objects per estimate."""
    flt = VoltageFilter()
    messages = list(_long_stream(400_000, 1000, seed=2))
    for t, u in messages[:10]:
        flt.add(t, u)
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        for t, u in messages[10:]:
            flt.add(t, u)
        grown = tracemalloc.get_traced_memory()[0] - base
    finally:
        tracemalloc.stop()
    per_sample = grown / (390 * 1000)
    assert per_sample < 8.0, f"{per_sample:.1f} B per sample kept"
    assert len(flt.estimates) == 40_000


@settings(max_examples=60, deadline=None)
@given(cap=st.integers(2, 40), sizes=st.lists(st.integers(0, 90), max_size=30))
def test_the_buffer_is_a_bounded_fifo(cap, sizes):
    buf, ref, k, total = EstimateBuffer(cap), deque(maxlen=cap), 0, 0
    for n in sizes:
        t = np.arange(k, k + n, dtype=np.int64)
        buf.extend(t, t * 0.5, t * 0.25)
        ref.extend(t.tolist())
        k, total = k + n, total + n
        assert len(buf) == len(ref) and buf._t.size <= 2 * cap
        assert buf.arrays()[0].tolist() == list(ref)
        assert buf.dropped == total - len(ref)
        if ref:
            assert buf[-1].t_ns == ref[-1] and buf[0].voltage == ref[0] * 0.5
    buf.clear()
    assert len(buf) == 0 and not buf and np.isnan(buf.mean_voltage())


@pytest.mark.parametrize("cap", [1, 0, -3, 2.5])
def test_a_capacity_below_two_is_refused(cap):
    with pytest.raises(VoltageSeriesError, match=f"max_estimates = {cap!r}"):
        EstimateBuffer(cap)
