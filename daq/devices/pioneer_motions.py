"""Blocking motions of the Pioneer driver on the robot's own position control (MOVE, DHEAD),
done within ARIA's tolerances. A mixin of `daq.devices.pioneer.Pioneer`."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from daq.clock import Clock
from daq.devices.pioneer_errors import PioneerError, PioneerTimeout
from daq.devices.pioneer_odometry import Pose
from daq.protocols.p2os import Cmd, ConfigPacket, Sip
from daq.transport import Transport, TransportError

log = logging.getLogger("daq.devices.pioneer")

# ARIA accepts a MOVE as done within ArRobot::myMoveDoneDist and a heading within
# myHeadingDoneDiff: robot-side position control (ARCOS, MobileSim/AMRISim) may stop short.
MOVE_DONE_MM = 40.0
HEADING_DONE_DEG = 3.0
MOVE_CHUNK_MM = 30000.0  # MOVE takes an int16 argument
DHEAD_CHUNK_DEG = 150.0  # DHEAD turns the short way: keep each step under 180°
STUCK_S = 1.5  # at rest this long short of the target: the robot is not going to move


class PioneerMotions:
    """drive_distance, rotate and the wait for a motion to be done."""

    # the driver's state and methods the motions use (set and defined by `Pioneer`)
    transport: Transport
    clock: Clock
    config: ConfigPacket | None
    connected: bool
    link_lost: bool
    link_timeout_s: float
    move_done_mm: float
    heading_done_deg: float
    last_residual_mm: float | None
    last_residual_deg: float | None
    _setpoint: list[bytes] | None
    _max_velocity_mm_s: float | None
    _max_rot_velocity_deg_s: float | None

    if TYPE_CHECKING:
        @property
        def pose(self) -> Pose: ...
        @property
        def heading_continuous_deg(self) -> float: ...
        def _command(self, cmd: int, arg: int | None = None) -> None: ...
        def _check_usable(self) -> None: ...
        def _stop_motion(self) -> None: ...
        def wait_for(self, packet_type: type, timeout_s: float = 1.0,
                     after_s: float | None = None) -> Any: ...
        def set_limits(self, *, max_velocity_mm_s: float | None = None,
                       accel_mm_s2: float | None = None, decel_mm_s2: float | None = None,
                       max_rot_velocity_deg_s: float | None = None,
                       rot_accel_deg_s2: float | None = None,
                       rot_decel_deg_s2: float | None = None) -> None: ...

    def drive_distance(self, distance_mm: float, speed_mm_s: float = 300.0,
                       tolerance_mm: float | None = None) -> Pose:
        """Drive straight `distance_mm` (± mm) at up to `speed_mm_s`, blocking, then stop.

        As ARIA's move(): MOVE runs on the robot's own odometry (so host latency cannot
        overshoot it), SETV caps the speed for the motion, and the move is done when the
        odometry along the start heading is within `tolerance_mm` (default `move_done_mm`)
        and the wheels are at rest. Returns the pose then; `last_residual_mm` holds what was
        left to go (+: short of the target).
        """
        if speed_mm_s <= 0:
            raise ValueError(f"speed_mm_s must be > 0, got {speed_mm_s}")
        tolerance_mm = self.move_done_mm if tolerance_mm is None else float(tolerance_mm)
        self.last_residual_mm = None
        self._check_usable()
        self.wait_for(Sip, timeout_s=self.link_timeout_s)
        restore = self._max_velocity_mm_s
        self.set_limits(max_velocity_mm_s=speed_mm_s)
        try:
            remaining = float(distance_mm)
            while True:
                chunk = max(-MOVE_CHUNK_MM, min(MOVE_CHUNK_MM, remaining))
                start = self.pose
                heading = math.radians(start.th_deg)
                ux, uy = math.cos(heading), math.sin(heading)

                def progress(start: Pose = start, ux: float = ux, uy: float = uy) -> float:
                    p = self.pose
                    return (p.x_mm - start.x_mm) * ux + (p.y_mm - start.y_mm) * uy

                self._setpoint = None
                self._command(Cmd.MOVE, round(chunk))
                decel = float(self.config.trans_decel if self.config and self.config.trans_decel else 300)
                budget_s = 2.0 * (abs(chunk) / speed_mm_s + speed_mm_s / decel) + 5.0
                self._wait_motion_done(progress, chunk, tolerance_mm, budget_s, "mm")
                remaining -= progress()
                self.last_residual_mm = remaining
                if abs(remaining) <= tolerance_mm or abs(chunk) < MOVE_CHUNK_MM:
                    break
        finally:
            self._stop_if_possible()
            if restore is not None and self.connected and not self.link_lost:
                self.set_limits(max_velocity_mm_s=restore)
        return self.pose

    def rotate(self, delta_deg: float, rot_speed_deg_s: float = 30.0,
               tolerance_deg: float | None = None) -> Pose:
        """Turn in place by `delta_deg` (+ CCW, any size) at up to `rot_speed_deg_s`, then stop.

        Uses DHEAD in steps of at most 150° (DHEAD takes the short way round), SETRV for the
        rate, and waits until the accumulated heading is within `tolerance_deg` (default
        `heading_done_deg`) at rest; `last_residual_deg` holds what was left to turn.
        """
        if rot_speed_deg_s <= 0:
            raise ValueError(f"rot_speed_deg_s must be > 0, got {rot_speed_deg_s}")
        tolerance_deg = self.heading_done_deg if tolerance_deg is None else float(tolerance_deg)
        self.last_residual_deg = None
        self._check_usable()
        self.wait_for(Sip, timeout_s=self.link_timeout_s)
        restore = self._max_rot_velocity_deg_s
        self.set_limits(max_rot_velocity_deg_s=rot_speed_deg_s)
        goal = self.heading_continuous_deg + delta_deg
        try:
            while True:
                remaining = goal - self.heading_continuous_deg
                self.last_residual_deg = remaining
                if abs(remaining) <= tolerance_deg:
                    break
                chunk = max(-DHEAD_CHUNK_DEG, min(DHEAD_CHUNK_DEG, remaining))
                start = self.heading_continuous_deg

                def turned(start: float = start) -> float:
                    return self.heading_continuous_deg - start

                self._setpoint = None
                self._command(Cmd.DHEAD, round(chunk))
                decel = float(self.config.rot_decel if self.config and self.config.rot_decel else 100)
                budget_s = 2.0 * (abs(chunk) / rot_speed_deg_s + rot_speed_deg_s / decel) + 5.0
                self._wait_motion_done(turned, round(chunk), tolerance_deg, budget_s, "°")
                if abs(chunk) < DHEAD_CHUNK_DEG:
                    self.last_residual_deg = goal - self.heading_continuous_deg
                    break
        finally:
            self._stop_if_possible()
            if restore is not None and self.connected and not self.link_lost:
                self.set_limits(max_rot_velocity_deg_s=restore)
        return self.pose

    def _wait_motion_done(self, progress: Callable[[], float], target: float, tolerance: float,
                          budget_s: float, unit: str) -> None:
        """Block until `progress()` is within `tolerance` of `target` with the wheels at rest."""
        deadline = self.clock.now() + budget_s
        rest_since: float | None = None
        while True:
            sip = self.wait_for(Sip, timeout_s=self.link_timeout_s)
            assert isinstance(sip, Sip)
            now = self.clock.now()
            at_rest = sip.left_vel_mm_s == 0 and sip.right_vel_mm_s == 0
            off = target - progress()
            if at_rest and abs(off) <= tolerance:
                return
            rest_since = (rest_since or now) if at_rest else None
            if rest_since is not None and now - rest_since > STUCK_S:
                raise PioneerError(
                    f"robot stopped {off:+.1f} {unit} short of the target and does not move: motors "
                    f"disabled, stalled (stall flags {sip.left_stall}/{sip.right_stall}) or e-stopped?")
            if now > deadline:
                raise PioneerTimeout(f"motion of {target:+.1f} {unit} not done within {budget_s:.0f} s "
                                     f"({off:+.1f} {unit} to go)")

    def _stop_if_possible(self) -> None:
        if self.connected:
            try:
                self._stop_motion()
            except TransportError as exc:
                log.warning("could not send stop to %s: %s", self.transport.url, exc)
