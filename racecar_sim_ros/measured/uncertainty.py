"""Uncertainty of a measured battery-voltage level: calibration and noise.

The standard uncertainty of the voltage *level* of a (validated) series:

* calibration: ``u_cal = sqrt((gain_rel * |mean U|)^2 + offset_v^2)`` (fully correlated over the
  series: a gain or offset error shifts every sample); the defaults :data:`GAIN_REL` = 0.2 % and
  :data:`OFFSET_V` = 10 mV are assumptions for an ADC behind a resistive divider (filter_node's
  ``logger_gain_error`` / ``logger_offset_error_v``) -- pass the figures of your logger's calibration;
* noise: the white-noise standard deviation sigma is estimated robustly from second differences
  (``sigma = 1.4826 * MAD(d2) / sqrt(6)``, insensitive to the smooth signal and to outliers), and
  its effect on the level is ``sigma / sqrt(n_eff)`` (white-noise assumption: ``n_eff`` = the
  number of samples unless given);
* total: ``sqrt(u_cal^2 + (sigma / sqrt(n_eff))^2)``.

The streaming filter (:mod:`.stream`) uses the same noise estimate and calibration figures for
the uncertainty of each low-passed estimate.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from racecar_sim_ros.measured.validate import VoltageSeriesError, as_1d

#: logger calibration, 1 sigma: relative gain error and offset error (V)
GAIN_REL = 0.002
OFFSET_V = 0.01


def estimate_noise_sigma(u) -> float:
    """Robust white-noise standard deviation (V) of a sampled signal, from second differences.

    ``1.4826 * MAD(u[k+1] - 2 u[k] + u[k-1]) / sqrt(6)``: exact for white Gaussian noise on a
    locally linear signal, insensitive to outliers. Needs at least 5 samples.
    """
    u = as_1d("u", u)
    if u.size < 5:
        raise VoltageSeriesError(f"u: the noise estimate needs at least 5 samples, got {u.size}")
    if not np.all(np.isfinite(u)):
        raise VoltageSeriesError("u: NaN/Inf samples; validate the series first (validate_series)")
    d2 = u[2:] - 2.0 * u[1:-1] + u[:-2]
    mad = float(np.median(np.abs(d2 - np.median(d2))))
    return 1.4826 * mad / math.sqrt(6.0)


def calibration_v(voltage_v: float, gain_rel: float = GAIN_REL, offset_v: float = OFFSET_V) -> float:
    """1-sigma calibration uncertainty (V) of a voltage: ``sqrt((gain_rel * |U|)^2 + offset_v^2)``."""
    return math.hypot(gain_rel * abs(voltage_v), offset_v)


@dataclass(frozen=True)
class VoltageUncertainty:
    """Standard uncertainty (1 sigma, V) of the measured voltage level, and its parts."""

    mean_v: float  # time-weighted mean of the series (V)
    noise_sigma_v: float  # per-sample white-noise standard deviation (V)
    n_samples: int
    n_eff: float  # independent samples assumed for the noise of the level
    noise_of_mean_v: float  # noise_sigma_v / sqrt(n_eff)
    gain_rel: float  # relative gain (calibration) uncertainty, 1 sigma
    offset_v: float  # offset (calibration) uncertainty, 1 sigma (V)
    calibration_v: float  # sqrt((gain_rel * |mean|)^2 + offset^2)
    total_v: float  # sqrt(calibration^2 + noise_of_mean^2)

    @property
    def relative(self) -> float:
        return self.total_v / abs(self.mean_v) if self.mean_v else math.inf

    def as_dict(self) -> dict:
        return {**asdict(self), "relative": self.relative}


def time_weighted_mean(t, u, t_from: float | None = None, t_to: float | None = None) -> float:
    """Mean of the piecewise-linear U(t) over ``[t_from, t_to]`` (default: the whole series).

    Outside the samples U is held constant (as the simulation does)."""
    t = as_1d("t", t)
    u = as_1d("u", u)
    a = float(t[0]) if t_from is None else float(t_from)
    b = float(t[-1]) if t_to is None else float(t_to)
    if not b > a:
        return float(np.interp(a, t, u))
    inner = (t > a) & (t < b)
    tt = np.concatenate(([a], t[inner], [b]))
    uu = np.interp(tt, t, u)
    return float(np.trapezoid(uu, tt) / (b - a))


def check_uncertainty_v(value: float, name: str = "uncertainty_v") -> float:
    """A given standard uncertainty (V): a finite number >= 0, else :class:`VoltageSeriesError`."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not (math.isfinite(value) and value >= 0):
        raise VoltageSeriesError(f"{name} = {value!r} must be a finite number >= 0 V")
    return float(value)


def estimate_uncertainty(t, u, *, gain_rel: float = GAIN_REL, offset_v: float = OFFSET_V,
                         noise_sigma_v: float | None = None, n_eff: float | None = None,
                         t_from: float | None = None, t_to: float | None = None) -> VoltageUncertainty:
    """Standard uncertainty of the level of a (validated) measured series; see the module docstring.

    ``t_from``/``t_to`` restrict the mean (and the noise estimate) to the part of the series the
    simulation uses."""
    t = as_1d("t", t)
    u = as_1d("u", u)
    if not (math.isfinite(gain_rel) and 0 <= gain_rel < 1):
        raise VoltageSeriesError(f"gain_rel = {gain_rel!r} must be in [0, 1) (relative, 1 sigma)")
    if not (math.isfinite(offset_v) and offset_v >= 0):
        raise VoltageSeriesError(f"offset_v = {offset_v!r} must be a finite number >= 0 V")
    sel = np.ones(t.size, dtype=bool)
    if t_from is not None:
        sel &= t >= t_from
    if t_to is not None:
        sel &= t <= t_to
    us = u[sel]
    if noise_sigma_v is None:
        noise_sigma_v = estimate_noise_sigma(us if us.size >= 5 else u)
    else:
        noise_sigma_v = check_uncertainty_v(noise_sigma_v, "noise_sigma_v")
    n = int(max(us.size, 1))
    if n_eff is None:
        n_eff = float(n)
    elif not (math.isfinite(n_eff) and n_eff >= 1):
        raise VoltageSeriesError(f"n_eff = {n_eff!r} must be a number >= 1")
    mean = time_weighted_mean(t, u, t_from, t_to)
    cal = calibration_v(mean, gain_rel, offset_v)
    nm = noise_sigma_v / math.sqrt(n_eff)
    return VoltageUncertainty(mean, float(noise_sigma_v), n, float(n_eff), nm, float(gain_rel), float(offset_v),
                              cal, math.hypot(cal, nm))
