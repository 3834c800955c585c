"""`daq demo`: the simulator in-process on virtual time, the real driver, odometry vs SIMSTAT truth."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from daq.cli import main


def run_demo(out: Path, *extra: str) -> dict[str, object]:
    result = CliRunner().invoke(main, ["demo", "--out", str(out), *extra], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert "odometry error after the" in result.output
    return json.loads((out / "summary.json").read_text())


def test_demo_square_writes_trace_and_error(tmp_path: Path) -> None:
    summary = run_demo(tmp_path)
    with (tmp_path / "pose_trace.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == summary["samples"] and len(rows) > 100
    assert {row["leg"] for row in rows} >= {str(leg) for leg in range(1, 9)}
    far = max(float(r["odo_x_mm"]) for r in rows)
    assert far == pytest.approx(1000, abs=10)  # odometry drove the full side
    # the injected wheel and wheelbase errors show up as a real odometry error
    assert 20 < float(summary["odometry_error_mm"]) < 1000  # type: ignore[arg-type]
    last = rows[-1]
    assert float(last["odo_x_mm"]) == pytest.approx(0, abs=10) and float(last["odo_y_mm"]) == pytest.approx(0, abs=10)


def test_demo_ideal_robot_closes_the_square(tmp_path: Path) -> None:
    summary = run_demo(tmp_path, "--ideal", "--side-mm", "500")
    assert float(summary["odometry_error_mm"]) < 10  # type: ignore[arg-type]
    assert abs(float(summary["heading_error_deg"])) < 1.5  # type: ignore[arg-type]
