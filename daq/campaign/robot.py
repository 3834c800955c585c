"""The robot seam: what the campaign runner needs of a robot (base + antenna servo + RSSI).

The runner sees only this interface, so a robot driven through the local device drivers
(`daq.campaign.robots.LocalRobot`) and one driven through a remote agent are interchangeable.
Positions are metres and headings degrees CCW in the campaign (floor plan) frame; times are
seconds of the run's clock.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from daq.errors import DeviceError
from daq.geometry import PoseM
from daq.store.sample import RssiSample

Interrupt = Callable[[], bool]
"""Polled during long actions; True means stop the robot now and return."""


class RobotError(DeviceError, RuntimeError):
    """A robot cannot do what was asked (device missing, link lost, refused command)."""


class DeviceNotResponding(RobotError):
    """A device did not answer when the run started; nothing has moved."""


class RobotLinkLost(RobotError):
    """A device stopped answering during the run."""


@dataclass(frozen=True)
class RobotPose(PoseM):
    """Where a robot believes it is (fused odometry): a `PoseM` (metres, degrees CCW) at `t_s`."""

    t_s: float


@dataclass(frozen=True)
class RobotHealth:
    """What the suspenders watch: battery (V, None if unknown), links, the stop button."""

    battery_v: float | None
    link_ok: bool
    stop_button: bool = False
    detail: str = ""


class Robot(abc.ABC):
    """A robot of the campaign. Implementations must make `stop()` safe to call at any time."""

    name: str

    @abc.abstractmethod
    def connect(self) -> None:
        """Open and check every device; raise `DeviceNotResponding` naming the device."""

    @abc.abstractmethod
    def pose(self) -> RobotPose:
        """The current fused pose estimate."""

    @abc.abstractmethod
    def move_to(self, xy_m: tuple[float, float], speed_m_s: float, *,
                interrupt: Interrupt, allow_reverse: bool = True) -> bool:
        """Drive to `xy_m` (straight line); True when reached, False if interrupted (stopped)."""

    @abc.abstractmethod
    def turn_to(self, heading_deg: float, *, interrupt: Interrupt) -> bool:
        """Turn in place to `heading_deg`; True when reached, False if interrupted (stopped)."""

    @abc.abstractmethod
    def point_antenna(self, servo_deg: float) -> float | None:
        """Set the antenna servo to `servo_deg` (robot frame); returns the angle reported back,
        or None when the robot has no servo."""

    @abc.abstractmethod
    def read_rssi(self) -> list[RssiSample]:
        """RSSI samples received since the previous call (empty for a robot without a reader)."""

    @abc.abstractmethod
    def health(self) -> RobotHealth:
        """Battery, link state and stop button."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop moving now. Never raises."""

    @abc.abstractmethod
    def close(self) -> None:
        """Stop and release every device. Never raises."""

    def recover(self) -> bool:
        """Try to re-establish lost links; True when the robot is usable again."""
        return self.health().link_ok

    def describe(self) -> dict[str, Any]:
        """Identity and device details for the start document."""
        return {"name": self.name}
