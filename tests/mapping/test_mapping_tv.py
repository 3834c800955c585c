"""TV by PDHG: Lemmas 1 and 2, agreement with CVXPY, bounds, infeasibility, recovery of T64."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp

from daq.mapping.geometry import sweep_rays, t64_map, t_column_map
from daq.mapping.grid import Grid
from daq.mapping.metrics import binary_error, binary_map, nmse
from daq.mapping.operators import difference_operator
from daq.mapping.raymodel import ray_matrix
from daq.mapping.tv import InfeasibleError, tv_discrepancy, tv_reconstruct

from .helpers import random_problem


def cvxpy_tv(
    psi: sp.spmatrix,
    y: np.ndarray,
    shape: tuple[int, int],
    eps: float,
    upper: np.ndarray | None = None,
) -> np.ndarray:
    x = cp.Variable(shape[0] * shape[1])
    cons = [cp.norm(psi @ x - y, 2) <= eps, x >= 0]
    if upper is not None:
        cons.append(x <= upper)
    cp.Problem(cp.Minimize(cp.norm1(difference_operator(shape) @ x)), cons).solve(solver="CLARABEL")
    return np.asarray(x.value)


def wall_problem(theta_deg: float) -> tuple[Grid, np.ndarray, sp.csr_matrix, np.ndarray]:
    m, p, k = 16, 6, 7
    grid = Grid(m, m)
    truth = np.zeros((m, m))
    truth[k, 5 : 5 + p] = 1.0
    rays = sweep_rays(grid, theta_deg, m)
    psi = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid)
    return grid, truth, psi, psi @ truth.ravel()


def test_difference_operator_shape_and_norm() -> None:
    d = difference_operator((5, 7))
    assert d.shape == (5 * 6 + 7 * 4, 35)
    assert difference_operator((5, 7), padded=True).shape == (70, 35)
    assert np.linalg.norm(d.toarray(), 2) ** 2 < 8


def test_lemma1_horizontal_wall_gives_constant_row() -> None:
    grid, _truth, psi, y = wall_problem(90.0)
    expected = np.zeros((16, 16))
    expected[7, :] = 6 / 16
    ref = cvxpy_tv(psi, y, grid.shape, 1e-9)
    np.testing.assert_allclose(ref.reshape(16, 16), expected, atol=1e-6)
    res = tv_reconstruct(psi, y, grid.shape, equality=True, tol=1e-7, max_iter=20000)
    np.testing.assert_allclose(res.alpha.reshape(16, 16), expected, atol=1e-3)


@pytest.mark.parametrize(("theta", "error"), [(90.0, 6 - 36 / 16), (0.0, 6 - 6 / 16)])
def test_lemma2_errors(theta: float, error: float) -> None:
    grid, truth, psi, y = wall_problem(theta)
    ref = cvxpy_tv(psi, y, grid.shape, 1e-9)
    assert np.sum((ref - truth.ravel()) ** 2) == pytest.approx(error, abs=1e-5)
    res = tv_reconstruct(psi, y, grid.shape, equality=True, tol=1e-7, max_iter=20000)
    assert np.sum((res.alpha - truth.ravel()) ** 2) == pytest.approx(error, abs=2e-2)


@pytest.mark.parametrize("n", [32, 64])
def test_pdhg_agrees_with_cvxpy(n: int) -> None:
    truth = t_column_map(n)
    grid, psi, y, eps = random_problem(truth, 600 if n == 64 else 200, seed=n)
    ref = cvxpy_tv(psi, y, grid.shape, eps)
    res = tv_reconstruct(psi, y, grid.shape, eps=eps, tol=1e-5)
    assert res.converged
    d = difference_operator(grid.shape)
    obj_ref = np.abs(d @ ref).sum()
    assert res.objective == pytest.approx(obj_ref, rel=1e-2)
    assert np.linalg.norm(res.alpha - ref) / np.linalg.norm(ref) <= 0.02
    assert res.residual <= 1.01 * eps
    assert np.linalg.norm(psi @ ref - y) <= 1.01 * eps
    assert res.alpha.min() >= 0.0


def test_bounds_and_known_free_hold_exactly() -> None:
    truth = t_column_map(32)
    grid, psi, y, eps = random_problem(truth, 200, seed=5)
    free = np.zeros(grid.n_cells, dtype=bool)
    free[: grid.n_cells // 3] = truth.ravel()[: grid.n_cells // 3] == 0
    res = tv_reconstruct(psi, y, grid.shape, eps=eps, upper=0.8, known_free=free)
    assert res.alpha.min() >= 0.0 and res.alpha.max() <= 0.8
    assert np.all(res.alpha[free] == 0.0)


def test_isotropic_and_lambda_forms_run_and_fit() -> None:
    truth = t_column_map(32)
    grid, psi, y, eps = random_problem(truth, 250, seed=6)
    iso = tv_reconstruct(psi, y, grid.shape, eps=eps, isotropic=True)
    assert iso.converged and nmse(iso.alpha, truth.ravel()) < 0.2
    disc = tv_discrepancy(psi, y, grid.shape, eps, max_iter=2000)
    assert abs(disc.residual - eps) / eps < 0.2
    assert nmse(disc.alpha, truth.ravel()) < 0.2


def test_tv_eq_on_noisy_data_is_reported_infeasible() -> None:
    truth = t_column_map(16)
    grid, psi, y, _ = random_problem(truth, 120, noise_frac=0.05, seed=7)
    with pytest.raises(InfeasibleError, match="infeasible"):
        tv_reconstruct(psi, y, grid.shape, equality=True, max_iter=1000)


def test_warm_start_converges_faster() -> None:
    truth = t_column_map(32)
    grid, psi, y, eps = random_problem(truth, 200, seed=8)
    cold = tv_reconstruct(psi, y, grid.shape, eps=eps)
    warm = tv_reconstruct(psi, y, grid.shape, eps=eps, x0=cold.alpha, dual0=cold.dual)
    assert warm.converged and warm.iterations < cold.iterations
    assert np.linalg.norm(warm.alpha - cold.alpha) / np.linalg.norm(cold.alpha) < 0.02


def test_t64_recovery_with_600_random_rays() -> None:
    truth = t64_map()
    grid, psi, y, eps = random_problem(truth, 600, seed=0)
    res = tv_reconstruct(psi, y, grid.shape, eps=eps)
    assert res.converged
    assert nmse(res.alpha, truth.ravel()) <= 1e-2
    assert binary_error(binary_map(res.alpha, 0.5), truth.ravel() > 0) == 0.0


def test_known_free_cells_improve_t64_at_100_rays() -> None:
    truth = t64_map()
    grid, psi, y, eps = random_problem(truth, 100, seed=1)
    alone = tv_reconstruct(psi, y, grid.shape, eps=eps)
    free_cells = np.flatnonzero(truth.ravel() == 0)
    rng = np.random.default_rng(2)
    known = rng.choice(free_cells, size=free_cells.size // 4, replace=False)
    mask = np.zeros(grid.n_cells, dtype=bool)
    mask[known] = True
    laser = tv_reconstruct(psi, y, grid.shape, eps=eps, known_free=mask)
    assert nmse(laser.alpha, truth.ravel()) * 10 <= nmse(alone.alpha, truth.ravel())
