"""Streaming voltage validation and filtering (what filter_node runs per message)."""
import math

import numpy as np
import pytest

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
    s.add(np.array([3600 * 10**9]), np.array([47.0]))  # an hour's gap: one sample, at most one estimate
    assert len(s.estimates) <= n + 1
    s.add(np.array([10**18]), np.array([47.0]))  # a jump to epoch time returns at once
    assert s.counters.accepted == 102
    s.add(np.array([5_000_000]), np.array([46.0]))  # one stray old sample: rejected, nothing else
    assert s.counters.rejected_order == 1 and s.counters.restarts == 0
    for k in range(100):  # the log again from its start, sample by sample: after 50 a new series
        s.add(np.array([k * 1_000_000]), np.array([46.0]))
    # the stray one and the first 49 of the new log were out of order; the 50th starts the new series
    assert s.counters.restarts == 1 and s.counters.rejected_order == 50
    assert s.counters.accepted == 102 + 51
    assert s.estimates[0].t_ns == 49 * 1_000_000 and s.estimates[-1].voltage < 47.0
    # single-sample messages (BatteryState) still know the sample spacing
    s2 = VoltageFilter()
    for k in range(10):
        s2.add([k * 1_000_000], [48.0])
    assert s2.sample_period_s() == pytest.approx(1e-3)
