"""The TV solver's speed-ups keep its answers: differences by slicing equal the sparse operator,
Anderson extrapolation converges where the plain iteration does, in fewer steps, and the
accelerated TV solve certifies the same optimum."""

from __future__ import annotations

import numpy as np
import pytest

from daq.mapping.anderson import AndersonAcceleration
from daq.mapping.geometry import random_pair_rays
from daq.mapping.grid import Grid
from daq.mapping.operators import GridDifferences, as_matrix_pair, difference_operator
from daq.mapping.tv import tv_reconstruct

from .helpers import l_wall_phantom, simulate


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (6, 1), (5, 8), (16, 16)])
def test_grid_differences_equal_the_padded_sparse_operator(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(sum(shape))
    d = difference_operator(shape, padded=True)
    fast = GridDifferences(shape)
    fwd, adj, dims = as_matrix_pair(fast)
    assert dims == d.shape
    x = rng.standard_normal(d.shape[1])
    z = rng.standard_normal(d.shape[0])
    np.testing.assert_allclose(fwd(x), d @ x, atol=1e-12)
    np.testing.assert_allclose(adj(z), d.T @ z, atol=1e-12)
    assert np.linalg.norm(d.toarray(), 2) <= fast.norm_bound
    assert (fast.tocsr() != d).nnz == 0


def contraction(n: int, rate: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """An affine map s ↦ M s + c with spectral radius `rate` (symmetric M)."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    m = (q * np.linspace(-rate, rate, n)) @ q.T
    return m, rng.standard_normal(n)


def iterations_to(tol: float, memory: int, m: np.ndarray, c: np.ndarray) -> int:
    fixed = np.linalg.solve(np.eye(len(c)) - m, c)
    s = np.zeros(len(c))
    accel = AndersonAcceleration(len(c), memory) if memory else None
    for k in range(1, 5001):
        t = m @ s + c
        s = t if accel is None else accel.step(s, t)
        if np.linalg.norm(s - fixed) <= tol * np.linalg.norm(fixed):
            return k
    return 5001


def test_anderson_reaches_the_fixed_point_in_far_fewer_steps() -> None:
    m, c = contraction(40, 0.98, seed=3)
    plain = iterations_to(1e-8, 0, m, c)
    accelerated = iterations_to(1e-8, 10, m, c)
    assert plain > 500
    assert accelerated < plain / 5


def test_anderson_restarts_when_an_extrapolation_makes_things_worse() -> None:
    accel = AndersonAcceleration(2, 3)
    s = np.zeros(2)
    accel.step(s, np.array([1.0, 0.0]))
    out = accel.step(np.array([1.0, 0.0]), np.array([1.5, 0.0]))
    assert accel.extrapolations == 1
    # a residual larger than the one before the extrapolation: the history is dropped
    plain = np.array([50.0, 50.0])
    assert np.array_equal(accel.step(out, plain), plain)
    assert accel.restarts == 1


def test_projection_keeps_extrapolated_points_in_their_set() -> None:
    seen: list[np.ndarray] = []

    def clip(v: np.ndarray) -> None:
        np.clip(v, 0.0, None, out=v)
        seen.append(v.copy())

    accel = AndersonAcceleration(3, 2, project=clip)
    s = np.zeros(3)
    for t in ([1.0, -1.0, 0.5], [1.5, -1.2, 0.2], [1.7, -1.3, 0.1]):
        s = accel.step(s, np.array(t))
    assert seen and all(v.min() >= 0.0 for v in seen)


@pytest.mark.parametrize("seed", [41, 42])
def test_accelerated_tv_certifies_the_same_optimum_in_fewer_iterations(seed: int) -> None:
    """Plain PDHG against the default (over-relaxed, Anderson-extrapolated) steps."""
    truth = l_wall_phantom(24, seed)
    grid = Grid(24, 24, 0.125)
    psi, y, eps = simulate(truth, random_pair_rays(grid, 220, seed=seed), grid,
                           noise_frac=0.03, seed=seed + 7)
    plain = tv_reconstruct(psi, y, grid.shape, eps=eps, gap_tol=1e-4, anderson_memory=0,
                           relaxation=1.0)
    fast = tv_reconstruct(psi, y, grid.shape, eps=eps, gap_tol=1e-4)
    assert plain.converged and fast.converged
    assert fast.residual <= eps and plain.residual <= eps
    # both are within 1e-4 of the optimum, above the other's dual bound
    assert fast.objective >= plain.info["dual_bound"] * (1 - 1e-9)
    assert plain.objective >= fast.info["dual_bound"] * (1 - 1e-9)
    assert abs(fast.objective - plain.objective) <= 2e-4 * plain.objective
    assert fast.iterations < plain.iterations
