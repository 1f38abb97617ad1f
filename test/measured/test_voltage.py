"""Measured voltage series -> MeasuredVoltage: validation, counted repair, uncertainty (measured)."""
import math

import numpy as np
import pytest

from racecar_sim_ros.model.sim import MeasuredVoltage
from racecar_sim_ros.measured import (VoltageSeries, VoltageSeriesError, estimate_noise_sigma, estimate_uncertainty,
                                      load_voltage_csv, time_weighted_mean, validate_series)


def series(n=2001, rate=1000.0, sigma=0.05, seed=1, t0=12.5):
    """A sagging 48 V battery under a launch load, sampled at ``rate`` with white noise."""
    rng = np.random.default_rng(seed)
    t = t0 + np.arange(n) / rate
    tr = t - t0
    u = 48.0 - 4.0 * np.exp(-tr / 0.5) - 1.5 * tr / tr[-1] + sigma * rng.standard_normal(n)
    return t, u


def test_clean_series_passes_unchanged():
    t, u = series()
    tc, uc, rep = validate_series(t, u)
    assert np.array_equal(tc, t) and np.array_equal(uc, u)
    assert not rep.repaired and rep.dropped == 0 and rep.gaps == []
    assert rep.sample_period_s == pytest.approx(1e-3)
    assert "no problems" in rep.summary()


@pytest.mark.parametrize("field,index,value,needle", [
    ("u", 17, math.nan, "NaN/Inf"),
    ("t", 40, math.inf, "NaN/Inf"),
    ("u", 5, 250.0, "out of range"),
    ("u", 6, -1.0, "out of range"),
])
def test_bad_samples_are_refused_with_field_value_and_allowed(field, index, value, needle):
    t, u = series()
    (u if field == "u" else t)[index] = value
    with pytest.raises(VoltageSeriesError) as e:
        validate_series(t, u, u_max_v=100.0)
    msg = str(e.value)
    assert needle in msg and f"{field}[{index}]" in msg and "allowed" in msg and "repair=True" in msg


def test_non_monotonic_and_duplicate_time_refused():
    t, u = series()
    t[100] = t[50]  # goes back in time
    with pytest.raises(VoltageSeriesError, match=r"out of time order, first t\[100\]"):
        validate_series(t, u)
    t, u = series()
    t[200] = t[199]
    with pytest.raises(VoltageSeriesError, match=r"repeated timestamp.*t\[200\]"):
        validate_series(t, u)


def test_gap_refused_then_bridged_and_reported():
    t, u = series()
    keep = np.ones(t.size, bool)
    keep[500:800] = False  # 0.3 s of lost samples
    t, u = t[keep], u[keep]
    with pytest.raises(VoltageSeriesError, match="gap"):
        validate_series(t, u)
    tc, uc, rep = validate_series(t, u, repair=True)
    assert tc.size == t.size and len(rep.gaps) == 1
    assert rep.gap_bridged_s == pytest.approx(0.301, abs=1e-9)
    assert rep.repaired and "bridged" in rep.summary()
    with pytest.raises(VoltageSeriesError, match="max_bridge_s"):
        validate_series(t, u, repair=True, max_bridge_s=0.1)
    # an explicit max_gap_s above the gap accepts it
    validate_series(t, u, max_gap_s=0.5)


def test_repair_drops_and_counts_every_kind():
    t, u = series()
    n = t.size
    u[[10, 11, 12]] = math.nan
    u[30] = 1e6
    t[60] = t[55]  # older
    t[70] = t[69]  # duplicate
    tc, uc, rep = validate_series(t, u, repair=True)
    assert rep.nan_dropped == 3 and rep.out_of_range_dropped == 1
    assert rep.out_of_order_dropped == 1 and rep.duplicate_dropped == 1
    assert rep.dropped == 6 and rep.n_out == n - 6 == tc.size
    assert np.all(np.diff(tc) > 0) and np.all(np.isfinite(uc)) and uc.max() < 100
    d = rep.as_dict()
    assert d["dropped"] == 6 and d["repaired"] is True
    # the repaired series is accepted by the simulation's supply type
    MeasuredVoltage(tc, uc)


def test_repair_refuses_when_too_much_is_bad():
    t, u = series(n=100)
    u[:20] = math.nan
    with pytest.raises(VoltageSeriesError, match="more than max_drop_fraction"):
        validate_series(t, u, repair=True)
    validate_series(t, u, repair=True, max_drop_fraction=0.5)


def test_shape_and_setting_errors():
    with pytest.raises(VoltageSeriesError, match="same length"):
        validate_series([0, 1, 2], [1, 2])
    with pytest.raises(VoltageSeriesError, match="at least 2"):
        validate_series([0.0], [48.0])
    with pytest.raises(VoltageSeriesError, match="1-D"):
        validate_series(np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(VoltageSeriesError, match="u_max_v"):
        validate_series([0, 1], [1, 2], u_min_v=5, u_max_v=1)


def test_noise_estimate_recovers_sigma_despite_signal_and_outliers():
    for sigma in (0.01, 0.05, 0.2):
        t, u = series(n=20001, sigma=sigma, seed=3)
        u[::997] += 5.0  # sparse spikes must not inflate the robust estimate much
        est = estimate_noise_sigma(u)
        assert est == pytest.approx(sigma, rel=0.05)


def test_uncertainty_components():
    t, u = series(n=4001, sigma=0.1)
    un = estimate_uncertainty(t, u, gain_rel=0.002, offset_v=0.01)
    assert un.mean_v == pytest.approx(time_weighted_mean(t, u))
    assert un.calibration_v == pytest.approx(math.hypot(0.002 * un.mean_v, 0.01))
    assert un.noise_of_mean_v == pytest.approx(un.noise_sigma_v / math.sqrt(4001))
    assert un.total_v == pytest.approx(math.hypot(un.calibration_v, un.noise_of_mean_v))
    assert un.total_v < 0.2  # a measured U is known far better than Table 1's +-2.4 V
    with pytest.raises(VoltageSeriesError, match="gain_rel"):
        estimate_uncertainty(t, u, gain_rel=-0.1)


def test_time_weighted_mean_of_linear_ramp():
    t = np.array([0.0, 1.0, 3.0])
    u = np.array([10.0, 20.0, 40.0])
    assert time_weighted_mean(t, u) == pytest.approx((15 * 1 + 30 * 2) / 3)
    assert time_weighted_mean(t, u, 0.5, 2.0) == pytest.approx((17.5 * 0.5 + 25 * 1.0) / 1.5)


def test_to_measured_voltage_rebases_time_and_carries_uncertainty(tmp_path):
    t, u = series()
    ms = VoltageSeries.from_samples(t, u, lowpass=False, align="start")
    assert ms.t_offset_s == pytest.approx(12.5)
    assert ms.supply.t[0] == 0.0 and ms.supply.uncertainty == pytest.approx(ms.uncertainty.total_v)
    ms2 = VoltageSeries.from_samples(t, u, lowpass=False, align="start", uncertainty_v=0.3)
    assert ms2.supply.uncertainty == 0.3
    p = tmp_path / "u.csv"
    lines = ["t_s,u_V"] + [f"{a},{b}" for a, b in zip(t[:50], u[:50])] + ["1000.0,"]
    p.write_text("\n".join(lines))
    tt, uu = load_voltage_csv(p)
    assert tt.size == 51 and math.isnan(uu[-1])
    with pytest.raises(VoltageSeriesError, match="NaN"):
        VoltageSeries.from_samples(tt, uu, lowpass=False, align="start")
