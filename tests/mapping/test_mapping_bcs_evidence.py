"""Scalar-prior BCS: the evidence is right, its maximiser is certified, and the map earns its place."""

from __future__ import annotations

import numpy as np
import pytest

from daq.mapping.bcs import bcs_reconstruct, posterior_woodbury
from daq.mapping.correlation import ExpCorrelation
from daq.mapping.evidence import EvidenceModel, _neg_log_evidence, fit_evidence, posterior
from daq.mapping.geometry import random_pair_rays
from daq.mapping.grid import Grid
from daq.mapping.metrics import nmse
from daq.mapping.tikhonov import exp_covariance_estimate, tikhonov_discrepancy

from .helpers import l_wall_phantom, simulate


def phantom_problem(seed: int, n: int = 24, m: int = 250, noise_frac: float = 0.05):  # type: ignore[no-untyped-def]
    truth = l_wall_phantom(n, seed)
    grid = Grid(n, n, 0.125)
    psi, y, eps = simulate(
        truth, random_pair_rays(grid, m, seed=seed), grid, noise_frac=noise_frac, seed=seed + 50
    )
    return truth, grid, psi, y, eps


def test_log_evidence_equals_the_dense_gaussian_density() -> None:
    _, grid, psi, y, _ = phantom_problem(11, n=16, m=40)
    model = EvidenceModel(psi, y, grid)
    sa2, s, zeta = 2.3, 0.4, 0.3
    c = sa2 * (psi @ (psi @ ExpCorrelation(grid, zeta).to_dense()).T) + s * np.eye(40)
    expected = (
        0.5 * y @ np.linalg.solve(c, y) + 0.5 * np.linalg.slogdet(c)[1] + 20 * np.log(2 * np.pi)
    )
    assert _neg_log_evidence(model.spectrum(zeta), sa2, s) == pytest.approx(expected, rel=1e-10)


def test_evidence_posterior_equals_woodbury_posterior_at_the_fit() -> None:
    _, grid, psi, y, _ = phantom_problem(12, n=12, m=60)
    model = EvidenceModel(psi, y, grid)
    fit = fit_evidence(model, zeta_m=0.4)
    mean, var, residual = posterior(model, fit)
    ref = posterior_woodbury(
        psi, y, np.full(grid.n_cells, fit.sigma_alpha), ExpCorrelation(grid, 0.4), fit.sigma0**2
    )
    # posterior_woodbury adds its own jitter of 1e-10·tr(G)/M to C
    scale = float(np.abs(ref.mean).max())
    np.testing.assert_allclose(mean, ref.mean, rtol=1e-5, atol=1e-6 * scale)
    np.testing.assert_allclose(var, ref.variance, rtol=1e-5, atol=1e-6 * fit.sigma_alpha**2)
    np.testing.assert_allclose(residual, ref.residual, rtol=1e-5, atol=1e-6 * scale)


@pytest.mark.parametrize("seed", [21, 22])
def test_fit_is_a_maximum_of_the_evidence(seed: int) -> None:
    _, grid, psi, y, _ = phantom_problem(seed)
    model = EvidenceModel(psi, y, grid)
    fit = fit_evidence(model)
    assert fit.converged and fit.stopped == "tolerance"
    best = -fit.log_evidence
    spec = model.spectrum(fit.zeta_m)
    for fa, fs in [(1.2, 1.0), (1 / 1.2, 1.0), (1.0, 1.2), (1.0, 1 / 1.2)]:
        assert _neg_log_evidence(spec, (fa * fit.sigma_alpha) ** 2, (fs * fit.sigma0) ** 2) > best
    for fz in (1.5, 1 / 1.5):
        other = fit_evidence(model, zeta_m=fz * fit.zeta_m)
        assert -other.log_evidence > best


@pytest.mark.parametrize("seed", [3, 8])
def test_scalar_bcs_matches_exp_covariance_and_beats_tikhonov(seed: int) -> None:
    truth, grid, psi, y, eps = phantom_problem(seed)
    sigma0 = eps / np.sqrt(y.size)
    res = bcs_reconstruct(psi, y, grid, sigma0_init=sigma0, prior="scalar")
    assert res.converged and res.info["stopped"] == "tolerance"
    bcs_err = nmse(res.alpha, truth.ravel())
    tik_err = nmse(tikhonov_discrepancy(psi, y, grid.shape, eps).alpha, truth.ravel())
    oracle = min(
        nmse(
            exp_covariance_estimate(
                psi,
                y,
                grid,
                sigma_alpha=f * truth.max(),
                delta_m=d * grid.cell_m,
                sigma0_db=sigma0,
            ).alpha,
            truth.ravel(),
        )
        for d in (1, 2, 4, 8)
        for f in (0.3, 1.0)
    )
    assert bcs_err < 0.95 * tik_err
    assert bcs_err <= 1.05 * oracle
    assert bcs_err < 0.5  # far better than the all-zero map (NMSE 1)
    assert np.all(res.variance >= 0) and res.variance.max() <= res.info["sigma_alpha"] ** 2 + 1e-12


def test_scalar_bcs_with_laser_cells_and_noise_free_data() -> None:
    truth, grid, psi, _, _ = phantom_problem(5, n=16, m=120)
    y = psi @ truth.ravel()
    free = truth.ravel() == 0
    free[np.random.default_rng(0).random(free.size) < 0.5] = False
    res = bcs_reconstruct(psi, y, grid, sigma0_init=0.0, prior="scalar", unknown=~free)
    assert np.isfinite(res.alpha).all() and np.all(res.alpha[free] == 0)
    assert np.all(res.variance[free] == 0) and res.info["noise"] == "given"
    with pytest.raises(ValueError, match="prior"):
        bcs_reconstruct(psi, y, grid, sigma0_init=0.1, prior="laplace")


def test_per_cell_em_leaves_pruned_cells_out_of_the_stopping_test() -> None:
    _, grid, psi, y, eps = phantom_problem(7, n=16, m=120)
    res = bcs_reconstruct(
        psi,
        y,
        grid,
        zeta_m=0.25,
        sigma0_init=eps / np.sqrt(y.size),
        prior="per-cell",
        max_iter=60,
    )
    assert res.info["prior"] == "per-cell" and res.info["iterations"] == res.iterations
    top = res.sigma_cells.max()
    assert (
        res.info["pruned_cells"] == int(np.sum(res.sigma_cells <= 1e-3 * top)) or not res.converged
    )
    assert res.info["stopped"] in ("tolerance", "evidence decreased", "max_iter")
