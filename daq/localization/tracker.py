"""Feeds a FusionFilter from a connected Pioneer driver's packet stream and wakes waiting pilots.

Mode A (GyroType 1): ENCODER 2 and GYRO 1 are requested; every ENCODERpac (after each SIP) is one
filter update. Mode B (GyroType 2): every SIP pose (firmware-fused) is one update; encoder packets,
if the controller sends them, still feed the encoder-only pose.
"""

from __future__ import annotations

from typing import Any

from daq.clock import Clock
from daq.devices.events import EncoderTicks, GyroReadings, LinkState, Odometry
from daq.errors import DeviceError
from daq.geometry import wrap_deg
from daq.localization.calibration_file import OdometryCalibration
from daq.localization.fusion import (
    MODE_CLIENT,
    MODE_FIRMWARE,
    FusionConfig,
    FusionFilter,
    mode_for_gyro_type,
)
from daq.localization.odometry import Pose2D

MIN_REAL_TIMEOUT_S = 2.0
"""A sped-up clock still waits at least this long in real seconds (a busy host stalls threads)."""


def scaled_timeout_s(clock: Clock, timeout_s: float) -> float:
    """`timeout_s` clock seconds, but never less than MIN_REAL_TIMEOUT_S of real time."""
    return clock.timeout_s(timeout_s, min_real_s=MIN_REAL_TIMEOUT_S)


GYRO_PACKET_FULL = 80
"""A GYROpac this long means the controller's buffer filled (the host fell behind): readings lost."""


class TrackerTimeout(DeviceError, RuntimeError):
    """No odometry update arrived in time."""


class RobotTracker:
    """Pose of a robot from its packets; thread-safe; `wait_update` blocks until the next update."""

    def __init__(
        self,
        robot: Any,
        calibration: OdometryCalibration,
        *,
        config: FusionConfig = FusionConfig(),
        mode: str | None = None,
        clock: Clock | None = None,
        update_timeout_s: float = 2.0,
    ) -> None:
        self.robot = robot
        self.clock: Clock = clock or robot.clock
        cfg = getattr(robot, "config", None)
        self.gyro_type = getattr(cfg, "gyro_type", None)
        self.mode = mode or mode_for_gyro_type(self.gyro_type)
        cycle_ms = getattr(cfg, "sip_cycle_ms", 0) or 100
        self.filter = FusionFilter(calibration, config, self.mode, cycle_s=cycle_ms / 1000.0)
        self.update_timeout_s = update_timeout_s
        self._cond = self.clock.condition()
        self._seq = 0
        self._unsubscribe = [
            robot.subscribe(EncoderTicks, self._on_encoder),
            robot.subscribe(GyroReadings, self._on_gyro),
            robot.subscribe(Odometry, self._on_sip),
        ]
        self._link_error: BaseException | None = None
        self.gyro_overflows = 0
        self._encoder_packets = 0
        self.gyro_packet_sizes: dict[int, int] = {}
        self._unsubscribe.append(robot.subscribe(LinkState, self._on_link_state))
        robot.request_encoder_packets(True)
        if self.mode == MODE_CLIENT:
            robot.request_gyro_packets(True)

    def close(self) -> None:
        """Stop listening (packet requests are left as they are)."""
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe = []

    # --- packet callbacks (reader thread) --------------------------------------------------

    def _on_link_state(self, state: LinkState, _t_s: float) -> None:
        with self._cond:
            self._link_error = (None if state.up
                                else ConnectionError(f"link to the robot lost: {state.reason}"))
            self._cond.notify_all()

    def _on_encoder(self, packet: EncoderTicks, t_s: float) -> None:
        with self._cond:
            self._encoder_packets += 1
            self.filter.on_encoder(packet.left_ticks, packet.right_ticks, t_s)
            if self.mode == MODE_CLIENT:
                self._seq += 1
                self._cond.notify_all()

    def _on_gyro(self, packet: GyroReadings, t_s: float) -> None:
        with self._cond:
            self.filter.on_gyro(packet.readings, t_s)
            self.gyro_packet_sizes[len(packet.readings)] = self.gyro_packet_sizes.get(len(packet.readings), 0) + 1
            if len(packet.readings) >= GYRO_PACKET_FULL:
                self.gyro_overflows += 1

    def _on_sip(self, odometry: Odometry, t_s: float) -> None:
        if self.mode != MODE_FIRMWARE:
            return
        with self._cond:
            self.filter.on_firmware_pose(odometry.x_mm, odometry.y_mm,
                                         wrap_deg(odometry.heading_deg), t_s)
            self._seq += 1
            self._cond.notify_all()

    # --- queries ---------------------------------------------------------------------------

    def wait_update(self, timeout_s: float | None = None) -> int:
        """Block until the next odometry update (clock seconds); returns its sequence number."""
        timeout = scaled_timeout_s(self.clock, self.update_timeout_s if timeout_s is None else timeout_s)
        deadline = self.clock.now() + timeout
        with self._cond:
            start = self._seq
            while self._seq == start:
                if self._link_error is not None:
                    raise TrackerTimeout(f"no odometry: {self._link_error}")
                remaining = deadline - self.clock.now()
                if remaining <= 0:
                    what = "ENCODERpac (ENCODER #19)" if self.mode == MODE_CLIENT else "SIP"
                    raise TrackerTimeout(
                        f"no {what} from the robot on {getattr(self.robot.transport, 'url', '?')} "
                        f"within {timeout:.1f} s: is the link up and does the controller send them?"
                    )
                self._cond.wait(self.clock.poll_s(remaining, max_real_s=0.05))
            return self._seq

    def pose(self, source: str = "fused") -> Pose2D:
        """Fused pose, or `source="encoder"` for encoder-only odometry (mm, continuous degrees).

        With firmware fusion the encoder pose comes from ENCODERpac when the controller sends them,
        else from the SIP pose (then calibrate with firmware gyro fusion off, GYRO #58 arg 0)."""
        with self._cond:
            if source == "encoder" and (self.mode == MODE_CLIENT or self._encoder_packets > 0):
                return self.filter.encoder.pose
            return self.filter.pose

    @property
    def at_rest(self) -> bool:
        with self._cond:
            return self.filter.at_rest

    def set_command(self, velocity_mm_s: float, rot_velocity_deg_s: float) -> None:
        with self._cond:
            self.filter.set_command(velocity_mm_s, rot_velocity_deg_s)

    def reset_pose(self, pose: Pose2D = Pose2D(), reason: str = "checkpoint") -> None:
        """Re-anchor fused and encoder pose (the campaign runner's checkpoint hook)."""
        with self._cond:
            self.filter.reset_pose(pose, self.clock.now(), reason)

    def reset_position(self, x_mm: float, y_mm: float, reason: str = "position checkpoint") -> None:
        """Re-anchor the position only; heading and its drift budget are kept."""
        with self._cond:
            self.filter.reset_position(x_mm, y_mm, self.clock.now(), reason)

    def set_calibration(self, calibration: OdometryCalibration) -> None:
        """Switch to new calibration values; pose and tick baseline are kept."""
        with self._cond:
            self.filter.calibration = calibration
            self.filter.encoder = self.filter.encoder.with_geometry(calibration.geometry)

    def set_bias(self, bias_counts: float, n_readings: float = 1200.0) -> None:
        """Adopt a bias (counts) measured over `n_readings` at rest."""
        with self._cond:
            self.filter.set_bias(bias_counts, n_readings)

    def start_gyro_log(self) -> int:
        """Start (or continue) logging raw gyro readings; returns the current log position."""
        with self._cond:
            self.filter.log_gyro = True
            return len(self.filter.gyro_log)

    def gyro_log(self, start: int = 0) -> list[tuple[float, int, int]]:
        """(t_s, counts, temperature) since log position `start`."""
        with self._cond:
            return list(self.filter.gyro_log[start:])
