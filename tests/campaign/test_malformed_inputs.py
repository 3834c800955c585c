"""Malformed files never crash: one documented error type with the file and the reason."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from daq.agent.config import load_agent_config
from daq.campaign.robots import servo_table
from daq.campaign.spec import SpecError, load_campaign, parse_campaign
from daq.devices.servo import CalibrationError, ServoCalibration
from daq.localization.calibration_file import CalibrationFileError, read_document
from daq.yamlsafe import MAX_DEPTH, YamlError, load_yaml

CAMPAIGN = """\
campaign: servo-check
floor_plan: {{bounds_m: [0, 0, 8, 8]}}
robots:
  tx1: {{role: tx, start_pose: {{x_m: 2.0, y_m: 3.5, heading_deg: 90}}, servo: {{mount_yaw_deg: 90}},
        calibration: {calibration}}}
  rx1: {{role: rx, start_pose: {{x_m: 6.0, y_m: 3.5, heading_deg: 90}}}}
measurement: {{mode: stop, packets_per_stop: 5, dwell_s: 0.2, sample_rate_hz: 20}}
plan: {{kind: sweep, structure_m: [3.5, 3.5, 4.5, 4.5], angles_deg: [0], step_m: 0.5, standoff_m: 1.0, speed_m_s: 0.5}}
"""

GOOD_POINTS = [[750, -60.0], [1500, 0.0], [2250, 60.0]]

# servo: sections the driver must refuse (each is one way a measured table goes wrong)
BAD_SERVO_SECTIONS = {
    "not a mapping": [1, 2],
    "points missing": {"min_us": 750},
    "points not a list": {"points": "750:-60"},
    "one point": {"points": [[1500, 0.0]]},
    "a point of three": {"points": [[750, -60, 1], [2250, 60]]},
    "a string angle": {"points": [[750, "-60"], [2250, 60]]},
    "a boolean": {"points": [[750, True], [2250, 60]]},
    "repeated pulse": {"points": [[1500, -60], [1500, 60]]},
    "not monotonic": {"points": [[750, -60], [1500, 10], [2250, 0]]},
    "flat": {"points": [[750, 0], [2250, 0]]},
    "non-finite": {"points": [[750, float("nan")], [2250, 60]]},
    "outside min/max": {"points": [[500, -60], [2250, 60]], "min_us": 750},
    "min_us not an integer": {"points": GOOD_POINTS, "min_us": "low"},
    "points null": {"points": None},
}


def _calibration(tmp_path: Path, servo: object, name: str = "tx1.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"robot": "tx1", "servo": servo}))
    return path


@pytest.mark.parametrize("case", sorted(BAD_SERVO_SECTIONS))
def test_a_bad_servo_table_stops_plan_and_run_with_file_and_reason(tmp_path: Path, case: str) -> None:
    path = _calibration(tmp_path, BAD_SERVO_SECTIONS[case])
    with pytest.raises(CalibrationError) as loaded:
        ServoCalibration.load(path)
    assert str(path) in str(loaded.value)
    # `daq campaign plan` validates the same way the driver loads
    with pytest.raises(SpecError, match=r"robots\.tx1\.servo: unusable servo calibration: .*tx1\.yaml"):
        parse_campaign(CAMPAIGN.format(calibration=path), source="c.yaml", base_dir=tmp_path)
    # and no linear table silently takes the place of the file on a real robot
    good = parse_campaign(CAMPAIGN.format(calibration=_calibration(tmp_path, {"points": GOOD_POINTS}, "ok.yaml")),
                          source="c.yaml", base_dir=tmp_path)
    robot = good.robots["tx1"]
    import dataclasses

    with pytest.raises(CalibrationError, match=str(path)):
        servo_table(dataclasses.replace(robot, calibration=str(path)))


def test_a_file_without_servo_section_falls_back_to_the_linear_table(tmp_path: Path) -> None:
    path = tmp_path / "odo.yaml"
    path.write_text("robot: tx1\nodometry: {gyro_scale: 1.0}\n")
    spec = parse_campaign(CAMPAIGN.format(calibration=path), source="c.yaml", base_dir=tmp_path)
    table = servo_table(spec.robots["tx1"])
    assert table.source.startswith("linear")


def test_local_robot_refuses_a_bad_table_before_touching_the_base(tmp_path: Path) -> None:
    import dataclasses

    from daq.campaign.robots import LocalRobot
    from daq.clock import VirtualClock

    ok = _calibration(tmp_path, {"points": GOOD_POINTS}, "ok.yaml")
    spec = parse_campaign(CAMPAIGN.format(calibration=ok), source="c.yaml", base_dir=tmp_path)
    bad = _calibration(tmp_path, BAD_SERVO_SECTIONS["not monotonic"])
    robot_spec = dataclasses.replace(spec.robots["tx1"], calibration=str(bad))
    clock = VirtualClock()
    try:
        robot = LocalRobot(robot_spec, clock=clock, base_url="socket://127.0.0.1:9")
        robot.servo_url = "socket://127.0.0.1:9"
        with pytest.raises(CalibrationError, match=r"tx1\.yaml.*monotonic"):
            robot.connect()
    finally:
        clock.detach()


BOMB = 'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n' + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [" + ",".join([f"*{chr(97 + i)}"] * 9) + "]\n" for i in range(8))

HOSTILE = {
    "not utf-8": b"campaign: caf\xe9\n",
    "deep brackets": b"[" * 3000,
    "deep mappings": b"a: " + b"{b: " * 200 + b"1" + b"}" * 200 + b"\n",
    "alias bomb": BOMB.encode(),
    "broken": b"campaign: [\n",
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_yaml_gets_a_one_line_error_from_every_loader(tmp_path: Path, case: str) -> None:
    path = tmp_path / "hostile.yaml"
    path.write_bytes(HOSTILE[case])
    loaders = [(load_campaign, SpecError), (load_agent_config, SpecError),
               (ServoCalibration.load, CalibrationError), (read_document, CalibrationFileError)]
    for load, family in loaders:
        with pytest.raises(family) as caught:
            load(path)
        message = str(caught.value)
        assert str(path) in message and "\n" not in message, (load, message)


def test_the_limits_keep_ordinary_files_and_refuse_the_rest() -> None:
    nested = "a: " + "[" * (MAX_DEPTH - 2) + "1" + "]" * (MAX_DEPTH - 2)
    assert load_yaml(nested, source="s")["a"] is not None
    with pytest.raises(YamlError, match="deeper than"):
        load_yaml("a: " + "[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1), source="s")
    assert load_yaml("x: &x [1, 2]\ny: *x\n", source="s") == {"x": [1, 2], "y": [1, 2]}
    with pytest.raises(YamlError, match="aliases expand"):
        load_yaml(BOMB, source="s")
    for shipped in Path(__file__).resolve().parents[2].glob("campaigns/*.yaml"):
        load_campaign(shipped)
