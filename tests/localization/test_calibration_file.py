"""calibration/<robot>.yaml: the odometry section round-trips and other sections survive."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from daq.localization.calibration_file import (
    CalibrationFileError,
    OdometryCalibration,
    calibration_path,
    load_odometry_calibration,
    load_or_default,
    save_odometry_calibration,
)


def test_round_trip_preserves_servo_section(tmp_path: Path) -> None:
    path = tmp_path / "rx1.yaml"
    path.write_text(
        "robot: rx1\nservo:\n  points: [[1000, -90.0], [2000, 90.0]]\n  min_us: 900\n  max_us: 2100\n  date: '2026-01-02'\n"
    )
    cal = OdometryCalibration(
        ticks_mm_basis=138.0, distance_scale=1.012, wheel_ratio=0.995, wheelbase_mm=601.5, gyro_bias_counts=511.2,
        gyro_scale_ccw=1.64, gyro_scale_cw=1.61, ticks_mm=136, rev_count=33000, drift_factor=-41,
        uncertainties={"distance_scale": 3e-4}, procedure=["straight"], raw={"straight": [{"d_odo_mm": 3000.0, "d_true_mm": 3036.0}]},
    ).stamped("umbmark")
    save_odometry_calibration(path, cal, robot="rx1")
    doc = yaml.safe_load(path.read_text())
    assert doc["servo"]["points"] == [[1000, -90.0], [2000, 90.0]] and doc["servo"]["min_us"] == 900
    assert doc["robot"] == "rx1"
    back = load_odometry_calibration(path)
    assert back == cal
    assert back.procedure == ["straight", "umbmark"] and back.date
    g = back.geometry
    assert (g.mm_per_tick_left + g.mm_per_tick_right) / 2 == pytest.approx(1.012 / 138.0)
    assert g.mm_per_tick_right / g.mm_per_tick_left == pytest.approx(0.995)


def test_second_write_keeps_servo_and_replaces_odometry(tmp_path: Path) -> None:
    path = tmp_path / "rx1.yaml"
    save_odometry_calibration(path, OdometryCalibration(distance_scale=1.01))
    doc = yaml.safe_load(path.read_text())
    doc["servo"] = {"min_us": 950}
    path.write_text(yaml.safe_dump(doc))
    save_odometry_calibration(path, OdometryCalibration(distance_scale=1.02))
    doc = yaml.safe_load(path.read_text())
    assert doc["servo"] == {"min_us": 950} and doc["odometry"]["distance_scale"] == 1.02
    assert not list(tmp_path.glob(".rx1.yaml.*")), "no temporary file left behind"


def test_errors_name_file_and_key(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("odometry:\n  distance_scael: 1.0\n")
    with pytest.raises(CalibrationFileError, match=r"bad.yaml.*odometry.distance_scael"):
        load_odometry_calibration(path)
    path.write_text("odometry:\n  wheelbase_mm: 12\n")
    with pytest.raises(CalibrationFileError, match=r"odometry.wheelbase_mm = 12.0 is outside"):
        load_odometry_calibration(path)
    path.write_text("odometry:\n  rev_count: 1.5\n")
    with pytest.raises(CalibrationFileError, match="rev_count must be an integer"):
        load_odometry_calibration(path)
    path.write_text("servo: {}\n")
    with pytest.raises(CalibrationFileError, match="no odometry section"):
        load_odometry_calibration(path)
    path.write_text("[1, 2]\n")
    with pytest.raises(CalibrationFileError, match="mapping of sections"):
        load_odometry_calibration(path)
    with pytest.raises(CalibrationFileError, match="no such calibration file"):
        load_odometry_calibration(tmp_path / "missing.yaml")


def test_defaults_and_robot_names(tmp_path: Path) -> None:
    assert load_or_default(tmp_path / "none.yaml", ticks_mm_basis=164).ticks_mm_basis == 164.0
    assert calibration_path("rx1", tmp_path) == tmp_path / "rx1.yaml"
    with pytest.raises(CalibrationFileError, match="plain name"):
        calibration_path("../etc/passwd", tmp_path)
