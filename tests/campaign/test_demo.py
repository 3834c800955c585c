"""`daq demo`'s campaign stage: run on the simulators, export, analyse, report."""

from __future__ import annotations

import json
from pathlib import Path

from daq.cli.demo import DEFAULT_CAMPAIGN, run_campaign_stage
from daq.store.load import read_measurement_table

SMALL = """\
campaign: demo-small
floor_plan: {bounds_m: [0, 0, 10, 6]}
transmitter: {id: ap, position_m: [1, 1], antenna: {height_m: 1.5}}
robots:
  rx1: {role: rx, start_pose: {x_m: 2, y_m: 2}}
measurement: {mode: continuous, spacing_wavelengths: 0.25, sample_rate_hz: 20}
sim: {seed: 3, channel: {beta_dbm: -40, eta: 3.0, shadowing: {sigma_db: 3.0, xc_m: 2.0}, fading: {nakagami_m: 2.0}}}
plan:
  kind: survey
  speed_m_s: 0.5
  routes:
    - {name: a, points_m: [[2, 2], [8, 2]]}
    - {name: b, points_m: [[8, 4], [2, 4]]}
"""


def test_demo_campaign_stage_writes_table_analysis_report(tmp_path: Path) -> None:
    campaign = tmp_path / "small.yaml"
    campaign.write_text(SMALL)
    info = run_campaign_stage(campaign, tmp_path, seed=None, progress=False)
    table = read_measurement_table(tmp_path / "table.parquet")
    assert len(table) == info["rssi_samples"] > 200
    assert len(read_measurement_table(tmp_path / "table.csv")) == len(table)
    assert (tmp_path / "report.html").read_text().startswith("<!DOCTYPE html>")
    analysis = json.loads((tmp_path / "analysis.json").read_text())
    assert analysis and info["path_loss"]["eta"] > 1.0
    assert Path(info["run_dir"]).is_dir()


def test_demo_campaign_ships() -> None:
    assert DEFAULT_CAMPAIGN.exists()
