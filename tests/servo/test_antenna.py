"""Antenna alignment geometry: servo angle to a peer, heading change when outside the travel."""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from daq.devices.antenna import (
    AlignmentError,
    AntennaMount,
    align,
    align_pair,
    antenna_position,
    beam_direction_deg,
    wrap_deg,
)
from daq.devices.servo import ServoCalibration
from daq.geometry import PoseM


def angle_between_deg(a_deg: float, b_deg: float) -> float:
    return abs(wrap_deg(a_deg - b_deg))


def bearing_deg(src: tuple[float, float], dst: tuple[float, float]) -> float:
    return math.degrees(math.atan2(dst[1] - src[1], dst[0] - src[0]))


def test_straight_ahead_and_to_the_side() -> None:
    pose = PoseM(0, 0, 0)
    assert align(pose, AntennaMount(), (10, 0)).servo_angle_deg == pytest.approx(0)
    result = align(pose, AntennaMount(), (10, 10))
    assert result.servo_angle_deg == pytest.approx(45) and not result.needs_turn
    assert result.distance_m == pytest.approx(math.hypot(10, 10))


def test_heading_and_mount_yaw_subtract() -> None:
    pose = PoseM(1, 1, 90)
    mount = AntennaMount(yaw_deg=-90)  # antenna mounted looking right
    assert align(pose, mount, (11, 1)).servo_angle_deg == pytest.approx(0)


def test_mount_offset_moves_the_antenna() -> None:
    pose = PoseM(0, 0, 90)
    mount = AntennaMount(x_m=0.3, y_m=0.1)
    assert antenna_position(pose, mount) == pytest.approx((-0.1, 0.3))
    result = align(pose, mount, (-0.1, 10.3))
    assert result.servo_angle_deg == pytest.approx(0, abs=1e-9)


def test_outside_the_travel_gives_the_smallest_turn() -> None:
    result = align(PoseM(0, 0, 0), AntennaMount(), (0, 10), (-60, 60), margin_deg=5)
    assert result.heading_change_deg == pytest.approx(35)
    assert result.servo_angle_deg == pytest.approx(55)
    behind = align(PoseM(0, 0, 0), AntennaMount(), (-10, -1), (-60, 60), margin_deg=0)
    assert behind.heading_change_deg == pytest.approx(wrap_deg(bearing_deg((0, 0), (-10, -1)) + 60))
    assert behind.servo_angle_deg == pytest.approx(-60)


def test_turn_with_an_off_centre_antenna_lands_inside() -> None:
    mount = AntennaMount(x_m=0.4, y_m=-0.2, yaw_deg=10)
    result = align(PoseM(2, 3, 30), mount, (1.0, 5.0), (-45, 45))
    assert -45 <= result.servo_angle_deg <= 45 and result.needs_turn
    turned = PoseM(2, 3, result.heading_deg)
    beam = beam_direction_deg(turned, mount, result.servo_angle_deg)
    assert angle_between_deg(beam, bearing_deg(antenna_position(turned, mount), (1.0, 5.0))) < 1e-9


def test_degenerate_geometry_is_refused() -> None:
    with pytest.raises(AlignmentError, match="on the antenna"):
        align(PoseM(0, 0, 0), AntennaMount(x_m=1), (1, 0))
    with pytest.raises(AlignmentError, match="max > min"):
        align(PoseM(0, 0, 0), AntennaMount(), (1, 0), (30, -30))


def test_servo_pulse_for_the_angle_through_the_calibration() -> None:
    cal = ServoCalibration.nominal()
    result = align(PoseM(0, 0, 0), AntennaMount(), (10, 10), cal.span_deg)
    assert cal.us_for_deg(result.servo_angle_deg) == pytest.approx(1500 + 45 / 0.08)


coords = st.floats(-50, 50, allow_nan=False)
headings = st.floats(-180, 180, allow_nan=False)
offsets = st.floats(-0.4, 0.4, allow_nan=False)
mounts = st.builds(AntennaMount, offsets, offsets, st.floats(-30, 30, allow_nan=False))
travels = st.sampled_from([(-60.0, 60.0), (-90.0, 90.0), (-45.0, 30.0), (-180.0, 180.0)])


@settings(max_examples=300, deadline=None)
@given(ax=coords, ay=coords, ah=headings, bx=coords, by=coords, bh=headings, ma=mounts, mb=mounts,
       ta=travels, tb=travels)
def test_two_aligned_robots_beams_point_at_each_other(
        ax: float, ay: float, ah: float, bx: float, by: float, bh: float, ma: AntennaMount,
        mb: AntennaMount, ta: tuple[float, float], tb: tuple[float, float]) -> None:
    assume(math.hypot(ax - bx, ay - by) > 2.0)
    al_a, al_b = align_pair(PoseM(ax, ay, ah), ma, PoseM(bx, by, bh), mb, ta, tb)
    pose_a, pose_b = PoseM(ax, ay, al_a.heading_deg), PoseM(bx, by, al_b.heading_deg)
    assert angle_between_deg(pose_a.heading_deg, ah + al_a.heading_change_deg) < 1e-9
    assert ta[0] <= al_a.servo_angle_deg <= ta[1] and tb[0] <= al_b.servo_angle_deg <= tb[1]
    pa, pb = antenna_position(pose_a, ma), antenna_position(pose_b, mb)
    beam_a = beam_direction_deg(pose_a, ma, al_a.servo_angle_deg)
    beam_b = beam_direction_deg(pose_b, mb, al_b.servo_angle_deg)
    assert angle_between_deg(beam_a, bearing_deg(pa, pb)) < 1e-6
    assert angle_between_deg(beam_b, bearing_deg(pb, pa)) < 1e-6
    assert angle_between_deg(beam_a, beam_b + 180) < 1e-6  # antiparallel: facing each other
