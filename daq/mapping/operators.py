"""Operators shared by the solvers: forward differences, norm estimates, bounds handling."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator, aslinearoperator


def difference_operator(shape: tuple[int, int], *, padded: bool = False) -> sp.csr_matrix:
    """D = [D_x; D_y], forward differences with no wrap-around (Gonzalez-Ruiz 2012, Eq. 3.9).

    Unpadded: ny(nx−1) + nx(ny−1) rows. Padded: 2·n rows, zero rows at the last column (D_x) and
    last row (D_y), so that row k of D_x and row k of D_y belong to cell k (isotropic TV groups).
    """
    ny, nx = shape

    def diff1(n: int) -> sp.csr_matrix:
        if n == 1:
            return sp.csr_matrix((1 if padded else 0, 1))
        d = sp.diags([-np.ones(n - 1), np.ones(n - 1)], [0, 1], shape=(n - 1, n))
        if padded:
            d = sp.vstack([d, sp.csr_matrix((1, n))])
        return sp.csr_matrix(d)

    dx = sp.kron(sp.identity(ny), diff1(nx))
    dy = sp.kron(diff1(ny), sp.identity(nx))
    return sp.csr_matrix(sp.vstack([dx, dy]))


@dataclass(frozen=True)
class GridDifferences:
    """The padded D = [D_x; D_y] of `difference_operator(shape, padded=True)` applied by array
    slicing (no sparse product): `forward(α)` (2n,), `adjoint(z)` (n,); ‖D‖ ≤ √8."""

    grid_shape: tuple[int, int]

    @property
    def shape(self) -> tuple[int, int]:
        n = self.grid_shape[0] * self.grid_shape[1]
        return 2 * n, n

    @property
    def norm_bound(self) -> float:
        return float(np.sqrt(8.0))

    def forward(self, x: np.ndarray) -> np.ndarray:
        ny, nx = self.grid_shape
        grid = x.reshape(ny, nx)
        out = np.zeros((2, ny, nx))
        np.subtract(grid[:, 1:], grid[:, :-1], out=out[0, :, :-1])
        np.subtract(grid[1:, :], grid[:-1, :], out=out[1, :-1, :])
        return out.reshape(-1)

    def adjoint(self, z: np.ndarray) -> np.ndarray:
        ny, nx = self.grid_shape
        zx, zy = z.reshape(2, ny, nx)
        out = np.zeros((ny, nx))
        out[:, :-1] -= zx[:, :-1]
        out[:, 1:] += zx[:, :-1]
        out[:-1, :] -= zy[:-1, :]
        out[1:, :] += zy[:-1, :]
        return out.reshape(-1)

    def tocsr(self) -> sp.csr_matrix:
        return difference_operator(self.grid_shape, padded=True)


def operator_norm(
    op: sp.spmatrix | LinearOperator, *, seed: int = 0, iterations: int = 30
) -> float:
    """Estimate of ‖op‖₂ by power iteration on opᵀop, times 1.01 (an upper bound in practice)."""
    lin = aslinearoperator(op)
    rng = np.random.default_rng(seed)
    v = rng.standard_normal(lin.shape[1])
    v /= np.linalg.norm(v)
    s = 0.0
    for _ in range(iterations):
        w = lin.rmatvec(lin.matvec(v))
        s = float(np.linalg.norm(w))
        if s == 0.0:
            return 0.0
        v = w / s
    return 1.01 * float(np.sqrt(s))


def bounds_arrays(
    n: int,
    lower: float | np.ndarray,
    upper: float | np.ndarray | None,
    known_free: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell (lower, upper) arrays; `known_free` (bool mask or indices) sets upper = 0 there."""
    lo = np.broadcast_to(np.asarray(lower, dtype=float), (n,)).astype(float, copy=True)
    hi = (
        np.full(n, np.inf)
        if upper is None
        else np.broadcast_to(np.asarray(upper, dtype=float), (n,)).astype(float, copy=True)
    )
    if known_free is not None:
        kf = np.asarray(known_free)
        if kf.dtype == bool:
            if kf.size != n:
                raise ValueError(f"known_free mask has {kf.size} cells, the grid has {n}")
            kf = kf.ravel()
        hi[kf] = 0.0
        lo[kf] = np.minimum(lo[kf], 0.0)
    if np.any(lo > hi):
        k = int(np.flatnonzero(lo > hi)[0])
        raise ValueError(f"lower bound exceeds upper bound at cell {k}: {lo[k]} > {hi[k]}")
    return lo, hi


def as_matrix_pair(
    psi: sp.spmatrix | LinearOperator | GridDifferences,
) -> tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray], tuple[int, int]]:
    """(forward, adjoint, shape) as plain functions; sparse Ψ gets a CSR transpose (fast adjoint)."""
    if isinstance(psi, GridDifferences):
        return psi.forward, psi.adjoint, psi.shape
    if sp.issparse(psi):
        csr = sp.csr_matrix(psi)
        csr_t = csr.T.tocsr()
        return csr.__matmul__, csr_t.__matmul__, csr.shape
    lin = aslinearoperator(psi)
    return lin.matvec, lin.rmatvec, lin.shape
