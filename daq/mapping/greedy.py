"""Greedy sparse recovery: OMP (J. Tropp, A. Gilbert, IEEE TIT 53(12), 2007) and ROMP (D. Needell,
R. Vershynin, Found. Comput. Math. 9, 2009), in the space domain (dictionary Ψ) or Haar (ΨWᵀ).

Zero columns (cells no ray crosses) are dropped and the rest normalised to unit ℓ2 norm; the
coefficients are rescaled back. No positivity constraint.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from daq.mapping.tv import SolverResult
from daq.mapping.wavelet import HaarOperator, pad_columns, padded_size

ROMP_WIDTH = 10
"""Atoms ROMP may add per step when the sparsity is unknown: the ray dictionaries are too coherent
(mutual coherence ≈ 0.9) for a step of s ≈ M/10 atoms, whose least-squares fit on a partly wrong
support gives maps worse than zero."""


def dictionary(
    psi: sp.spmatrix, shape: tuple[int, int], domain: str = "space"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, norms, kept columns): the dense, unit-norm dictionary of the non-zero columns."""
    if domain == "space":
        a = np.asarray(sp.csr_matrix(psi).toarray())
    elif domain == "haar":
        p = padded_size(shape)
        psi_p, _ = pad_columns(psi, shape, p)
        w = HaarOperator(p)
        # A = Ψ_p Wᵀ: row i of A is W applied to row i of Ψ_p
        a = (
            np.vstack([w.matvec(row) for row in psi_p.toarray()])
            if psi_p.shape[0]
            else np.zeros((0, p * p))
        )
    else:
        raise ValueError(f"domain must be 'space' or 'haar', got {domain!r}")
    norms = np.linalg.norm(a, axis=0)
    kept = np.flatnonzero(norms > 1e-12 * max(float(norms.max(initial=0.0)), 1e-300))
    return a[:, kept] / norms[kept], norms[kept], kept


def omp(
    a: np.ndarray, y: np.ndarray, *, n_nonzero: int | None = None, tol: float | None = None
) -> tuple[np.ndarray, int]:
    """OMP on unit-norm dictionary `a`: stop at `n_nonzero` atoms or when ‖r‖² ≤ `tol` (squared norm)."""
    if n_nonzero is None and tol is None:
        raise ValueError(
            "OMP needs n_nonzero (sparsity) or tol (squared residual norm, e.g. M·σ0²)"
        )
    m, n = a.shape
    limit = min(n_nonzero if n_nonzero is not None else m, m, n)
    support: list[int] = []
    r = y.copy()
    coef = np.zeros(0)
    q = np.zeros((m, 0))
    for _ in range(limit):
        if tol is not None and r @ r <= tol:
            break
        corr = np.abs(a.T @ r)
        corr[support] = -1.0
        j = int(np.argmax(corr))
        if corr[j] <= 1e-14:
            break
        support.append(j)
        # Gram–Schmidt (twice) on the new atom keeps Q orthonormal
        v = a[:, j] - q @ (q.T @ a[:, j])
        v -= q @ (q.T @ v)
        nv = np.linalg.norm(v)
        if nv < 1e-12:
            support.pop()
            break
        q = np.column_stack([q, v / nv])
        r = y - q @ (q.T @ y)
    x = np.zeros(n)
    if support:
        coef, *_ = np.linalg.lstsq(a[:, support], y, rcond=None)
        x[support] = coef
    return x, len(support)


def romp_select(u: np.ndarray, s: int) -> np.ndarray:
    """ROMP's step 1–2: among the s largest |u_j|, the comparable subset (max ≤ 2·min) of largest energy."""
    mag = np.abs(u)
    nz = np.flatnonzero(mag > 0)
    if nz.size == 0:
        return nz
    j = nz[np.argsort(-mag[nz], kind="stable")][:s]
    vals = mag[j]  # descending
    energy = np.concatenate([[0.0], np.cumsum(vals**2)])
    best, best_lo, best_hi = -1.0, 0, 1
    hi = 0
    for lo in range(vals.size):
        hi = max(hi, lo + 1)
        while hi < vals.size and vals[lo] <= 2.0 * vals[hi]:
            hi += 1
        e = energy[hi] - energy[lo]
        if e > best:
            best, best_lo, best_hi = e, lo, hi
    return j[best_lo:best_hi]


def romp(
    a: np.ndarray,
    y: np.ndarray,
    s: int,
    *,
    tol: float | None = None,
    max_atoms: int | None = None,
) -> tuple[np.ndarray, int]:
    """ROMP selecting ≤ s atoms per step: stop when ‖r‖² ≤ `tol` or |I| reaches `max_atoms`
    (default 2s, Needell–Vershynin's rule for a known sparsity s)."""
    m, n = a.shape
    cap = min(2 * s if max_atoms is None else max_atoms, m, n)
    support = np.zeros(0, dtype=np.int64)
    r = y.copy()
    x_s = np.zeros(0)
    while support.size < cap:
        if tol is not None and r @ r <= tol:
            break
        u = a.T @ r
        u[support] = 0.0
        j0 = romp_select(u, s)[: cap - support.size]
        if j0.size == 0:
            break
        support = np.union1d(support, j0)
        x_s, *_ = np.linalg.lstsq(a[:, support], y, rcond=None)
        r = y - a[:, support] @ x_s
    x = np.zeros(n)
    x[support] = x_s
    return x, int(support.size)


def greedy_reconstruct(
    psi: sp.spmatrix,
    y: np.ndarray,
    shape: tuple[int, int],
    *,
    method: str = "omp",
    domain: str = "space",
    sigma0: float | None = None,
    sparsity: int | None = None,
) -> SolverResult:
    """OMP/ROMP reconstruction of a (ny, nx) map; tol = M·σ0² when σ0 is given.

    ROMP with a known `sparsity` s adds ≤ s atoms per step and stops at 2s atoms; without it,
    ≤ `ROMP_WIDTH` atoms per step until ‖r‖² ≤ M·σ0² (at most M/2 atoms). `converged` says
    whether the residual reached the noise level.
    """
    t0 = time.perf_counter()
    y = np.asarray(y, float).ravel()
    a, norms, kept = dictionary(psi, shape, domain)
    tol = y.size * sigma0**2 if sigma0 is not None else None
    width = None
    if method == "omp":
        c, k = omp(a, y, n_nonzero=sparsity, tol=tol)
    elif method == "romp":
        if sparsity is None and tol is None:
            raise ValueError("ROMP needs sparsity (atoms) or sigma0 (noise level) to stop")
        if sparsity is None:
            # unknown sparsity: few atoms per step, stop on the noise level; a support wider
            # than M/2 only fits the noise
            width, cap = ROMP_WIDTH, y.size // 2
        else:
            width, cap = sparsity, 2 * sparsity
        c, k = romp(a, y, width, tol=tol, max_atoms=cap)
    else:
        raise ValueError(f"greedy method must be 'omp' or 'romp', got {method!r}")
    n = shape[0] * shape[1]
    if domain == "space":
        alpha = np.zeros(n)
        alpha[kept] = c / norms
    else:
        p = padded_size(shape)
        coeffs = np.zeros(p * p)
        coeffs[kept] = c / norms
        alpha_p = HaarOperator(p).rmatvec(coeffs)
        _, index = pad_columns(sp.csr_matrix((0, n)), shape, p)
        alpha = alpha_p[index]
    residual = float(np.linalg.norm(sp.csr_matrix(psi) @ alpha - y))
    converged = tol is None or residual**2 <= tol * (1.0 + 1e-9)
    info = {
        "method": f"{method}-{domain}",
        "atoms": k,
        "sparsity": sparsity,
        "atoms_per_step": width,
        "tol": tol,
        "converged": converged,
        "stopped": "noise level reached" if converged else "atom limit before the noise level",
        "solve_s": time.perf_counter() - t0,
    }
    return SolverResult(alpha, converged, k, residual, None, float(k), info)
