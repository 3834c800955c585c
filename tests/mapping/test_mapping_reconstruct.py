"""End to end: measurement table → path-loss removal → reconstruction → NPZ/JSON/PNG, and the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from daq.cli import main
from daq.mapping.geometry import (
    Rays,
    angle_set,
    coordinated_rays,
    occluded_column_map,
    random_pair_rays,
)
from daq.mapping.grid import Grid
from daq.mapping.metrics import nmse
from daq.mapping.pathloss_removal import links_from_table
from daq.mapping.raymodel import ray_matrix
from daq.mapping.reconstruct import load_map_result, prepare, reconstruct

BETA, ETA, SIGMA, DECAY = -30.0, 2.0, 0.5, 10.0


def los_rays(grid: Grid, n: int, seed: int) -> Rays:
    """Links in open space beside the grid (they miss it): line-of-sight for the path-loss fit."""
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, _ymax = grid.extent_m
    tx = np.column_stack([rng.uniform(xmin, xmax, n), np.full(n, ymin - 1.0)])
    rx = np.column_stack(
        [rng.uniform(xmin, xmax, n) + rng.uniform(1, 6, n), np.full(n, ymin - 2.0)]
    )
    return Rays(tx, rx, np.full(n, np.nan), np.full(n, np.nan))


def sweep_table(
    grid: Grid, truth_db_per_m: np.ndarray, rays: Rays, *, repeats: int = 2, seed: int = 0
) -> pd.DataFrame:
    rays = Rays.concat([rays, los_rays(grid, 60, seed)])
    psi = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid)
    d = np.hypot(*(rays.tx_xy_m - rays.rx_xy_m).T)
    mean = BETA - 10 * ETA * np.log10(d) - psi @ truth_db_per_m.ravel()
    rng = np.random.default_rng(seed)
    rows = []
    for rep in range(repeats):
        rssi = mean + SIGMA * rng.standard_normal(mean.size)
        rows.append(
            pd.DataFrame(
                {
                    "t_s": np.arange(mean.size) + rep * 0.1,
                    "rx_x_m": rays.rx_xy_m[:, 0],
                    "rx_y_m": rays.rx_xy_m[:, 1],
                    "tx_x_m": rays.tx_xy_m[:, 0],
                    "tx_y_m": rays.tx_xy_m[:, 1],
                    "rssi_dbm": rssi,
                    "tx_id": "tx1",
                    "rx_id": "rx1",
                }
            )
        )
    table = pd.concat(rows, ignore_index=True)
    table.loc[3, "rssi_dbm"] = np.nan  # a lost packet
    return table


@pytest.fixture
def column_case() -> tuple[Grid, np.ndarray, pd.DataFrame]:
    grid = Grid(32, 32, 0.25, (2.0, 1.0))
    truth = DECAY * occluded_column_map(32)
    rays = coordinated_rays(grid, angle_set(8, (0.0, 90.0)), 40)
    return grid, truth, sweep_table(grid, truth, rays)


def test_links_average_repeats_and_count_losses(
    column_case: tuple[Grid, np.ndarray, pd.DataFrame],
) -> None:
    _, _, table = column_case
    links = links_from_table(table)
    assert links.dropped_lost == 1
    assert len(links) == len(table) // 2
    assert links.count.max() == 2 and links.count.min() == 1


def test_pathloss_fit_recovers_beta_eta_and_obstructed_links_are_positive(
    column_case: tuple[Grid, np.ndarray, pd.DataFrame],
) -> None:
    grid, truth, table = column_case
    problem = prepare(table, grid)
    assert problem.pathloss.beta_dbm == pytest.approx(BETA, abs=0.5)
    assert problem.pathloss.eta == pytest.approx(ETA, abs=0.1)
    assert problem.sigma0_db == pytest.approx(SIGMA, rel=0.25)
    clean = problem.psi @ truth.ravel()
    assert np.all(problem.y_db[clean > 10] > 0)


def test_tv_maps_the_occluded_column(
    column_case: tuple[Grid, np.ndarray, pd.DataFrame], tmp_path: Path
) -> None:
    grid, truth, table = column_case
    result = reconstruct(table, grid, "tv")
    assert nmse(result.alpha_db_per_m, truth) < 0.05
    c = grid.ny // 2
    assert result.binary[c, c] == 1 and result.binary[c, c // 2] == 0
    out = result.save(tmp_path / "map.npz")
    back = load_map_result(out)
    np.testing.assert_array_equal(back.alpha_db_per_m, result.alpha_db_per_m)
    assert back.grid == grid and back.info["method"] == "tv"


@pytest.mark.parametrize(
    "method", ["bcs", "tikhonov", "fourier", "wavelet", "romp", "omp", "tv-iso", "space-bp"]
)
def test_every_method_runs_through_one_interface(method: str) -> None:
    grid = Grid(16, 16, 0.5)
    truth = DECAY * occluded_column_map(16)
    rays = (
        coordinated_rays(grid, [0.0, 90.0, 45.0, 135.0], 16)
        if method == "fourier"
        else random_pair_rays(grid, 120, seed=3)
    )
    table = sweep_table(grid, truth, rays, repeats=1)
    result = reconstruct(table, grid, method)
    assert result.alpha_db_per_m.shape == (16, 16)
    assert np.all(np.isfinite(result.alpha_db_per_m))
    limit = {"omp": 5.0, "romp": 5.0, "space-bp": 1.2, "fourier": 1.0}.get(method, 0.6)
    assert nmse(result.alpha_db_per_m, truth) < limit
    assert (result.variance is not None) == (method == "bcs")


def test_missing_line_of_sight_needs_pathloss(
    column_case: tuple[Grid, np.ndarray, pd.DataFrame],
) -> None:
    grid, truth, _ = column_case
    rays = coordinated_rays(grid, [0.0, 90.0], 32)
    full = sweep_table(grid, truth, rays)
    table = pd.concat([full.iloc[:64], full.iloc[124:188]])  # drop the line-of-sight links
    with pytest.raises(ValueError, match="--pathloss"):
        reconstruct(table, grid, "tv")
    result = reconstruct(table, grid, "tv", pathloss=(BETA, ETA), sigma0_db=SIGMA)
    assert result.info["pathloss_source"] == "given"


def test_bad_tables_give_clear_errors() -> None:
    grid = Grid(4, 4)
    with pytest.raises(ValueError, match="lacks column"):
        reconstruct(pd.DataFrame({"tx_x_m": [0.0]}), grid)
    with pytest.raises(ValueError, match="unknown method"):
        reconstruct(
            sweep_table(grid, np.zeros((4, 4)), random_pair_rays(grid, 10, seed=0)), grid, "magic"
        )


def test_cli_reconstruct_writes_npz_and_png(
    column_case: tuple[Grid, np.ndarray, pd.DataFrame], tmp_path: Path
) -> None:
    _grid, truth, table = column_case
    table.to_csv(tmp_path / "sweep.csv", index=False)
    out = tmp_path / "map.npz"
    png = tmp_path / "map.png"
    args = [
        "map",
        "reconstruct",
        str(tmp_path / "sweep.csv"),
        "--grid",
        "32",
        "32",
        "--cell-m",
        "0.25",
        "--origin",
        "2",
        "1",
        "--method",
        "tv",
        "--out",
        str(out),
        "--png",
        str(png),
    ]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output.strip().splitlines()[-1])
    assert summary["method"] == "tv" and summary["occupied_cells"] > 0
    with np.load(out) as data:
        assert {"alpha", "binary"} <= set(data.files)
        assert nmse(data["alpha"], truth) < 0.05
    assert png.stat().st_size > 1000
    svg = png.with_suffix(".svg").read_text()
    assert "x (m)" in svg and "α (dB/m)" in svg and "robot positions" in svg


def test_map_figure_is_in_metres_with_unit_colour_bars(
    column_case: tuple[Grid, np.ndarray, pd.DataFrame],
) -> None:
    from matplotlib.text import Text

    from daq.mapping.figures import map_figure
    from daq.mapping.reconstruct import reconstruct

    grid, _, table = column_case
    result = reconstruct(table, grid, "tikhonov")
    robots = table[["rx_x_m", "rx_y_m"]].to_numpy()
    fig = map_figure(result, robots_xy_m=robots)
    maps = [ax for ax in fig.axes if ax.get_images()]
    x0, y0, x1, y1 = grid.extent_m
    assert maps[0].get_images()[0].get_extent() == [x0, x1, y0, y1]
    assert all(ax.get_xlabel() == "x (m)" for ax in maps)
    bars = [ax.get_ylabel() for ax in fig.axes if not ax.get_images()]
    assert "α (dB/m)" in bars and "ray length per cell (m)" in bars
    sizes = [t.get_fontsize() for t in fig.findobj(Text) if t.get_text().strip()]
    assert min(sizes) >= 9


def test_cli_reports_bad_grid_cleanly(
    column_case: tuple[Grid, np.ndarray, pd.DataFrame], tmp_path: Path
) -> None:
    _, _, table = column_case
    table.to_csv(tmp_path / "sweep.csv", index=False)
    args = [
        "map",
        "reconstruct",
        str(tmp_path / "sweep.csv"),
        "--grid",
        "8",
        "8",
        "--cell-m",
        "0.1",
        "--origin",
        "100",
        "100",
        "--out",
        str(tmp_path / "m.npz"),
    ]
    result = CliRunner().invoke(main, args)
    assert result.exit_code != 0
    assert "no link crosses the grid" in result.output


def test_cli_study_writes_json_and_png(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["map", "study", "sparsity", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    table = json.loads((tmp_path / "sparsity.json").read_text())
    assert table["findings"]["haar_sparser_than_space"] is True
    assert {r["domain"]: r["nonzeros"] for r in table["rows"]}["haar"] == 48
    assert (tmp_path / "sparsity.png").stat().st_size > 1000
    listed = CliRunner().invoke(main, ["map", "study", "list", "--out", str(tmp_path)])
    assert "coordinated_vs_random" in listed.output
    bad = CliRunner().invoke(main, ["map", "study", "nope", "--out", str(tmp_path)])
    assert bad.exit_code != 0 and "unknown study" in bad.output


def test_cli_laser_map_fixes_free_cells(
    column_case: tuple[Grid, np.ndarray, pd.DataFrame], tmp_path: Path
) -> None:
    from daq.mapping.occupancy import OccupancyMap, write_map_yaml

    grid, truth, table = column_case
    fine = Grid(64, 64, 0.125, grid.origin_m)  # a finer laser grid, resampled conservatively
    fine_truth = np.kron(truth > 0, np.ones((2, 2))) > 0
    prob = np.where(fine_truth, 1.0, 0.0)
    prob[24:40, 24:40] = np.nan  # the column's surroundings unknown to the laser
    write_map_yaml(tmp_path / "laser.yaml", OccupancyMap(fine, prob))
    table.to_csv(tmp_path / "sweep.csv", index=False)
    out = tmp_path / "m.npz"
    args = [
        "map",
        "reconstruct",
        str(tmp_path / "sweep.csv"),
        "--grid",
        "32",
        "32",
        "--cell-m",
        "0.25",
        "--origin",
        "2",
        "1",
        "--laser-map",
        str(tmp_path / "laser.yaml"),
        "--out",
        str(out),
    ]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    with np.load(out) as data:
        alpha, binary = data["alpha"], data["binary"]
    free = truth == 0
    free[12:20, 12:20] = False
    assert np.all(alpha[free] == 0.0) and np.all(binary[free] == 0)
    occupied = truth > 0
    occupied[12:20, 12:20] = False
    assert np.all(binary[occupied] == 1)  # laser decisions are final
    assert nmse(alpha, truth) < 0.05
