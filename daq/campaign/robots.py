"""`LocalRobot`: the robot seam over the real device drivers on this machine.

The base is a `daq.devices.pioneer.Pioneer` on its URL; go-to and turn are closed-loop on its
fused odometry (`daq.localization.tracker`: gyro + encoders with the robot's calibration file),
driven by the package's one pilot (`daq.localization.pilot`) in the campaign frame, which the
robot's start pose fixes against odometry (`Frame`). The antenna servo and the RSSI reader are optional parts
behind two small protocols (`AntennaServo`, `RssiReader`), opened from their URLs.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

from daq.campaign.robot import (
    DeviceNotResponding,
    Interrupt,
    Robot,
    RobotError,
    RobotHealth,
    RobotLinkLost,
    RobotPose,
)
from daq.campaign.spec import RobotSpec
from daq.clock import Clock
from daq.geometry import PoseMm, wrap_deg
from daq.localization.pilot import Frame, Pilot, PilotConfig, PilotError
from daq.store.sample import RssiSample

log = logging.getLogger(__name__)

SETTLE_TOLERANCE_M = 0.03  # a robot at rest farther than this from its target corrects
PILOT_CONFIG = PilotConfig(rot_speed_deg_s=40.0, decel_mm_s2=200.0, approach_gain_per_s=3.0,
                           position_tolerance_mm=5.0,
                           angle_tolerance_deg=0.5, settle_tolerance_mm=SETTLE_TOLERANCE_M * 1000.0)
"""The pilot's constants for campaign moves: its control law, with centimetre tolerances."""
CONNECT_ATTEMPTS = 2  # a handshake cut short once (a busy link) is tried again
MAX_SEQ_GAP = 100_000  # a larger jump in sensor sequence numbers is a restart, not losses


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


class ServoPart:
    """`AntennaServo` over `daq.devices.servo.ServoController` (MAVLink 2)."""

    def __init__(self, url: str, calibration: Any, clock: Clock,
                 options: dict[str, Any] | None = None) -> None:
        from daq.devices.servo import ServoController, ServoError
        from daq.transport import TransportError

        try:
            self.controller = ServoController.open(url, calibration=calibration, clock=clock,
                                                   **(options or {}))
        except (ServoError, TransportError, OSError) as exc:
            raise DeviceNotResponding(f"the antenna servo at {url} does not answer: {exc}") from exc
        self.url = url

    def set_angle_deg(self, angle_deg: float) -> float | None:
        from daq.devices.servo import CalibrationError, LinkLost, ServoError

        try:
            self.controller.set_angle_deg(angle_deg)
        except LinkLost as exc:
            raise RobotLinkLost(str(exc)) from exc
        except (ServoError, CalibrationError) as exc:
            raise RobotError(f"antenna servo at {self.url}: {exc}") from exc
        return self.controller.output_angle_deg()

    def healthy(self) -> bool:
        from daq.devices.servo import LinkLost

        try:
            self.controller.check_link()
        except LinkLost:
            return False
        return True

    def close(self) -> None:
        self.controller.close()


class RssiPart:
    """`RssiReader` over a `daq.devices.rssi` backend, read by a background thread."""

    def __init__(self, source_spec: str, clock: Clock) -> None:
        from daq.devices.rssi import RssiSourceError, open_reader

        self.spec = source_spec
        self.clock = clock
        try:
            self.reader = open_reader(source_spec, clock=clock)
            self.reader.open()
        except (RssiSourceError, OSError) as exc:
            raise DeviceNotResponding(f"the RSSI source {source_spec} cannot be opened: "
                                      f"{exc}") from exc
        self._queue: deque[RssiSample] = deque()
        self._last_heard: tuple[int, float] | None = None
        self.error: str | None = None
        self._thread = clock.thread(self._run, name="rssi-reader")
        self._thread.start()

    def _lost_between(self, seq: int | None, t_s: float) -> None:
        """Lost samples for the sequence numbers skipped since the last heard packet (a sensor
        writes nothing for a packet it did not hear), at interpolated times."""
        last = self._last_heard
        if seq is not None:
            self._last_heard = (seq, t_s)
        if seq is None or last is None:
            return
        gap = (seq - last[0]) & 0xFFFFFFFF
        if gap <= 1 or gap > MAX_SEQ_GAP:
            return
        for k in range(1, gap):
            t = last[1] + (t_s - last[1]) * k / gap
            self._queue.append(RssiSample.lost_packet(t, (last[0] + k) & 0xFFFFFFFF))

    def _run(self) -> None:
        try:
            for reading in self.reader.samples():
                # the reader boundary: the one conversion to the run's sample record
                sample = reading.to_sample(self.clock.now())
                self._lost_between(sample.seq, sample.t_s)
                self._queue.append(sample)
        except Exception as exc:  # reported through healthy()
            self.error = f"{self.spec}: {exc}"

    def read(self) -> list[RssiSample]:
        out = []
        while self._queue:
            out.append(self._queue.popleft())
        return out

    def healthy(self) -> bool:
        return self.error is None and self._thread.is_alive()

    def close(self) -> None:
        try:
            self.reader.close()
        finally:
            self._thread.join(timeout=2.0)


def servo_table(robot: RobotSpec) -> Any:
    """The µs↔degree table of a robot's servo: its calibration file's `servo:` section, or a
    linear table spanning the campaign's servo range over 750..2250 µs."""
    from daq.devices.servo import NoServoSection, ServoCalibration

    if robot.calibration is not None:
        try:
            return ServoCalibration.load(robot.calibration)
        except NoServoSection:
            pass  # the file holds only other sections (odometry); a bad servo: section raises
    assert robot.servo is not None
    return ServoCalibration(((750.0, robot.servo.min_deg), (2250.0, robot.servo.max_deg)),
                            source=f"linear {robot.servo.min_deg:g}..{robot.servo.max_deg:g}°")


def rssi_source_spec(source: str, url: str) -> str:
    """The `daq.devices.rssi` source spec for a campaign's `rssi: {source, url}`."""
    if url.startswith("serial:"):
        url = url[len("serial:"):]
    return f"{source}:{url}"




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
        servo_url: str | None = None,
        servo_calibration: Any = None,
        rssi_url: str | None = None,
        start_xy_m: tuple[float, float] | None = None,
        start_heading_deg: float | None = None,
        link_timeout_s: float = 3.0,
        pioneer_options: dict[str, Any] | None = None,
        servo_options: dict[str, Any] | None = None,
    ) -> None:
        self.name = spec.name
        self.spec = spec
        self.clock = clock
        url = base_url or spec.base_url
        if url is None:
            raise RobotError(f"robot {spec.name}: no base URL (robots.{spec.name}.base.url)")
        self.base_url: str = url
        self.servo = servo
        self.rssi = rssi
        self.servo_url = servo_url or (spec.servo.url if spec.servo is not None else None)
        self.servo_calibration = servo_calibration
        self.rssi_url = rssi_url or spec.rssi_url
        self.rssi_source = spec.rssi_source
        self.start_xy_m = start_xy_m if start_xy_m is not None else spec.start_xy_m
        self.start_heading_deg = (start_heading_deg if start_heading_deg is not None
                                  else spec.start_heading_deg)
        self.link_timeout_s = link_timeout_s
        self.pioneer_options = dict(pioneer_options or {})
        self.servo_options = dict(servo_options or {})
        self.base: Any = None
        self.tracker: Any = None
        self._pose_time_s: float | None = None
        self._unsubscribe: list[Any] = []
        # odometry at connect is the start pose of the campaign frame
        self._frame: Frame | None = None

    # ---- lifecycle -----------------------------------------------------------------------
    def connect(self) -> None:
        from daq.devices.pioneer import Pioneer, PioneerError
        from daq.transport import TransportError

        if self.servo is None and self.servo_url is not None and self.servo_calibration is None:
            # a malformed table stops here, naming the file and the reason, before anything moves
            self.servo_calibration = servo_table(self.spec)
        for attempt in range(CONNECT_ATTEMPTS):
            try:
                self.base = Pioneer.open(self.base_url, clock=self.clock, **self.pioneer_options)
                break
            except (PioneerError, TransportError, OSError) as exc:
                if attempt + 1 == CONNECT_ATTEMPTS:
                    raise DeviceNotResponding(f"robot {self.name}: the base at {self.base_url} "
                                              f"does not answer: {exc}") from exc
                log.warning("%s: connecting to %s: %s; trying again", self.name,
                            self.base_url, exc)
        try:
            self.tracker = self._start_tracker()
        except Exception as exc:
            self.close()
            raise DeviceNotResponding(
                f"robot {self.name}: no odometry from the base at {self.base_url}: {exc}") from exc
        self._frame = self._frame_from(self.tracker.pose())
        try:
            if self.servo is None and self.servo_url is not None:
                calibration = self.servo_calibration
                if calibration is None:
                    calibration = servo_table(self.spec)
                self.servo = ServoPart(self.servo_url, calibration, self.clock,
                                       self.servo_options)
            if self.rssi is None and self.rssi_url is not None:
                self.rssi = RssiPart(rssi_source_spec(self.rssi_source, self.rssi_url),
                                     self.clock)
        except DeviceNotResponding as exc:
            self.close()
            raise DeviceNotResponding(f"robot {self.name}: {exc}") from exc

    def _start_tracker(self) -> Any:
        """Fused odometry (gyro + encoders, `daq.localization`) with the robot's calibration."""
        from daq.localization.calibration_file import OdometryCalibration, load_or_default
        from daq.localization.tracker import RobotTracker

        calibration = (load_or_default(self.spec.calibration) if self.spec.calibration
                       else OdometryCalibration())
        from daq.devices.events import EncoderTicks, Odometry

        tracker = RobotTracker(self.base, calibration, clock=self.clock)
        # subscribed after the tracker, so these run once it has taken the event
        self._unsubscribe = [self.base.subscribe(kind, self._on_odometry)
                             for kind in (EncoderTicks, Odometry)]
        tracker.wait_update()
        return tracker

    def close(self) -> None:
        self.stop()
        tracker = getattr(self, "tracker", None)
        if tracker is not None:
            tracker.close()
            self.tracker = None
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe = []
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
            "rssi_source": self.rssi_source if self.rssi is not None else None,
            "servo_url": self.servo_url, "rssi_url": self.rssi_url,
        }

    # ---- state -----------------------------------------------------------------------------
    def _require_base(self) -> Any:
        if self.base is None:
            raise RobotError(f"robot {self.name}: not connected")
        if getattr(self.base, "link_lost", False) or not getattr(self.base, "connected", True):
            raise RobotLinkLost(f"robot {self.name}: link to the base at {self.base_url} lost")
        return self.base

    def _on_odometry(self, _packet: Any, t_s: float) -> None:
        """After each odometry packet (the tracker has just taken it): note when it was valid."""
        self._pose_time_s = t_s

    def pose(self) -> RobotPose:
        """The fused pose in the campaign frame, stamped with the receive time of the packet
        that produced it (so samples can be placed between odometry updates)."""
        self._require_base()
        assert self._frame is not None and self.tracker is not None
        p = self._frame.from_odometry(self.tracker.pose())
        stamp = self._pose_time_s if self._pose_time_s is not None else self.clock.now()
        return RobotPose(p.x_mm / 1000.0, p.y_mm / 1000.0, wrap_deg(p.th_deg), stamp)

    def _frame_from(self, odometry: PoseMm) -> Frame:
        """The campaign frame: this odometry pose is the robot's start pose."""
        start = PoseMm(self.start_xy_m[0] * 1000.0, self.start_xy_m[1] * 1000.0,
                       self.start_heading_deg)
        return Frame(origin=odometry, start=start)

    def health(self) -> RobotHealth:
        base = self.base
        if base is None:
            return RobotHealth(None, False, False, "not connected")
        if getattr(base, "link_lost", False) or not getattr(base, "connected", True):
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
        if getattr(base, "link_lost", False) or not getattr(base, "connected", True):
            try:
                base.reconnect()
            except Exception as exc:
                log.warning("%s: reconnecting to %s failed: %s", self.name, self.base_url, exc)
                return False
            log.info("%s: reconnected to %s", self.name, self.base_url)
            try:
                self._restart_tracker()
            except Exception as exc:
                log.warning("%s: odometry after reconnecting: %s", self.name, exc)
                return False
        return self.health().link_ok

    def _restart_tracker(self) -> None:
        """New odometry streams after a reconnect, continuing from the last campaign-frame pose."""
        last = self.pose() if self.tracker is not None else None
        if self.tracker is not None:
            self.tracker.close()
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self.tracker = self._start_tracker()
        if last is not None:
            self.start_xy_m = last.xy_m
            self.start_heading_deg = last.heading_deg
        self._frame = self._frame_from(self.tracker.pose())

    # ---- motion ----------------------------------------------------------------------------
    def _pilot(self) -> Pilot:
        """The closed-loop pilot on the fused pose, in the campaign frame (mm)."""
        self._require_base()
        if self.tracker is None or self._frame is None:
            raise RobotError(f"robot {self.name}: not connected")
        return Pilot(self.base, self.tracker, PILOT_CONFIG, "fused", self._frame)

    def _motion(self, what: str, motion: Callable[[Pilot], bool]) -> bool:
        """Run one pilot motion; a lost link, a stall or a refused command is a RobotError."""
        from daq.devices.pioneer import PioneerError
        from daq.localization.tracker import TrackerTimeout
        from daq.transport import TransportError

        pilot = self._pilot()
        try:
            return motion(pilot)
        except PilotError as exc:
            self.stop()
            raise RobotError(f"robot {self.name}: {what}: {exc}") from exc
        except (PioneerError, TransportError, TrackerTimeout) as exc:
            self.stop()
            raise RobotLinkLost(f"robot {self.name}: base at {self.base_url}: {exc}") from exc

    def move_to(self, xy_m: tuple[float, float], speed_m_s: float, *,
                interrupt: Interrupt, allow_reverse: bool = True) -> bool:
        """Drive to `xy_m` with the pilot: face, straight, rest, and correct (up to twice, in
        reverse if need be) until within `SETTLE_TOLERANCE_M`."""
        ok = self._motion(f"going to {list(xy_m)}", lambda pilot: pilot.go_to(
            xy_m[0] * 1000.0, xy_m[1] * 1000.0, speed_m_s * 1000.0, interrupt=interrupt,
            allow_reverse=allow_reverse))
        if ok:
            pose = self.pose()
            log.info("%s at (%.3f, %.3f) m, %.1f°: %.3f m from the target", self.name,
                     pose.x_m, pose.y_m, pose.heading_deg, math.dist(pose.xy_m, xy_m))
        return ok

    def turn_to(self, heading_deg: float, *, interrupt: Interrupt) -> bool:
        """Turn in place the short way to `heading_deg` (campaign frame) with the pilot."""
        return self._motion(f"turning to {heading_deg:.1f}°",
                            lambda pilot: pilot.face(heading_deg, interrupt=interrupt))

    # ---- antenna and radio -------------------------------------------------------------------
    def point_antenna(self, servo_deg: float) -> float | None:
        if self.servo is None:
            return None
        return self.servo.set_angle_deg(servo_deg)

    def read_rssi(self) -> list[RssiSample]:
        if self.rssi is None:
            return []
        return self.rssi.read()
