"""Adaptive selection: the rules on toy geometries, admissible pairs, pool mode, random baseline."""

from __future__ import annotations

import numpy as np
import pytest

from daq.mapping.adaptive import (
    adaptive_run,
    admissible,
    candidate_pairs,
    pool_measure,
    score_adhoc,
    score_variance,
    select,
    simulated_measure,
)
from daq.mapping.geometry import perimeter_points, t_column_map
from daq.mapping.grid import Grid


def square_candidates(n: int = 8, points: int = 32):  # type: ignore[no-untyped-def]
    grid = Grid(n, n)
    pos, sides = perimeter_points(grid, points)
    return grid, candidate_pairs(pos, sides, grid)


def test_same_side_pairs_are_excluded_and_rows_built_once() -> None:
    grid, cands = square_candidates()
    assert np.all(cands.sides[cands.first] != cands.sides[cands.second])
    assert cands.rows.shape == (len(cands), grid.n_cells)


def test_adhoc_rule_picks_pair_through_least_covered_cells() -> None:
    grid, cands = square_candidates()
    coverage = np.full(grid.n_cells, 5.0)
    coverage.reshape(8, 8)[6, :] = 0.0  # row 6 never measured
    k = select(
        "adhoc",
        cands,
        np.ones(len(cands), bool),
        coverage_m=coverage,
        variance=None,
        cell_m=1.0,
        rng=np.random.default_rng(0),
    )
    row = cands.rows[k].toarray().reshape(8, 8)
    assert row[6].sum() > 0.9 * row.sum()
    np.testing.assert_allclose(
        score_adhoc(cands.rows, np.zeros(grid.n_cells), 1.0),
        np.asarray(cands.rows.sum(axis=1)).ravel(),
    )


def test_variance_rule_picks_line_through_high_variance_block() -> None:
    grid, cands = square_candidates()
    variance = np.full(grid.n_cells, 0.01)
    variance.reshape(8, 8)[:, 2] = 1.0  # a high-variance column
    k = select(
        "variance",
        cands,
        np.ones(len(cands), bool),
        coverage_m=np.zeros(grid.n_cells),
        variance=variance,
        cell_m=1.0,
        rng=np.random.default_rng(0),
    )
    row = cands.rows[k].toarray().reshape(8, 8)
    assert row[:, 2].sum() > 0.9 * row.sum()
    assert score_variance(cands.rows, variance)[k] == pytest.approx(
        score_variance(cands.rows, variance).max()
    )
    with pytest.raises(ValueError, match="variance"):
        select(
            "variance",
            cands,
            np.ones(len(cands), bool),
            coverage_m=np.zeros(64),
            variance=None,
            cell_m=1.0,
            rng=np.random.default_rng(0),
        )


def test_admissible_respects_d_max_repeats_and_antenna_limits() -> None:
    grid, cands = square_candidates()
    used = np.zeros(len(cands), bool)
    used[0] = True
    ok = admissible(
        cands, current=(int(cands.first[5]), int(cands.second[5])), d_max_m=2.0, used=used
    )
    assert not ok[0]
    p = cands.positions_m
    a, b = p[cands.first[5]], p[cands.second[5]]
    for k in np.flatnonzero(ok):
        ends = [p[cands.first[k]], p[cands.second[k]]]
        direct = np.linalg.norm(ends[0] - a) <= 2 and np.linalg.norm(ends[1] - b) <= 2
        swapped = np.linalg.norm(ends[1] - a) <= 2 and np.linalg.norm(ends[0] - b) <= 2
        assert direct or swapped
    pos, sides = perimeter_points(grid, 32)
    normals = np.array([[0, 1], [-1, 0], [0, -1], [1, 0]], float)[sides]
    limited = candidate_pairs(pos, sides, grid, inward_normals=normals, max_antenna_turn_deg=30.0)
    assert 0 < len(limited) < len(cands)
    d = limited.positions_m[limited.second] - limited.positions_m[limited.first]
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    assert np.all(
        np.einsum("ij,ij->i", u, normals[limited.first]) >= np.cos(np.deg2rad(30)) - 1e-12
    )


def test_pool_mode_reveals_recorded_values() -> None:
    grid, cands = square_candidates()
    recorded = np.arange(len(cands), dtype=float) * 0.5
    run = adaptive_run(
        grid,
        cands,
        np.array([3, 40, 77]),
        5,
        pool_measure(recorded),
        rule="adhoc",
        estimator="tv",
        sigma0_db=0.1,
    )
    assert run.y_db == [recorded[k] for k in run.chosen]
    assert len(set(run.chosen)) == len(run.chosen) == 8


@pytest.mark.parametrize(
    ("rule", "estimator"),
    [("random", "tv"), ("adhoc", "tv"), ("adhoc", "bcs"), ("variance", "bcs")],
)
def test_rules_extend_a_random_start_and_improve_it(rule: str, estimator: str) -> None:
    grid = Grid(12, 12)
    truth = t_column_map(12)
    pos, sides = perimeter_points(grid, 48)
    cands = candidate_pairs(pos, sides, grid)
    start = np.random.default_rng(0).choice(len(cands), 8, replace=False)
    measure = simulated_measure(cands, truth, 0.05, seed=1)
    opts = {"max_iter": 10} if estimator == "bcs" else {}
    run = adaptive_run(
        grid,
        cands,
        start,
        24,
        measure,
        rule=rule,
        estimator=estimator,
        sigma0_db=0.05,
        zeta_m=1.0,
        truth=truth,
        seed=2,
        batch=4,
        estimator_opts=opts,
    )
    assert len(run.chosen) == 32
    assert run.history[-1]["nmse"] < run.history[0]["nmse"]
    assert (run.variance is not None) == (estimator == "bcs")
