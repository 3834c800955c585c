"""Forward model: exact length (m) of each TX–RX segment inside each grid cell (Siddon), as CSR.

Row m of Ψ holds ℓ_mk, the length in metres of segment m inside cell k, so that the obstacle
attenuation of link m is (Ψα)_m in dB for α in dB/m. Siddon's parametric method (Med. Phys. 12(2),
1985): the plane crossings of each segment, clamped to its in-grid interval, form two sorted runs
(x planes, y planes) that are merged; consecutive crossings bound one piece each, whose cell is the
one holding the piece's midpoint (floor rule). A segment lying exactly on a grid line belongs to the
cell whose lower/left edge is that line; on the top/right outer boundary it contributes nothing.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from daq.mapping.grid import Grid

LOG10_E = float(np.log10(np.e))
_CHUNK_CELLS = 4_000_000  # bound on (rays in a chunk) × (planes per ray): ~32 MB per float array


def _as_points(name: str, xy: np.ndarray) -> np.ndarray:
    arr = np.asarray(xy, dtype=float)
    if arr.ndim == 1 and arr.shape == (2,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must be an (M, 2) array of x, y in metres, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise ValueError(f"{name} row {bad} is not finite: {arr[bad].tolist()}")
    return arr


def _chunk_rows(
    p0: np.ndarray, p1: np.ndarray, grid: Grid
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pieces of a chunk of segments: (row counts, column indices, lengths in m), row-major order."""
    nx, ny, h = grid.nx, grid.ny, grid.cell_m
    x0, y0 = grid.origin_m
    d = p1 - p0
    length = np.hypot(d[:, 0], d[:, 1])
    n = p0.shape[0]
    runs = []
    bounds_lo = [np.zeros(n)]
    bounds_hi = [np.ones(n)]
    for axis, (origin, cells) in enumerate(((x0, nx), (y0, ny))):
        planes = origin + h * np.arange(cells + 1)
        dd = d[:, axis]
        moving = dd != 0
        inv = np.where(moving, 1.0 / np.where(moving, dd, 1.0), 0.0)
        a = planes[None, :] * inv[:, None] - (p0[:, axis] * inv)[:, None]
        neg = np.flatnonzero(dd < 0)
        if neg.size:  # ascending in a: reverse the plane order for segments moving backwards
            a[neg] = a[neg, ::-1]
        bounds_lo.append(np.where(moving, a[:, 0], -np.inf))
        bounds_hi.append(np.where(moving, a[:, -1], np.inf))
        runs.append((a, moving))
    a_min = np.maximum.reduce(bounds_lo)
    a_max = np.minimum.reduce(bounds_hi)
    keep = (a_max > a_min) & (length > 0)
    a_min = np.where(keep, a_min, 0.0)  # empty rows: all pieces of zero length, all values finite
    a_max = np.where(keep, a_max, 0.0)
    for a, moving in runs:
        np.clip(a, a_min[:, None], a_max[:, None], out=a)
        still = np.flatnonzero(~moving)
        if still.size:
            a[still] = a_min[still, None]
    # two sorted runs per row: a stable sort (timsort) merges them in linear time
    merged = np.sort(np.concatenate([runs[0][0], runs[1][0]], axis=1), axis=1, kind="stable")
    da = np.diff(merged, axis=1)
    mid = merged[:, 1:]
    mid += merged[:, :-1]
    mid *= 0.5
    # cell of each piece's midpoint: floor((p0 + a·d − origin)/h), one multiply-add per axis
    fx = np.floor(mid * (d[:, 0:1] / h) + ((p0[:, 0] - x0) / h)[:, None])
    fy = np.floor(mid * (d[:, 1:2] / h) + ((p0[:, 1] - y0) / h)[:, None])
    valid = da > 0
    valid &= fx >= 0
    valid &= fx < nx
    valid &= fy >= 0
    valid &= fy < ny
    counts = valid.sum(axis=1)
    cols = (fy[valid] * nx + fx[valid]).astype(np.int64)
    vals = da[valid] * np.repeat(length, counts)
    return counts, cols, vals


def ray_matrix(
    tx_xy_m: np.ndarray, rx_xy_m: np.ndarray, grid: Grid, *, scale: float = 1.0
) -> sp.csr_matrix:
    """Ψ (M × n_cells CSR, float64): length in metres of segment tx→rx inside each cell, times `scale`.

    Row sums equal the in-grid segment lengths; ψ(tx, rx) = ψ(rx, tx). `scale = LOG10_E` gives the
    reference's Chapter-5 rows (length × log10 e). The result is canonical: sorted column indices,
    no duplicates, no explicit zeros.
    """
    p0 = _as_points("tx_xy_m", tx_xy_m)
    p1 = _as_points("rx_xy_m", rx_xy_m)
    if p0.shape != p1.shape:
        raise ValueError(f"tx_xy_m has {p0.shape[0]} rows but rx_xy_m has {p1.shape[0]}")
    m = p0.shape[0]
    # orient every segment the same way so that ψ(tx, rx) = ψ(rx, tx) bit for bit
    swap = (p1[:, 0] < p0[:, 0]) | ((p1[:, 0] == p0[:, 0]) & (p1[:, 1] < p0[:, 1]))
    a_pts = np.where(swap[:, None], p1, p0)
    b_pts = np.where(swap[:, None], p0, p1)
    chunk = max(1, _CHUNK_CELLS // (grid.nx + grid.ny + 2))
    counts_all, cols_all, vals_all = [], [], []
    for start in range(0, m, chunk):
        c, k, v = _chunk_rows(a_pts[start : start + chunk], b_pts[start : start + chunk], grid)
        counts_all.append(c)
        cols_all.append(k)
        vals_all.append(v)
    counts = np.concatenate(counts_all) if counts_all else np.zeros(0, dtype=np.int64)
    nnz = int(counts.sum())
    index_dtype = np.int32 if max(nnz, grid.n_cells) < 2**31 else np.int64
    indptr = np.zeros(m + 1, dtype=index_dtype)
    np.cumsum(counts, out=indptr[1:])
    cols = np.concatenate(cols_all).astype(index_dtype) if cols_all else np.zeros(0, index_dtype)
    vals = np.concatenate(vals_all) if vals_all else np.zeros(0)
    if scale != 1.0:
        vals = vals * float(scale)
    psi = sp.csr_matrix((vals, cols, indptr), shape=(m, grid.n_cells))
    psi.sort_indices()
    psi.sum_duplicates()
    psi.eliminate_zeros()
    return psi


def coverage(psi: sp.spmatrix, grid: Grid) -> np.ndarray:
    """Coverage map Ψᵀ1 (ny × nx, metres of ray per cell): 0 means no ray passed, not "free"."""
    return grid.to_image(np.asarray(psi.sum(axis=0)).ravel())
