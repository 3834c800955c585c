"""The exponential correlation S_ij = exp(−‖ξ_i − ξ_j‖/ζ) between grid cells (ξ: centres, m)."""

from __future__ import annotations

import numpy as np
import scipy.fft as sfft
import scipy.sparse as sp

from daq.mapping.grid import Grid

DENSE_LIMIT_CELLS = 8000


class ExpCorrelation:
    """S on a subset of grid cells: dense up to 8000 cells, else applied by FFT convolution."""

    def __init__(self, grid: Grid, zeta_m: float, cells: np.ndarray | None = None) -> None:
        if not zeta_m > 0:
            raise ValueError(f"correlation length zeta_m must be > 0 m, got {zeta_m}")
        self.grid = grid
        self.zeta_m = float(zeta_m)
        self.cells = np.arange(grid.n_cells) if cells is None else np.asarray(cells, dtype=np.int64)
        self.n = self.cells.size
        self.dense: np.ndarray | None = None
        if self.n <= DENSE_LIMIT_CELLS:
            xy = grid.cell_centres_m()[self.cells]
            d = np.sqrt(((xy[:, None, :] - xy[None, :, :]) ** 2).sum(axis=-1))
            self.dense = np.exp(-d / self.zeta_m)
        else:
            ny, nx = grid.shape
            py, px = 2 * ny, 2 * nx
            iy = np.minimum(np.arange(py), py - np.arange(py))
            ix = np.minimum(np.arange(px), px - np.arange(px))
            dist = grid.cell_m * np.hypot(iy[:, None], ix[None, :])
            self._kernel_hat = sfft.rfft2(np.exp(-dist / self.zeta_m))
            self._pad = (py, px)

    def matmat_rows(self, rows: np.ndarray) -> np.ndarray:
        """X·S for X of shape (k, n) (S is symmetric), dense result."""
        rows = np.asarray(rows, dtype=float)
        if self.dense is not None:
            return rows @ self.dense
        ny, nx = self.grid.shape
        out = np.empty_like(rows)
        chunk = 64
        for start in range(0, rows.shape[0], chunk):
            block = rows[start : start + chunk]
            full = np.zeros((block.shape[0], ny * nx))
            full[:, self.cells] = block
            img = np.zeros((block.shape[0],) + self._pad)
            img[:, :ny, :nx] = full.reshape(-1, ny, nx)
            conv = sfft.irfft2(
                sfft.rfft2(img, workers=-1) * self._kernel_hat, s=self._pad, workers=-1
            )
            out[start : start + chunk] = conv[:, :ny, :nx].reshape(block.shape[0], -1)[
                :, self.cells
            ]
        return out

    def sparse_rows_times_s(self, p: sp.csr_matrix) -> np.ndarray:
        """P·S for sparse P (M × n): cost nnz(P)·n when dense."""
        if self.dense is not None:
            return np.asarray(p @ self.dense)
        return self.matmat_rows(p.toarray())

    def to_dense(self) -> np.ndarray:
        if self.dense is not None:
            return self.dense
        return self.matmat_rows(np.eye(self.n))
