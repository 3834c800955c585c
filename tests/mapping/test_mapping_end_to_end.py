"""End to end with the project's channel simulator: sweeps through a walled room with an occluded
column (path loss, correlated shadowing, Nakagami fading, exact floor-plan attenuation), then
`daq map reconstruct` on the measurement table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from click.testing import CliRunner

from daq.cli import main
from daq.floorplan import FloorPlan
from daq.mapping.geometry import Rays, angle_set, coordinated_rays
from daq.mapping.grid import Grid
from daq.sim.channel import ChannelParams, ChannelWorld

ROOM = {
    "name": "walled-room",
    "bounds_m": [0.0, 0.0, 14.0, 14.0],
    "walls": [
        {
            "points": [[3.0, 3.0], [11.0, 3.0], [11.0, 11.0], [3.0, 11.0], [3.0, 3.0]],
            "thickness_m": 0.2,
            "attenuation_db_per_m": 15.0,
            "material": "drywall",
        }
    ],
    "obstacles": [
        {
            "name": "column",
            "polygon": [[6.5, 6.5], [7.5, 6.5], [7.5, 7.5], [6.5, 7.5]],
            "attenuation_db_per_m": 40.0,
        }
    ],
}
GRID = Grid(44, 44, 0.2, (2.6, 2.6))


def simulated_sweep_table(
    seed: int = 0, rays_per_angle: int = 44, packets: int = 5
) -> pd.DataFrame:
    """Coordinated sweeps at 8 angles plus line-of-sight links in the corridor below the room."""
    sweeps = coordinated_rays(GRID, angle_set(8, (0.0, 90.0)), rays_per_angle)
    rng = np.random.default_rng(seed)
    n_los = 40
    x = rng.uniform(0.5, 13.5, (n_los, 2))
    los = Rays(
        np.column_stack([x[:, 0], np.full(n_los, 0.8)]),
        np.column_stack([x[:, 1], np.full(n_los, 1.8)]),
        np.full(n_los, np.nan),
        np.full(n_los, np.nan),
    )
    rays = Rays.concat([sweeps, los])
    rows = pd.DataFrame(
        {
            "tx_x_m": np.repeat(rays.tx_xy_m[:, 0], packets),
            "tx_y_m": np.repeat(rays.tx_xy_m[:, 1], packets),
            "rx_x_m": np.repeat(rays.rx_xy_m[:, 0], packets),
            "rx_y_m": np.repeat(rays.rx_xy_m[:, 1], packets),
            "route": np.repeat(np.arange(len(rays)).astype(str), packets),
        }
    )
    rows["t_s"] = np.arange(len(rows)) * 0.05
    params = ChannelParams.from_mapping(
        {
            "beta_dbm": -30.0,
            "eta": 2.0,
            "shadowing": {"sigma_db": 0.5, "xc_m": 2.0},
            "fading": {"nakagami_m": 20.0},
        }
    )
    world = ChannelWorld(params, FloorPlan.from_mapping(ROOM), seed)
    table = world.simulate_table(rows)
    return table[
        ["t_s", "tx_x_m", "tx_y_m", "rx_x_m", "rx_y_m", "tx_z_m", "rx_z_m", "rssi_dbm", "route"]
    ]


def test_cli_maps_the_occluded_column_of_a_simulated_sweep(tmp_path: Path) -> None:
    table = simulated_sweep_table()
    table.to_parquet(tmp_path / "sweep.parquet")
    out = tmp_path / "room.npz"
    args = [
        "map",
        "reconstruct",
        str(tmp_path / "sweep.parquet"),
        "--grid",
        "44",
        "44",
        "--cell-m",
        "0.2",
        "--origin",
        "2.6",
        "2.6",
        "--method",
        "tv",
        "--out",
        str(out),
        "--png",
        str(tmp_path / "room.png"),
    ]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output.strip().splitlines()[-1])
    assert abs(summary["eta"] - 2.0) < 0.3
    with np.load(out) as data:
        alpha = data["alpha"]
    truth = FloorPlan.from_mapping(ROOM).rasterize(GRID.cell_m, GRID.origin_m, GRID.shape)
    column = truth >= 39.0
    walls = (truth > 0) & ~column
    free = truth == 0
    # the occluded column stands out from the free space inside the room, the walls show up too
    assert alpha[column].mean() > 4 * alpha[free].mean()
    assert alpha[column].mean() > 10.0
    assert alpha[walls].mean() > 2 * alpha[free].mean()
