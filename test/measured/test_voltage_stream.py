"""Streaming voltage validation and filtering (what filter_node runs per message)."""
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from racecar_sim_ros.measured import VoltageFilter, VoltageSeriesError


def test_counts_every_rejected_sample_and_keeps_the_rest():
    s = VoltageFilter(u_min_v=10.0, u_max_v=60.0)
    t = np.arange(10) * 1_000_000  # 1 kHz, ns
    u = np.full(10, 48.0)
    u[2] = np.nan
    u[3] = 75.0
    s.add(t, u)
    s.add([5_000_000, 9_000_000, 10_000_000], [48.0, 48.0, 48.0])  # older, duplicate, new
    s.add([12_000_000, 11_000_000], [48.0, 48.0])  # inside one message: the second goes back
    c = s.counters
    assert (c.accepted, c.rejected_nan, c.rejected_range, c.rejected_order, c.rejected_duplicate) == (10, 1, 1, 2, 1)
    assert c.accepted + c.rejected == 10 + 3 + 2


def test_low_pass_tracks_a_step_with_its_time_constant_and_estimates_are_periodic():
    s = VoltageFilter(tau_s=0.05, estimate_period_s=0.01, gain_rel=0.0, offset_v=0.0)
    t = np.arange(0, 50_000) * 20_000  # 50 kS/s for 1 s
    u = np.where(t < 500_000_000, 48.0, 44.0)
    est = []
    for k in range(0, t.size, 5000):  # batches of 0.1 s
        est += s.add(t[k:k + 5000], u[k:k + 5000])
    assert s.counters.accepted == t.size
    te = np.array([e.t_ns for e in est]) * 1e-9
    ve = np.array([e.voltage for e in est])
    assert np.allclose(np.diff(te), 0.01, atol=2e-5)
    k = np.searchsorted(te, 0.5 + 0.05)  # one time constant after the step
    assert ve[k] == pytest.approx(44.0 + 4.0 * math.exp(-1), abs=0.05)
    assert ve[-1] == pytest.approx(44.0, abs=1e-3)
    # the same result for irregular spacing handled sample by sample
    s2 = VoltageFilter(tau_s=0.05, estimate_period_s=0.01)
    jitter = t + np.random.default_rng(0).integers(0, 5_000, t.size)
    s2.add(jitter, u)
    assert s2.estimates[-1].voltage == pytest.approx(44.0, abs=1e-3)


def test_uncertainty_combines_filtered_noise_and_calibration():
    rng = np.random.default_rng(3)
    t = np.arange(20_000) * 1_000_000  # 1 kHz, 20 s
    u = 48.0 + rng.normal(0, 0.05, t.size)
    s = VoltageFilter(tau_s=0.1, gain_rel=0.002, offset_v=0.01)
    s.add(t, u)
    assert s.noise_sigma_v == pytest.approx(0.05, rel=0.1)
    a = 1 - math.exp(-1e-3 / 0.1)
    expected = math.hypot(0.05 * math.sqrt(a / (2 - a)), math.hypot(0.002 * 48, 0.01))
    assert s.estimates[-1].uncertainty == pytest.approx(expected, rel=0.1)
    # the filtered values really scatter that little (noise part)
    v = np.array([e.voltage for e in s.estimates][100:])
    assert np.std(v) == pytest.approx(0.05 * math.sqrt(a / (2 - a)), rel=0.3)
    sup = s.supply()
    assert sup.t[0] == 0 and sup.u.size == len(s.estimates)


def test_bad_configuration():
    with pytest.raises(VoltageSeriesError, match="tau_s"):
        VoltageFilter(tau_s=0)
    with pytest.raises(VoltageSeriesError, match="u_min_v"):
        VoltageFilter(u_min_v=50, u_max_v=40)
    with pytest.raises(VoltageSeriesError, match="length"):
        VoltageFilter().add([1, 2], [48.0])


def test_the_measured_series_starts_at_the_launch():
    from racecar_sim_ros.measured import launch_index, measured_supply
    t = np.arange(0, 10, 0.01)
    u = np.where(t < 2.0, 48.0, 45.0 - 0.2 * (t - 2.0))  # idle, then the sag when the motor draws current
    u = u + np.random.default_rng(1).normal(0, 0.02, t.size)
    k = launch_index(t, u)
    assert t[k] == pytest.approx(2.0, abs=0.03)  # the last idle sample before the sag
    s = measured_supply(t, u, 0.05)
    assert s.t[0] == 0 and s.u[2] < 45.5 and s.t[-1] == pytest.approx(t[-1] - t[k], abs=1e-9)
    # a slow drift is no launch, and a series that starts with the run is kept whole
    assert launch_index(t, 48.0 - 0.25 * t) == 0
    assert launch_index(t, np.where(t < 0.02, 48.0, 45.0)) <= 1  # at most the one idle sample
    assert measured_supply(t, u, 0.05, align="start").t[-1] == pytest.approx(t[-1])


def test_gaps_cost_nothing_and_a_new_log_restarts_the_series():
    s = VoltageFilter(estimate_period_s=0.01)
    s.add(np.arange(100) * 1_000_000, np.full(100, 48.0))
    n = len(s.estimates)
    # an hour's gap, then the log goes on: at most one estimate for the gap (a stamp far ahead is
    # held until the next sample confirms it, measured.clock)
    s.add(np.array([3600 * 10**9, 3600 * 10**9 + 1_000_000]), np.array([47.0, 47.0]))
    assert len(s.estimates) <= n + 2
    s.add(np.array([10**18]), np.array([47.0]))  # a jump to epoch time, confirmed by the next sample
    s.add(np.array([10**18 + 1_000_000]), np.array([47.0]))
    assert s.counters.accepted == 104
    s.add(np.array([5_000_000]), np.array([46.0]))  # one stray old sample: rejected, nothing else
    assert s.counters.rejected_order == 1 and s.counters.restarts == 0
    for k in range(100):  # the log again from its start, sample by sample: after 50 a new series
        s.add(np.array([k * 1_000_000]), np.array([46.0]))
    # the stray one and the first 49 of the new log were out of order; the 50th starts the new series
    assert s.counters.restarts == 1 and s.counters.rejected_order == 50
    assert s.counters.accepted == 104 + 51
    assert s.estimates[0].t_ns == 49 * 1_000_000 and s.estimates[-1].voltage < 47.0
    # single-sample messages (BatteryState) still know the sample spacing
    s2 = VoltageFilter()
    for k in range(10):
        s2.add([k * 1_000_000], [48.0])
    assert s2.sample_period_s() == pytest.approx(1e-3)


def _clock_log(stray: dict[int, int], n=1000, period=10_000_000):
    """A 100 Hz log's stamps [ns, from today's epoch] with stamp k moved by ``stray[k]`` ns."""
    t = 1_766_000_000 * 10**9 + np.arange(n, dtype=np.int64) * period
    for k, d in stray.items():
        t[k] += d
    return t


@pytest.mark.parametrize("shift_ns", [5 * 10**9, 2**61, -5 * 10**9], ids=["5s_ahead", "bitflip_68y_ahead", "5s_behind"])
@pytest.mark.parametrize("batch", [False, True], ids=["battery_state", "batch"])
def test_a_lone_stray_stamp_costs_that_sample_only(shift_ns, batch):
    """One stamp 5 s ahead, 68 years ahead (a flipped bit) or 5 s behind, in the middle of a log:
    that sample is rejected (out of order), the series goes on; no restart, no jump, one missing."""
    t = _clock_log({500: shift_ns})
    s = VoltageFilter()
    if batch:
        s.add(t, np.full(t.size, 48.0), period_s=0.01)
    else:
        _one_by_one(s, t)
    c = s.counters
    assert (c.accepted, c.rejected_order, c.restarts, c.jumps, c.missing) == (999, 1, 0, 0, 1), c.as_dict()
    assert c.outliers == (1 if shift_ns > 0 else 0)
    assert s.estimates[-1].t_ns > t[-2] - 20_000_000 and s.estimates[-1].t_ns < t[-1] + 1


def test_a_sustained_jump_ahead_keeps_every_sample():
    """The stamps jump 5 s ahead and stay there (a logger pause, a new time base): all accepted."""
    t = _clock_log({k: 5 * 10**9 for k in range(500, 1000)})
    s = VoltageFilter()
    _one_by_one(s, t)
    c = s.counters
    assert (c.accepted, c.rejected, c.restarts, c.outliers) == (1000, 0, 0, 0), c.as_dict()
    s2 = VoltageFilter()  # the jump's first sample ends a message: held, decided by the next one
    s2.add(t[:501], np.full(501, 48.0))
    assert s2.counters.accepted == 500
    s2.add(t[501:], np.full(499, 48.0))
    assert s2.counters.accepted == 1000 and s2.counters.rejected == 0


def test_series_repair_drops_a_lone_stamp_ahead_alone():
    """validate_series (a file's series) judges the stamps as the stream does."""
    from racecar_sim_ros.measured import validate_series

    t = _clock_log({500: 5 * 10**9}).astype(np.float64) * 1e-9
    tc, _, rep = validate_series(t, np.full(t.size, 48.0), repair=True)
    assert rep.out_of_order_dropped == 1 and tc.size == 999 and np.all(np.diff(tc) > 0)


def _one_by_one(flt, t_ns, u=48.0):
    for t in t_ns:
        flt.add(np.array([t]), np.array([u]))


def test_missing_samples_are_counted_against_the_median_spacing():
    """A gap of k nominal periods between two received samples is k - 1 missing samples; the
    other counters keep their meaning (a NaN sample arrived: rejected, not missing)."""
    period = 1_000_000  # 1 kHz
    t = np.arange(2000) * period
    keep = np.ones(t.size, bool)
    keep[3] = False  # before the period is known (judged once it is)
    keep[500:510] = False  # 10 missing: a gap of 11 periods
    keep[1200] = False
    t = t[keep]
    s = VoltageFilter()
    _one_by_one(s, t[:1000])
    s.add(t[1000:], np.where(np.arange(t.size - 1000) == 5, np.nan, 48.0))  # the rest in one message, one NaN
    c = s.counters
    assert (c.missing, c.gaps, c.jumps) == (12, 3, 0)
    assert c.accepted == t.size - 1 and c.rejected_nan == 1 and c.rejected == 1
    assert s.nominal_period_s() == pytest.approx(1e-3)
    # stamp jitter of up to +-20 % of a period is no gap (spacings up to 1.4 periods); a forward
    # jump over max_gap_s is a jump, not missing samples
    s2 = VoltageFilter()
    rng = np.random.default_rng(4)
    _one_by_one(s2, np.arange(500) * period + rng.integers(-200_000, 200_000, 500) + 10**9)
    assert s2.counters.missing == 0 and s2.counters.accepted == 500
    s2.add(np.array([3600 * 10**9]), np.array([48.0]))
    s2.add(np.array([3600 * 10**9 + period]), np.array([48.0]))  # the log goes on after the jump
    assert s2.counters.jumps == 1 and s2.counters.missing == 0 and s2.counters.accepted == 502
    assert set(c.as_dict()) >= {"accepted", "rejected_nan", "rejected_range", "rejected_order", "rejected_duplicate",
                                "restarts", "missing", "gaps", "jumps", "outliers"}


def test_a_lost_batch_is_missing_samples_at_the_batch_sample_period():
    s = VoltageFilter()
    n, dt = 500, 20_000  # 50 kS/s
    for b in (0, 1, 3, 4):  # batch 2 lost
        t = (b * n + np.arange(n)) * dt
        s.add(t, np.full(n, 48.0), period_s=2e-5)
    assert s.counters.missing == n and s.counters.gaps == 1 and s.counters.accepted == 4 * n
    assert s.nominal_period_s() == pytest.approx(2e-5)
    # duplicates and out-of-order samples are rejected, they do not make or fill gaps
    s.add(np.array([0, 5 * n * dt]), np.array([48.0, 48.0]), period_s=2e-5)
    assert s.counters.rejected_order == 1 and s.counters.missing == n
    # a new log (the time went back by more than restart_jump_s) counts gaps from its own first sample
    s3 = VoltageFilter()
    _one_by_one(s3, np.arange(3000) * 1_000_000)
    _one_by_one(s3, np.concatenate((np.arange(100), np.arange(103, 200))) * 1_000_000)
    assert s3.counters.restarts == 1 and s3.counters.missing == 3  # 100, 101, 102


@settings(max_examples=60, deadline=None)
@given(drop=st.lists(st.booleans(), min_size=30, max_size=300), cuts=st.lists(st.integers(1, 40), max_size=20),
       batch=st.booleans())
def test_missing_equals_the_samples_dropped_between_the_first_and_the_last(drop, cuts, batch):
    """Whatever is dropped between the first and the last received sample, and however the stream
    is cut into messages, missing counts exactly the dropped samples (without a stated period: as
    long as most spacings are the nominal one, so their median is the period)."""
    if not batch:
        assume(3 * sum(drop) < len(drop))
    t = np.arange(len(drop) + 20) * 1_000_000
    keep = np.array([True] * 10 + [not d for d in drop] + [True] * 10)
    tt = t[keep]
    s = VoltageFilter()
    k = 0
    for c in cuts + [tt.size]:
        part = tt[k:k + c]
        if part.size:
            s.add(part, np.full(part.size, 48.0), period_s=1e-3 if batch else None)
        k += c
        if k >= tt.size:
            break
    assert s.counters.accepted == tt.size
    assert s.counters.missing == int((~keep).sum())
