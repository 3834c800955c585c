"""A seeded simulated run gives the same samples and the same analysis on an idle or a busy
machine: the demo campaign twice, the second time beside two CPU-burning processes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pandas as pd

from daq.cli.demo import DEFAULT_CAMPAIGN, run_campaign_stage
from daq.store.load import read_measurement_table

WALL_CLOCK_COLUMNS = ["run_uid"]  # everything else in a row is simulated


def _burners(n: int) -> list[subprocess.Popen[bytes]]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def _analysis(path: Path) -> dict[str, Any]:
    data = json.loads(path.read_text())
    data.pop("provenance")  # names the run directory and uid (wall-clock stamps)
    return data


def test_demo_campaign_is_the_same_on_a_loaded_machine(tmp_path: Path) -> None:
    quiet = run_campaign_stage(DEFAULT_CAMPAIGN, tmp_path / "quiet", seed=None, progress=False)
    burners = _burners(2)
    try:
        busy = run_campaign_stage(DEFAULT_CAMPAIGN, tmp_path / "busy", seed=None, progress=False)
    finally:
        for proc in burners:
            proc.kill()
            proc.wait()
    a = read_measurement_table(tmp_path / "quiet" / "table.parquet")
    b = read_measurement_table(tmp_path / "busy" / "table.parquet")
    assert len(a) > 1000 and quiet["rssi_samples"] == busy["rssi_samples"]
    pd.testing.assert_frame_equal(a.drop(columns=WALL_CLOCK_COLUMNS),
                                  b.drop(columns=WALL_CLOCK_COLUMNS), check_exact=True)
    assert _analysis(tmp_path / "quiet" / "analysis.json") == \
        _analysis(tmp_path / "busy" / "analysis.json")
