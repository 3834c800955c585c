"""Forward model: exact Siddon lengths, canonical CSR, symmetry, scaling, Monte-Carlo agreement."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.sparse as sp

from daq.mapping.grid import Grid
from daq.mapping.raymodel import LOG10_E, coverage, ray_matrix


def clipped_length(p0: np.ndarray, p1: np.ndarray, grid: Grid) -> np.ndarray:
    """Reference: length of each segment inside the box (Liang–Barsky clipping)."""
    xmin, ymin, xmax, ymax = grid.extent_m
    out = np.zeros(len(p0))
    for i, (a, b) in enumerate(zip(p0, p1, strict=False)):
        d = b - a
        t0, t1 = 0.0, 1.0
        ok = True
        for p, q in (
            (-d[0], a[0] - xmin),
            (d[0], xmax - a[0]),
            (-d[1], a[1] - ymin),
            (d[1], ymax - a[1]),
        ):
            if p == 0:
                if q < 0:
                    ok = False
            else:
                r = q / p
                if p < 0:
                    t0 = max(t0, r)
                else:
                    t1 = min(t1, r)
        if ok and t1 > t0:
            out[i] = (t1 - t0) * np.hypot(*d)
    return out


def reference_row(p0: np.ndarray, p1: np.ndarray, grid: Grid) -> np.ndarray:
    """A per-ray loop (independent of the vectorised code): all crossings, sorted, midpoint cells."""
    d = p1 - p0
    a_vals = [0.0, 1.0]
    for axis, n in ((0, grid.nx), (1, grid.ny)):
        if d[axis] != 0:
            for j in range(n + 1):
                a = (grid.origin_m[axis] + j * grid.cell_m - p0[axis]) / d[axis]
                if 0 < a < 1:
                    a_vals.append(a)
    a_vals.sort()
    row = np.zeros(grid.n_cells)
    length = np.hypot(*d)
    for lo, hi in itertools.pairwise(a_vals):
        if hi <= lo:
            continue
        k = grid.cell_of(p0 + 0.5 * (lo + hi) * d)[0]
        if k >= 0:
            row[k] += (hi - lo) * length
    return row


def special_segments(grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    xmax, ymax = grid.extent_m[2], grid.extent_m[3]
    p0 = [
        [-1, -1],
        [0, 0],
        [1.5, 1.5],
        [-2, 3],
        [-1, 2.0],
        [2.0, -1],
        [0.3, 0.3],
        [-5, -5],
        [xmax + 1, 0],
        [0, ymax],
        [xmax, 0],
    ]
    p1 = [
        [xmax + 1, ymax + 1],
        [xmax, ymax],
        [2.5, 3.5],
        [-2, 9],
        [xmax + 1, 2.0],
        [2.0, ymax + 3],
        [0.3, 0.3],
        [-4, -6],
        [xmax + 3, ymax],
        [xmax, ymax],
        [xmax, ymax],
    ]
    return np.array(p0, float), np.array(p1, float)


def test_row_sums_equal_in_grid_length_for_many_segments() -> None:
    grid = Grid(13, 9, 0.5, (-1.0, 2.0))
    rng = np.random.default_rng(0)
    xmin, ymin, xmax, ymax = grid.extent_m
    n = 10_000
    p0 = rng.uniform([xmin - 3, ymin - 3], [xmax + 3, ymax + 3], (n, 2))
    p1 = rng.uniform([xmin - 3, ymin - 3], [xmax + 3, ymax + 3], (n, 2))
    # axis-aligned, inside, on grid lines and exact diagonals among them
    p1[:500, 1] = p0[:500, 1]
    p1[500:1000, 0] = p0[500:1000, 0]
    p0[1000:1200, 1] = p1[1000:1200, 1] = ymin + grid.cell_m * rng.integers(0, grid.ny + 1, 200)
    t = rng.uniform(-2, 8, 200)
    p0[1200:1400] = np.column_stack([xmin + grid.cell_m * np.floor(t), np.full(200, ymin)])
    p1[1200:1400] = p0[1200:1400] + 3.0
    s0, s1 = special_segments(grid)
    p0 = np.vstack([p0, s0])
    p1 = np.vstack([p1, s1])
    psi = ray_matrix(p0, p1, grid)
    sums = np.asarray(psi.sum(axis=1)).ravel()
    expected = clipped_length(p0, p1, grid)
    on_upper_edge = ((p0[:, 1] == ymax) & (p1[:, 1] == ymax)) | (
        (p0[:, 0] == xmax) & (p1[:, 0] == xmax)
    )
    expected[on_upper_edge] = 0.0
    np.testing.assert_allclose(sums, expected, rtol=1e-12, atol=1e-12)


def test_csr_is_canonical_float64() -> None:
    grid = Grid(16, 16)
    rng = np.random.default_rng(1)
    psi = ray_matrix(rng.uniform(-2, 18, (300, 2)), rng.uniform(-2, 18, (300, 2)), grid)
    assert isinstance(psi, sp.csr_matrix)
    assert psi.dtype == np.float64 and psi.indices.dtype == np.int32
    assert psi.has_sorted_indices and psi.has_canonical_format
    assert np.all(psi.data > 0)
    for i in range(psi.shape[0]):
        cols = psi.indices[psi.indptr[i] : psi.indptr[i + 1]]
        assert np.all(np.diff(cols) > 0)


def test_axis_aligned_row_through_centres_gives_h_per_cell() -> None:
    grid = Grid(10, 4, 0.25)
    psi = ray_matrix(np.array([[-1.0, 0.375]]), np.array([[4.0, 0.375]]), grid)
    row = psi.toarray().reshape(grid.shape)
    np.testing.assert_allclose(row[1], 0.25, rtol=1e-14)
    assert np.count_nonzero(row) == grid.nx


def test_partly_outside_segment_is_clipped() -> None:
    grid = Grid(4, 4)
    psi = ray_matrix(np.array([[2.5, 2.5]]), np.array([[10.0, 2.5]]), grid)
    np.testing.assert_allclose(psi.toarray().reshape(4, 4)[2], [0, 0, 0.5, 1.0])


def test_segment_on_grid_lines_follows_floor_rule() -> None:
    grid = Grid(4, 4)
    interior = (
        ray_matrix(np.array([[-1.0, 2.0]]), np.array([[5.0, 2.0]]), grid).toarray().reshape(4, 4)
    )
    np.testing.assert_allclose(interior[2], 1.0)  # the row whose lower edge is y = 2
    assert interior.sum() == pytest.approx(4.0)
    bottom = (
        ray_matrix(np.array([[-1.0, 0.0]]), np.array([[5.0, 0.0]]), grid).toarray().reshape(4, 4)
    )
    np.testing.assert_allclose(bottom[0], 1.0)
    for p0, p1 in (([-1.0, 4.0], [5.0, 4.0]), ([4.0, -1.0], [4.0, 5.0])):
        assert ray_matrix(np.array([p0]), np.array([p1]), grid).nnz == 0


def test_diagonal_through_corners_visits_diagonal_cells() -> None:
    grid = Grid(5, 5)
    row = ray_matrix(np.array([[0.0, 0.0]]), np.array([[5.0, 5.0]]), grid).toarray().reshape(5, 5)
    np.testing.assert_allclose(np.diag(row), np.sqrt(2.0), rtol=1e-14)
    assert np.count_nonzero(row) == 5


def test_empty_rows_for_outside_and_zero_length() -> None:
    grid = Grid(4, 4)
    psi = ray_matrix(
        np.array([[-3.0, -3.0], [1.0, 1.0], [5.0, 0.0]]),
        np.array([[-1.0, 9.0], [1.0, 1.0], [9.0, 5.0]]),
        grid,
    )
    assert psi.shape == (3, 16) and psi.nnz == 0


def test_reversal_and_scaling() -> None:
    rng = np.random.default_rng(2)
    grid = Grid(12, 7, 1.0, (0.5, -0.5))
    p0, p1 = rng.uniform(-2, 14, (200, 2)), rng.uniform(-2, 14, (200, 2))
    a = ray_matrix(p0, p1, grid)
    b = ray_matrix(p1, p0, grid)
    assert (a != b).nnz == 0
    s = 0.37
    scaled = ray_matrix(p0 * s, p1 * s, Grid(12, 7, s, (0.5 * s, -0.5 * s)))
    np.testing.assert_allclose(scaled.toarray(), s * a.toarray(), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(
        ray_matrix(p0, p1, grid, scale=LOG10_E).toarray(), LOG10_E * a.toarray()
    )


def test_matches_per_ray_loop_and_monte_carlo() -> None:
    grid = Grid(8, 6, 0.5, (1.0, 1.0))
    rng = np.random.default_rng(3)
    p0 = rng.uniform(0, 6, (40, 2))
    p1 = rng.uniform(0, 6, (40, 2))
    psi = ray_matrix(p0, p1, grid).toarray()
    for i in range(40):
        np.testing.assert_allclose(
            psi[i], reference_row(p0[i], p1[i], grid), rtol=1e-12, atol=1e-13
        )
    # Monte-Carlo: 10^6 uniform points along one long segment, histogram by cell
    a, b = np.array([0.7, 1.3]), np.array([5.6, 3.9])
    t = rng.uniform(0, 1, 1_000_000)
    cells = grid.cell_of(a + t[:, None] * (b - a))
    hist = np.bincount(cells[cells >= 0], minlength=grid.n_cells) / t.size * np.hypot(*(b - a))
    row = ray_matrix(a[None], b[None], grid).toarray()[0]
    big = row > 0.05
    np.testing.assert_allclose(hist[big], row[big], rtol=2e-2)
    assert abs(hist.sum() - row.sum()) / row.sum() < 1e-3


def test_coverage_is_column_sums_and_errors_are_clear() -> None:
    grid = Grid(3, 2)
    psi = ray_matrix(np.array([[-1.0, 0.5]]), np.array([[4.0, 0.5]]), grid)
    np.testing.assert_allclose(coverage(psi, grid), [[1, 1, 1], [0, 0, 0]])
    with pytest.raises(ValueError, match="rx_xy_m row 0 is not finite"):
        ray_matrix(np.zeros((1, 2)), np.array([[np.nan, 1.0]]), grid)
    with pytest.raises(ValueError, match="rows"):
        ray_matrix(np.zeros((2, 2)), np.ones((3, 2)), grid)


def test_floor_plan_decay_grid_attenuation_equals_psi_alpha() -> None:
    from daq.floorplan import DecayGrid, FloorPlan

    grid = Grid(20, 14, 0.25, (1.0, 2.0))
    alpha = np.random.default_rng(9).uniform(0, 30, grid.shape)
    plan = FloorPlan(
        "grid", (0.0, 0.0, 10.0, 10.0), decay_grid=DecayGrid(grid.origin_m, grid.cell_m, alpha)
    )
    rng = np.random.default_rng(10)
    tx, rx = rng.uniform(0, 8, (500, 2)), rng.uniform(0, 8, (500, 2))
    expected = ray_matrix(tx, rx, grid) @ alpha.ravel()
    np.testing.assert_allclose(plan.attenuation_db(tx, rx), expected, rtol=1e-9, atol=1e-9)
