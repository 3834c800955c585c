"""Bayesian compressive sensing with an exponential spatial-correlation prior and EM (Gonzalez-Ruiz
2012, §5.3; docs/references.md#gr).

Prior α ~ N(0, R), R = diag(σ)·S·diag(σ), S_ij = exp(−‖ξ_i − ξ_j‖/ζ) (ξ: cell centres, m).
Posterior Σ = (ΨᵀΨ/σ0² + R⁻¹)⁻¹, α̂ = ΣΨᵀỹ/σ0², computed in the measurement space (Woodbury):
C = ΨRΨᵀ + σ0²I = LLᵀ, α̂ = RΨᵀC⁻¹ỹ, diag Σ = σ² − colsum((L⁻¹ΨR)²), so the cost per iteration is
O(nnz(Ψ)·n + M²·n + M³) and no n×n inverse is formed (when M ≥ n, the cell-space form). EM (Eqs. 5.17–5.19):
σ0² ← (tr(ΨΣΨᵀ) + ‖ỹ − Ψα̂‖²)/M,  σ_k² ← Σ_kk + α̂_k².
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from daq.mapping.correlation import ExpCorrelation
from daq.mapping.evidence import EvidenceModel, fit_evidence, posterior
from daq.mapping.grid import Grid

__all__ = ["ExpCorrelation", "bcs_reconstruct", "posterior_woodbury"]


@dataclass
class Posterior:
    """Posterior mean, per-cell variance and the EM terms."""

    mean: np.ndarray
    variance: np.ndarray
    trace_term: float  # tr(ΨΣΨᵀ)
    residual: np.ndarray  # ỹ − Ψα̂
    log_evidence: float = float("nan")  # ln p(ỹ | σ, σ0) up to the constant −M/2·ln 2π


def posterior_woodbury(
    psi: sp.csr_matrix, y: np.ndarray, sigma: np.ndarray, corr: ExpCorrelation, noise_var: float
) -> Posterior:
    """Posterior of α given ỹ, prior std `sigma` per cell, correlation `corr`, σ0² = `noise_var`."""
    m = psi.shape[0]
    p = sp.csr_matrix(psi @ sp.diags(sigma))
    b = corr.sparse_rows_times_s(p) * sigma[None, :]  # B = ΨR (M × n)
    g = np.asarray(psi @ b.T).T  # G = ΨRΨᵀ
    g = 0.5 * (g + g.T)
    jitter = 1e-10 * max(float(np.trace(g)) / max(m, 1), 1e-300)
    c = g + (noise_var + jitter) * np.eye(m)
    lower = sla.cholesky(c, lower=True)
    cinv_y = sla.cho_solve((lower, True), y)
    mean = b.T @ cinv_y
    lb = sla.solve_triangular(lower, b, lower=True)
    variance = np.maximum(sigma**2 - np.einsum("ij,ij->j", lb, lb), 0.0)
    linv = sla.solve_triangular(lower, np.eye(m), lower=True)
    tr_cinv = float(np.einsum("ij,ij->", linv, linv))
    s = noise_var
    trace_term = s * m - s * s * tr_cinv
    residual = s * cinv_y
    log_evidence = -0.5 * float(y @ cinv_y) - float(np.sum(np.log(np.diag(lower))))
    return Posterior(mean, variance, float(max(trace_term, 0.0)), residual, log_evidence)


def posterior_direct(
    psi: np.ndarray | sp.spmatrix, y: np.ndarray, sigma: np.ndarray, s_dense: np.ndarray, noise_var: float
) -> Posterior:
    """Eq. 5.15 directly (n × n inverse): for tests on small problems only."""
    psi = np.asarray(sp.csr_matrix(psi).toarray() if sp.issparse(psi) else psi)
    r = sigma[:, None] * s_dense * sigma[None, :]
    cov = np.linalg.inv(psi.T @ psi / noise_var + np.linalg.inv(r))
    mean = cov @ psi.T @ y / noise_var
    return Posterior(mean, np.diag(cov).copy(), float(np.trace(psi @ cov @ psi.T)), y - psi @ mean)


def _posterior_direct_fast(
    psi: np.ndarray, y: np.ndarray, sigma: np.ndarray, s_inv: np.ndarray, noise_var: float
) -> Posterior:
    """Eq. 5.15 in the cell space (used when M ≥ n): Σ⁻¹ = ΨᵀΨ/σ0² + diag(1/σ)·S⁻¹·diag(1/σ)."""
    prec = psi.T @ psi / noise_var + s_inv / np.outer(sigma, sigma)
    lower = sla.cholesky(0.5 * (prec + prec.T), lower=True)
    mean = sla.cho_solve((lower, True), psi.T @ y / noise_var)
    linv = sla.solve_triangular(lower, np.eye(lower.shape[0]), lower=True)
    variance = np.einsum("ij,ij->j", linv, linv)
    pl = psi @ linv.T
    trace_term = float(np.einsum("ij,ij->", pl, pl))
    # evidence by the determinant lemma: ln det C = ln det Σ⁻¹ + ln det R + M ln σ0²
    s_logdet = -np.linalg.slogdet(s_inv)[1]
    logdet_c = (
        2.0 * float(np.sum(np.log(np.diag(lower))))
        + s_logdet
        + 2.0 * float(np.sum(np.log(sigma)))
        + psi.shape[0] * np.log(noise_var)
    )
    residual = y - psi @ mean
    prior_quad = float((mean / sigma) @ (s_inv @ (mean / sigma)))
    quad = float(residual @ residual) / noise_var + prior_quad  # = ỹᵀC⁻¹ỹ
    return Posterior(mean, variance, trace_term, residual, -0.5 * quad - 0.5 * logdet_c)


@dataclass
class BCSResult:
    alpha: np.ndarray
    variance: np.ndarray
    sigma0_db: float
    sigma_cells: np.ndarray
    converged: bool
    iterations: int
    info: dict = field(default_factory=dict)


PRIORS = ("scalar", "per-cell")


def _cells_of(unknown: np.ndarray | None, n: int) -> np.ndarray:
    if unknown is None:
        return np.arange(n)
    u = np.asarray(unknown)
    return np.flatnonzero(u.ravel()) if u.dtype == bool else np.sort(u.astype(np.int64))


def bcs_reconstruct(
    psi: sp.spmatrix,
    y: np.ndarray,
    grid: Grid,
    *,
    zeta_m: float | None = None,
    sigma0_init: float,
    sigma_cell_init: float = 1.0,
    unknown: np.ndarray | None = None,
    max_iter: int = 150,
    tol: float = 1e-3,
    update: str = "em",
    estimate_noise: bool = True,
    guard: bool = True,
    prior: str = "per-cell",
) -> BCSResult:
    """BCS with an exponential-correlation prior (Gonzalez-Ruiz 2012, Algorithm 1 without the laser part).

    `prior="scalar"`: R = σ_α²·S with σ_α, σ0 and ζ (when `zeta_m` is None) chosen by maximising
    the evidence (`daq.mapping.evidence`); well posed and certified by its 1-D searches.
    `prior="per-cell"` (Gonzalez-Ruiz 2012): one σ_k per cell by EM (`update="em"`, or "mackay" for the
    sparse-Bayesian fixed point γ ← α̂²/(1 − Σ/γ)), from σ_k = `sigma_cell_init`, or from the
    scalar fit when `zeta_m` is None. With fewer rays than cells its evidence keeps rising while
    most σ_k shrink geometrically to zero: cells below 1e-3·max σ count as pruned and are left
    out of the tol test. `unknown` (bool mask or cell indices) restricts the unknowns to
    I_o ∪ I_u; other cells are 0 with zero variance. σ0 = 0 runs stay noise-free. `guard`
    stops the per-cell EM when an update lowers the evidence and keeps the best estimate;
    `info["stopped"]` says why the solver stopped. Returns the posterior mean (may be negative)
    and diag Σ.
    """
    t0 = time.perf_counter()
    if update not in ("em", "mackay"):
        raise ValueError(f"update must be 'em' or 'mackay', got {update!r}")
    if prior not in PRIORS:
        raise ValueError(f"prior must be one of {', '.join(PRIORS)}, got {prior!r}")
    psi = sp.csr_matrix(psi)
    y = np.asarray(y, dtype=float).ravel()
    n = grid.n_cells
    cells = _cells_of(unknown, n)
    noise_given = None if (estimate_noise and sigma0_init > 0) else float(sigma0_init) ** 2
    fit = None
    if prior == "scalar" or zeta_m is None:
        model = EvidenceModel(psi, y, grid, cells)
        fit = fit_evidence(model, zeta_m=zeta_m, noise_var=noise_given, max_iter=max_iter)
    if prior == "scalar":
        assert fit is not None
        mean, var, _ = posterior(model, fit)
        sigma = np.full(cells.size, fit.sigma_alpha)
        info = {
            "method": "bcs",
            "prior": "scalar",
            "iterations": fit.evaluations,
            "converged": fit.converged,
            "stopped": fit.stopped,
            "at_bound": fit.at_bound,
            "zeta_m": fit.zeta_m,
            "sigma_alpha": fit.sigma_alpha,
            "log_evidence": fit.log_evidence,
            "zeta_profile": fit.zeta_profile,
            "sigma0_db": fit.sigma0,
            "noise": "estimated" if noise_given is None else "given",
            "n_unknown": int(cells.size),
            "form": "evidence",
        }
        noise_sd = fit.sigma0 if noise_given is None else float(sigma0_init)
        converged, it = fit.converged, fit.evaluations
    else:
        if fit is not None:
            zeta_m = fit.zeta_m
            sigma_cell_init = fit.sigma_alpha
            if noise_given is None:
                sigma0_init = fit.sigma0
        assert zeta_m is not None
        mean, var, sigma, noise_sd, converged, it, info = _per_cell_em(
            psi[:, cells],
            y,
            grid,
            cells,
            float(zeta_m),
            float(sigma0_init),
            sigma_cell_init,
            max_iter=max_iter,
            tol=tol,
            update=update,
            estimate_noise=estimate_noise,
            guard=guard,
        )
        if fit is not None:
            info["zeta_source"] = "evidence (scalar fit)"
    alpha = np.zeros(n)
    variance = np.zeros(n)
    alpha[cells] = mean
    variance[cells] = var
    sigma_full = np.zeros(n)
    sigma_full[cells] = sigma
    info["solve_s"] = time.perf_counter() - t0
    return BCSResult(alpha, variance, float(noise_sd), sigma_full, bool(converged), it, info)


def _per_cell_em(
    psi_u: sp.csr_matrix,
    y: np.ndarray,
    grid: Grid,
    cells: np.ndarray,
    zeta_m: float,
    sigma0_init: float,
    sigma_cell_init: float,
    *,
    max_iter: int,
    tol: float,
    update: str,
    estimate_noise: bool,
    guard: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, bool, int, dict]:
    """Gonzalez-Ruiz 2012's EM on one σ_k per cell (Eqs. 5.17–5.19)."""
    psi_u = sp.csr_matrix(psi_u)
    corr = ExpCorrelation(grid, zeta_m, cells)
    sigma = np.full(cells.size, float(sigma_cell_init))
    noise_var = float(sigma0_init) ** 2
    m = y.size
    converged = False
    it = 0
    direct = m >= cells.size and noise_var > 0
    s_inv = np.linalg.inv(corr.to_dense()) if direct else None
    psi_dense = psi_u.toarray() if direct else None

    def post_of(sig: np.ndarray, nv: float) -> Posterior:
        if s_inv is None or psi_dense is None or nv <= 0:
            return posterior_woodbury(psi_u, y, sig, corr, nv)
        return _posterior_direct_fast(psi_dense, y, sig, s_inv, nv)

    post = post_of(sigma, noise_var)
    stopped = "max_iter"
    pruned = np.zeros(cells.size, dtype=bool)
    for it in range(1, max_iter + 1):  # noqa: B007 (the count is read after the loop)
        if update == "em":
            new_sigma = np.sqrt(post.variance + post.mean**2)
        else:
            gamma = sigma**2
            denom = np.maximum(1.0 - post.variance / np.maximum(gamma, 1e-300), 1e-12)
            new_sigma = np.sqrt(post.mean**2 / denom)
        top = float(new_sigma.max()) if new_sigma.size else 0.0
        floor = 1e-6 * top
        new_sigma = np.maximum(new_sigma, max(floor, 1e-300))
        # EM shrinks a pruned cell's σ_k by a near-constant factor per step: it would reach the
        # floor only after tens of iterations and hold the tol test off all that time
        pruned = (new_sigma <= 1e-3 * top) | (sigma <= 1e-3 * top)
        prev_noise = noise_var
        if estimate_noise and noise_var > 0:
            noise_var = float((post.trace_term + post.residual @ post.residual) / m)
        active = ~pruned
        change = (
            float(np.max(np.abs(np.log(new_sigma[active] / sigma[active]))))
            if active.any()
            else 0.0
        )
        candidate = post_of(new_sigma, noise_var)
        if (
            guard
            and np.isfinite(post.log_evidence)
            and candidate.log_evidence < post.log_evidence - 1e-9 * abs(post.log_evidence)
        ):
            # the M-step is exact only for ζ → 0; with a correlated prior it can lower the
            # evidence and then diverge: keep the best estimate
            stopped = "evidence decreased"
            noise_var = prev_noise
            break
        sigma, post = new_sigma, candidate
        if change < tol:
            converged = True
            stopped = "tolerance"
            break
    info = {
        "method": "bcs",
        "prior": "per-cell",
        "update": update,
        "iterations": it,
        "converged": converged,
        "zeta_m": zeta_m,
        "stopped": stopped,
        "pruned_cells": int(pruned.sum()),
        "log_evidence": post.log_evidence,
        "sigma0_db": float(np.sqrt(noise_var)),
        "n_unknown": int(cells.size),
        "s_dense": corr.dense is not None,
        "form": "direct" if direct else "woodbury",
    }
    return post.mean, post.variance, sigma, float(np.sqrt(noise_var)), converged, it, info


def agreement_curve(
    maps: list[np.ndarray], cell_m: float, max_lag_cells: int
) -> tuple[np.ndarray, np.ndarray]:
    """γ(d): fraction of cell pairs at distance d whose binary values agree (XNOR), pooled over maps.

    Distances are the integer-offset lags (dy, dx) with 0 < |d| ≤ max_lag_cells, binned to unique
    lengths; returns (d_m, γ).
    """
    sums: dict[float, list[float]] = {}
    for binmap in maps:
        b = np.asarray(binmap) > 0
        ny, nx = b.shape
        for dy in range(max_lag_cells + 1):
            for dx in range(-max_lag_cells, max_lag_cells + 1):
                if (dy == 0 and dx <= 0) or dy * dy + dx * dx > max_lag_cells**2:
                    continue
                a1 = b[dy:, max(dx, 0) : nx + min(dx, 0)]
                a2 = b[: ny - dy, max(-dx, 0) : nx - max(dx, 0)]
                d = round(float(np.hypot(dy, dx)) * cell_m, 9)
                s = sums.setdefault(d, [0.0, 0.0])
                s[0] += float(np.sum(a1 == a2))
                s[1] += float(a1.size)
    dists = np.array(sorted(sums))
    gamma = np.array([sums[d][0] / sums[d][1] for d in dists])
    return dists, gamma


def fit_correlation_length(distance_m: np.ndarray, gamma: np.ndarray) -> float:
    """ζ̂ from γ(d) ≈ exp(−d/ζ): least squares on Γ = ln γ gives 1/ζ̂ = −DᵀΓ/DᵀD, so ζ̂ = −DᵀD/DᵀΓ.

    (The formula printed in Gonzalez-Ruiz 2012, Eq. 5.16, is the reciprocal of this.)
    """
    d = np.asarray(distance_m, dtype=float)
    g = np.asarray(gamma, dtype=float)
    keep = g > 0
    big_gamma = np.log(g[keep])
    d = d[keep]
    denom = float(d @ big_gamma)
    if denom >= 0:
        raise ValueError(
            "γ(d) does not decay over the given distances: cannot fit a correlation length"
        )
    return float(-(d @ d) / denom)


def correlation_length_from_maps(
    maps: list[np.ndarray], cell_m: float, max_lag_cells: int = 3
) -> float:
    """ζ̂ (m) from example binary maps, over lags up to `max_lag_cells` where γ still decays."""
    d, g = agreement_curve(maps, cell_m, max_lag_cells)
    return fit_correlation_length(d, g)
