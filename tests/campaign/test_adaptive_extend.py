"""`daq campaign extend` on the simulators: a small random run around a walled room with a column,
extended online pair by pair with each rule through the real runner, journal and export."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from daq.campaign.adaptive import (
    ExtendError,
    build_candidates,
    default_grid,
    estimate_map,
    extend_run,
    measured_ends,
    measured_used,
    perimeter_positions,
)
from daq.campaign.launch import run_campaign
from daq.campaign.plans import RobotTarget, Step, expand
from daq.campaign.runner import RunEngine
from daq.campaign.spec import parse_campaign
from daq.clock import VirtualClock
from daq.mapping.adaptive import admissible, score_adhoc, score_variance
from daq.mapping.grid import Grid
from daq.store.export import journal_table, run_chain
from daq.store.journal import read_journal

ROOM = """\
campaign: adaptive-room
floor_plan:
  bounds_m: [0, 0, 8, 8]
  walls: [{points: [[2, 2], [6, 2], [6, 6], [2, 6], [2, 2]], thickness_m: 0.15, attenuation_db_per_m: 15}]
  obstacles: [{name: column, polygon: [[3.6, 3.6], [4.4, 3.6], [4.4, 4.4], [3.6, 4.4]], attenuation_db_per_m: 40}]
robots:
  tx1: {role: tx, start_pose: {x_m: 1.0, y_m: 1.0, heading_deg: 0}}
  rx1: {role: rx, start_pose: {x_m: 7.0, y_m: 7.0, heading_deg: 180}}
measurement: {mode: stop, packets_per_stop: 4, dwell_s: 0.1, sample_rate_hz: 20}
sim: {seed: 4, channel: {beta_dbm: -40, eta: 2.0, shadowing: {sigma_db: 0.5, xc_m: 2.0}, fading: {nakagami_m: null}}}
plan:
  kind: random
  perimeter_m: [1, 1, 7, 7]
  pairs: 4
  seed: 3
  margin_m: 0.5
  forbidden_m: [[[1, 4], [1, 7]]]
  speed_m_s: 0.7
"""

GRID = Grid(24, 24, 0.25, (1.0, 1.0))


@pytest.fixture(scope="module")
def base_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("adaptive")
    campaign = tmp / "room.yaml"
    campaign.write_text(ROOM)
    result = run_campaign(campaign, tmp / "runs", sim=True, progress=False,
                          handle_signals=False)
    assert result.exit_status == "success", result.reason
    return result.run_dir


def _on_forbidden(xy: tuple[float, float]) -> bool:
    return abs(xy[0] - 1.0) < 1e-9 and 4.0 <= xy[1] <= 7.0


def _check_chain(run_dir: Path, n_random: int, n_adaptive: int) -> None:
    chain = run_chain(run_dir)
    done = [s for j in chain for s in j.done_step_ids()]
    assert len(done) == len(set(done)) == n_random + n_adaptive
    assert sorted(s for s in done if s.startswith("adaptive/")) == [
        f"adaptive/{i:03d}" for i in range(n_adaptive)]
    table = journal_table(run_dir)
    assert set(table["step_id"]) == set(done)
    per_step = table.groupby("step_id").size()
    assert (per_step == 4).all()  # every step once, its packets once


def test_candidates_respect_plan_geometry() -> None:
    spec = parse_campaign(ROOM)
    positions, sides = perimeter_positions(spec, spec.plan, 0.5)  # type: ignore[arg-type]
    assert not any(_on_forbidden(tuple(p)) for p in positions)
    assert set(sides) == {"south", "east", "north", "west"}
    assert np.all(positions[sides == "west"][:, 1] < 4.0)
    cands = build_candidates(spec, GRID, 0.5)
    assert np.all(cands.sides[cands.first] != cands.sides[cands.second])
    assert default_grid(spec.plan).shape == (60, 60)  # type: ignore[arg-type]
    with pytest.raises(ExtendError, match="spacing"):
        perimeter_positions(spec, spec.plan, 0.0)  # type: ignore[arg-type]


def test_a_pair_with_every_packet_lost_counts_as_measured() -> None:
    spec = parse_campaign(ROOM)
    cands = build_candidates(spec, GRID, 0.5)
    k = 7
    t, r = cands.positions_m[cands.first[k]], cands.positions_m[cands.second[k]]
    table = pd.DataFrame({
        "step_id": ["a", "a", "b", "b"], "rssi_dbm": [np.nan, np.nan, -60.0, -61.0],
        "tx_x_m": [t[0] + 0.02, t[0], 1.0, 1.0], "tx_y_m": [t[1], t[1] - 0.02, 5.0, 5.0],
        "rx_x_m": [r[0], r[0], 7.0, 7.0], "rx_y_m": [r[1], r[1], 5.5, 5.5]})
    tx_xy, rx_xy = measured_ends(table)
    assert tx_xy.shape == (2, 2)
    used = measured_used(cands, tx_xy, rx_xy)
    assert used[k]
    assert measured_used(cands, rx_xy[:1], tx_xy[:1])[k]  # either robot at either end


def test_extend_adhoc_online(base_run: Path) -> None:
    before = journal_table(base_run)
    result = extend_run(base_run, 2, rule="adhoc", grid=GRID, progress=False,
                        handle_signals=False)
    assert result.exit_status == "success", [r.reason for r in result.runs]
    assert len(result.runs) == 1  # batch 1: one online run, re-estimated after each step_done
    chain = run_chain(result.run_dir)
    assert chain[-1].start["resumes"] == [chain[-2].uid] and chain[-2].path.parent == base_run
    assert chain[-1].start["step_ids"] == ["adaptive/000"]  # the rest came from the step source
    assert chain[-1].stop is not None and chain[-1].stop["steps_done"] == 2
    _check_chain(result.run_dir, 4, 2)
    assert len({c.candidate for c in result.choices}) == 2  # never the same pair twice
    spec = parse_campaign(ROOM)
    cands = build_candidates(spec, GRID, 0.5)
    after = journal_table(result.run_dir)
    tables = [before, after[after["step_id"] != "adaptive/001"]]
    for choice, table in zip(result.choices, tables, strict=False):
        assert not _on_forbidden(choice.tx_xy_m) and not _on_forbidden(choice.rx_xy_m)
        assert cands.sides[cands.first[choice.candidate]] != cands.sides[
            cands.second[choice.candidate]]
        est = estimate_map(table, GRID, "tv")
        ok = admissible(cands, used=measured_used(cands, *measured_ends(table)))
        assert ok[choice.candidate]
        scores = score_adhoc(cands.rows, est.coverage_m, GRID.cell_m)
        assert scores[choice.candidate] == pytest.approx(scores[ok].max())
        assert scores[choice.candidate] >= choice.best_other_score
    # the measured pair is where the robots were sent
    table = journal_table(result.run_dir)
    rows = table[table["step_id"] == "adaptive/000"]
    assert np.allclose(rows[["tx_x_m", "tx_y_m"]].mean(), result.choices[0].tx_xy_m, atol=0.1)
    assert np.allclose(rows[["rx_x_m", "rx_y_m"]].mean(), result.choices[0].rx_xy_m, atol=0.1)
    with pytest.raises(ExtendError, match="already continued"):
        extend_run(base_run, 1, grid=GRID, progress=False, handle_signals=False)


def test_extend_variance_cli_batch(base_run: Path, tmp_path: Path) -> None:
    from daq.cli.campaign import campaign

    # a copy of the base run, so this chain is independent of the adhoc one
    runs = tmp_path / "runs"
    (runs / base_run.name).mkdir(parents=True)
    for f in base_run.iterdir():
        (runs / base_run.name / f.name).write_bytes(f.read_bytes())
    before = journal_table(runs / base_run.name)
    out = CliRunner().invoke(campaign, [
        "extend", str(runs / base_run.name), "--pairs", "2", "--rule", "variance",
        "--batch", "2", "--grid", "24", "24", "--cell-m", "0.25", "--origin", "1", "1",
        "--no-progress"])
    assert out.exit_code == 0, out.output
    report = json.loads(out.output.strip().splitlines()[-1])
    assert report["exit_status"] == "success"
    assert len(report["runs"]) == 1 and report["runs"][0]["steps_done"] == 2
    run_dir = Path(report["run_dir"])
    _check_chain(run_dir, 4, 2)
    spec = parse_campaign(ROOM)
    cands = build_candidates(spec, GRID, 0.5)
    est = estimate_map(before, GRID, "bcs")
    assert est.variance is not None
    ok = admissible(cands, used=measured_used(cands, *measured_ends(before)))
    scores = score_variance(cands.rows, est.variance)
    first = report["pairs"][0]
    assert first["score"] == pytest.approx(scores[ok].max(), rel=1e-6)
    for pair in report["pairs"]:
        assert not _on_forbidden(tuple(pair["tx_xy_m"])) and not _on_forbidden(
            tuple(pair["rx_xy_m"]))
    bad = CliRunner().invoke(campaign, ["extend", str(run_dir), "--pairs", "1",
                                        "--rule", "variance", "--estimator", "tv"])
    assert bad.exit_code != 0 and "BCS" in bad.output


SWEEP = """\
campaign: unit-online
floor_plan: {bounds_m: [0, 0, 10, 10]}
robots:
  tx1: {role: tx, start_pose: {x_m: 3, y_m: 5}}
  rx1: {role: rx, start_pose: {x_m: 7, y_m: 5}}
measurement: {mode: stop, packets_per_stop: 3, dwell_s: 0.1, sample_rate_hz: 20}
plan: {kind: sweep, structure_m: [4.5, 4.5, 5.5, 5.5], angles_deg: [0], step_m: 1.0, standoff_m: 1.0, speed_m_s: 0.6}
"""


def _online_engine(tmp_path: Path, kinematic_robot: Any, source: Any) -> RunEngine:
    spec = parse_campaign(SWEEP, source="unit.yaml")
    clock = VirtualClock()
    tx = kinematic_robot("tx1", clock, spec.tx_robot.start_xy_m)  # type: ignore[union-attr]
    rx = kinematic_robot("rx1", clock, spec.rx_robot.start_xy_m, tx_xy=lambda: (tx.x, tx.y))
    first = expand(spec)[:1]
    return RunEngine(spec, {"tx1": tx, "rx1": rx}, runs_root=tmp_path, clock=clock,
                     steps=first, handle_signals=False, next_step=source)


def test_runner_step_source_runs_after_each_step_done(tmp_path: Path,
                                                      kinematic_robot: Any) -> None:
    seen: list[list[str]] = []

    def source(run_dir: Path) -> Step | None:
        seen.append(read_journal(run_dir).done_step_ids())  # durable before it is asked
        if len(seen) > 2:
            return None
        k = len(seen)
        return Step(f"online/{k:03d}", k, "stationary",
                    (RobotTarget("tx1", (3.0, 5.0 + 0.5 * k), None, 0.0),
                     RobotTarget("rx1", (7.0, 5.0 + 0.5 * k), None, 180.0)))

    result = _online_engine(tmp_path, kinematic_robot, source).run()
    assert result.exit_status == "success", result.reason
    first = seen[0][0]
    assert seen == [[first], [first, "online/001"], [first, "online/001", "online/002"]]
    journal = read_journal(result.run_dir)
    assert journal.stop["steps_done"] == 3 and journal.stop["steps_planned"] == 3
    assert set(journal_table(result.run_dir)["step_id"]) == {first, "online/001", "online/002"}


def test_runner_step_source_repeating_an_id_fails_cleanly(tmp_path: Path,
                                                          kinematic_robot: Any) -> None:
    def source(_run_dir: Path) -> Step | None:
        return expand(parse_campaign(SWEEP))[0]

    result = _online_engine(tmp_path, kinematic_robot, source).run()
    assert result.exit_status == "fail" and "repeated step id" in result.reason
    assert read_journal(result.run_dir).complete


def test_cli_rejects_bad_options(base_run: Path) -> None:
    from daq.cli.campaign import campaign

    agents = CliRunner().invoke(campaign, ["extend", str(base_run), "--pairs", "1", "--agents",
                                           "--no-sim"])
    assert agents.exit_code != 0 and "--agents" in agents.output
    zero = CliRunner().invoke(campaign, ["extend", str(base_run), "--pairs", "0"])
    assert zero.exit_code != 0 and "--pairs" in zero.output
