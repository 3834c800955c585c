"""Campaign validation (errors name file, line, field) and plan expansion geometry."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from daq.campaign.plans import expand, perimeter_sides, summarize, sweep_geometry
from daq.campaign.spec import SpecError, load_campaign, parse_campaign
from daq.geometry import wrap_deg

SURVEY = """\
campaign: tiny
frequency_mhz: 2437
floor_plan:
  bounds_m: [0, 0, 10, 6]
  walls:
    - {points: [[5, 0], [5, 2.5]], thickness_m: 0.2, attenuation_db_per_m: 20}
transmitter:
  position_m: [1, 1]
  antenna: {type: omni, height_m: 1.5}
robots:
  rx1:
    role: rx
    base: {url: "socket://127.0.0.1:8101"}
    start_pose: {x_m: 1, y_m: 4}
measurement: {mode: continuous, spacing_wavelengths: 0.25, sample_rate_hz: 20}
plan:
  kind: survey
  speed_m_s: 0.3
  routes:
    - {name: a, points_m: [[1, 4], [4, 4], [4, 5]]}
    - {name: b, points_m: [[6, 4], [9, 4]]}
"""

SWEEP = """\
campaign: sweep
floor_plan: {bounds_m: [0, 0, 12, 12]}
robots:
  tx1:
    role: tx
    start_pose: {x_m: 1, y_m: 1}
    antenna: {type: grid, gain_dbi: 15, beamwidth_deg: 21, height_m: 0.5}
    servo: {min_deg: -90, max_deg: 90}
  rx1:
    role: rx
    start_pose: {x_m: 11, y_m: 1}
    antenna: {type: grid, gain_dbi: 15, beamwidth_deg: 21, height_m: 0.5}
    servo: {min_deg: -90, max_deg: 90}
measurement: {mode: stop, packets_per_stop: 5, dwell_s: 0.5}
plan:
  kind: sweep
  structure_m: [5, 5, 7, 6]
  angles_deg: [0, 45, 90, 135]
  step_m: 0.5
  standoff_m: 2.0
"""


def error_of(text: str) -> str:
    with pytest.raises(SpecError) as info:
        expand(parse_campaign(text, source="c.yaml"))
    return str(info.value)


def test_valid_survey_expands_per_leg() -> None:
    spec = parse_campaign(SURVEY, source="c.yaml")
    assert spec.wavelength_m == pytest.approx(0.1229, abs=1e-3)
    steps = expand(spec)
    assert [s.step_id for s in steps] == ["a/leg00", "a/leg01", "b/leg00"]
    assert steps[1].targets[0].heading_deg == pytest.approx(90.0)
    summary = summarize(spec, steps)
    assert summary.distance_m["rx1"] == pytest.approx(3 + 1 + math.dist((4, 5), (6, 4)) + 3)
    assert summary.duration_s > 0


def test_ids_are_stable() -> None:
    a = [s.step_id for s in expand(parse_campaign(SWEEP))]
    b = [s.step_id for s in expand(parse_campaign(SWEEP))]
    assert a == b and a[0] == "theta0/k000"


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("    base: {url", "    bsae: {url", r"c\.yaml:13: robots\.rx1\.bsae: unknown key; did you mean 'base'"),
        ("  speed_m_s: 0.3", "  speed: 0.3", r"c\.yaml:18: plan\.speed: unknown key; did you mean 'speed_m_s' \(units are part"),
        ("  speed_m_s: 0.3", "  speed_m_s: 30 cm/s", r"c\.yaml:18: plan\.speed_m_s: expected a number in m/s, got str '30 cm/s' \(write the number only"),
        ("  speed_m_s: 0.3", "  speed_m_s: 3", r"plan\.speed_m_s: must be <= 0.7 m/s"),
        ("[[6, 4], [9, 4]]", "[[6, 4], [12, 4]]", r"c\.yaml:21: plan\.routes\[1\]\.points_m\[1\]: point \[12\.0, 4\.0\] is outside the floor plan bounds"),
        ("[[1, 4], [4, 4], [4, 5]]", "[[1, 1.5], [8, 1.5]]", r"c\.yaml:20: plan\.routes\[0\]\.points_m: step a/leg00: the leg .* runs through a wall"),
        ("    role: rx", "    role: receiver", r"c\.yaml:12: robots\.rx1\.role: expected one of \['rx', 'tx'\]"),
        ("name: b", "name: a", r"c\.yaml:21: plan\.routes\[1\]\.name: route name 'a' is used twice"),
        ("  kind: survey", "  kind: spiral", r"c\.yaml:17: plan\.kind: expected one of \['survey', 'sweep', 'random'\]"),
        ("transmitter:\n  position_m: [1, 1]\n  antenna: {type: omni, height_m: 1.5}\n", "", r"c\.yaml:1: transmitter: a survey needs a fixed transmitter"),
        ("frequency_mhz: 2437", "frequency_mhz: [1]", r"c\.yaml:2: frequency_mhz: expected a number in MHz, got a list of 1"),
        ("  position_m: [1, 1]", "  position_m: [1, 1, 1]", r"c\.yaml:8: transmitter\.position_m: expected \[x_m, y_m\]"),
    ],
)
def test_errors_name_file_line_field(old: str, new: str, expected: str) -> None:
    assert old in SURVEY
    assert __import__("re").search(expected, error_of(SURVEY.replace(old, new))), error_of(
        SURVEY.replace(old, new))


def test_yaml_syntax_error_has_line() -> None:
    with pytest.raises(SpecError, match=r"c\.yaml:4: not valid YAML"):
        parse_campaign("campaign: x\nrobots: {}\nplan: [\n", source="c.yaml")


def test_floor_plan_error_is_located() -> None:
    text = SURVEY.replace("thickness_m: 0.2", "thickness_m: -1")
    with pytest.raises(SpecError, match=r"c\.yaml:3: floor_plan: walls\[0\]\.thickness_m: must be > 0"):
        parse_campaign(text, source="c.yaml")


def test_servo_cannot_reach_angle() -> None:
    text = SWEEP.replace("servo: {min_deg: -90, max_deg: 90}", "servo: {min_deg: -30, max_deg: 30}", 1)
    message = error_of(text)
    assert "c.yaml:18: plan.angles_deg[0]: angle 0: robot 'tx1' would need its antenna servo at" in message
    assert "reaches only [-30, 30] degrees" in message


def test_sweep_lines_parallel_opposite_and_crossing() -> None:
    spec = parse_campaign(SWEEP)
    steps = expand(spec)
    structure = (5.0, 5.0, 7.0, 6.0)
    corners = np.array([[5, 5], [7, 5], [7, 6], [5, 6]], float)
    for angle in (0.0, 45.0, 90.0, 135.0):
        at = [s for s in steps if s.meta["angle_deg"] == angle]
        tx = np.array([s.target("tx1").start_xy_m for s in at])
        rx = np.array([s.target("rx1").start_xy_m for s in at])
        n = np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
        d = np.array([-n[1], n[0]])
        # each robot's positions lie on one line along d (constant projection on n)
        assert np.ptp(tx @ n) < 1e-6 and np.ptp(rx @ n) < 1e-6
        # the two lines are parallel, on opposite sides of every corner of the structure
        assert (tx @ n).max() < (corners @ n).min() and (rx @ n).min() > (corners @ n).max()
        # the TX->RX segment is perpendicular to the lines and crosses the structure
        for t, r in zip(tx, rx, strict=False):
            assert abs((r - t) @ d) < 1e-6
            assert _segment_hits_rect(t, r, structure)
        # steps are step_m apart
        assert np.allclose(np.diff(tx @ d), 0.5)
        for s in at:
            tx_t, rx_t = s.target("tx1"), s.target("rx1")
            assert wrap_deg(tx_t.heading_deg + tx_t.servo_deg - angle) == pytest.approx(0, abs=1e-6)
            assert wrap_deg(rx_t.heading_deg + rx_t.servo_deg - angle - 180) == pytest.approx(0, abs=1e-6)


def _segment_hits_rect(a: np.ndarray, b: np.ndarray, rect: tuple[float, ...]) -> bool:
    f = np.linspace(0, 1, 2001)[:, None]
    p = a + f * (b - a)
    return bool(((p[:, 0] >= rect[0]) & (p[:, 0] <= rect[2]) & (p[:, 1] >= rect[1]) & (p[:, 1] <= rect[3])).any())


def test_sweep_outside_bounds_rejected() -> None:
    message = error_of(SWEEP.replace("standoff_m: 2.0", "standoff_m: 6.0"))
    assert "plan.standoff_m: step theta0/k000: robot 'tx1' would stand at" in message
    assert "outside the floor plan bounds" in message


def test_sweep_geometry_count_covers_structure() -> None:
    out = sweep_geometry((0, 0, 2, 1), 0.0, 0.25, 1.0)
    offsets = [o for _, _, o in out]
    assert len(out) == 5 and offsets[0] == -0.5 and offsets[-1] == 0.5


RANDOM = """\
campaign: rnd
floor_plan:
  bounds_m: [0, 0, 10, 10]
  walls: [{points: [[2, 2], [8, 2], [8, 8], [2, 8], [2, 2]], thickness_m: 0.2, attenuation_db_per_m: 10}]
  obstacles: [{name: column, polygon: [[4, 4], [5, 4], [5, 5], [4, 5]], attenuation_db_per_m: 30}]
robots:
  tx1: {role: tx, start_pose: {x_m: 1, y_m: 1}}
  rx1: {role: rx, start_pose: {x_m: 9, y_m: 9}}
plan:
  kind: random
  perimeter_m: [1, 1, 9, 9]
  pairs: 40
  seed: 7
  forbidden_m: [[[1, 3], [1, 9]], [[4, 9], [9, 9]]]
"""


def test_random_pairs_on_different_sides_avoid_forbidden() -> None:
    steps = expand(parse_campaign(RANDOM))
    assert len(steps) == 40
    assert [s.step_id for s in steps] == [s.step_id for s in expand(parse_campaign(RANDOM))]
    sides = perimeter_sides((1, 1, 9, 9))
    for s in steps:
        assert s.meta["tx_side"] != s.meta["rx_side"]
        for t in s.targets:
            x, y = t.start_xy_m
            assert not (x == 1 and 3 <= y <= 9)
            assert not (y == 9 and 4 <= x <= 9)
            assert min(abs(x - 1), abs(x - 9), abs(y - 1), abs(y - 9)) < 1e-9
        tx, rx = s.target("tx1"), s.target("rx1")
        bearing = math.degrees(math.atan2(rx.start_xy_m[1] - tx.start_xy_m[1], rx.start_xy_m[0] - tx.start_xy_m[0]))
        assert wrap_deg(tx.antenna_bearing_deg - bearing) == pytest.approx(0, abs=1e-9)
    assert len(sides) == 4


def test_random_forbidden_off_perimeter() -> None:
    text = RANDOM.replace("[[1, 3], [1, 9]]", "[[3, 3], [3, 9]]")
    with pytest.raises(SpecError, match=r"plan\.forbidden_m\[0\]: segment .* does not lie on one side"):
        expand(parse_campaign(text, source="c.yaml"))


def test_stop_mode_survey_points() -> None:
    text = SURVEY.replace("mode: continuous, spacing_wavelengths: 0.25", "mode: stop, spacing_wavelengths: 8")
    spec = parse_campaign(text)
    steps = expand(spec)
    a = [s for s in steps if s.meta["route"] == "a"]
    gaps = [math.dist(p.targets[0].start_xy_m, q.targets[0].start_xy_m) for p, q in zip(a, a[1:], strict=False)]
    assert all(g <= spec.spacing_m + 1e-6 for g in gaps)
    assert a[0].targets[0].start_xy_m == (1, 4) and a[-1].targets[0].start_xy_m == (4, 5)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match="cannot read the campaign file"):
        load_campaign(tmp_path / "none.yaml")


def test_random_transits_follow_perimeter_around_blocked_stretches() -> None:
    from daq.campaign.plans import transit_path

    spec = parse_campaign(RANDOM)
    # south (4, 1) to west (1, 2): the short way round is the SW corner
    assert transit_path(spec, (4.0, 1.0), (1.0, 2.0)) == [(1.0, 1.0)]
    # south (6, 1) to east (9, 8): via the SE corner
    assert transit_path(spec, (6.0, 1.0), (9.0, 8.0)) == [(9.0, 1.0)]
    # east (9, 3) to west (1, 2.5): round by the south, clear of both blocked stretches
    path = transit_path(spec, (9.0, 3.0), (1.0, 2.5))
    assert path == [(9.0, 1.0), (1.0, 1.0)]
    # a start pose off the perimeter first joins it at the nearest point
    assert transit_path(spec, (1.2, 5.0), (1.0, 2.0))[0] == (1.0, 5.0)
    for s_ in expand(spec):
        target = s_.target("tx1").start_xy_m
        for a, b in zip([(5.0, 1.0), *transit_path(spec, (5.0, 1.0), target)],
                        [*transit_path(spec, (5.0, 1.0), target), target], strict=False):
            assert abs(a[0] - b[0]) < 1e-6 or abs(a[1] - b[1]) < 1e-6  # along one side


def test_sweep_transit_goes_around_structure() -> None:
    from daq.campaign.plans import transit_path

    spec = parse_campaign(SWEEP)
    path = [(2.0, 5.5), *transit_path(spec, (2.0, 5.5), (10.0, 5.5)), (10.0, 5.5)]
    assert len(path) > 2
    pts = np.concatenate([np.linspace(a, b, 50) for a, b in zip(path, path[1:], strict=False)])
    inside = (pts[:, 0] >= 5) & (pts[:, 0] <= 7) & (pts[:, 1] >= 5) & (pts[:, 1] <= 6)
    assert not inside.any()
    assert transit_path(spec, (2.0, 1.0), (2.0, 3.0)) == []


def test_servo_range_checked_against_calibration(tmp_path: Path) -> None:
    calibration = tmp_path / "rx1.yaml"
    calibration.write_text("robot: rx1\nservo:\n  points: [[750, -61.5], [1500, 0.0], [2250, 60.8]]\n")
    text = SWEEP.replace("    servo: {min_deg: -90, max_deg: 90}\n  rx1:",
                         "    servo: {min_deg: -90, max_deg: 90}\n    calibration: rx1.yaml\n  rx1:")
    (tmp_path / "c.yaml").write_text(text)
    with pytest.raises(SpecError, match=r"c\.yaml:\d+: robots\.tx1\.servo\.min_deg: -90 degrees is beyond what the servo reaches: -61\.5\.\.60\.8"):
        load_campaign(tmp_path / "c.yaml")
    # without explicit limits the calibrated span is the range; a sideways mount makes the sweep
    text = text.replace("servo: {min_deg: -90, max_deg: 90}\n    calibration", "servo: {mount_yaw_deg: 90}\n    calibration")
    (tmp_path / "c.yaml").write_text(text)
    spec = load_campaign(tmp_path / "c.yaml")
    assert (spec.robots["tx1"].servo.min_deg, spec.robots["tx1"].servo.max_deg) == (-61.5, 60.8)
    for step in expand(spec):
        t = step.target("tx1")
        assert wrap_deg(t.heading_deg + 90 + t.servo_deg - t.antenna_bearing_deg) == pytest.approx(0, abs=1e-6)
