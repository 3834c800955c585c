"""The 15-bit position unwrap, SETO re-baselining and heading, as property tests."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daq.devices.pioneer_odometry import PoseTracker, signed15

steps = st.lists(st.integers(min_value=-0x0FFF, max_value=0x0FFF), min_size=1, max_size=300)


def _wire(units: int, signed16: bool) -> int:
    """What a robot sends for a position: 15-bit masked, or AMRISim's signed 16-bit word."""
    return units & 0xFFFF if signed16 else units & 0x7FFF


@settings(max_examples=200, deadline=None)
@given(start=st.sampled_from([0, 5, 0x7FFF - 5, 0x7FFF, 0x4000, -3]), dx=steps,
       signed16=st.booleans(), factor=st.sampled_from([0.465, 1.0]))
def test_unwrap_recovers_the_true_path_across_any_number_of_wraps(
        start: int, dx: list[int], signed16: bool, factor: float) -> None:
    tracker = PoseTracker(factor)
    truth = start
    tracker.update(_wire(truth, signed16), _wire(-truth, signed16), 0)
    x0, y0 = tracker.pose.x_mm, tracker.pose.y_mm
    for d in dx:
        truth += d
        tracker.update(_wire(truth, signed16), _wire(-truth, signed16), 0)
    assert tracker.pose.x_mm - x0 == pytest.approx((truth - start) * factor, abs=1e-6)
    assert tracker.pose.y_mm - y0 == pytest.approx((start - truth) * factor, abs=1e-6)
    assert tracker.discontinuities == 0


def test_full_speed_straight_loses_nothing_where_a_12_bit_unwrap_fails() -> None:
    factor = 0.465
    step_units = round(120 / factor)  # 1200 mm/s, 10 SIPs/s: 258 units per SIP
    tracker = PoseTracker(factor)
    raw, twelve_bit_mm, prev12 = 0, 0.0, 0
    for _ in range(2000):  # 240 m: 15 wraps of 15.2 m
        tracker.update(raw & 0x7FFF, 0, 0)
        p12 = (raw & 0xEFFF) % 4096  # the P2OS driver's mask and modulo
        d12 = p12 - prev12
        if d12 > 2048:
            d12 -= 4096
        elif d12 < -2048:
            d12 += 4096
        twelve_bit_mm += d12 * factor if abs(d12 * factor) <= 100 else 0  # and its "tainted" drop
        prev12 = p12
        raw += step_units
    expected = (raw - step_units) * factor
    assert tracker.pose.x_mm == pytest.approx(expected)
    assert abs(twelve_bit_mm - expected) > 1000


def test_first_sip_anchors_at_the_signed_raw_position() -> None:
    tracker = PoseTracker(0.465)
    tracker.update(3735, 0xFB64, -534)  # the last SIP of the ARIA/AMRISim capture
    assert tracker.pose.x_mm == pytest.approx(3735 * 0.465)
    assert tracker.pose.y_mm == pytest.approx(-1180 * 0.465)
    assert tracker.pose.th_deg == pytest.approx(-534 * 360 / 4096)
    assert signed15(0xFB64) == -1180


def test_seto_mid_run_is_rebaselined_not_integrated() -> None:
    tracker = PoseTracker(1.0)
    for x in range(0, 5000, 100):
        tracker.update(x, 0, 100)
    tracker.expect_reset()
    tracker.update(5000, 0, 100)  # in flight before the robot applied SETO: integrated
    assert tracker.pose.x_mm == 5000 and tracker.reset_pending
    tracker.update(0, 0, 0)  # the reset
    assert tracker.pose.x_mm == 0 and not tracker.reset_pending
    tracker.update(40, 0, 0)
    assert tracker.pose.x_mm == 40 and tracker.discontinuities == 0


def test_an_impossible_step_is_a_discontinuity_and_keeps_the_pose() -> None:
    tracker = PoseTracker(1.0)
    tracker.update(10000, 0, 0)
    tracker.update(10100, 0, 0)
    tracker.update(20, 0, 0)  # controller reset without SETO
    assert tracker.pose.x_mm == 10100 and tracker.discontinuities == 1
    tracker.update(120, 0, 0)
    assert tracker.pose.x_mm == 10200


@settings(max_examples=100, deadline=None)
@given(turns=st.lists(st.integers(min_value=-300, max_value=300), min_size=1, max_size=400))
def test_heading_normalises_and_accumulates_over_many_revolutions(turns: list[int]) -> None:
    tracker = PoseTracker(1.0)
    th = 0
    tracker.update(0, 0, 0)
    for d in turns:
        th += d
        wire = ((th + 0x8000) & 0xFFFF) - 0x8000  # i16 on the wire, may wrap
        tracker.update(0, 0, wire)
        assert -180 < tracker.pose.th_deg <= 180
    assert tracker.heading_continuous_deg == pytest.approx(th * 360 / 4096, abs=1e-6)


def test_continue_from_here_keeps_the_pose_across_a_reconnect() -> None:
    tracker = PoseTracker(1.0)
    tracker.update(0, 0, 0)
    tracker.update(500, 0, 0)
    tracker.continue_from_here()
    tracker.update(9000, 7000, 0)  # new session, robot counters elsewhere
    assert tracker.pose.x_mm == 500 and tracker.pose.y_mm == 0
    tracker.update(9100, 7000, 0)
    assert tracker.pose.x_mm == 600
