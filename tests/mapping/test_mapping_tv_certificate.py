"""TV's stopping certificate: a valid dual bound, a gap below tolerance, an exact noise-ball fit."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from daq.mapping.certificate import certified_upper_bounds, onto_ball
from daq.mapping.geometry import random_pair_rays
from daq.mapping.grid import Grid
from daq.mapping.metrics import nmse
from daq.mapping.operators import difference_operator, operator_norm
from daq.mapping.tikhonov import tikhonov_discrepancy
from daq.mapping.tv import tv_reconstruct

from .helpers import l_wall_phantom, simulate


def problem(seed: int, n: int = 24, m: int = 220):  # type: ignore[no-untyped-def]
    truth = l_wall_phantom(n, seed)
    grid = Grid(n, n, 0.125)
    psi, y, eps = simulate(
        truth, random_pair_rays(grid, m, seed=seed), grid, noise_frac=0.03, seed=seed + 7
    )
    return truth, grid, psi, y, eps


def cvxpy_optimum(psi, y, shape, *, eps=None, lam=None):  # type: ignore[no-untyped-def]
    x = cp.Variable(shape[0] * shape[1])
    tv = cp.norm1(difference_operator(shape) @ x)
    if eps is not None:
        prob = cp.Problem(cp.Minimize(tv), [cp.norm(psi @ x - y, 2) <= eps, x >= 0])
    else:
        prob = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(psi @ x - y) + lam * tv), [x >= 0])
    prob.solve(solver="CLARABEL")
    return float(prob.value), np.asarray(x.value)


@pytest.mark.parametrize("seed", [31, 32])
def test_tv_eps_stops_on_a_valid_certificate_inside_the_ball(seed: int) -> None:
    truth, grid, psi, y, eps = problem(seed)
    res = tv_reconstruct(psi, y, grid.shape, eps=eps)
    info = res.info
    assert res.converged and info["certificate"] == "primal-dual gap"
    assert info["relative_gap"] <= 1e-3
    assert res.residual <= eps and info["feasible"]
    assert res.alpha.min() >= 0.0
    optimum, _ = cvxpy_optimum(psi, y, grid.shape, eps=eps)
    # the dual bound is below the true optimum, the objective within the gap above it
    assert info["dual_bound"] <= optimum * (1 + 1e-6)
    assert optimum * (1 - 1e-6) <= res.objective <= optimum * (1 + 1e-3)
    tik = tikhonov_discrepancy(psi, y, grid.shape, eps).alpha
    assert nmse(res.alpha, truth.ravel()) < nmse(tik, truth.ravel())


def test_tv_lambda_dual_bound_is_below_the_optimum() -> None:
    _, grid, psi, y, _ = problem(33, n=16, m=120)
    res = tv_reconstruct(psi, y, grid.shape, lam=0.5)
    optimum, _ = cvxpy_optimum(psi, y, grid.shape, lam=0.5)
    assert res.converged and res.info["relative_gap"] <= 1e-3
    assert res.info["dual_bound"] <= optimum * (1 + 1e-6)
    assert res.objective <= optimum * (1 + 1e-3)


def test_upper_bounds_hold_for_feasible_points() -> None:
    _, grid, psi, y, eps = problem(34, n=16, m=120)
    lo, hi = np.zeros(grid.n_cells), np.full(grid.n_cells, np.inf)
    bound = certified_upper_bounds(psi, y, eps, lo, hi, differences=True)
    assert bound is not None and np.all(np.isfinite(bound))
    _, opt = cvxpy_optimum(psi, y, grid.shape, eps=eps)
    crossed = np.asarray(psi.sum(axis=0)).ravel() > 0
    # the largest α_k any feasible point can have, for a few crossed cells
    for k in np.flatnonzero(crossed)[::37]:
        x = cp.Variable(grid.n_cells)
        cp.Problem(cp.Maximize(x[k]), [cp.norm(psi @ x - y, 2) <= eps, x >= 0]).solve(
            solver="CLARABEL"
        )
        assert x.value[k] <= bound[k] * (1 + 1e-6)
    assert np.all(opt <= bound * (1 + 1e-6) + 1e-9)
    assert certified_upper_bounds(-psi, y, eps, lo, hi, differences=True) is None
    assert certified_upper_bounds(psi, y, eps, lo - 1.0, hi, differences=True) is None


def test_onto_ball_lands_exactly_in_the_ball_and_box() -> None:
    _, grid, psi, y, eps = problem(35, n=16, m=120)
    _, opt = cvxpy_optimum(psi, y, grid.shape, eps=eps)
    lo, hi = np.zeros(grid.n_cells), np.full(grid.n_cells, 1.02 * opt.max())
    start = np.clip(opt * 1.05, lo, hi)  # a little outside the ball
    assert np.linalg.norm(psi @ start - y) > eps
    csr_t = psi.T.tocsr()
    out, ok = onto_ball(start, psi.__matmul__, csr_t.__matmul__, y, eps, lo, hi, operator_norm(psi))
    assert ok and np.linalg.norm(psi @ out - y) <= eps
    assert np.all(out >= lo) and np.all(out <= hi)
    assert np.linalg.norm(out - start) < 0.5 * np.linalg.norm(start)
