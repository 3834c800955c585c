"""Occupancy grids, map_server maps, CARMEN logs, and the integrated laser + RF algorithms."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from daq.mapping.geometry import occluded_column_map, random_pair_rays
from daq.mapping.grid import Grid
from daq.mapping.integrated import integrated_bcs, integrated_tv, laser_view_sets
from daq.mapping.metrics import nmse
from daq.mapping.occupancy import (
    L_FREE,
    L_OCC,
    IndexSets,
    OccupancyGrid,
    OccupancyMap,
    flaser_angles,
    index_sets,
    index_sets_from_map_file,
    index_sets_from_message,
    occupancy_grid_message,
    read_carmen,
    read_map_yaml,
    read_pgm,
    resample_conservative,
    write_map_yaml,
)
from daq.mapping.raymodel import ray_matrix
from daq.mapping.tv import tv_reconstruct

CARMEN_SAMPLE = """\
# CARMEN Logfile
PARAM robot_front_laser_max 50.0 nohost 0.0
ODOM 1.000 2.000 0.100 0.2 0.0 0.0 1.5 host 1.5
FLASER 4 1.0 2.0 50.0 3.5 1.0 2.0 0.1 1.0 2.0 0.1 12.5 host 12.6
ROBOTLASER1 0 -1.5708 3.1416 1.5708 8.0 0.01 0 3 1.0 1.5 2.0 0 0.5 0.5 0.0 0.5 0.5 0.0 0.0 0.0 0.5 0.0 0.0 20.0 host 20.1
TRUEPOS 1 2 3
"""


def wall_scan(grid: Grid) -> OccupancyGrid:
    occ = OccupancyGrid(grid, clamp=None)
    angles = np.deg2rad(np.linspace(-20, 20, 21))
    ranges = 4.0 / np.cos(angles)  # a wall at x = 5 seen from x = 1
    occ.update(np.array([1.0, 5.0]), 0.0, ranges, angles, r_max_m=8.0)
    return occ


def test_scan_marks_free_before_and_occupied_at_the_hit() -> None:
    grid = Grid(10, 10, 1.0)
    occ = wall_scan(grid)
    lo = grid.to_image(occ.log_odds)
    assert lo[5, 5] == pytest.approx(L_OCC)
    assert lo[5, 2] == pytest.approx(L_FREE)
    assert lo[5, 7] == 0.0 and lo[0, 0] == 0.0  # beyond the hit and outside the footprint
    p = occ.probability()
    np.testing.assert_allclose(p, 1 / (1 + np.exp(-occ.log_odds)))


def test_recursive_update_equals_batch_sum() -> None:
    grid = Grid(12, 12, 0.5)
    rng = np.random.default_rng(0)
    scans = [
        (
            rng.uniform(1, 5, 2),
            rng.uniform(-np.pi, np.pi),
            rng.uniform(0.5, 4, 30),
            np.linspace(-1, 1, 30),
        )
        for _ in range(6)
    ]
    occ = OccupancyGrid(grid, clamp=None)
    total = np.zeros(grid.n_cells)
    for pose, heading, ranges, angles in scans:
        occ.update(pose, heading, ranges, angles, r_max_m=3.5)
        cells, values = occ.inverse_sensor(pose, heading, ranges, angles, r_max_m=3.5)
        total[cells] += values
    np.testing.assert_allclose(occ.log_odds, total)


def test_max_range_beam_marks_nothing_occupied() -> None:
    grid = Grid(10, 10)
    occ = OccupancyGrid(grid)
    occ.update(np.array([0.5, 5.5]), 0.0, np.array([8.0, 9.0]), np.array([0.0, 0.0]), r_max_m=8.0)
    assert occ.log_odds.max() == 0.0 and occ.log_odds.min() < 0


def test_index_sets_partition_and_resampling_is_conservative() -> None:
    lo = np.random.default_rng(1).normal(0, 2, 64)
    sets = index_sets(lo)
    stacked = sets.free.astype(int) + sets.occupied.astype(int) + sets.unknown.astype(int)
    assert np.all(stacked == 1)
    fine_grid, coarse_grid = Grid(4, 4, 0.5), Grid(2, 2, 1.0)
    free = np.ones(16, dtype=bool)
    occ = np.zeros(16, dtype=bool)
    free[fine_grid.cell_of(np.array([[1.25, 0.25]]))] = (
        False  # one unknown sub-cell in coarse (0, 1)
    )
    free[fine_grid.cell_of(np.array([[0.25, 1.75]]))] = False
    occ[fine_grid.cell_of(np.array([[0.25, 1.75]]))] = (
        True  # one occupied sub-cell in coarse (1, 0)
    )
    coarse = resample_conservative(IndexSets(free, occ, ~free & ~occ), fine_grid, coarse_grid)
    assert coarse.free.tolist() == [True, False, False, True]
    assert coarse.occupied.tolist() == [False, False, True, False]
    assert coarse.unknown.tolist() == [False, True, False, False]


def test_map_server_round_trip_keeps_orientation(tmp_path: Path) -> None:
    grid = Grid(5, 3, 0.1, (-1.0, 2.0))
    prob = np.full((3, 5), 0.0)
    prob[2, 0] = 1.0  # top-left in the world (largest y)
    prob[0, 4] = np.nan
    write_map_yaml(tmp_path / "map.yaml", OccupancyMap(grid, prob))
    image = read_pgm(tmp_path / "map.pgm")
    assert image[0, 0] == 0 and image[2, 4] == 205  # image row 0 is the top
    back = read_map_yaml(tmp_path / "map.yaml")
    assert back.grid == grid
    sets = back.index_sets()
    assert sets.occupied.reshape(3, 5)[2, 0] and sets.unknown.reshape(3, 5)[0, 4]
    assert sets.free.sum() == 13
    msg = occupancy_grid_message(OccupancyMap(grid, prob))
    assert msg[4] == -1 and msg[10] == 100
    from_msg = index_sets_from_message(msg)
    assert from_msg.unknown[4] and from_msg.occupied[10]
    assert index_sets_from_map_file(tmp_path / "map.yaml", grid).occupied.sum() == 1


def test_carmen_parser_reads_the_line_types(tmp_path: Path) -> None:
    path = tmp_path / "log.clf"
    path.write_text(CARMEN_SAMPLE)
    log = read_carmen(path)
    assert log.params["robot_front_laser_max"] == "50.0 nohost 0.0"
    assert log.odometry[0][:3] == (1.0, 2.0, 0.1)
    flaser, robot = log.scans
    np.testing.assert_allclose(flaser.ranges_m, [1.0, 2.0, 50.0, 3.5])
    assert (flaser.x_m, flaser.y_m, flaser.theta_rad, flaser.timestamp_s) == (1.0, 2.0, 0.1, 12.5)
    assert robot.max_range_m == 8.0 and robot.ranges_m.size == 3
    np.testing.assert_allclose(robot.angles_rad, [-1.5708, 0.0, 1.5708])
    assert log.skipped_lines == 1
    a = flaser_angles(180)
    assert np.rad2deg(a[0]) == pytest.approx(-90) and np.rad2deg(a[-1]) == pytest.approx(89)
    path.write_text("FLASER 3 1.0 2.0\n")
    with pytest.raises(ValueError, match=":1: malformed FLASER"):
        read_carmen(path)


def laser_case() -> tuple[Grid, np.ndarray, IndexSets]:
    grid = Grid(24, 24)
    truth = occluded_column_map(24)
    view = np.array(
        [
            [12.0, 4.0],
            [4.0, 12.0],
            [20.0, 12.0],
            [12.0, 20.0],
            [-0.5, 12.0],
            [24.5, 12.0],
            [12.0, -0.5],
            [12.0, 24.5],
        ]
    )
    # the laser sees the room from inside and outside: walls and the column's faces, not what lies behind
    sets = laser_view_sets(truth, grid, view, r_max_m=30.0)
    return grid, truth, sets


def test_laser_view_sees_free_space_and_leaves_occluded_cells_unknown() -> None:
    grid, truth, sets = laser_case()
    t = truth.ravel() > 0
    assert not np.any(sets.free & t)  # never calls an obstacle free
    assert sets.free.sum() > 0.4 * grid.n_cells
    assert sets.unknown.sum() > 0


def test_integrated_tv_beats_wireless_only_at_the_same_rate() -> None:
    grid, truth, sets = laser_case()
    rays = random_pair_rays(grid, 60, seed=3)
    psi = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid)
    clean = psi @ truth.ravel()
    sigma = 0.01 * np.sqrt(np.mean(clean**2))
    y = clean + sigma * np.random.default_rng(4).standard_normal(60)
    eps = sigma * np.sqrt(60)
    alone = tv_reconstruct(psi, y, grid.shape, eps=eps)
    laser = integrated_tv(psi, y, grid, sets, eps=eps, alpha_th=0.5)
    assert np.all(laser.alpha[sets.free] == 0.0)
    assert np.all(laser.binary[sets.occupied] == 1) and np.all(laser.binary[sets.free] == 0)
    assert nmse(laser.alpha, truth.ravel()) < 0.75 * nmse(alone.alpha, truth.ravel())
    assert laser.info["rate_m_over_nu"] > laser.info["rate_m_over_n"]
    bcs = integrated_bcs(
        psi, y, grid, sets, zeta_m=1.0, sigma0_init=sigma, alpha_th=0.5, max_iter=15
    )
    assert np.all(bcs.alpha[sets.free] == 0.0) and np.all(bcs.variance[sets.free] == 0.0)
    assert np.all(bcs.binary[sets.occupied] == 1)
