"""Least-squares baselines: gradient Tikhonov (CG), the exponential-covariance estimate, minimum norm.

Gradient Tikhonov: min ‖Ψα − ỹ‖² + λ‖Dα‖², i.e. (ΨᵀΨ + λDᵀD + ρI)α = Ψᵀỹ by matrix-free CG.
Exponential covariance (J. Wilson, N. Patwari, IEEE TMC 9(5), 2010): α̂ = Π·ỹ with
Π = CΨᵀ(ΨCΨᵀ + σ0²I)⁻¹, C = σ_α²·exp(−d/δ): the BCS posterior mean with fixed σ_k = σ_α.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator, cg, lsqr

from daq.mapping.bcs import ExpCorrelation, posterior_woodbury
from daq.mapping.grid import Grid
from daq.mapping.operators import difference_operator
from daq.mapping.tv import SolverResult, discrepancy_bisection


def tikhonov_gradient(
    psi: sp.spmatrix,
    y: np.ndarray,
    shape: tuple[int, int],
    lam: float,
    *,
    ridge: float = 1e-8,
    rtol: float = 1e-10,
    max_iter: int = 5000,
) -> SolverResult:
    """Gradient-Tikhonov solution by conjugate gradients (λ ≥ 0, tiny ridge ρ for definiteness)."""
    t0 = time.perf_counter()
    psi = sp.csr_matrix(psi)
    psit = psi.T.tocsr()
    d = difference_operator(shape)
    dtd = (d.T @ d).tocsr()
    n = psi.shape[1]
    y = np.asarray(y, dtype=float).ravel()

    def normal(v: np.ndarray) -> np.ndarray:
        return psit @ (psi @ v) + lam * (dtd @ v) + ridge * v

    op = LinearOperator((n, n), matvec=normal, dtype=float)
    iters = [0]

    def count(_: np.ndarray) -> None:
        iters[0] += 1

    alpha, status = cg(op, psit @ y, rtol=rtol, atol=0.0, maxiter=max_iter, callback=count)
    residual = float(np.linalg.norm(psi @ alpha - y))
    objective = residual**2 + lam * float(np.sum((d @ alpha) ** 2))
    info = {
        "method": "tikhonov",
        "lam": lam,
        "iterations": iters[0],
        "converged": status == 0,
        "solve_s": time.perf_counter() - t0,
    }
    return SolverResult(alpha, status == 0, iters[0], residual, None, objective, info)


def tikhonov_discrepancy(
    psi: sp.spmatrix,
    y: np.ndarray,
    shape: tuple[int, int],
    eps: float,
    *,
    lam_range: tuple[float, float] = (1e-6, 1e4),
    steps: int = 20,
) -> SolverResult:
    """Gradient Tikhonov with λ by the discrepancy principle (bisection on log λ, ‖Ψα̂ − ỹ‖ ≈ ε)."""
    best = discrepancy_bisection(
        lambda lam, _previous: tikhonov_gradient(psi, y, shape, lam, rtol=1e-8),
        eps, lam_range=lam_range, steps=steps)
    best.info["method"] = "tikhonov-discrepancy"
    best.info["eps"] = eps
    return best


class ExpCovarianceProjection:
    """Precomputed Π (n × M) for one geometry; each new frame ỹ then costs one mat-vec."""

    def __init__(
        self, psi: sp.spmatrix, grid: Grid, *, sigma_alpha: float, delta_m: float, sigma0_db: float
    ) -> None:
        psi = sp.csr_matrix(psi)
        corr = ExpCorrelation(grid, delta_m)
        sigma = np.full(grid.n_cells, float(sigma_alpha))
        p = sp.csr_matrix(psi @ sp.diags(sigma))
        b = corr.sparse_rows_times_s(p) * sigma[None, :]
        g = np.asarray(psi @ b.T).T
        c = 0.5 * (g + g.T) + (sigma0_db**2 + 1e-10 * np.trace(g) / max(psi.shape[0], 1)) * np.eye(
            psi.shape[0]
        )
        self.projection = sla.cho_solve(sla.cho_factor(c, lower=True), b).T  # (n × M) = RΨᵀC⁻¹

    def __call__(self, y: np.ndarray) -> np.ndarray:
        return self.projection @ np.asarray(y, dtype=float)


def exp_covariance_estimate(
    psi: sp.spmatrix,
    y: np.ndarray,
    grid: Grid,
    *,
    sigma_alpha: float,
    delta_m: float,
    sigma0_db: float,
) -> SolverResult:
    """α̂ = Π·ỹ (a fresh solve; same as the BCS posterior mean with σ_k ≡ σ_α and no EM)."""
    t0 = time.perf_counter()
    corr = ExpCorrelation(grid, delta_m)
    post = posterior_woodbury(
        sp.csr_matrix(psi),
        np.asarray(y, float),
        np.full(grid.n_cells, float(sigma_alpha)),
        corr,
        sigma0_db**2,
    )
    residual = float(np.linalg.norm(sp.csr_matrix(psi) @ post.mean - y))
    info = {
        "method": "exp-covariance",
        "sigma_alpha": sigma_alpha,
        "delta_m": delta_m,
        "sigma0_db": sigma0_db,
        "solve_s": time.perf_counter() - t0,
    }
    return SolverResult(post.mean, True, 1, residual, None, 0.0, info)


def min_norm_least_squares(
    psi: sp.spmatrix, y: np.ndarray, *, atol: float = 1e-10, max_iter: int = 10000
) -> SolverResult:
    """Minimum-norm least-squares Ψᵀ(ΨΨᵀ)⁻¹ỹ via LSQR (started from 0)."""
    t0 = time.perf_counter()
    out = lsqr(sp.csr_matrix(psi), np.asarray(y, float), atol=atol, btol=atol, iter_lim=max_iter)
    alpha, istop, itn = out[0], out[1], out[2]
    residual = float(np.linalg.norm(psi @ alpha - y))
    info = {
        "method": "min-norm-ls",
        "iterations": int(itn),
        "converged": istop in (1, 2),
        "solve_s": time.perf_counter() - t0,
    }
    return SolverResult(
        alpha, istop in (1, 2), int(itn), residual, None, float(alpha @ alpha), info
    )
