"""The one closed-loop pilot against the simulated P3-AT through the real driver, on virtual time:
go-to in a frame offset from odometry, reverse for a near target behind, interrupts, corrections,
and the same law for the campaign robot's configuration."""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from simrig import served

from daq.campaign.robots import PILOT_CONFIG
from daq.localization.calibration_file import OdometryCalibration
from daq.localization.link import open_robot
from daq.localization.odometry import Pose2D
from daq.localization.pilot import Frame, Pilot, PilotConfig
from daq.localization.tracker import RobotTracker
from daq.sim.pioneer import PioneerErrors


@contextmanager
def pilot_on(config: PilotConfig = PilotConfig(), frame: Frame = Frame(),
             source: str = "fused") -> Iterator[tuple[Pilot, list[tuple[float, float]]]]:
    """A pilot on a perfect simulated robot; also yields the list of (VEL, RVEL) commands sent."""
    with served(PioneerErrors()) as (_server, url, clock):
        robot = open_robot(url, clock)
        tracker = RobotTracker(robot, OdometryCalibration(), clock=clock)
        commands: list[tuple[float, float]] = []
        original = robot.set_velocity

        def set_velocity(v: float, w: float = 0.0) -> None:
            commands.append((v, w))
            original(v, w)

        setattr(robot, "set_velocity", set_velocity)  # noqa: B010 (the driver's method, recorded)
        try:
            tracker.wait_update(5.0)
            yield Pilot(robot, tracker, config, source, frame), commands
        finally:
            tracker.close()
            robot.close()


def test_go_to_in_an_offset_frame_lands_within_the_tolerance() -> None:
    # odometry (0, 0, 0) is the frame's (2000, 1000, 90°): frame x is odometry −y
    frame = Frame(origin=Pose2D(), start=Pose2D(2000.0, 1000.0, 90.0))
    with pilot_on(frame=frame) as (pilot, _commands):
        here = pilot.pose
        assert (here.x_mm, here.y_mm, here.th_deg) == pytest.approx((2000.0, 1000.0, 90.0), abs=0.5)
        assert pilot.go_to(2000.0, 1800.0) is True  # straight ahead in the frame
        p = pilot.pose
        assert math.hypot(p.x_mm - 2000.0, p.y_mm - 1800.0) <= pilot.config.settle_tolerance_mm
        odo = pilot.tracker.pose("fused")
        assert (odo.x_mm, odo.y_mm) == pytest.approx((800.0, 0.0), abs=pilot.config.settle_tolerance_mm)
        assert pilot.go_to(1400.0, 1800.0) is True  # a left turn, then 600 mm
        p = pilot.pose
        assert math.hypot(p.x_mm - 1400.0, p.y_mm - 1800.0) <= pilot.config.settle_tolerance_mm
        assert abs(p.th_deg - 180.0) < 2.0


def test_a_near_target_behind_is_reached_in_reverse_unless_reversing_is_off() -> None:
    with pilot_on() as (pilot, commands):
        assert pilot.go_to(-400.0, 0.0) is True
        p = pilot.pose
        assert abs(p.x_mm + 400.0) <= pilot.config.settle_tolerance_mm
        assert abs(p.th_deg) < 1.0  # it backed up, it did not turn round
        assert min(v for v, _ in commands) < -50.0
        commands.clear()
        assert pilot.go_to(-800.0, 0.0, allow_reverse=False) is True
        assert abs(abs(pilot.pose.th_deg) - 180.0) < 2.0  # turned round to face it
        assert all(v >= 0.0 for v, _ in commands)
        commands.clear()
        far = pilot.pose.x_mm + pilot.config.reverse_limit_mm + 500.0  # too far behind to back up
        assert pilot.go_to(far, 0.0) is True
        assert abs(pilot.pose.th_deg) < 2.0 or abs(pilot.pose.th_deg - 360.0) < 2.0
        assert all(v >= 0.0 for v, _ in commands)


def test_an_interrupt_stops_the_robot_and_the_motion_returns_false() -> None:
    with pilot_on() as (pilot, commands):
        clock = pilot.tracker.clock
        start = pilot.pose
        t0 = clock.now()
        assert pilot.go_to(3000.0, 0.0, interrupt=lambda: clock.now() - t0 > 2.0) is False
        assert commands[-1] == (0.0, 0.0)
        assert pilot.stop() is True
        moved = pilot.pose.x_mm - start.x_mm
        assert 100.0 < moved < 1500.0  # stopped on the way, well short of 3 m
        t1 = clock.now()
        assert pilot.turn_to(180.0, interrupt=lambda: clock.now() - t1 > 1.0) is False
        assert commands[-1] == (0.0, 0.0)
        assert pilot.stop() is True
        assert 5.0 < pilot.pose.th_deg < 90.0


def test_the_settle_check_corrects_an_overshoot(monkeypatch: pytest.MonkeyPatch) -> None:
    # planning to brake at twice what the robot can (300 mm/s²) overshoots the first approach by
    # decimetres; each correction after rest is shorter and slower, so it converges
    sloppy = PilotConfig(decel_mm_s2=600.0, approach_gain_per_s=20.0, speed_mm_s=700.0,
                         position_tolerance_mm=5.0, settle_tolerance_mm=30.0, max_corrections=3)
    with pilot_on(sloppy) as (pilot, commands):
        straights: list[float] = []
        original = pilot.straight

        def straight(distance_mm: float, *args: Any, **kwargs: Any) -> bool:
            straights.append(distance_mm)
            return original(distance_mm, *args, **kwargs)

        monkeypatch.setattr(pilot, "straight", straight)
        assert pilot.go_to(1500.0, 0.0) is True
        assert math.hypot(pilot.pose.x_mm - 1500.0, pilot.pose.y_mm) <= 30.0
        assert len(straights) >= 2 and straights[1] < -30.0  # backed up to take the overshoot back
        assert abs(pilot.pose.th_deg) < 2.0
        assert all(abs(b) < abs(a) for a, b in zip(straights, straights[1:], strict=False))


def test_the_campaign_configuration_is_the_same_law_with_centimetre_tolerances() -> None:
    law = {f: getattr(PILOT_CONFIG, f) for f in ("heading_gain_per_s", "cross_track_lookahead_mm",
                                                  "max_correction_deg_s", "latency_s",
                                                  "max_corrections", "reverse_limit_mm")}
    assert law == {f: getattr(PilotConfig(), f) for f in law}
    assert PILOT_CONFIG.settle_tolerance_mm == 30.0
    with pilot_on(PILOT_CONFIG) as (pilot, _commands):
        assert pilot.go_to(1000.0, 500.0, 400.0) is True
        p = pilot.pose
        assert math.hypot(p.x_mm - 1000.0, p.y_mm - 500.0) <= 30.0
        assert pilot.face(-90.0) is True
        assert abs(p.th_deg - math.degrees(math.atan2(500.0, 1000.0))) < 2.0
        assert abs(pilot.pose.th_deg + 90.0) <= 2.0 * PILOT_CONFIG.angle_tolerance_deg + 0.5


def test_bad_configurations_are_refused() -> None:
    with pytest.raises(ValueError, match="settle_tolerance_mm must be > 0"):
        PilotConfig(settle_tolerance_mm=0.0)
    with pytest.raises(ValueError, match="max_corrections"):
        PilotConfig(max_corrections=-1)
