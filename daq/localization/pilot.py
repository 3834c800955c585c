"""Closed-loop moves on the toolkit's own pose: straights that hold a line, turns to a heading.

The calibration procedures drive with the robot's current odometry, as a real run does (UMBmark
depends on it: docs/guide/calibration.md#check). Commands are VEL (mm/s) and RVEL (°/s, whole
degrees on the wire), recomputed on every odometry update (10 Hz); speeds follow a v = √(2·a·d)
profile with a planning deceleration below the controller's so the stop lands on the target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from daq.errors import DeviceError
from daq.geometry import wrap_deg
from daq.localization.odometry import Pose2D
from daq.localization.tracker import RobotTracker, scaled_timeout_s


class PilotError(DeviceError, RuntimeError):
    """A move that could not be completed (timeout, stall)."""


@dataclass(frozen=True)
class PilotConfig:
    """Speeds (mm/s, °/s), planning decelerations (mm/s², °/s²), gains (1/s) and tolerances."""

    speed_mm_s: float = 300.0
    rot_speed_deg_s: float = 30.0
    min_speed_mm_s: float = 15.0
    min_rot_speed_deg_s: float = 1.0
    decel_mm_s2: float = 150.0
    rot_decel_deg_s2: float = 40.0
    heading_gain_per_s: float = 2.0
    approach_gain_per_s: float = 1.5
    cross_track_lookahead_mm: float = 400.0
    max_correction_deg_s: float = 8.0
    position_tolerance_mm: float = 2.0
    angle_tolerance_deg: float = 0.25
    latency_s: float = 0.1
    settle_timeout_s: float = 6.0


class Pilot:
    """Moves a robot (Pioneer driver) on the pose of a RobotTracker (`source` "encoder" or "fused")."""

    def __init__(self, robot: Any, tracker: RobotTracker, config: PilotConfig = PilotConfig(), source: str = "encoder") -> None:
        if source not in ("encoder", "fused"):
            raise ValueError(f"pilot source must be 'encoder' or 'fused', got {source!r}")
        self.robot = robot
        self.tracker = tracker
        self.config = config
        self.source = source

    @property
    def pose(self) -> Pose2D:
        return self.tracker.pose(self.source)

    def _command(self, velocity_mm_s: float, rot_velocity_deg_s: float) -> None:
        self.tracker.set_command(velocity_mm_s, rot_velocity_deg_s)
        self.robot.set_velocity(velocity_mm_s, rot_velocity_deg_s)

    def stop(self) -> Pose2D:
        """Command zero velocity and wait until the wheels are still; returns the pose then."""
        self._command(0.0, 0.0)
        clock = self.tracker.clock
        deadline = clock.now() + scaled_timeout_s(clock, self.config.settle_timeout_s)
        still = 0
        while still < 3:
            self.tracker.wait_update()
            still = still + 1 if self.tracker.at_rest else 0
            if clock.now() > deadline:
                raise PilotError(f"the robot did not come to rest within {self.config.settle_timeout_s:.0f} s")
        return self.pose

    def rest(self, duration_s: float) -> Pose2D:
        """Stand still for `duration_s` seconds (after stopping)."""
        self.stop()
        clock = self.tracker.clock
        end = clock.now() + duration_s
        while clock.now() < end:
            self.tracker.wait_update()
        return self.pose

    def _timeout(self, nominal_s: float) -> float:
        return scaled_timeout_s(self.tracker.clock, 3.0 * nominal_s + 15.0)

    def straight(self, distance_mm: float, heading_deg: float | None = None, speed_mm_s: float | None = None) -> Pose2D:
        """Drive `distance_mm` (negative: reverse) along `heading_deg` (default: the present one),
        holding the line through the start point; stops and returns the settled pose."""
        c = self.config
        v_max = speed_mm_s or c.speed_mm_s
        start = self.pose
        h = start.th_deg if heading_deg is None else heading_deg
        ux, uy = math.cos(math.radians(h)), math.sin(math.radians(h))
        sign = 1.0 if distance_mm >= 0 else -1.0
        length = abs(distance_mm)
        clock = self.tracker.clock
        deadline = clock.now() + self._timeout(length / v_max)
        v_cmd = 0.0
        while True:
            self.tracker.wait_update()
            p = self.pose
            dx, dy = p.x_mm - start.x_mm, p.y_mm - start.y_mm
            along = sign * (dx * ux + dy * uy)
            cross = -dx * uy + dy * ux
            remaining = length - along - abs(v_cmd) * c.latency_s
            if length - along <= c.position_tolerance_mm or remaining <= 0.0:
                break
            if clock.now() > deadline:
                self._command(0.0, 0.0)
                raise PilotError(f"straight of {distance_mm:.0f} mm not finished in time ({along:.0f} mm done): stalled?")
            v = min(v_max, math.sqrt(2.0 * c.decel_mm_s2 * remaining), c.approach_gain_per_s * remaining)
            v = max(v, c.min_speed_mm_s)
            correction = math.degrees(math.atan2(cross, c.cross_track_lookahead_mm))
            desired = h - sign * correction
            omega = c.heading_gain_per_s * wrap_deg(desired - p.th_deg)
            omega = max(-c.max_correction_deg_s, min(c.max_correction_deg_s, omega))
            v_cmd = sign * v
            self._command(v_cmd, omega)
        return self.stop()

    def turn_to(self, heading_deg: float, rot_speed_deg_s: float | None = None) -> Pose2D:
        """Turn in place to the continuous heading `heading_deg` (not wrapped: +720 is two turns);
        an overshoot beyond twice the tolerance is taken back at creep speed."""
        pose = self._turn_once(heading_deg, rot_speed_deg_s, must_finish=True)
        for _ in range(2):
            if abs(heading_deg - pose.th_deg) <= 2.0 * self.config.angle_tolerance_deg:
                break
            pose = self._turn_once(heading_deg, self.config.min_rot_speed_deg_s * 2.0, must_finish=False)
        return pose

    def _turn_once(self, heading_deg: float, rot_speed_deg_s: float | None, *, must_finish: bool) -> Pose2D:
        """One turn towards `heading_deg`; a correction (`must_finish` False) that cannot converge
        in its time (a heading drifting faster than the creep speed) stops where it is."""
        c = self.config
        w_max = rot_speed_deg_s or c.rot_speed_deg_s
        clock = self.tracker.clock
        start = self.pose.th_deg
        deadline = clock.now() + self._timeout(abs(heading_deg - start) / w_max)
        w_cmd = 0.0
        while True:
            self.tracker.wait_update()
            err = heading_deg - self.pose.th_deg
            remaining = abs(err) - abs(w_cmd) * c.latency_s
            if abs(err) <= c.angle_tolerance_deg or remaining <= 0.0 or (w_cmd != 0.0 and math.copysign(1.0, err) != math.copysign(1.0, w_cmd)):
                break
            if clock.now() > deadline:
                if not must_finish:
                    break
                self._command(0.0, 0.0)
                raise PilotError(f"turn to {heading_deg:.1f}° not finished in time (at {self.pose.th_deg:.1f}°): stalled?")
            w = min(w_max, math.sqrt(2.0 * c.rot_decel_deg_s2 * remaining), c.approach_gain_per_s * remaining)
            w = max(w, c.min_rot_speed_deg_s)
            w_cmd = math.copysign(w, err)
            self._command(0.0, w_cmd)
        return self.stop()

    def turn_by(self, delta_deg: float, rot_speed_deg_s: float | None = None) -> Pose2D:
        """Turn in place by `delta_deg` (CCW positive; several turns allowed)."""
        return self.turn_to(self.pose.th_deg + delta_deg, rot_speed_deg_s)

    def go_to(self, x_mm: float, y_mm: float, speed_mm_s: float | None = None) -> Pose2D:
        """Face the point, then drive a straight to it (on the pilot's pose)."""
        p = self.pose
        bearing = math.degrees(math.atan2(y_mm - p.y_mm, x_mm - p.x_mm))
        target = p.th_deg + wrap_deg(bearing - p.th_deg)
        self.turn_to(target)
        p = self.pose
        ux, uy = math.cos(math.radians(target)), math.sin(math.radians(target))
        distance = (x_mm - p.x_mm) * ux + (y_mm - p.y_mm) * uy
        return self.straight(distance, heading_deg=target, speed_mm_s=speed_mm_s)
