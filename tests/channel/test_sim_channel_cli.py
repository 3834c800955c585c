"""`daq sim channel` writes a valid measurement table from a plan and a route."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
from click.testing import CliRunner

from daq.cli import main

PLAN = """
name: corridor
bounds_m: [0, 0, 30, 10]
walls:
  - {points: [[10, 0], [10, 10]], thickness_m: 0.2, attenuation_db_per_m: 25.0, material: concrete}
channel: {eta: 2.8, shadowing: {sigma_db: 3, xc_m: 1.5}, fading: {nakagami_m: 1.2}}
seed: 5
"""


def test_sim_channel_writes_measurement_table(tmp_path) -> None:
    (tmp_path / "plan.yaml").write_text(PLAN)
    n = 400
    route = pd.DataFrame({"t_s": np.arange(n) * 0.02, "rx_x_m": np.linspace(2, 25, n), "rx_y_m": 5.0,
                          "tx_x_m": 1.0, "tx_y_m": 5.0, "route": "r1"})
    route.to_csv(tmp_path / "route.csv", index=False)
    out = tmp_path / "table.csv"
    args = ["sim", "channel", "--plan", str(tmp_path / "plan.yaml"), "--route", str(tmp_path / "route.csv"),
            "--out", str(out)]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["rows"] == n
    t = pd.read_csv(out)
    for col in ("t_s", "rx_x_m", "rx_y_m", "tx_x_m", "tx_y_m", "rssi_dbm", "route", "tx_id", "channel_mhz", "seq"):
        assert col in t.columns
    beyond = t["rx_x_m"] > 10.1
    assert np.allclose(t.loc[beyond, "obstacle_db"], 5.0) and np.allclose(t.loc[t["rx_x_m"] < 9.9, "obstacle_db"], 0)
    again = tmp_path / "again.csv"
    CliRunner().invoke(main, args[:-1] + [str(again)])
    pd.testing.assert_frame_equal(t, pd.read_csv(again))


def test_sim_channel_errors_name_the_problem(tmp_path) -> None:
    (tmp_path / "plan.yaml").write_text(PLAN.replace("thickness_m: 0.2", "thickness_m: -1"))
    pd.DataFrame({"rx_x_m": [1.0]}).to_csv(tmp_path / "route.csv", index=False)
    res = CliRunner().invoke(main, ["sim", "channel", "--plan", str(tmp_path / "plan.yaml"), "--route",
                                    str(tmp_path / "route.csv"), "--out", str(tmp_path / "o.csv")])
    assert res.exit_code == 2 and "walls[0].thickness_m" in res.output
    (tmp_path / "plan.yaml").write_text(PLAN)
    res = CliRunner().invoke(main, ["sim", "channel", "--plan", str(tmp_path / "plan.yaml"), "--route",
                                    str(tmp_path / "route.csv"), "--out", str(tmp_path / "o.csv")])
    assert res.exit_code == 2 and "lacks columns" in res.output and "Traceback" not in res.output
