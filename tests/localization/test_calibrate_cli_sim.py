"""`daq calibrate all --truth sim` on a simulated robot with errors from the spec's ranges writes a
file that makes `daq calibrate check` pass; the same check with nominal values fails.

Without --url the command calibrates a simulator it starts in its own process on virtual time
(errors from --sim-errors), so these runs do not depend on the host's speed. One test drives a
simulator in another process over TCP (--url socket://..., --time-scale) and asserts nothing that
depends on timing."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml
from click.testing import CliRunner

sys.path.insert(0, str(Path(__file__).parent))
from simrig import SPEC_ERRORS, served_process, truth_of, write_errors

from daq.cli import main


def _invoke(args: list[str]) -> tuple[int, str]:
    result = CliRunner().invoke(main, args, catch_exceptions=False)
    return result.exit_code, result.stdout


def test_calibrate_all_then_check_passes_and_nominal_check_fails(tmp_path: Path) -> None:
    truth = truth_of(SPEC_ERRORS)
    cal_file = tmp_path / "rx1.yaml"
    cal_file.write_text("robot: rx1\nservo:\n  points: [[1000, -90.0], [2000, 90.0]]\n  min_us: 900\n")
    errors_file = write_errors(SPEC_ERRORS, tmp_path / "errors.yaml")
    # each command starts its own simulator with these errors (a fresh robot, as after a power cycle)
    common = ["--sim-errors", str(errors_file), "--robot", "rx1", "--truth", "sim", "--dir", str(tmp_path),
              "--json"]
    code, out = _invoke(["calibrate", "all", *common, "--runs", "1", "--square-runs", "1", "--rest-s", "20"])
    assert code == 0, out
    summary = json.loads(out[out.index("{"):])
    doc = yaml.safe_load(cal_file.read_text())
    assert doc["servo"] == {"points": [[1000, -90.0], [2000, 90.0]], "min_us": 900}
    odo = doc["odometry"]
    assert abs(odo["distance_scale"] - truth.distance_scale) <= 1e-3
    assert abs(odo["wheel_ratio"] - truth.wheel_ratio) <= 1e-3
    assert abs(odo["wheelbase_mm"] / truth.wheelbase_mm - 1) <= 3e-3
    assert abs(odo["gyro_scale_ccw"] / truth.gyro_scale_ccw - 1) <= 2e-3
    assert abs(odo["gyro_scale_cw"] / truth.gyro_scale_cw - 1) <= 2e-3
    assert abs(odo["gyro_bias_counts"] - truth.gyro_bias_counts) <= 0.05
    assert odo["procedure"] == ["gyro_bias", "straight", "rotation", "umbmark_pass_1", "umbmark_pass_2"]
    assert set(odo["raw"]) >= {"gyro_bias", "straight", "rotation", "umbmark_pass_1", "umbmark_pass_2"}
    pass1, pass2 = summary["umbmark_pass1"], summary["umbmark_pass2"]
    # Spec §11.3: ≤ 10 % of before. The noise-free square model predicts 14.8 mm after pass 1 for
    # E_d = 1.0203 at L = 2 m (4 % of before; 146 mm at 4 m, so the spec's 20 mm, stated for milder
    # errors, is not asserted).
    assert pass2["e_max_syst_mm"] <= 0.1 * pass1["e_max_syst_mm"], (odo["raw"]["umbmark_pass_2"], pass1)

    code, out = _invoke(["calibrate", "check", *common, "--n", "20"])
    report = json.loads(out[out.index("{"):])
    assert code == 0 and report["passed"], (report["errors_mm"], report["heading_resets"], odo)
    assert report["max_mm_per_m"] < 25.0  # every straight: < 2.5 cm per metre travelled
    assert report["heading_resets"] >= 1

    code, out = _invoke(["calibrate", "check", *common, "--n", "6", "--nominal"])
    report = json.loads(out[out.index("{"):])
    assert code == 1 and not report["passed"]
    assert report["max_mm_per_m"] > 25.0


def test_unknown_url_is_a_clear_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["calibrate", "check", "--url", "socket://127.0.0.1:1", "--robot", "rx1",
                                       "--truth", "sim", "--dir", str(tmp_path)])
    assert result.exit_code != 0
    assert "cannot connect to socket://127.0.0.1:1" in result.output


@pytest.mark.parametrize("name", ["straight", "rotation", "umbmark", "gyro", "allan", "all", "check", "drift-sign"])
def test_every_subcommand_has_help(name: str) -> None:
    result = CliRunner().invoke(main, ["calibrate", name, "--help"])
    assert result.exit_code == 0 and "--url" in result.output and "--robot" in result.output


def test_straight_with_apply_writes_the_working_ticks_mm(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import daq.sim.pioneer as sim_pioneer
    from daq.sim.pioneer import PioneerErrors

    started: list[Any] = []

    class Recorded(sim_pioneer.PioneerSimServer):  # the simulator the command starts, kept to look at
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            started.append(self)

    monkeypatch.setattr(sim_pioneer, "PioneerSimServer", Recorded)
    errors_file = write_errors(PioneerErrors(left_wheel_scale=1.03, right_wheel_scale=1.03, gyro_noise_deg_s=0.5),
                               tmp_path / "errors.yaml")
    code, out = _invoke(["calibrate", "straight", "--sim-errors", str(errors_file), "--robot", "rx2",
                         "--truth", "sim", "--dir", str(tmp_path), "--runs", "1", "--distance-mm", "1500",
                         "--apply", "--yes"])
    assert code == 0, out
    [server] = started
    with server.lock:
        ticks_mm = server.model.ticks_mm
    assert "ticks_mm" in out and "before" in out and "after" in out
    assert ticks_mm == round(138 / 1.03)
    odo = yaml.safe_load((tmp_path / "rx2.yaml").read_text())["odometry"]
    assert odo["ticks_mm"] == ticks_mm and odo["procedure"] == ["straight"]


def test_sim_errors_needs_the_simulator_started_here(tmp_path: Path) -> None:
    errors_file = write_errors(SPEC_ERRORS, tmp_path / "errors.yaml")
    result = CliRunner().invoke(main, ["calibrate", "check", "--url", "socket://127.0.0.1:1", "--sim-errors",
                                       str(errors_file), "--robot", "rx1", "--truth", "sim", "--dir", str(tmp_path)])
    assert result.exit_code != 0 and "--sim-errors goes with a simulator started here" in result.output


def test_a_robot_without_gyro_is_told_to_enable_it(tmp_path: Path) -> None:
    # The one run over TCP (--url socket://, --time-scale) against a simulator in another process,
    # on real time: a robot that sends no GYROpac is refused however slowly the host runs.
    from daq.sim.pioneer import PioneerErrors

    with served_process(PioneerErrors(), gyro=False, time_scale=2.0) as url:
        result = CliRunner().invoke(main, ["calibrate", "gyro", "--url", url, "--robot", "rx3", "--truth", "sim",
                                           "--dir", str(tmp_path), "--time-scale", "2", "--rest-s", "4"])
    assert result.exit_code != 0
    assert "GYROpac" in result.output and "HasGyro" in result.output


def test_a_stopped_session_keeps_its_measurements_and_resumes(tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    from daq.localization import truth as truth_module
    from daq.sim.pioneer import PioneerErrors

    errors_file = write_errors(PioneerErrors(left_wheel_scale=1.02, right_wheel_scale=1.02),
                               tmp_path / "errors.yaml")
    args = ["calibrate", "straight", "--sim-errors", str(errors_file), "--robot", "rx4", "--truth",
            "sim", "--dir", str(tmp_path), "--runs", "2", "--distance-mm", "1000"]
    measure = truth_module.SimTruth.displacement
    calls = []

    def lost_after_two(self: Any, label: str, expected: Any) -> Any:
        calls.append(label)
        if len(calls) == 3:
            raise truth_module.TruthError("no SIMSTAT truth (link lost)")
        return measure(self, label, expected)

    monkeypatch.setattr(truth_module.SimTruth, "displacement", lost_after_two)
    first = CliRunner().invoke(main, args)
    assert first.exit_code == 1 and "2 measurements of this session are saved" in first.output
    log = tmp_path / "rx4.session.jsonl"
    assert not (tmp_path / "rx4.yaml").exists()

    again = CliRunner().invoke(main, args)  # not resumed: refused, nothing lost
    assert again.exit_code == 1 and "continue it with --resume" in again.output
    monkeypatch.setattr(truth_module.SimTruth, "displacement", measure)
    changed = CliRunner().invoke(main, [*args[:-2], "--distance-mm", "1200", "--resume"])
    assert changed.exit_code == 1 and "differs in params" in changed.output

    resumed = CliRunner().invoke(main, [*args, "--resume"])
    assert resumed.exit_code == 0, resumed.output
    assert resumed.output.count("measured before") == 2
    records = [json.loads(line) for line in (tmp_path / "rx4.session.done.jsonl").read_text().splitlines()]
    assert [r["key"] for r in records if r["type"] == "run"] == ["run 1", "run 2", "run 3", "run 4"]
    assert not log.exists()
    odo = yaml.safe_load((tmp_path / "rx4.yaml").read_text())["odometry"]
    assert [r["d_true_mm"] for r in odo["raw"]["straight"]["runs"][:2]] == \
        [r["run"]["d_true_mm"] for r in records if r["type"] == "run"][:2]
    assert abs(odo["distance_scale"] - 1.02) < 2e-3
