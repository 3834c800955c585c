"""Nakagami m, small-sample correction, Rician K, lognormal alternative and goodness of fit."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import special, stats

from daq.analysis.errors import AnalysisError
from daq.analysis.fading import (
    bias_corrected_m,
    fit_fading,
    gamma_shape_from_delta,
    greenwood_durand,
    lognormal_fit,
    moment_m,
    nakagami_m_by_section,
    nakagami_mle,
    rician_k_moment,
    stationary_sections,
)

PACKAGE = Path(__file__).resolve().parents[2] / "daq"


@pytest.mark.parametrize("m", [0.6, 1.0, 1.25, 3.0, 12.0, 80.0])
def test_mle_matches_scipy_gamma_fit(m: float) -> None:
    p = np.random.default_rng(int(m * 10)).gamma(m, 1.0 / m, 500)
    m_hat, omega = nakagami_mle(p)
    a, loc, scale = stats.gamma.fit(p, floc=0)
    assert m_hat == pytest.approx(a, rel=1e-8)
    assert omega == pytest.approx(a * scale, rel=1e-8)


def test_greenwood_durand_within_2e_4_of_exact_mle() -> None:
    m = np.geomspace(0.5, 200.0, 400)
    delta = np.log(m) - special.digamma(m)
    assert np.max(np.abs(greenwood_durand(delta) / m - 1)) < 2e-4
    assert np.max(np.abs(gamma_shape_from_delta(delta) / m - 1)) < 1e-10


def test_constant_power_has_no_finite_m() -> None:
    with pytest.raises(AnalysisError, match="all 10 power samples are equal"):
        fit_fading(np.ones(10))
    with pytest.raises(AnalysisError, match="> 0"):
        fit_fading(np.array([1.0, 0.0, 2.0, 3.0, 4.0, 5.0]))


def _mle_many(m: float, n: int, reps: int, seed: int) -> np.ndarray:
    p = np.random.default_rng(seed).gamma(m, 1.0 / m, (reps, n)).ravel()
    return nakagami_m_by_section(p, np.repeat(np.arange(reps), n))


def test_small_sample_bias_and_its_correction_at_n_100() -> None:
    # 2000 reps at n = 100: RMSE 0.17 -> SE of the mean 0.004; ±0.02 is 5 SE.
    m_hat = _mle_many(1.25, 100, 2000, 1)
    m_bc = (100 - 3) / 100 * m_hat + 2 / 300
    assert np.mean(m_bc) == pytest.approx(1.25, abs=0.02)
    assert np.mean(m_hat) == pytest.approx(1.282, abs=0.02)
    assert bias_corrected_m(float(m_hat[0]), 100) == pytest.approx(m_bc[0])


def test_uncorrected_bias_at_n_20() -> None:
    # 2000 reps at n = 20: RMSE 0.51 -> SE 0.011; ±0.04 is 3.5 SE.
    m_hat = _mle_many(1.25, 20, 2000, 2)
    assert np.mean(m_hat) - 1.25 == pytest.approx(0.19, abs=0.04)


def _rice_power(rng: np.random.Generator, k: float, shape: tuple[int, ...]) -> np.ndarray:
    nu = math.sqrt(k / (k + 1))
    sigma = math.sqrt(1 / (2 * (k + 1)))
    re = nu + rng.normal(0, sigma, shape)
    im = rng.normal(0, sigma, shape)
    return re * re + im * im


def test_rician_k_moment_estimator() -> None:
    rng = np.random.default_rng(3)
    k_hat = [rician_k_moment(p)[0] for p in _rice_power(rng, 3.0, (300, 1000))]
    assert np.median(k_hat) == pytest.approx(3.0, rel=0.05)
    clipped = [rician_k_moment(p)[1] for p in _rice_power(rng, 0.8, (1000, 50))]
    assert 0.05 <= np.mean(clipped) <= 0.20


def test_moment_m_equals_k_mapping_and_rice_ml_agrees() -> None:
    rng = np.random.default_rng(4)
    for p in _rice_power(rng, 3.0, (5, 1000)):
        k, clipped = rician_k_moment(p)
        assert not clipped
        assert moment_m(p) == pytest.approx((k + 1) ** 2 / (2 * k + 1), rel=1e-10)
        b, _, _ = stats.rice.fit(np.sqrt(p), floc=0)
        assert b * b / 2 == pytest.approx(k, rel=0.15)


def test_lognormal_closed_form_matches_scipy() -> None:
    r = np.random.default_rng(5).lognormal(0.1, 0.4, 300)
    mu, s = lognormal_fit(r)
    s_ref, _, scale_ref = stats.lognorm.fit(r, floc=0)
    assert s == pytest.approx(s_ref, rel=1e-6)
    assert math.exp(mu) == pytest.approx(scale_ref, rel=1e-6)


def test_likelihood_picks_the_generating_model() -> None:
    # Spec §12: ≥ 99 % of 200 seeds at n = 2000 for each generating model.
    rng = np.random.default_rng(6)
    naka = sum(
        fit_fading(rng.gamma(1.25, 1 / 1.25, 2000)).preferred == "nakagami" for _ in range(200)
    )
    logn = sum(
        fit_fading(rng.lognormal(0.0, 0.4, 2000) ** 2).preferred == "lognormal" for _ in range(200)
    )
    assert naka >= 198 and logn >= 198


def test_bootstrap_p_values_are_calibrated_and_naive_ones_are_not() -> None:
    rng = np.random.default_rng(7)
    boot, naive = [], []
    for seed in range(100):
        p = rng.gamma(1.25, 1 / 1.25, 200)
        fit = fit_fading(p, n_boot=100, seed=seed)
        boot.append(fit.p_boot_nakagami)
        cdf = stats.gamma(fit.m, scale=fit.omega / fit.m).cdf
        naive.append(stats.kstest(p, cdf).pvalue)
    assert stats.kstest(boot, "uniform").pvalue > 0.01
    assert 0.4 < np.mean(boot) < 0.6
    assert np.mean(naive) > 0.7  # too optimistic: parameters were fitted on the same data


def test_bootstrap_p_agrees_with_scipy_goodness_of_fit() -> None:
    p = np.random.default_rng(8).gamma(1.25, 1 / 1.25, 300)
    ours = fit_fading(p, n_boot=500, seed=1).p_boot_nakagami
    ref = stats.goodness_of_fit(
        stats.gamma, p, known_params={"loc": 0}, statistic="ks", n_mc_samples=500,
        random_state=np.random.default_rng(2),
    ).pvalue
    assert ours == pytest.approx(ref, abs=0.1)


def test_fit_reports_every_metric() -> None:
    fit = fit_fading(np.random.default_rng(9).gamma(1.25, 1 / 1.25, 400), n_eff=120.0)
    d = fit.to_dict()
    for key in ("m", "m_corrected", "n", "k_rice", "ks_nakagami", "ks_lognormal",
                "loglik_nakagami", "loglik_lognormal", "nmse_pdf_nakagami", "mse_cdf_nakagami"):
        assert math.isfinite(d[key]), key
    assert fit.n_eff == 120.0
    assert fit.m_corrected == pytest.approx(bias_corrected_m(fit.m, 120.0))
    assert fit.ks_nakagami < fit.ks_lognormal


def test_sections_split_at_heading_and_label_changes() -> None:
    heading = np.array([0, 5, 10, 14, 16, 20, 30, 31, 360 + 30, 30], dtype=float)
    codes = np.array([0, 0, 0, 0, 0, 0, 0, 0, 0, 1])
    sections = stationary_sections(heading, codes, max_heading_change_deg=15.0)
    # 16° departs from 0° by > 15° (new section at index 4); 31° is 15° from 16° (kept); 390°
    # unwraps to 30°; the code change at index 9 starts the last section.
    assert sections.tolist() == [0, 0, 0, 0, 1, 1, 1, 1, 1, 2]
    assert stationary_sections(None, codes).tolist() == [0] * 9 + [1]


def test_no_module_calls_scipy_nakagami_fit() -> None:
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and node.attr == "fit"
                and isinstance(node.value, ast.Attribute)
                and node.value.attr == "nakagami"
            ):
                offenders.append(f"{path}:{node.lineno}")
    assert offenders == []


def test_profile_likelihood_ci_covers_m_at_the_nominal_rate() -> None:
    # 400 replications at n = 100: coverage SE ≈ 1.1 %, so [0.92, 0.98] is about ±3 SE.
    rng = np.random.default_rng(10)
    hits = 0
    for _ in range(400):
        fit = fit_fading(rng.gamma(1.25, 1 / 1.25, 100))
        assert fit.m_ci is not None and fit.m_ci[0] < fit.m < fit.m_ci[1]
        hits += fit.m_ci[0] <= 1.25 <= fit.m_ci[1]
    assert 0.92 <= hits / 400 <= 0.98


def test_fewer_effective_samples_widen_the_ci() -> None:
    p = np.random.default_rng(11).gamma(1.25, 1 / 1.25, 2000)
    full = fit_fading(p).m_ci
    thin = fit_fading(p, n_eff=100.0).m_ci
    assert full is not None and thin is not None
    assert (thin[1] - thin[0]) > 3 * (full[1] - full[0])
