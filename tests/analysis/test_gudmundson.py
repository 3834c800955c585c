"""Gudmundson Xc: recovery on long 1-D and 2-D records, finite-record bias, Euclidean separation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from daq.analysis.errors import AnalysisError
from daq.analysis.gudmundson import fit_gudmundson

XC_M, SIGMA_DB, NUGGET_DB, SPACING_M = 2.0, 4.0, 1.5, 0.05


def _route(seed: int, length_m: float) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    s = np.arange(0.0, length_m, SPACING_M)
    rho = math.exp(-SPACING_M / XC_M)
    e = rng.normal(0, SIGMA_DB * math.sqrt(1 - rho * rho), s.size)
    e[0] = rng.normal(0, SIGMA_DB)
    return s, lfilter([1.0], [1.0, -rho], e) + rng.normal(0, NUGGET_DB, s.size)


def test_long_record_log_fit_recovers_xc() -> None:
    # L/Xc = 100; spec (sim.) median 1.88-1.90 m; ±15 % over the median of 50 seeds.
    estimates = []
    for seed in range(50):
        s, r = _route(seed, 100 * XC_M)
        fit = fit_gudmundson(s, np.zeros_like(s), r, route_s_m=s, n_boot=0)
        estimates.append(fit.xc_m)
        assert fit.warning is None
    assert np.median(estimates) == pytest.approx(XC_M, rel=0.15)


def test_short_record_is_biased_low_and_warned() -> None:
    # L/Xc = 10 with maximum lag L/2: the exponential LS median is below 0.6·Xc (sim.: 0.46·Xc).
    ls, warned = [], 0
    for seed in range(50):
        s, r = _route(seed, 10 * XC_M)
        fit = fit_gudmundson(s, np.zeros_like(s), r, route_s_m=s, h_max_m=10.0, n_boot=0)
        ls.append(fit.xc_exp_ls_m)
        warned += fit.warning is not None and "route too short" in fit.warning
    assert np.median(ls) < 0.6 * XC_M
    assert warned == 50


def test_two_dimensional_lawnmower_track() -> None:
    # 30 × 30 m, lines 1.5 m apart, 0.25 m spacing; spec (sim.) median 1.94 m; ±15 % over 30 seeds.
    xs = np.arange(0.0, 30.0 + 1e-9, 0.25)
    lines = np.arange(0.0, 30.0 + 1e-9, 1.5)
    x = np.concatenate([xs if i % 2 == 0 else xs[::-1] for i in range(lines.size)])
    y = np.repeat(lines, xs.size)
    h = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
    chol = np.linalg.cholesky(SIGMA_DB**2 * np.exp(-h / XC_M) + 1e-9 * np.eye(x.size))
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    rng = np.random.default_rng(12)
    estimates = []
    for _ in range(30):
        r = chol @ rng.normal(size=x.size) + rng.normal(0, NUGGET_DB, x.size)
        estimates.append(fit_gudmundson(x, y, r, route_s_m=s, n_boot=0).xc_m)
    assert np.median(estimates) == pytest.approx(XC_M, rel=0.15)


def test_retraced_route_pairs_by_position_not_arc_length() -> None:
    s_out, r_out = _route(3, 20.0)
    # Back along the same line 1 cm to the side, seeing the same shadowing field.
    x = np.concatenate([s_out, s_out[::-1]])
    y = np.concatenate([np.zeros_like(s_out), np.full_like(s_out, 0.01)])
    r = np.concatenate([r_out, r_out[::-1]])
    s = np.concatenate([s_out, s_out[-1] + s_out])
    both = fit_gudmundson(x, y, r, route_s_m=s, n_boot=0)
    one = fit_gudmundson(s_out, np.zeros_like(s_out), r_out, route_s_m=s_out, n_boot=0)
    # The first bin gains one cross-leg pair per sample at h = 0.01 m, with ρ close to 1.
    assert both.pairs[0] >= 2 * one.pairs[0] + s_out.size - 1
    assert both.rho[0] > one.rho[0]


def test_bootstrap_ci_brackets_the_estimate() -> None:
    s, r = _route(4, 200.0)
    fit = fit_gudmundson(s, np.zeros_like(s), r, route_s_m=s, n_boot=200, seed=1)
    assert fit.ci is not None
    assert fit.ci[0] < fit.xc_m < fit.ci[1]
    assert fit.block_m == pytest.approx(max(5 * fit.xc_m, 2.0))
    assert "route-block bootstrap" in fit.ci_method
    d = fit.to_dict()
    assert {"xc_m", "ci", "warning"} <= set(d)
    assert len(d["bins"]["h_m"]) == 30


def test_window_floor_warning() -> None:
    s, r = _route(5, 200.0)
    fit = fit_gudmundson(s, np.zeros_like(s), r, route_s_m=s, n_boot=0, window_m=5.0)
    assert fit.warning is not None and "Xc/W" in fit.warning


def test_uncorrelated_or_tiny_inputs_say_why() -> None:
    with pytest.raises(AnalysisError, match="only 3 usable"):
        fit_gudmundson(np.arange(3.0), np.zeros(3), np.ones(3))
    rng = np.random.default_rng(6)
    s = np.arange(0.0, 100.0, 0.05)
    with pytest.raises(AnalysisError, match="does not decay"):
        fit_gudmundson(s, np.zeros_like(s), rng.normal(size=s.size), route_s_m=s, n_boot=0)


def test_subset_of_a_dense_long_record_keeps_short_separations() -> None:
    # 1 cm spacing over 300 m (30 000 samples) reduced to 3000: thinning to 5 cm and random
    # 6 m stretches keep pairs at every lag; the median of 10 seeds stays within ±20 % (the
    # stretches cover about half of a 200 m record, whose log-fit median is within ±15 %).
    estimates = []
    for seed in range(10):
        rng = np.random.default_rng(100 + seed)
        s = np.arange(0.0, 300.0, 0.01)
        rho = math.exp(-0.01 / XC_M)
        e = rng.normal(0, SIGMA_DB * math.sqrt(1 - rho * rho), s.size)
        e[0] = rng.normal(0, SIGMA_DB)
        r = lfilter([1.0], [1.0, -rho], e) + rng.normal(0, NUGGET_DB, s.size)
        fit = fit_gudmundson(s, np.zeros_like(s), r, route_s_m=s, n_boot=0, max_samples=3000,
                             seed=seed)
        assert fit.n_samples <= 3000 and "stretches" in (fit.warning or "")
        estimates.append(fit.xc_m)
    assert np.median(estimates) == pytest.approx(XC_M, rel=0.20)
