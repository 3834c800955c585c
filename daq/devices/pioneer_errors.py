"""What the Pioneer driver raises, and the robot's identity from its SYNC2 reply."""

from __future__ import annotations

from dataclasses import dataclass

from daq.errors import DeviceError

__all__ = ["LinkLost", "NoRobotResponding", "PioneerError", "PioneerTimeout", "RobotIdentity",
           "WrongRobot"]


@dataclass(frozen=True)
class RobotIdentity:
    """What the robot said in its SYNC2 reply."""

    name: str
    robot_class: str
    subclass: str


class PioneerError(DeviceError, RuntimeError):
    """The Pioneer did not do what was asked."""


class NoRobotResponding(PioneerError):
    """Nothing answered the SYNC handshake."""


class WrongRobot(PioneerError):
    """Something answered, but not as a supported Pioneer class/subclass."""


class LinkLost(PioneerError):
    """No SIP arrived within the link timeout, or the transport closed."""


class PioneerTimeout(PioneerError):
    """An expected packet or motion did not arrive in time."""
