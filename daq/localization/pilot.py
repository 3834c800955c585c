"""The closed-loop pilot: go-to, straights that hold a line, turns to a heading, on the toolkit's
own pose. The one host-side motion controller of the package.

Who moves how:

- The calibration procedures (`daq.localization.procedures`) and the campaign's robots
  (`daq.campaign.robots.LocalRobot`, also behind a robot agent) drive with this pilot, on the
  tracker's pose (gyro + encoders): the pose the run records is the pose the motion closed on,
  a move can be interrupted between odometry updates, and UMBmark measures the odometry a real
  run uses (docs/guide/calibration.md#check).
- The driver's own motions (`Pioneer.drive_distance`, `Pioneer.rotate`, `daq pioneer drive`)
  run on the robot's position control (MOVE, DHEAD, as ARIA's `ArRobot::move` and
  `setDeltaHeading`): one command, closed on the controller's odometry without host latency, done
  within ARIA's tolerances. The driver sits below `localization` and cannot use the tracker.

The control law: commands are VEL (mm/s) and RVEL (°/s, whole degrees on the wire), recomputed on
every odometry update (10 Hz). Speeds follow a v = √(2·a·d) profile with a planning deceleration
below the controller's, so the stop lands on the target; a straight steers back onto the line
through its start point (cross-track correction); `go_to` faces the target, drives the straight,
comes to rest and corrects up to `max_corrections` times while farther than
`settle_tolerance_mm`, in reverse for a near target behind. The tolerances differ per use
through `PilotConfig` (calibration stops within millimetres, campaigns settle within 3 cm); the
law does not. Every motion takes an `interrupt` callable, polled at each update: True stops the
robot and the motion returns False. Poses are in the pilot's `Frame` (a fixed rigid offset from
odometry: the campaign's floor-plan frame, or odometry itself).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from daq.errors import DeviceError
from daq.geometry import wrap_deg
from daq.localization.odometry import Pose2D
from daq.localization.tracker import RobotTracker, scaled_timeout_s

log = logging.getLogger(__name__)

Interrupt = Callable[[], bool]
"""Polled at every odometry update during a motion; True: stop now, the motion returns False."""


def never() -> bool:
    """The interrupt of a motion nobody interrupts."""
    return False


class PilotError(DeviceError, RuntimeError):
    """A move that could not be completed (timeout, stall)."""


@dataclass(frozen=True)
class PilotConfig:
    """Speeds (mm/s, °/s), planning decelerations (mm/s², °/s²), gains (1/s), tolerances (mm, °).

    `position_tolerance_mm` / `angle_tolerance_deg`: where a straight / turn stops commanding;
    `settle_tolerance_mm`: how far from its target `go_to` may come to rest before it corrects
    (at most `max_corrections` times); targets closer than `reverse_limit_mm` and more than
    `reverse_beyond_deg` off the heading are reached in reverse; a target closer than
    `align_beyond_mm` is approached along the present heading (forward or back) without a turn."""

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
    settle_tolerance_mm: float = 10.0
    max_corrections: int = 2
    reverse_limit_mm: float = 1500.0
    reverse_beyond_deg: float = 100.0
    align_beyond_mm: float = 50.0
    latency_s: float = 0.1
    settle_timeout_s: float = 6.0

    def __post_init__(self) -> None:
        for name in ("speed_mm_s", "rot_speed_deg_s", "min_speed_mm_s", "min_rot_speed_deg_s",
                     "decel_mm_s2", "rot_decel_deg_s2", "position_tolerance_mm",
                     "angle_tolerance_deg", "settle_tolerance_mm", "settle_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"pilot {name} must be > 0, got {getattr(self, name)}")
        if self.max_corrections < 0:
            raise ValueError(f"pilot max_corrections must be >= 0, got {self.max_corrections}")


@dataclass(frozen=True)
class Frame:
    """A rigid offset from odometry (mm, continuous degrees) to the pilot's frame: odometry pose
    `origin` is pose `start` of the frame (the identity by default)."""

    origin: Pose2D = Pose2D()
    start: Pose2D = Pose2D()

    def from_odometry(self, odometry: Pose2D) -> Pose2D:
        """An odometry pose in this frame (the heading stays continuous)."""
        return self.start.compose(odometry.relative_to(self.origin))


class Pilot:
    """Moves a robot (Pioneer driver) on the pose of a RobotTracker (`source` "encoder" or
    "fused"), in `frame`."""

    def __init__(self, robot: Any, tracker: RobotTracker, config: PilotConfig = PilotConfig(),
                 source: str = "encoder", frame: Frame = Frame()) -> None:
        if source not in ("encoder", "fused"):
            raise ValueError(f"pilot source must be 'encoder' or 'fused', got {source!r}")
        self.robot = robot
        self.tracker = tracker
        self.config = config
        self.source = source
        self.frame = frame

    @property
    def pose(self) -> Pose2D:
        """The pose in the pilot's frame (mm, continuous degrees)."""
        return self.frame.from_odometry(self.tracker.pose(self.source))

    def _command(self, velocity_mm_s: float, rot_velocity_deg_s: float) -> None:
        self.tracker.set_command(velocity_mm_s, rot_velocity_deg_s)
        self.robot.set_velocity(velocity_mm_s, rot_velocity_deg_s)

    def _halt(self) -> None:
        """Zero velocity without waiting (a motion cut short or failing)."""
        try:
            self._command(0.0, 0.0)
        except Exception:  # the link may be what failed; the robot's watchdog stops it then
            log.debug("could not command zero velocity", exc_info=True)

    def stop(self, *, interrupt: Interrupt = never) -> bool:
        """Command zero velocity and wait until the wheels are still (three updates at rest);
        False if interrupted first."""
        self._command(0.0, 0.0)
        clock = self.tracker.clock
        deadline = clock.now() + scaled_timeout_s(clock, self.config.settle_timeout_s)
        still = 0
        while still < 3:
            if interrupt():
                return False
            self.tracker.wait_update()
            still = still + 1 if self.tracker.at_rest else 0
            if clock.now() > deadline:
                raise PilotError(f"the robot did not come to rest within "
                                 f"{self.config.settle_timeout_s:.0f} s")
        return True

    def rest(self, duration_s: float) -> Pose2D:
        """Stand still for `duration_s` seconds (after stopping); the pose then."""
        self.stop()
        clock = self.tracker.clock
        end = clock.now() + duration_s
        while clock.now() < end:
            self.tracker.wait_update()
        return self.pose

    def _guarded(self, motion: Callable[[], bool], interrupt: Interrupt) -> bool:
        """Run a control loop; the robot is told to stop when it is interrupted (False) or raises,
        and waited for at rest when it finished."""
        try:
            if not motion():
                self._halt()
                return False
        except BaseException:
            self._halt()
            raise
        return self.stop(interrupt=interrupt)

    def _timeout(self, nominal_s: float) -> float:
        return scaled_timeout_s(self.tracker.clock, 3.0 * nominal_s + 15.0)

    def straight(self, distance_mm: float, heading_deg: float | None = None,
                 speed_mm_s: float | None = None, *, interrupt: Interrupt = never) -> bool:
        """Drive `distance_mm` (negative: reverse) along `heading_deg` (default: the present one),
        holding the line through the start point; stops, waits for rest and returns True
        (False: interrupted, the robot told to stop)."""
        return self._guarded(
            lambda: self._straight(distance_mm, heading_deg, speed_mm_s, interrupt), interrupt)

    def _straight(self, distance_mm: float, heading_deg: float | None, speed_mm_s: float | None,
                  interrupt: Interrupt) -> bool:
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
            if interrupt():
                return False
            self.tracker.wait_update()
            p = self.pose
            dx, dy = p.x_mm - start.x_mm, p.y_mm - start.y_mm
            along = sign * (dx * ux + dy * uy)
            cross = -dx * uy + dy * ux
            remaining = length - along - abs(v_cmd) * c.latency_s
            if length - along <= c.position_tolerance_mm or remaining <= 0.0:
                return True
            if clock.now() > deadline:
                raise PilotError(f"straight of {distance_mm:.0f} mm not finished in time "
                                 f"({along:.0f} mm done): stalled?")
            v = min(v_max, math.sqrt(2.0 * c.decel_mm_s2 * remaining),
                    c.approach_gain_per_s * remaining)
            v = max(v, c.min_speed_mm_s)
            correction = math.degrees(math.atan2(cross, c.cross_track_lookahead_mm))
            desired = h - sign * correction
            omega = c.heading_gain_per_s * wrap_deg(desired - p.th_deg)
            omega = max(-c.max_correction_deg_s, min(c.max_correction_deg_s, omega))
            v_cmd = sign * v
            self._command(v_cmd, omega)

    def turn_to(self, heading_deg: float, rot_speed_deg_s: float | None = None, *,
                interrupt: Interrupt = never) -> bool:
        """Turn in place to the continuous heading `heading_deg` (not wrapped: +720 is two turns);
        an overshoot beyond twice the tolerance is taken back at creep speed (twice at most).
        True when done, False if interrupted."""
        if not self._turn_once(heading_deg, rot_speed_deg_s, must_finish=True, interrupt=interrupt):
            return False
        for _ in range(2):
            if abs(heading_deg - self.pose.th_deg) <= 2.0 * self.config.angle_tolerance_deg:
                break
            if not self._turn_once(heading_deg, self.config.min_rot_speed_deg_s * 2.0,
                                   must_finish=False, interrupt=interrupt):
                return False
        return True

    def _turn_once(self, heading_deg: float, rot_speed_deg_s: float | None, *, must_finish: bool,
                   interrupt: Interrupt) -> bool:
        """One turn towards `heading_deg`, then rest; a correction (`must_finish` False) that
        cannot converge in its time (a heading drifting faster than the creep speed) stops where
        it is."""
        return self._guarded(
            lambda: self._turn_loop(heading_deg, rot_speed_deg_s, must_finish, interrupt),
            interrupt)

    def _turn_loop(self, heading_deg: float, rot_speed_deg_s: float | None, must_finish: bool,
                   interrupt: Interrupt) -> bool:
        c = self.config
        w_max = rot_speed_deg_s or c.rot_speed_deg_s
        clock = self.tracker.clock
        start = self.pose.th_deg
        deadline = clock.now() + self._timeout(abs(heading_deg - start) / w_max)
        w_cmd = 0.0
        while True:
            if interrupt():
                return False
            self.tracker.wait_update()
            err = heading_deg - self.pose.th_deg
            remaining = abs(err) - abs(w_cmd) * c.latency_s
            if (abs(err) <= c.angle_tolerance_deg or remaining <= 0.0
                    or (w_cmd != 0.0 and math.copysign(1.0, err) != math.copysign(1.0, w_cmd))):
                return True
            if clock.now() > deadline:
                if not must_finish:
                    return True
                raise PilotError(f"turn to {heading_deg:.1f}° not finished in time "
                                 f"(at {self.pose.th_deg:.1f}°): stalled?")
            w = min(w_max, math.sqrt(2.0 * c.rot_decel_deg_s2 * remaining),
                    c.approach_gain_per_s * remaining)
            w = max(w, c.min_rot_speed_deg_s)
            w_cmd = math.copysign(w, err)
            self._command(0.0, w_cmd)

    def turn_by(self, delta_deg: float, rot_speed_deg_s: float | None = None, *,
                interrupt: Interrupt = never) -> bool:
        """Turn in place by `delta_deg` (CCW positive; several turns allowed)."""
        return self.turn_to(self.pose.th_deg + delta_deg, rot_speed_deg_s, interrupt=interrupt)

    def face(self, heading_deg: float, *, interrupt: Interrupt = never) -> bool:
        """Turn the short way to the (wrapped) heading `heading_deg`."""
        here = self.pose.th_deg
        return self.turn_to(here + wrap_deg(heading_deg - here), interrupt=interrupt)

    def go_to(self, x_mm: float, y_mm: float, speed_mm_s: float | None = None, *,
              interrupt: Interrupt = never, allow_reverse: bool = True) -> bool:
        """Reach the point: face it (its back to it for a near target behind, when
        `allow_reverse`), drive a straight to it, rest, and correct while farther than
        `settle_tolerance_mm` (corrections may reverse). True when done (a residual left after
        the last correction is logged), False if interrupted."""
        c = self.config
        residual = math.inf
        for attempt in range(1 + c.max_corrections):
            if not self._approach(x_mm, y_mm, speed_mm_s, allow_reverse or attempt > 0, interrupt):
                return False
            p = self.pose
            before, residual = residual, math.hypot(x_mm - p.x_mm, y_mm - p.y_mm)
            if residual <= c.settle_tolerance_mm:
                return True
            if residual >= before:
                break  # off to the side of a near target: a correction along the heading cannot help
        log.warning("stopped %.0f mm from (%.0f, %.0f) mm after corrections", residual,
                    x_mm, y_mm)
        return True

    def _approach(self, x_mm: float, y_mm: float, speed_mm_s: float | None, reverse_ok: bool,
                  interrupt: Interrupt) -> bool:
        """One face-and-straight towards the point; the robot at rest after it."""
        c = self.config
        p = self.pose
        distance = math.hypot(x_mm - p.x_mm, y_mm - p.y_mm)
        if distance <= c.position_tolerance_mm:
            return True
        if distance < c.align_beyond_mm:
            along = ((x_mm - p.x_mm) * math.cos(math.radians(p.th_deg))
                     + (y_mm - p.y_mm) * math.sin(math.radians(p.th_deg)))
            if along < 0.0 and not reverse_ok:
                return True  # just past it, on a leg that must not back up
            return self.straight(along, speed_mm_s=speed_mm_s, interrupt=interrupt)
        off = wrap_deg(self._drive_heading(p, x_mm, y_mm, reverse_ok) - p.th_deg)
        if abs(off) > c.angle_tolerance_deg and not self.turn_to(p.th_deg + off,
                                                                 interrupt=interrupt):
            return False
        p = self.pose
        h = p.th_deg + wrap_deg(self._drive_heading(p, x_mm, y_mm, reverse_ok) - p.th_deg)
        # the target's distance along the robot's facing: negative (reverse) when behind it
        along = ((x_mm - p.x_mm) * math.cos(math.radians(h))
                 + (y_mm - p.y_mm) * math.sin(math.radians(h)))
        return self.straight(along, heading_deg=h, speed_mm_s=speed_mm_s, interrupt=interrupt)

    def _drive_heading(self, p: Pose2D, x_mm: float, y_mm: float, reverse_ok: bool) -> float:
        """The heading to face for the point: its bearing, or the opposite for a near point
        behind (reached in reverse)."""
        c = self.config
        bearing = math.degrees(math.atan2(y_mm - p.y_mm, x_mm - p.x_mm))
        near = math.hypot(x_mm - p.x_mm, y_mm - p.y_mm) < c.reverse_limit_mm
        if reverse_ok and near and abs(wrap_deg(bearing - p.th_deg)) > c.reverse_beyond_deg:
            return bearing + 180.0
        return bearing
