"""Operator truth: units are required, impossible values are refused and asked again."""

from __future__ import annotations

import math

import pytest

from daq.localization.odometry import Pose2D
from daq.localization.truth import OperatorTruth, TruthError, parse_angle_deg, parse_length_mm


class Script:
    """Answers prompts from a list and records what was said."""

    def __init__(self, answers: list[str]) -> None:
        self.answers = list(answers)
        self.prompts: list[str] = []
        self.said: list[str] = []

    def ask(self, prompt: str) -> str:
        self.prompts.append(prompt)
        if not self.answers:
            raise AssertionError(f"unexpected prompt {prompt!r}")
        return self.answers.pop(0)

    def say(self, text: str) -> None:
        self.said.append(text)


@pytest.mark.parametrize(("text", "mm"), [("2950 mm", 2950.0), ("295 cm", 2950.0), ("2.95 m", 2950.0),
                                          ("-12mm", -12.0), (" +3.5 CM ", 35.0), (".5 m", 500.0)])
def test_lengths_with_units(text: str, mm: float) -> None:
    assert parse_length_mm(text) == pytest.approx(mm)


@pytest.mark.parametrize(("text", "message"), [("2950", "no unit"), ("3 ft", "not a length unit"),
                                               ("abc", "not a length"), ("", "not a length"), ("1e999 m", "finite")])
def test_bad_lengths_are_explained(text: str, message: str) -> None:
    with pytest.raises(TruthError, match=message):
        parse_length_mm(text)


def test_angles_need_degrees() -> None:
    assert parse_angle_deg("-3.5 deg") == -3.5
    assert parse_angle_deg("2°") == 2.0
    with pytest.raises(TruthError, match="not radians"):
        parse_angle_deg("0.1 rad")
    with pytest.raises(TruthError, match="no unit"):
        parse_angle_deg("3")


def test_displacement_re_asks_until_plausible() -> None:
    s = Script(["", "2950", "29.5 m", "2.95 m", "-12 mm"])
    truth = OperatorTruth(s.ask, s.say)
    truth.mark("run 1")
    pose = truth.displacement("run 1", Pose2D(3000.0, 0.0, 0.0))
    assert pose.x_mm == pytest.approx(2950.0) and pose.y_mm == pytest.approx(-12.0) and math.isnan(pose.th_deg)
    rejections = [t for t in s.said if "not accepted" in t]
    assert len(rejections) == 2
    assert "no unit" in rejections[0] and "impossible" in rejections[1]


def test_bad_answers_are_asked_again_until_a_valid_one() -> None:
    s = Script(["", "3 ft", "3 yards", "three metres", "3000 m", "3.01 m", "0 mm"])
    truth = OperatorTruth(s.ask, s.say)
    truth.mark("a")
    pose = truth.displacement("a", Pose2D(3000.0, 0.0, 0.0))
    assert pose.x_mm == pytest.approx(3010.0) and pose.y_mm == 0.0
    assert sum("not accepted" in t for t in s.said) == 4


def test_a_cap_on_attempts_gives_up_when_asked_for() -> None:
    s = Script(["", "3 ft", "3 yards", "three metres"])
    truth = OperatorTruth(s.ask, s.say, attempts=3)
    truth.mark("a")
    with pytest.raises(TruthError, match="no valid answer after 3 attempts"):
        truth.displacement("a", Pose2D(3000.0, 0.0, 0.0))


def test_rotation_counts_turns_and_residual() -> None:
    s = Script(["", "4.5", "9", "5", "200 deg", "-3.5 deg"])
    truth = OperatorTruth(s.ask, s.say)
    truth.mark("rot")
    assert truth.rotation_deg("rot", -1800.0) == pytest.approx(-1803.5)
    said = " ".join(s.said)
    assert "not a whole number" in said and "impossible" in said and "(−180, 180]" in said


def test_unknown_mark_is_an_error() -> None:
    truth = OperatorTruth(lambda _p: "", lambda _t: None)
    with pytest.raises(TruthError, match="mark the floor first"):
        truth.displacement("nowhere", Pose2D())
