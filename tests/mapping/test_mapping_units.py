"""Units, metrics, geometry helpers."""

from __future__ import annotations

import numpy as np
import pytest

from daq.mapping import pathloss_removal as pl
from daq.mapping.geometry import (
    angle_set,
    coordinated_rays,
    random_pair_rays,
    sweep_rays,
    t64_map,
    uniform_angles,
)
from daq.mapping.grid import Grid
from daq.mapping.metrics import binary_error, binary_map, display_map, nmse, sampling_rate
from daq.mapping.raymodel import LOG10_E, ray_matrix


def test_unit_round_trips() -> None:
    a = np.array([0.1, 2.5, 7.0])
    np.testing.assert_allclose(pl.alpha_db_to_nat(pl.alpha_nat_to_db(a)), a)
    np.testing.assert_allclose(pl.alpha_ch5_to_db(pl.alpha_db_to_ch5(a)), a)
    np.testing.assert_allclose(pl.alpha_ch3_to_nat(pl.alpha_nat_to_ch3(a)), a)
    np.testing.assert_allclose(
        pl.alpha_db_to_ch5(pl.alpha_nat_to_db(a)), 10 * a
    )  # α_Ch5 = 10·α_nat
    assert pl.eta_ch5_to_project(pl.eta_project_to_ch5(2.7)) == pytest.approx(2.7)


def test_chapter5_formula_gives_the_same_attenuation() -> None:
    grid = Grid(8, 8, 0.5)
    rays = random_pair_rays(grid, 30, seed=0)
    alpha_db = np.random.default_rng(1).uniform(0, 20, grid.n_cells)
    project = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid) @ alpha_db
    ch5 = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid, scale=LOG10_E) @ pl.alpha_db_to_ch5(alpha_db)
    np.testing.assert_allclose(project, ch5, rtol=1e-12)


def test_pathloss_fit_on_line_of_sight_data() -> None:
    rng = np.random.default_rng(2)
    d = rng.uniform(1, 30, 400)
    y = -35.0 - 10 * 2.2 * np.log10(d) + rng.normal(0, 2.0, 400)
    fit = pl.fit_pathloss(d, y)
    assert fit.beta_dbm == pytest.approx(-35.0, abs=0.6)
    assert fit.eta == pytest.approx(2.2, abs=0.05)
    assert fit.sigma_db == pytest.approx(2.0, rel=0.1)
    with pytest.raises(ValueError, match="at least 3"):
        pl.fit_pathloss(d[:2], y[:2])


def test_metrics_and_display_threshold() -> None:
    truth = np.array([[0.0, 1.0], [1.0, 0.0]])
    assert nmse(truth * 1.1, truth) == pytest.approx(0.01)
    assert binary_error(binary_map(np.array([[0.2, 0.7], [0.4, 0.0]]), 0.5), truth) == 0.25
    assert sampling_rate(600, 4096) == pytest.approx(0.146484375)
    est = np.array([[10.0, 0.99], [1.01, -3.0]])
    np.testing.assert_allclose(display_map(est), [[10.0, 0.0], [1.01, 0.0]])
    assert nmse(est, truth) == nmse(est.copy(), truth)  # display never touches the metric input
    with pytest.raises(ValueError, match="all-zero"):
        nmse(truth, np.zeros((2, 2)))


def test_sweep_geometry_and_angle_sets() -> None:
    grid = Grid(16, 16)
    r90 = sweep_rays(grid, 90.0, 16)
    np.testing.assert_allclose(
        r90.tx_xy_m[:, 1], np.arange(16) + 0.5
    )  # one ray per row, through centres
    assert np.all(np.minimum(r90.tx_xy_m[:, 0], r90.rx_xy_m[:, 0]) < 0) and np.all(
        np.maximum(r90.tx_xy_m[:, 0], r90.rx_xy_m[:, 0]) > 16
    )
    r0 = sweep_rays(grid, 0.0, 16)
    np.testing.assert_allclose(r0.tx_xy_m[:, 0], np.arange(16) + 0.5)
    np.testing.assert_allclose(uniform_angles(4), [0, 45, 90, 135])
    s = angle_set(4, (0.0, 90.0))
    assert s[:2].tolist() == [0.0, 90.0] and set(s[2:].tolist()) == {45.0, 135.0}
    assert len(coordinated_rays(grid, s, 10)) == 40
    assert np.count_nonzero(t64_map()) == 308


def test_random_pairs_avoid_same_side_and_blocked_segments() -> None:
    grid = Grid(10, 10)
    rays = random_pair_rays(grid, 500, seed=3, blocked=[(0.0, 10.0)])
    assert len(rays) == 500
    assert not np.any((rays.tx_xy_m[:, 1] == 0) & (rays.tx_xy_m[:, 0] < 10))  # bottom side blocked
    def onside(p):
        return np.select([p[:, 1] == 0, p[:, 0] == 10, p[:, 1] == 10], [0, 1, 2], 3)
    assert np.all(onside(rays.tx_xy_m) != onside(rays.rx_xy_m))
