"""`daq campaign simulate`: seeded simulated campaigns as Dask tasks on a real LocalCluster,
the same estimates as running them one after another, and a route-count study."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from click.testing import CliRunner

from daq.campaign.predict import ESTIMATES, PredictError, RepeatTask, predict, simulate_once

SMALL = """\
campaign: predict-small
floor_plan: {bounds_m: [0, 0, 12, 8]}
transmitter: {id: ap, position_m: [1, 1], antenna: {height_m: 1.5}}
robots:
  rx1: {role: rx, start_pose: {x_m: 2, y_m: 2}}
measurement: {mode: continuous, spacing_wavelengths: 0.25, sample_rate_hz: 20}
sim: {seed: 11, channel: {beta_dbm: -40, eta: 3.0, shadowing: {sigma_db: 3.0, xc_m: 1.0}, fading: {nakagami_m: 2.0}}}
plan:
  kind: survey
  speed_m_s: 0.5
  routes:
    - {name: a, points_m: [[2, 2], [9, 2]]}
    - {name: b, points_m: [[9, 4], [2, 4]]}
    - {name: c, points_m: [[2, 6], [10, 6]]}
"""


@pytest.fixture()
def campaign(tmp_path: Path) -> Path:
    path = tmp_path / "small.yaml"
    path.write_text(SMALL)
    return path


def test_parallel_repeats_equal_serial_ones(campaign: Path) -> None:
    result = predict(campaign, repeats=3, workers=2, progress=False)
    assert result["seeds"] == [11, 12, 13]
    rows = result["rows"]
    assert [r["seed"] for r in rows] == [11, 12, 13]
    assert all(r["exit_status"] == "success" and r["n_samples"] > 300 for r in rows)
    # the same tasks run here, one after another, give the same estimates
    for row in rows:
        serial = simulate_once(RepeatTask(SMALL, campaign.name, str(campaign.parent), row["seed"]))
        assert {k: serial[k] for k in ESTIMATES} == {k: row[k] for k in ESTIMATES}
    (plan,) = result["plans"]
    assert plan["routes"] == 3 and plan["failed"] == 0
    eta = plan["summary"]["eta"]
    assert eta["n"] == 3 and eta["interval_lo"] <= eta["mean"] <= eta["interval_hi"]
    # different seeds, different campaigns: a spread, centred near the truth
    assert eta["std"] > 0 and abs(eta["mean"] - 3.0) < 0.6
    assert result["truth"]["sigma_db"] == 3.0


def test_route_study_and_cli_outputs(campaign: Path, tmp_path: Path) -> None:
    from daq.cli import main

    out = tmp_path / "pred"
    res = CliRunner().invoke(main, ["campaign", "simulate", str(campaign), "--repeat", "2",
                                    "--routes", "1,3", "--workers", "2", "--out", str(out),
                                    "--no-progress"])
    assert res.exit_code == 0, res.output
    data = json.loads((out / "prediction.json").read_text())
    assert [p["routes"] for p in data["plans"]] == [1, 3]
    assert set(data["levelling_off"]) == set(ESTIMATES)
    assert (out / "prediction.png").stat().st_size > 10_000
    assert "truth" in res.output
    one, three = (p["summary"]["eta"] for p in data["plans"])
    assert one["n"] == three["n"] == 2 and not math.isnan(three["mean"])


def test_bad_requests_are_clear(campaign: Path) -> None:
    with pytest.raises(PredictError, match=r"--routes 5 is outside 1\.\.3"):
        predict(campaign, repeats=2, routes=[5], workers=1, progress=False)
    with pytest.raises(PredictError, match="--repeat must be >= 2"):
        predict(campaign, repeats=1, workers=1, progress=False)
