"""BCS: Woodbury equals the direct posterior, S, ζ̂, EM behaviour, variance where no ray passes; baselines."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from daq.mapping import correlation
from daq.mapping.bcs import (
    ExpCorrelation,
    agreement_curve,
    bcs_reconstruct,
    fit_correlation_length,
    posterior_direct,
    posterior_woodbury,
)
from daq.mapping.geometry import random_pair_rays, t_column_map
from daq.mapping.grid import Grid
from daq.mapping.metrics import nmse
from daq.mapping.operators import difference_operator
from daq.mapping.raymodel import ray_matrix
from daq.mapping.tikhonov import (
    ExpCovarianceProjection,
    exp_covariance_estimate,
    min_norm_least_squares,
    tikhonov_gradient,
)

from .helpers import random_problem


def small_problem(seed: int = 0) -> tuple[Grid, sp.csr_matrix, np.ndarray]:
    grid = Grid(12, 10, 0.5)
    rays = random_pair_rays(grid, 40, seed=seed)
    psi = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid)
    y = np.random.default_rng(seed).standard_normal(40) + 1.0
    return grid, psi, y


def test_woodbury_equals_direct_posterior() -> None:
    grid, psi, y = small_problem()
    sigma = np.random.default_rng(1).uniform(0.3, 2.0, grid.n_cells)
    corr = ExpCorrelation(grid, 0.7)
    w = posterior_woodbury(psi, y, sigma, corr, 0.25)
    d = posterior_direct(psi, y, sigma, corr.to_dense(), 0.25)
    np.testing.assert_allclose(w.mean, d.mean, atol=1e-8, rtol=1e-8)
    np.testing.assert_allclose(w.variance, d.variance, atol=1e-8, rtol=1e-8)
    assert w.trace_term == pytest.approx(d.trace_term, rel=1e-8)
    np.testing.assert_allclose(w.residual, d.residual, atol=1e-8)


def test_correlation_matrix_is_spd_and_fft_matches_dense(monkeypatch: pytest.MonkeyPatch) -> None:
    grid = Grid(9, 7, 0.3)
    dense = ExpCorrelation(grid, 0.5)
    s = dense.to_dense()
    np.testing.assert_allclose(s, s.T)
    np.testing.assert_allclose(np.diag(s), 1.0)
    assert np.linalg.eigvalsh(s).min() > 0
    monkeypatch.setattr(correlation, "DENSE_LIMIT_CELLS", 10)
    cells = np.arange(0, grid.n_cells, 2)
    fft = ExpCorrelation(grid, 0.5, cells)
    assert fft.dense is None
    x = np.random.default_rng(0).standard_normal((5, cells.size))
    np.testing.assert_allclose(fft.matmat_rows(x), x @ s[np.ix_(cells, cells)], atol=1e-10)


def test_correlation_length_fit_recovers_zeta_and_agreement_curve() -> None:
    d = np.linspace(0.1, 2.0, 15)
    assert fit_correlation_length(d, np.exp(-d / 0.37)) == pytest.approx(0.37, rel=1e-12)
    checker = np.indices((8, 8)).sum(axis=0) % 2
    dist, gamma = agreement_curve([checker], 1.0, 2)
    assert gamma[dist == 1.0][0] == 0.0  # neighbours always differ
    assert gamma[np.isclose(dist, np.sqrt(2))][0] == 1.0
    _dist0, gamma0 = agreement_curve([np.zeros((6, 6))], 1.0, 2)
    np.testing.assert_allclose(gamma0, 1.0)


@pytest.mark.parametrize("seed", [4, 5])
def test_em_estimates_noise_within_20_percent(seed: int) -> None:
    truth = t_column_map(12)
    grid = Grid(12, 12)
    rays = random_pair_rays(grid, 250, seed=seed)
    psi = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid)
    sigma0 = 0.3
    y = psi @ truth.ravel() + sigma0 * np.random.default_rng(seed + 1).standard_normal(250)
    res = bcs_reconstruct(psi, y, grid, zeta_m=2.0, sigma0_init=1.0, max_iter=30)
    assert res.info["form"] == "direct" and res.info["iterations"] == res.iterations
    assert res.sigma0_db == pytest.approx(sigma0, rel=0.2)
    assert nmse(res.alpha, truth.ravel()) < 0.1


def test_variance_is_higher_where_no_ray_passes() -> None:
    truth = t_column_map(24)
    grid = Grid(24, 24)
    rays = random_pair_rays(Grid(24, 16), 150, seed=4)  # rays only through the lower two thirds
    psi = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid)
    y = psi @ truth.ravel() + 0.3 * np.random.default_rng(5).standard_normal(150)
    res = bcs_reconstruct(psi, y, grid, zeta_m=1.0, sigma0_init=0.3, max_iter=15)
    assert res.info["form"] == "woodbury"
    var = res.variance.reshape(24, 24)
    assert var[20:, :].mean() > 5 * var[:14, :].mean()
    assert np.isfinite(res.alpha).all()


def test_noise_free_run_completes_without_nan() -> None:
    truth = t_column_map(16)
    grid, psi, _, _ = random_problem(truth, 120, seed=2)
    y = psi @ truth.ravel()
    res = bcs_reconstruct(psi, y, grid, zeta_m=1.0, sigma0_init=0.0, max_iter=40)
    assert np.isfinite(res.alpha).all() and np.isfinite(res.variance).all()
    assert res.sigma0_db == 0.0
    assert nmse(res.alpha, truth.ravel()) < 0.5


def test_mackay_update_and_bad_update_name() -> None:
    grid, psi, y = small_problem(3)
    res = bcs_reconstruct(psi, y, grid, zeta_m=0.5, sigma0_init=1.0, update="mackay", max_iter=20)
    assert np.isfinite(res.alpha).all()
    with pytest.raises(ValueError, match="update"):
        bcs_reconstruct(psi, y, grid, zeta_m=0.5, sigma0_init=1.0, update="magic")


def test_exp_covariance_projection_equals_posterior_mean() -> None:
    grid, psi, y = small_problem(6)
    proj = ExpCovarianceProjection(psi, grid, sigma_alpha=1.3, delta_m=0.6, sigma0_db=0.5)
    fresh = exp_covariance_estimate(psi, y, grid, sigma_alpha=1.3, delta_m=0.6, sigma0_db=0.5)
    np.testing.assert_allclose(proj(y), fresh.alpha, atol=1e-10)
    post = posterior_woodbury(psi, y, np.full(grid.n_cells, 1.3), ExpCorrelation(grid, 0.6), 0.25)
    np.testing.assert_allclose(fresh.alpha, post.mean, atol=1e-12)


def test_cg_tikhonov_equals_direct_solve_and_min_norm() -> None:
    grid, psi, y = small_problem(7)
    lam = 0.3
    res = tikhonov_gradient(psi, y, grid.shape, lam, ridge=1e-8, rtol=1e-14)
    d = difference_operator(grid.shape)
    direct = spsolve(
        sp.csc_matrix(psi.T @ psi + lam * (d.T @ d) + 1e-8 * sp.identity(grid.n_cells)), psi.T @ y
    )
    np.testing.assert_allclose(res.alpha, direct, atol=1e-8, rtol=1e-8)
    mn = min_norm_least_squares(psi, y)
    dense = psi.toarray()
    np.testing.assert_allclose(mn.alpha, np.linalg.pinv(dense) @ y, atol=1e-7)


def test_evidence_matches_direct_and_guard_keeps_best() -> None:
    grid, psi, y = small_problem(8)
    sigma = np.random.default_rng(2).uniform(0.5, 1.5, grid.n_cells)
    corr = ExpCorrelation(grid, 0.6)
    w = posterior_woodbury(psi, y, sigma, corr, 0.3)
    r = sigma[:, None] * corr.to_dense() * sigma[None, :]
    c = psi.toarray() @ r @ psi.toarray().T + 0.3 * np.eye(psi.shape[0])
    expected = -0.5 * y @ np.linalg.solve(c, y) - 0.5 * np.linalg.slogdet(c)[1]
    assert w.log_evidence == pytest.approx(expected, rel=1e-8)
    from daq.mapping.bcs import _posterior_direct_fast

    d = _posterior_direct_fast(psi.toarray(), y, sigma, np.linalg.inv(corr.to_dense()), 0.3)
    assert d.log_evidence == pytest.approx(expected, rel=1e-8)
    res = bcs_reconstruct(psi, y, grid, zeta_m=0.6, sigma0_init=0.5, max_iter=200)
    assert res.info["stopped"] in ("tolerance", "evidence decreased", "max_iter")
    assert np.isfinite(res.info["log_evidence"])
