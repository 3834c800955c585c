"""Orthonormal 2-D Haar transform (full depth) and ℓ1 basis pursuit in the Haar and space domains.

W needs a 2^J × 2^J map: other grids are padded to the next power of two with upper = 0 on the
padding cells. BP-ε: min ‖Wα‖₁ s.t. ‖Ψα − ỹ‖ ≤ ε (PDHG, bounds allowed); BP-λ: min ½‖Ψα − ỹ‖² +
λ‖Wα‖₁ by FISTA in the coefficients (A. Beck, M. Teboulle, SIAM J. Imaging Sci. 2(1), 2009).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator

from daq.mapping.operators import bounds_arrays, operator_norm
from daq.mapping.tv import SolverResult, pdhg_l1

_S = 1.0 / np.sqrt(2.0)


def haar2(image: np.ndarray) -> np.ndarray:
    """Full-depth orthonormal 2-D Haar coefficients of a 2^J × 2^J image, packed Mallat-style."""
    a = np.array(image, dtype=float, copy=True)
    p = _check_dyadic(a.shape)
    size = p
    while size > 1:
        blk = a[:size, :size]
        lo = (blk[:, 0::2] + blk[:, 1::2]) * _S
        hi = (blk[:, 0::2] - blk[:, 1::2]) * _S
        blk = np.concatenate([lo, hi], axis=1)
        lo = (blk[0::2, :] + blk[1::2, :]) * _S
        hi = (blk[0::2, :] - blk[1::2, :]) * _S
        a[:size, :size] = np.concatenate([lo, hi], axis=0)
        size //= 2
    return a


def ihaar2(coefficients: np.ndarray) -> np.ndarray:
    """Inverse of `haar2` (its transpose: W is orthonormal)."""
    a = np.array(coefficients, dtype=float, copy=True)
    p = _check_dyadic(a.shape)
    size = 2
    while size <= p:
        blk = a[:size, :size]
        h = size // 2
        lo, hi = blk[:h, :], blk[h:, :]
        out = np.empty_like(blk)
        out[0::2, :] = (lo + hi) * _S
        out[1::2, :] = (lo - hi) * _S
        lo, hi = out[:, :h], out[:, h:]
        blk2 = np.empty_like(out)
        blk2[:, 0::2] = (lo + hi) * _S
        blk2[:, 1::2] = (lo - hi) * _S
        a[:size, :size] = blk2
        size *= 2
    return a


def _check_dyadic(shape: tuple[int, ...]) -> int:
    if len(shape) != 2 or shape[0] != shape[1] or shape[0] & (shape[0] - 1):
        raise ValueError(
            f"the Haar transform needs a square 2^J × 2^J map, got shape {shape}: pad it first"
        )
    return shape[0]


def padded_size(shape: tuple[int, int]) -> int:
    """Side of the smallest 2^J square holding a (ny, nx) map."""
    return 1 << int(np.ceil(np.log2(max(shape[0], shape[1], 1))))


class HaarOperator(LinearOperator):
    """W on the padded p×p map (vector order k = iy·p + ix); adjoint = inverse."""

    def __init__(self, p: int) -> None:
        self.p = p
        super().__init__(dtype=np.float64, shape=(p * p, p * p))

    def _matvec(self, x: np.ndarray) -> np.ndarray:
        return haar2(np.asarray(x).reshape(self.p, self.p)).ravel()

    def _rmatvec(self, x: np.ndarray) -> np.ndarray:
        return ihaar2(np.asarray(x).reshape(self.p, self.p)).ravel()


def pad_columns(
    psi: sp.spmatrix, shape: tuple[int, int], p: int
) -> tuple[sp.csr_matrix, np.ndarray]:
    """Ψ with columns moved to the padded p×p map; returns (Ψ_p, index of each original cell)."""
    ny, nx = shape
    iy, ix = np.divmod(np.arange(ny * nx), nx)
    new_index = iy * p + ix
    psi = sp.csr_matrix(psi)
    padded = sp.csr_matrix(
        (psi.data, new_index[psi.indices], psi.indptr), shape=(psi.shape[0], p * p)
    )
    padded.sort_indices()
    return padded, new_index


def bp_eps(
    psi: sp.spmatrix,
    y: np.ndarray,
    shape: tuple[int, int],
    eps: float,
    *,
    domain: str = "haar",
    lower: float | np.ndarray = 0.0,
    upper: float | np.ndarray | None = None,
    known_free: np.ndarray | None = None,
    max_iter: int = 5000,
    tol: float = 1e-4,
    seed: int = 0,
) -> SolverResult:
    """BP-ε in the Haar (`domain="haar"`) or space (`"space"`, α ≥ 0 by default) domain, by PDHG."""
    n = shape[0] * shape[1]
    lo, hi = bounds_arrays(n, lower, upper, known_free)
    if domain == "space":
        res = pdhg_l1(
            psi,
            y,
            sp.identity(n, format="csr"),
            reg_norm=1.0,
            eps=eps,
            lower=lo,
            upper=hi,
            max_iter=max_iter,
            tol=tol,
            seed=seed,
        )
        res.info["method"] = "bp-space"
        return res
    if domain != "haar":
        raise ValueError(f"domain must be 'haar' or 'space', got {domain!r}")
    p = padded_size(shape)
    psi_p, index = pad_columns(psi, shape, p)
    lo_p = np.zeros(p * p)
    hi_p = np.zeros(p * p)  # padding cells fixed at 0
    lo_p[index], hi_p[index] = lo, hi
    res = pdhg_l1(
        psi_p,
        y,
        HaarOperator(p),
        reg_norm=1.0,
        eps=eps,
        lower=lo_p,
        upper=hi_p,
        max_iter=max_iter,
        tol=tol,
        seed=seed,
    )
    res.alpha = res.alpha[index]
    res.info["method"] = "bp-haar"
    res.info["padded_side"] = p
    return res


def bp_lambda_fista(
    psi: sp.spmatrix,
    y: np.ndarray,
    shape: tuple[int, int],
    lam: float,
    *,
    domain: str = "haar",
    max_iter: int = 2000,
    tol: float = 1e-6,
    seed: int = 0,
) -> SolverResult:
    """BP-λ, min ½‖Ψα − ỹ‖² + λ‖Wα‖₁, by FISTA on c = Wα with step 1/‖Ψ‖² (no bounds)."""
    t0 = time.perf_counter()
    y = np.asarray(y, float).ravel()
    if domain == "haar":
        p = padded_size(shape)
        psi_p, index = pad_columns(psi, shape, p)
        w = HaarOperator(p)
        synth = w.rmatvec
        analysis = w.matvec
    else:
        psi_p, index = sp.csr_matrix(psi), np.arange(shape[0] * shape[1])
        synth = analysis = lambda v: v
    psit = psi_p.T.tocsr()
    lip = operator_norm(psi_p, seed=seed) ** 2
    c = np.zeros(psi_p.shape[1])
    z = c.copy()
    t = 1.0
    it = 0
    converged = False
    for it in range(1, max_iter + 1):  # noqa: B007 (the count is read after the loop)
        grad = analysis(psit @ (psi_p @ synth(z) - y))
        v = z - grad / lip
        c_new = np.sign(v) * np.maximum(np.abs(v) - lam / lip, 0.0)
        t_new = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * t * t))
        z = c_new + ((t - 1.0) / t_new) * (c_new - c)
        change = np.linalg.norm(c_new - c) / max(float(np.linalg.norm(c_new)), 1e-300)
        c, t = c_new, t_new
        if change < tol:
            converged = True
            break
    alpha_p = synth(c)
    residual = float(np.linalg.norm(psi_p @ alpha_p - y))
    objective = 0.5 * residual**2 + lam * float(np.abs(c).sum())
    info = {
        "method": f"bp-lambda-{domain}",
        "lam": lam,
        "iterations": it,
        "converged": converged,
        "solve_s": time.perf_counter() - t0,
    }
    return SolverResult(alpha_p[index], converged, it, residual, None, objective, info)
