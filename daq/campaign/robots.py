"""`LocalRobot`: the robot seam over the real device drivers on this machine.

The base is a `daq.devices.pioneer.Pioneer` on its URL; go-to and turn are closed-loop on its
odometry (a pure-pursuit style controller sending VEL/RVEL), transformed into the campaign
frame by the robot's start pose. The antenna servo and the RSSI reader are optional parts
behind two small protocols (`AntennaServo`, `RssiReader`), opened from their URLs.
"""

from __future__ import annotations

import math
import threading
from typing import Any, Protocol

from daq.campaign.robot import (
    DeviceNotResponding,
    Interrupt,
    Robot,
    RobotError,
    RobotHealth,
    RobotLinkLost,
    RobotPose,
    RssiSample,
)
from daq.campaign.spec import RobotSpec
from daq.clock import Clock

CONTROL_PERIOD_S = 0.05
POSITION_TOLERANCE_M = 0.01
HEADING_TOLERANCE_DEG = 0.5
MAX_ROT_SPEED_DEG_S = 40.0
ROT_GAIN_PER_S = 2.0  # rotational velocity per degree of heading error (deg/s per deg)
DECEL_M_S2 = 0.3      # planned deceleration towards a target
REVERSE_LIMIT_M = 1.5  # targets behind the robot closer than this are reached in reverse


class AntennaServo(Protocol):
    """An antenna servo: set an angle (degrees, robot frame) and read it back."""

    def set_angle_deg(self, angle_deg: float) -> float | None: ...
    def healthy(self) -> bool: ...
    def close(self) -> None: ...


class RssiReader(Protocol):
    """A source of RSSI samples; `read()` returns what arrived since the last call."""

    def read(self) -> list[RssiSample]: ...
    def healthy(self) -> bool: ...
    def close(self) -> None: ...


def wrap_deg(angle_deg: float) -> float:
    a = math.fmod(angle_deg, 360.0)
    if a <= -180.0:
        a += 360.0
    elif a > 180.0:
        a -= 360.0
    return a


class LocalRobot(Robot):
    """A robot whose devices are reached from this process through the real drivers."""

    def __init__(
        self,
        spec: RobotSpec,
        *,
        clock: Clock,
        base_url: str | None = None,
        servo: AntennaServo | None = None,
        rssi: RssiReader | None = None,
        start_xy_m: tuple[float, float] | None = None,
        start_heading_deg: float | None = None,
        link_timeout_s: float = 3.0,
        pioneer_options: dict[str, Any] | None = None,
    ) -> None:
        self.name = spec.name
        self.spec = spec
        self.clock = clock
        self.base_url = base_url or spec.base_url
        if self.base_url is None:
            raise RobotError(f"robot {spec.name}: no base URL (robots.{spec.name}.base.url)")
        self.servo = servo
        self.rssi = rssi
        self.start_xy_m = start_xy_m if start_xy_m is not None else spec.start_xy_m
        self.start_heading_deg = (start_heading_deg if start_heading_deg is not None
                                  else spec.start_heading_deg)
        self.link_timeout_s = link_timeout_s
        self.pioneer_options = dict(pioneer_options or {})
        self.base: Any = None
        self._origin: tuple[float, float, float] | None = None  # odometry at connect (mm, mm, deg)
        self._lock = threading.Lock()

    # ---- lifecycle -----------------------------------------------------------------------
    def connect(self) -> None:
        from daq.devices.pioneer import Pioneer, PioneerError
        from daq.transport import TransportError

        try:
            self.base = Pioneer.open(self.base_url, clock=self.clock, **self.pioneer_options)
        except (PioneerError, TransportError, OSError) as exc:
            raise DeviceNotResponding(
                f"robot {self.name}: the base at {self.base_url} does not answer: {exc}") from exc
        pose = self.base.pose
        self._origin = (pose.x_mm, pose.y_mm, pose.th_deg)

    def close(self) -> None:
        self.stop()
        for part in (self.servo, self.rssi):
            if part is not None:
                try:
                    part.close()
                except Exception:  # closing must never raise
                    pass
        if self.base is not None:
            try:
                self.base.close()
            except Exception:
                pass
            self.base = None

    def stop(self) -> None:
        base = self.base
        if base is None:
            return
        try:
            base.stop()
        except Exception:  # a lost link cannot take the stop; the robot's watchdog will
            pass

    def describe(self) -> dict[str, Any]:
        identity = getattr(self.base, "identity", None)
        return {
            "name": self.name, "role": self.spec.role, "base_url": self.base_url,
            "identity": None if identity is None else {
                "name": identity.name, "robot_class": identity.robot_class,
                "subclass": identity.subclass},
            "start_xy_m": list(self.start_xy_m), "start_heading_deg": self.start_heading_deg,
            "antenna": self.spec.antenna.__dict__,
            "servo": self.spec.servo.__dict__ if self.spec.servo else None,
            "rssi_source": self.spec.rssi_source if self.rssi is not None else None,
        }

    # ---- state -----------------------------------------------------------------------------
    def _require_base(self) -> Any:
        if self.base is None:
            raise RobotError(f"robot {self.name}: not connected")
        if getattr(self.base, "link_lost", False):
            raise RobotLinkLost(f"robot {self.name}: link to the base at {self.base_url} lost")
        return self.base

    def pose(self) -> RobotPose:
        base = self._require_base()
        assert self._origin is not None
        p = base.pose
        ox, oy, oth = self._origin
        # odometry displacement since connect, rotated into the campaign frame
        rot = math.radians(self.start_heading_deg - oth)
        dx, dy = p.x_mm - ox, p.y_mm - oy
        x = self.start_xy_m[0] + (math.cos(rot) * dx - math.sin(rot) * dy) / 1000.0
        y = self.start_xy_m[1] + (math.sin(rot) * dx + math.cos(rot) * dy) / 1000.0
        heading = wrap_deg(self.start_heading_deg + p.th_deg - oth)
        return RobotPose(x, y, heading, self.clock.now())

    def health(self) -> RobotHealth:
        base = self.base
        if base is None:
            return RobotHealth(None, False, False, "not connected")
        if getattr(base, "link_lost", False):
            return RobotHealth(None, False, False, f"base {self.base_url} silent")
        latest = base.latest_sip
        stop_button = bool(latest is not None and getattr(latest, "stop_button", False))
        for part, what in ((self.servo, "servo"), (self.rssi, "rssi")):
            if part is not None and not part.healthy():
                return RobotHealth(base.battery_v, False, stop_button, f"{what} silent")
        return RobotHealth(base.battery_v, True, stop_button)

    def recover(self) -> bool:
        base = self.base
        if base is None:
            return False
        if getattr(base, "link_lost", False):
            try:
                base.reconnect()
            except Exception:
                return False
        return self.health().link_ok

    # ---- motion ----------------------------------------------------------------------------
    def _command(self, velocity_m_s: float, rot_velocity_deg_s: float) -> None:
        base = self._require_base()
        base.set_velocity(velocity_m_s * 1000.0, rot_velocity_deg_s)

    def move_to(self, xy_m: tuple[float, float], speed_m_s: float, *,
                interrupt: Interrupt, allow_reverse: bool = True) -> bool:
        pose = self.pose()
        distance = math.dist(pose.xy_m, xy_m)
        if distance <= POSITION_TOLERANCE_M:
            return True
        bearing = math.degrees(math.atan2(xy_m[1] - pose.y_m, xy_m[0] - pose.x_m))
        reverse = (allow_reverse and distance < REVERSE_LIMIT_M
                   and abs(wrap_deg(bearing - pose.heading_deg)) > 100.0)
        budget_s = 3.0 * distance / speed_m_s + 30.0
        deadline = self.clock.now() + budget_s
        try:
            while True:
                if interrupt():
                    self.stop()
                    return False
                pose = self.pose()
                dx, dy = xy_m[0] - pose.x_m, xy_m[1] - pose.y_m
                distance = math.hypot(dx, dy)
                bearing = math.degrees(math.atan2(dy, dx))
                drive_heading = wrap_deg(bearing + 180.0) if reverse else bearing
                error = wrap_deg(drive_heading - pose.heading_deg)
                # along-track distance left (negative: overshot)
                along = distance * math.cos(math.radians(error))
                if distance <= POSITION_TOLERANCE_M or along <= 0.0:
                    self.stop()
                    return True
                if self.clock.now() > deadline:
                    self.stop()
                    raise RobotError(f"robot {self.name}: did not reach {list(xy_m)} in "
                                     f"{budget_s:.0f} s (stalled or blocked?)")
                rot = max(-MAX_ROT_SPEED_DEG_S, min(MAX_ROT_SPEED_DEG_S, ROT_GAIN_PER_S * error))
                if abs(error) > 20.0 and distance > 0.05:
                    velocity = 0.0  # turn towards the target first
                else:
                    velocity = min(speed_m_s, max(0.02, math.sqrt(2 * DECEL_M_S2 * along)))
                    if distance < 0.05:
                        rot = 0.0
                self._command(-velocity if reverse else velocity, rot)
                self.clock.sleep(CONTROL_PERIOD_S)
        except BaseException:
            self.stop()
            raise

    def turn_to(self, heading_deg: float, *, interrupt: Interrupt) -> bool:
        deadline = self.clock.now() + 30.0
        try:
            while True:
                if interrupt():
                    self.stop()
                    return False
                error = wrap_deg(heading_deg - self.pose().heading_deg)
                if abs(error) <= HEADING_TOLERANCE_DEG:
                    self.stop()
                    return True
                if self.clock.now() > deadline:
                    self.stop()
                    raise RobotError(f"robot {self.name}: did not turn to {heading_deg:.1f}° in "
                                     f"30 s (stalled?)")
                rot = max(-MAX_ROT_SPEED_DEG_S, min(MAX_ROT_SPEED_DEG_S, ROT_GAIN_PER_S * error))
                if abs(rot) < 3.0:
                    rot = math.copysign(3.0, error)
                self._command(0.0, rot)
                self.clock.sleep(CONTROL_PERIOD_S)
        except BaseException:
            self.stop()
            raise

    # ---- antenna and radio -------------------------------------------------------------------
    def point_antenna(self, servo_deg: float) -> float | None:
        if self.servo is None:
            return None
        return self.servo.set_angle_deg(servo_deg)

    def read_rssi(self) -> list[RssiSample]:
        if self.rssi is None:
            return []
        return self.rssi.read()
