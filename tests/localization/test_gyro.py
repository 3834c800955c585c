"""Gyro conversion (ARIA's constants), at-rest bias, per-direction scale, Allan deviation, temperature fit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from daq.localization.gyro import (
    GYRO_RATE_HZ,
    GYRO_SCALER_NOMINAL,
    AtRestBiasEstimator,
    GyroError,
    apparent_arw_deg_rt_s,
    apply_deadband,
    counts_to_rate_deg_s,
    estimate_bias,
    fit_bias_temperature,
    integrate_counts_deg,
    noise_terms,
    overlapping_adev,
    scale_from_turn,
)

LSB_DEG_S = (5 / 1023) * (300 / 2.5) * GYRO_SCALER_NOMINAL


def test_aria_conversion_ten_counts_above_bias_is_cw() -> None:
    assert counts_to_rate_deg_s(522, 512) == pytest.approx(-9.537, abs=1e-3)
    assert counts_to_rate_deg_s(502, 512) == pytest.approx(9.537, abs=1e-3)
    assert LSB_DEG_S == pytest.approx(0.954, abs=1e-3)


def test_per_direction_scalers() -> None:
    rates = counts_to_rate_deg_s(np.array([502.0, 522.0]), 512.0, scaler_ccw=1.6, scaler_cw=1.7)
    assert rates[0] == pytest.approx(10 * 5 / 1023 * 120 * 1.6)
    assert rates[1] == pytest.approx(-10 * 5 / 1023 * 120 * 1.7)


def test_deadband_only_at_rest() -> None:
    assert apply_deadband(513.5, 512.0, at_rest=True) == 512.0
    assert apply_deadband(513.5, 512.0, at_rest=False) == 513.5
    assert apply_deadband(514.5, 512.0, at_rest=True) == 514.5


def test_at_rest_estimator_follows_arias_criteria() -> None:
    est = AtRestBiasEstimator()
    rng = np.random.default_rng(1)
    t = 0.0
    for _ in range(30):  # 0.75 s: not long enough yet
        est.add(512 + rng.integers(-1, 2), t, 0.0, 0.0)
        t += 0.025
    assert not est.ready
    for _ in range(20):
        est.add(512 + rng.integers(-1, 2), t, 0.0, 0.0)
        t += 0.025
    assert est.ready and est.bias_counts == pytest.approx(512, abs=0.3)
    est.add(512, t, 5.0, 0.0)  # moving: restart
    assert est.n_readings == 0 and not est.ready
    for _ in range(10):
        est.add(512, t, 0.0, 0.0)
        t += 0.025
    est.add(530, t, 0.0, 0.0)  # 3.5 % off the mean: restart from this reading
    assert est.n_readings == 1 and est.bias_counts == 530
    with pytest.raises(GyroError):
        AtRestBiasEstimator().bias_counts  # noqa: B018


def test_bias_mean_with_dithering_noise_is_within_005_count() -> None:
    rng = np.random.default_rng(7)
    true_bias = 511.37
    hits = 0
    for _ in range(40):  # 30 s at 40 Hz, 0.5 count rms: σ(b̂) ≈ 0.015 count
        est = estimate_bias(np.round(true_bias + rng.normal(0, 0.5, size=int(30 * GYRO_RATE_HZ))))
        assert est.dithered
        hits += abs(est.bias_counts - true_bias) <= 0.05
    assert hits >= 38
    quiet = estimate_bias(np.round(true_bias + rng.normal(0, 0.1, size=1200)))
    assert not quiet.dithered


def test_integration_and_scale_per_direction() -> None:
    k_true = GYRO_SCALER_NOMINAL * 1.02
    rate = 30.0  # °/s CCW for 60 s: 1800°
    counts = 512 - rate / ((5 / 1023) * 120 * k_true) * np.ones(int(60 * GYRO_RATE_HZ))
    theta_gyro = integrate_counts_deg(counts, 512.0)
    assert theta_gyro == pytest.approx(1800 / 1.02, rel=1e-9)
    assert scale_from_turn(1800.0, theta_gyro) == pytest.approx(k_true, rel=1e-9)
    with pytest.raises(GyroError, match="opposite signs"):
        scale_from_turn(-1800.0, theta_gyro)
    with pytest.raises(GyroError, match="quarter turn"):
        scale_from_turn(10.0, 10.0)


def test_allan_white_noise_reads_back_arw() -> None:
    n_arw = 0.0707  # °/√s
    rng = np.random.default_rng(3)
    rate = rng.normal(0.0, n_arw * math.sqrt(GYRO_RATE_HZ), size=int(1200 * GYRO_RATE_HZ))
    terms = noise_terms(overlapping_adev(rate, GYRO_RATE_HZ))
    assert terms.arw_deg_rt_s == pytest.approx(n_arw, rel=0.10)
    # the √(f_s/2) convention would read back 1/√2 low: make sure we are not there
    assert terms.arw_deg_rt_s > n_arw / math.sqrt(2) * 1.2


def test_allan_quantised_noise_matches_apparent_arw() -> None:
    n_arw = 0.0707
    rng = np.random.default_rng(4)
    true_rate = rng.normal(0.0, n_arw * math.sqrt(GYRO_RATE_HZ), size=int(1200 * GYRO_RATE_HZ))
    counts = np.round(512.3 - true_rate / LSB_DEG_S)
    rate = counts_to_rate_deg_s(counts, 512.3)
    n_app = apparent_arw_deg_rt_s(n_arw, LSB_DEG_S, GYRO_RATE_HZ)
    assert n_app == pytest.approx(0.083, abs=0.002)
    assert noise_terms(overlapping_adev(rate, GYRO_RATE_HZ)).arw_deg_rt_s == pytest.approx(n_app, rel=0.10)


def test_allan_bias_instability_floor_of_a_random_walk_plus_white() -> None:
    rng = np.random.default_rng(5)
    n = int(3600 * GYRO_RATE_HZ)
    walk = np.cumsum(rng.normal(0, 2e-4, size=n))
    rate = rng.normal(0, 0.3, size=n) + walk
    res = overlapping_adev(rate, GYRO_RATE_HZ)
    terms = noise_terms(res)
    assert res.taus_s[0] == pytest.approx(1 / GYRO_RATE_HZ)
    assert 1.0 < terms.tau_min_s < res.taus_s[-1]
    assert terms.bias_instability_deg_s > 0


def test_allan_rejects_bad_input() -> None:
    with pytest.raises(GyroError, match="NaN"):
        overlapping_adev([0.0, math.nan, 1.0, 2.0, 3.0], 40.0)
    with pytest.raises(GyroError, match="at least 4"):
        overlapping_adev([0.0, 1.0], 40.0)


def test_temperature_fit_recovers_line() -> None:
    temps = np.array([20.0, 25.0, 30.0, 35.0, 40.0])
    biases = 511.0 + 0.04 * (temps - 30.0) + np.array([0.01, -0.01, 0.0, 0.01, -0.01])
    fit = fit_bias_temperature(temps, biases)
    assert fit.coeff_counts_per_unit == pytest.approx(0.04, abs=2e-3)
    assert fit.bias_at(30.0) == pytest.approx(511.0, abs=0.01)
    with pytest.raises(GyroError, match="same temperature"):
        fit_bias_temperature([25.0, 25.0], [511.0, 511.1])
