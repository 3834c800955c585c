"""`daq campaign plan`, `daq runs list|show`, `daq export` on the shipped campaign files and on
runs recorded by the engine."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from click.testing import CliRunner

from daq.campaign.runner import RunEngine
from daq.campaign.spec import load_campaign
from daq.cli import main
from daq.clock import VirtualClock
from daq.store.load import read_measurement_table

CAMPAIGNS = Path(__file__).resolve().parents[2] / "campaigns"


@pytest.mark.parametrize(
    ("name", "kind", "steps"),
    [("basement-survey.yaml", "survey", 78), ("sweep-t-column.yaml", "sweep", 52),
     ("random-occluded.yaml", "random", 30), ("demo.yaml", "survey", 8)],
)
def test_shipped_campaigns_plan(name: str, kind: str, steps: int) -> None:
    result = CliRunner().invoke(main, ["campaign", "plan", str(CAMPAIGNS / name), "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert info["plan"] == kind and info["n_steps"] == steps
    assert info["total_distance_m"] > 0 and info["estimated_duration_s"] > 0
    table = CliRunner().invoke(main, ["campaign", "plan", str(CAMPAIGNS / name), "--limit", "2"])
    assert table.exit_code == 0 and "estimated" in table.output


def test_basement_has_70_routes_and_tx_at_location_1() -> None:
    spec = load_campaign(CAMPAIGNS / "basement-survey.yaml")
    assert len(spec.plan.routes) == 70  # type: ignore[union-attr]
    assert spec.transmitter is not None and spec.transmitter.id == "location1"


def test_plan_error_is_one_clear_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text((CAMPAIGNS / "demo.yaml").read_text().replace("speed_m_s: 0.5", "speed_mm_s: 500"))
    result = CliRunner().invoke(main, ["campaign", "plan", str(bad)])
    assert result.exit_code == 1
    assert "bad.yaml:" in result.output and "plan.speed_mm_s: unknown key; did you mean 'speed_m_s'" in result.output
    assert "Traceback" not in result.output


def test_runs_list_show_export(tmp_path: Path, kinematic_robot: Any) -> None:
    spec = load_campaign(CAMPAIGNS / "demo.yaml")
    clock = VirtualClock()
    tx = spec.transmitter.position_m  # type: ignore[union-attr]
    robot = kinematic_robot("rx1", clock, spec.rx_robot.start_xy_m, tx_xy=lambda: tx)
    # nested as `daq demo` writes it: the runs folder is found below the root
    result = RunEngine(spec, {"rx1": robot}, runs_root=tmp_path / "demo" / "runs", clock=clock,
                       handle_signals=False).run()
    assert result.exit_status == "success"
    runner = CliRunner()
    listed = runner.invoke(main, ["runs", "list", "--root", str(tmp_path), "--json"])
    assert listed.exit_code == 0, listed.output
    runs = json.loads(listed.output)["runs"]
    assert [r["uid"] for r in runs] == [result.uid] and runs[0]["exit_status"] == "success"
    piped = runner.invoke(main, ["runs", "list", "--root", str(tmp_path)])
    assert piped.exit_code == 0, piped.output
    lines = [line.split("\t") for line in piped.output.splitlines()]
    assert lines[0][0] == "uid" and lines[1][0] == result.uid  # full uid, not cut
    shown = runner.invoke(main, ["runs", "show", result.uid[:20], "--root", str(tmp_path), "--json"])
    assert shown.exit_code == 0, shown.output
    assert len(json.loads(shown.output)["steps"]) == 8
    text = runner.invoke(main, ["runs", "show", str(result.run_dir)])
    assert text.exit_code == 0 and "steps done  8 of 8" in text.output
    for fmt in ("parquet", "csv"):
        out = tmp_path / f"table.{fmt}"
        exported = runner.invoke(main, ["export", result.uid, "--root", str(tmp_path),
                                        "--out", str(out)])  # the format from the suffix
        assert exported.exit_code == 0, exported.output
        assert json.loads(exported.output)["rows"] == result.n_rssi
        assert json.loads(exported.output)["format"] == fmt
        df = read_measurement_table(out)
        assert len(df) == result.n_rssi and set(df["route"]) == {f"r{i}" for i in range(1, 7)}
        assert isinstance(df, pd.DataFrame)
    missing = runner.invoke(main, ["runs", "show", "nope", "--root", str(tmp_path)])
    assert missing.exit_code == 1 and "no run 'nope'" in missing.output
