"""Haar transform, basis pursuit, OMP and ROMP, Fourier slice sampling."""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pytest

from daq.mapping.fourier import FourierSampling, nonideal_samples, radial_frequencies
from daq.mapping.geometry import random_pair_rays, sweep_rays, t64_map, t_column_map
from daq.mapping.greedy import dictionary, greedy_reconstruct, omp, romp, romp_select
from daq.mapping.grid import Grid
from daq.mapping.metrics import nmse
from daq.mapping.raymodel import ray_matrix
from daq.mapping.wavelet import HaarOperator, bp_eps, bp_lambda_fista, haar2, ihaar2

from .helpers import l_wall_phantom, simulate


def test_haar_is_orthonormal_and_counts_t64() -> None:
    rng = np.random.default_rng(0)
    x = rng.standard_normal((16, 16))
    c = haar2(x)
    assert np.linalg.norm(c) == pytest.approx(np.linalg.norm(x), rel=1e-12)
    np.testing.assert_allclose(ihaar2(c), x, atol=1e-12)
    w = HaarOperator(8)
    v, u = rng.standard_normal(64), rng.standard_normal(64)
    assert w.matvec(v) @ u == pytest.approx(v @ w.rmatvec(u), rel=1e-12)
    t = t64_map()
    assert np.count_nonzero(t) == 308
    assert np.count_nonzero(np.abs(haar2(t)) > 1e-12) == 48
    assert np.count_nonzero(np.abs(haar2(np.roll(t, 1, axis=1))) > 1e-12) == 131
    with pytest.raises(ValueError, match="2\\^J"):
        haar2(np.zeros((6, 6)))


def test_haar_bp_pads_with_zero_cells_and_recovers() -> None:
    truth = t_column_map(24)[:, :20]
    grid = Grid(20, 24)
    rays = random_pair_rays(grid, 300, seed=1)
    psi = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid)
    y = psi @ truth.ravel()
    res = bp_eps(psi, y, grid.shape, 1e-3 * np.linalg.norm(y), max_iter=3000)
    assert res.info["padded_side"] == 32
    assert res.alpha.shape == (480,)
    assert nmse(res.alpha, truth.ravel()) < 0.2
    lam = bp_lambda_fista(psi, y, grid.shape, 0.05, max_iter=500)
    assert nmse(lam.alpha, truth.ravel()) < 0.5


def sparse_truth(n: int, k: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    alpha = np.zeros(n * n)
    alpha[rng.choice(n * n, size=k, replace=False)] = rng.uniform(0.5, 1.5, k)
    return alpha


def test_space_bp_and_omp_recover_truly_sparse_maps() -> None:
    grid = Grid(32, 32)
    truth = sparse_truth(32, 10, 0)
    rays = random_pair_rays(grid, 600, seed=2)
    psi = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid)
    sigma = 1e-4
    y = psi @ truth + sigma * np.random.default_rng(3).standard_normal(600)
    bp = bp_eps(psi, y, grid.shape, sigma * np.sqrt(600), domain="space", max_iter=5000, tol=1e-6)
    assert nmse(bp.alpha, truth) <= 1e-3
    om = greedy_reconstruct(psi, y, grid.shape, method="omp", domain="space", sigma0=sigma)
    assert nmse(om.alpha, truth) <= 1e-3


def test_omp_tol_is_squared_residual() -> None:
    rng = np.random.default_rng(4)
    a = rng.standard_normal((30, 60))
    a /= np.linalg.norm(a, axis=0)
    y = rng.standard_normal(30)
    x, k = omp(a, y, tol=0.5 * (y @ y))
    r = y - a @ x
    assert r @ r <= 0.5 * (y @ y) + 1e-12
    x1, _k1 = omp(a, y, tol=None, n_nonzero=k - 1)
    r1 = y - a @ x1
    assert r1 @ r1 > 0.5 * (y @ y)


def test_romp_subset_is_comparable_with_largest_energy() -> None:
    rng = np.random.default_rng(5)
    for _ in range(200):
        u = rng.standard_normal(9) * rng.choice([0.1, 1, 10], 9)
        s = int(rng.integers(1, 7))
        sel = romp_select(u, s)
        mag = np.abs(u)
        top = np.argsort(-mag, kind="stable")[:s]
        assert set(sel) <= set(top.tolist())
        assert mag[sel].max() <= 2 * mag[sel].min() + 1e-15
        best = max(
            (
                sum(mag[list(c)] ** 2)
                for r in range(1, s + 1)
                for c in combinations(top.tolist(), r)
                if mag[list(c)].max() <= 2 * mag[list(c)].min()
            ),
        )
        assert np.sum(mag[sel] ** 2) == pytest.approx(best, rel=1e-12)


def test_romp_recovers_gaussian_problems() -> None:
    rng = np.random.default_rng(6)
    exact = 0
    for _ in range(100):
        a = rng.standard_normal((128, 256))
        a /= np.linalg.norm(a, axis=0)
        x = np.zeros(256)
        x[rng.choice(256, 8, replace=False)] = rng.standard_normal(8)
        xr, _ = romp(a, a @ x, 8)
        exact += np.linalg.norm(xr - x) <= 1e-6 * np.linalg.norm(x)
    assert exact >= 95


def test_dictionary_drops_uncovered_columns() -> None:
    grid = Grid(8, 8)
    psi = ray_matrix(np.array([[-1.0, 0.5], [-1.0, 2.5]]), np.array([[9.0, 0.5], [9.0, 2.5]]), grid)
    a, _norms, kept = dictionary(psi, grid.shape, "space")
    assert kept.size == 16 and np.allclose(np.linalg.norm(a, axis=0), 1.0)


def test_fourier_operator_adjoint_and_counts() -> None:
    m = 16
    op = FourierSampling(m, radial_frequencies(m, [0, 30, 45, 90, 120]))
    rng = np.random.default_rng(7)
    x, y = rng.standard_normal(m * m), rng.standard_normal(op.shape[0])
    assert op.matvec(x) @ y == pytest.approx(x @ op.rmatvec(y), abs=1e-12)
    for k in range(1, 13):
        count = len(radial_frequencies(64, np.arange(k) * 180.0 / k))
        assert 0.95 * (k * 63 + 1) <= count <= k * 63 + 1
    assert len(radial_frequencies(132, np.arange(4) * 45.0)) / 132**2 == pytest.approx(
        0.0301, abs=5e-4
    )


def test_nonideal_equals_ideal_at_0_and_90_degrees() -> None:
    m = 16
    grid = Grid(m, m, 0.5, (1.0, -2.0))
    truth = t_column_map(m)
    for theta in (0.0, 90.0):
        rays = sweep_rays(grid, theta, m, spacing_m=0.5)
        psi = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid)
        op, data = nonideal_samples(psi @ truth.ravel(), rays.offset_m, rays.theta_deg, grid)
        np.testing.assert_allclose(data, op.matvec(truth.ravel()), atol=1e-12)


@pytest.mark.parametrize("seed", [41, 42])
def test_haar_romp_with_unknown_sparsity_fits_to_the_noise_and_beats_the_zero_map(
    seed: int,
) -> None:
    truth = l_wall_phantom(32, seed)
    grid = Grid(32, 32, 0.125)
    psi, y, eps = simulate(
        truth, random_pair_rays(grid, 400, seed=seed), grid, noise_frac=0.05, seed=seed + 3
    )
    sigma0 = eps / np.sqrt(y.size)
    res = greedy_reconstruct(psi, y, grid.shape, method="romp", domain="haar", sigma0=sigma0)
    assert res.converged and res.info["stopped"] == "noise level reached"
    assert res.residual <= eps * (1 + 1e-9)
    assert res.info["atoms"] <= y.size // 2
    assert nmse(res.alpha, truth.ravel()) < 0.7  # an all-zero map has NMSE 1
    # the 2s rule with s = M/10 atoms per step stops far above the noise level on these rays
    wide = greedy_reconstruct(
        psi, y, grid.shape, method="romp", domain="haar", sigma0=sigma0, sparsity=y.size // 10
    )
    assert not wide.converged and wide.residual > 2 * eps
