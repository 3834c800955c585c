"""Path loss: OLS, Tobit, dual slope and the route-block bootstrap recover known parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from daq.analysis.errors import AnalysisError
from daq.analysis.pathloss import (
    bootstrap_break_ci,
    bootstrap_path_loss,
    fit_dual_slope,
    fit_path_loss,
    fit_path_loss_tobit,
    route_blocks,
)


def _iid(seed: int, n: int = 2000, hi: float = 30.0, eta: float = 3.0, sigma: float = 4.0):
    rng = np.random.default_rng(seed)
    d = np.exp(rng.uniform(0.0, math.log(hi), n))
    return d, -40.0 - 10 * eta * np.log10(d) + rng.normal(0, sigma, n)


def test_ols_recovers_parameters() -> None:
    # n = 2000 iid: SE(η) ≈ σ/(10·sd(log10 d)·√n) ≈ 0.04, SE(β) ≈ 0.2 dB, SE(σ) ≈ σ/√(2n) = 0.06 dB;
    # tolerances are about 2.5 standard errors.
    d, p = _iid(1)
    fit = fit_path_loss(d, p)
    assert fit.eta == pytest.approx(3.0, abs=0.1)
    assert fit.beta_db == pytest.approx(-40.0, abs=0.5)
    assert fit.sigma_db == pytest.approx(4.0, abs=0.2)
    assert fit.n == 2000 and fit.n_excluded == 0
    assert any("independent residuals" in w for w in fit.warnings)


def test_d_min_excludes_and_counts_close_samples() -> None:
    d, p = _iid(2)
    fit = fit_path_loss(d, p, d_min_m=2.0)
    assert fit.n_excluded == int(np.count_nonzero(d < 2.0)) > 0
    assert fit.d_range_m[0] >= 2.0


def _censored_demo(seed: int):
    rng = np.random.default_rng(seed)
    n = 2000
    d = np.exp(rng.uniform(0.0, math.log(60.0), n))
    p = -40.0 - 30.0 * np.log10(d) + rng.normal(0, 6.0, n)
    return d, p, p <= -90.0


def test_tobit_recovers_censored_regression_and_ols_is_biased() -> None:
    # Spec demo (n = 2000, ~8 % censored at -90 dBm): Tobit η 5-95 % over seeds is 2.95-3.04,
    # so ±0.08 is about 2.5 SE; σ ±0.3 dB likewise.
    d, p, cens = _censored_demo(7)
    assert 0.04 < cens.mean() < 0.12
    ols = fit_path_loss(d[~cens], p[~cens])
    tobit = fit_path_loss_tobit(d, np.where(cens, np.nan, p), cens, -90.0)
    assert ols.eta < 2.9
    assert tobit.eta == pytest.approx(3.0, abs=0.08)
    assert tobit.sigma_db == pytest.approx(6.0, abs=0.3)
    assert tobit.n_censored == int(cens.sum())
    assert tobit.sensitivity_dbm == -90.0


def test_tobit_without_censoring_reproduces_ols() -> None:
    d, p = _iid(3)
    ols = fit_path_loss(d, p)
    tobit = fit_path_loss_tobit(d, p, np.zeros(d.size, bool), -200.0)
    assert tobit.beta_db == pytest.approx(ols.beta_db, abs=1e-4)
    assert tobit.eta == pytest.approx(ols.eta, abs=1e-4)
    assert tobit.sigma_db == pytest.approx(ols.sigma_db * math.sqrt((d.size - 2) / d.size), rel=1e-5)


def test_tobit_all_censored_is_a_clear_error() -> None:
    d, _ = _iid(4, n=50)
    with pytest.raises(AnalysisError, match="all 50 samples are censored"):
        fit_path_loss_tobit(d, np.full(50, np.nan), np.ones(50, bool), -90.0)


def _dual(seed: int):
    rng = np.random.default_rng(seed)
    d = np.exp(rng.uniform(0.0, math.log(60.0), 2000))
    mu = np.where(d <= 13.0, -20 * np.log10(d), -20 * np.log10(13.0) - 40 * np.log10(d / 13.0))
    return d, -40.0 + mu + rng.normal(0, 3.0, d.size)


def test_dual_slope_recovers_break_and_slopes() -> None:
    fit = fit_dual_slope(*_dual(11))
    assert fit.selected
    assert fit.break_m == pytest.approx(13.0, rel=0.2)
    assert fit.eta1 == pytest.approx(2.0, abs=0.2)
    assert fit.eta2 == pytest.approx(4.0, abs=0.2)


def test_break_distance_bootstrap_ci_brackets_the_truth() -> None:
    d, p = _dual(12)
    order = np.argsort(np.random.default_rng(0).random(d.size))
    blocks = np.empty(d.size, np.int64)
    blocks[order] = np.arange(d.size) // 40  # 50 blocks of 40 independent samples
    fit = bootstrap_break_ci(fit_dual_slope(d, p), d, p, blocks, n_boot=100)
    assert fit.break_ci_m is not None
    lo, hi = fit.break_ci_m
    assert lo < 13.0 < hi and lo < fit.break_m < hi and hi / lo < 2.0


def test_implausible_dual_slope_is_not_selected() -> None:
    rng = np.random.default_rng(13)
    d = np.exp(rng.uniform(0.0, math.log(8.0), 3000))
    # Flat to 5 m, then a cliff of 40 dB over one decade: BIC prefers it, physics does not.
    p = -40.0 - 400 * np.maximum(0.0, np.log10(d / 5.0)) + rng.normal(0, 2.0, d.size)
    fit = fit_dual_slope(d, p)
    assert fit.bic_single - fit.bic > 10
    assert not fit.selected and fit.note is not None and "outside" in fit.note


def test_bic_selects_the_right_model_in_95_of_100_seeds() -> None:
    dual_picked = sum(fit_dual_slope(*_dual(100 + s), n_grid=40).selected for s in range(100))
    single_kept = sum(
        not fit_dual_slope(*_iid(200 + s, hi=60.0, sigma=3.0), n_grid=40).selected
        for s in range(100)
    )
    assert dual_picked >= 95
    assert single_kept >= 95


def test_single_distance_and_empty_inputs_say_why() -> None:
    with pytest.raises(AnalysisError, match="single distance"):
        fit_path_loss(np.full(20, 5.0), np.full(20, -60.0))
    with pytest.raises(AnalysisError, match="only 0 usable samples"):
        fit_path_loss(np.array([]), np.array([]))
    with pytest.raises(AnalysisError, match="only 2 usable samples"):
        fit_path_loss(np.array([2.0, 3.0, np.nan]), np.array([-50.0, -55.0, -60.0]))


def _correlated_route(seed: int):
    """Radial route 1-201 m, 5 cm spacing, Xc = 2 m, σ = 4 dB shadowing + 1.5 dB nugget."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    s = np.arange(0.0, 200.0, 0.05)
    rho = math.exp(-0.05 / 2.0)
    e = rng.normal(0, 4.0 * math.sqrt(1 - rho * rho), s.size)
    e[0] = rng.normal(0, 4.0)
    shadow = lfilter([1.0], [1.0, -rho], e)
    d = 1.0 + s
    p = -40.0 - 30.0 * np.log10(d) + shadow + rng.normal(0, 1.5, s.size)
    return s, d, p


def test_block_bootstrap_covers_eta_where_ols_does_not() -> None:
    # Spec §12 (sim.): OLS 95 % CI covers η in about 20 % of seeds, the B = 10 m bootstrap in
    # about 88 %; over 200 seeds the binomial SE is about 3 %, so the bounds are ≥ 2.5 SE away.
    ols_hits = boot_hits = 0
    seeds = 200
    for seed in range(seeds):
        s, d, p = _correlated_route(seed)
        fit = fit_path_loss(d, p)
        half = 1.96 * fit.se_ols["eta"]
        ols_hits += abs(fit.eta - 3.0) <= half
        blocks = route_blocks(np.zeros(s.size, np.int64), s, 10.0)
        boot = bootstrap_path_loss(fit, d, p, blocks, block_m=10.0, n_boot=500, seed=seed)
        lo, hi = boot.ci["eta"]
        boot_hits += lo <= 3.0 <= hi
    assert ols_hits / seeds <= 0.40
    assert boot_hits / seeds >= 0.80


def test_bootstrap_with_too_few_blocks_warns_instead() -> None:
    s, d, p = _correlated_route(0)
    fit = fit_path_loss(d, p)
    blocks = route_blocks(np.zeros(s.size, np.int64), s, 100.0)
    boot = bootstrap_path_loss(fit, d, p, blocks, block_m=100.0)
    assert boot.ci == {}
    assert any("route blocks" in w for w in boot.warnings)


def test_pooled_devices_get_their_own_beta_and_a_common_eta() -> None:
    # Two receivers whose RSSI scales differ by 12 dB: one β would inflate σ; per-device β
    # recovers the common η = 3 and σ = 4 dB (n = 4000: SE(η) ≈ 0.03).
    d1, p1 = _iid(21)
    d2, p2 = _iid(22)
    d = np.concatenate([d1, d2])
    p = np.concatenate([p1, p2 - 12.0])
    dev = np.repeat([0, 1], d1.size)
    single = fit_path_loss(d, p)
    pooled = fit_path_loss(d, p, devices=dev, device_names=["a", "b"])
    assert single.sigma_db > 6.0
    assert pooled.eta == pytest.approx(3.0, abs=0.1)
    assert pooled.sigma_db == pytest.approx(4.0, abs=0.2)
    assert pooled.beta_by_device_db["a"] - pooled.beta_by_device_db["b"] == pytest.approx(
        12.0, abs=0.5)
    assert np.allclose(pooled.predict_db(d[:3], dev[:3]), pooled.beta_by_device_db["a"]
                       - 30 * np.log10(d[:3]), atol=0.2)
    s = np.concatenate([np.sort(np.random.default_rng(1).uniform(0, 100, d1.size))] * 2)
    blocks = route_blocks(dev, s, 5.0)
    boot = bootstrap_path_loss(pooled, d, p, blocks, block_m=5.0, n_boot=300, devices=dev)
    lo, hi = boot.ci["eta"]
    assert lo < pooled.eta < hi and hi - lo < 0.5
    assert "one β per device" in boot.ci_method
