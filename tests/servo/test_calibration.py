"""Degrees <-> µs calibration tables: interpolation, refusal outside the span, file round trip."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from daq.devices.servo import CalibrationError, ServoCalibration

EXAMPLE = Path(__file__).resolve().parents[2] / "calibration" / "example-robot.yaml"


def test_example_file_loads_and_says_it_is_an_example() -> None:
    cal = ServoCalibration.load(EXAMPLE)
    assert cal.meta["example"] is True and len(cal.points) >= 7
    assert cal.us_for_deg(-0.4) == pytest.approx(1500.0)
    assert cal.deg_for_us(1625) == pytest.approx((-0.4 + 19.9) / 2)
    assert cal.span_deg == (-61.5, 60.8)


def test_outside_the_span_is_refused_never_extrapolated() -> None:
    cal = ServoCalibration.load(EXAMPLE)
    with pytest.raises(CalibrationError, match="outside the calibrated span"):
        cal.us_for_deg(61.0)
    with pytest.raises(CalibrationError, match="outside the calibrated pulses"):
        cal.deg_for_us(700)


def test_reversed_direction_tables_work() -> None:
    cal = ServoCalibration(((800.0, 90.0), (1500.0, 0.0), (2200.0, -90.0)))
    assert cal.us_for_deg(45) == pytest.approx(1150.0)
    assert cal.deg_for_us(1850) == pytest.approx(-45.0)


@pytest.mark.parametrize(("points", "message"), [
    ([[1500, 0]], "at least 2"),
    ([[1000, 0], [1500, 10], [2000, 5]], "strictly monotonic"),
    ([[1000, 0], [1000, 10]], "repeated pulse_us"),
    ([[600, -70], [1500, 0]], "outside min_us..max_us"),
    ([[1000, 0], ["x", 10]], r"points\[1\]"),
])
def test_malformed_tables_name_the_problem(points: list, message: str) -> None:
    with pytest.raises(CalibrationError, match=message):
        ServoCalibration.from_mapping({"points": points}, source="robot.yaml:servo")


def test_missing_section_and_bad_file(tmp_path: Path) -> None:
    path = tmp_path / "rx1.yaml"
    path.write_text("robot: rx1\nodometry: {ticks_mm: 0.5}\n")
    with pytest.raises(CalibrationError, match="no servo: section"):
        ServoCalibration.load(path)
    path.write_text("robot: [unclosed\n")
    with pytest.raises(CalibrationError, match="cannot read"):
        ServoCalibration.load(path)


def test_save_keeps_the_other_sections(tmp_path: Path) -> None:
    path = tmp_path / "rx1.yaml"
    path.write_text("robot: rx1\nodometry: {ticks_mm: 0.5, drift_factor: 1.01}\n")
    cal = ServoCalibration(((900.0, -48.0), (1500.0, 0.0), (2100.0, 48.0)),
                           meta={"label": "HS-7955TG #2", "date": "2026-12-01"})
    cal.save(path)
    doc = yaml.safe_load(path.read_text())
    assert doc["robot"] == "rx1" and doc["odometry"] == {"ticks_mm": 0.5, "drift_factor": 1.01}
    again = ServoCalibration.load(path)
    assert again.points == cal.points and again.meta["label"] == "HS-7955TG #2"


def test_nominal_table_says_it_is_for_simulation() -> None:
    cal = ServoCalibration.nominal()
    assert "simulation only" in cal.meta["note"]
    assert cal.us_for_deg(8.0) == pytest.approx(1600.0)


@settings(deadline=None)
@given(st.floats(-61.5, 60.8))
def test_round_trip_inside_the_span(angle_deg: float) -> None:
    cal = ServoCalibration.load(EXAMPLE)
    assert cal.deg_for_us(cal.us_for_deg(angle_deg)) == pytest.approx(angle_deg, abs=1e-9)
