"""Typed events a robot base publishes, in the toolkit's units: what the layers above
(localization, campaign) subscribe to instead of wire packets.

Each event carries `t_s`, the receive time on the driver's clock. Headings are continuous
(accumulated across turns, not wrapped), positions in mm from the start-up origin.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["EncoderTicks", "GyroReadings", "LinkState", "Odometry", "TruePose"]


@dataclass(frozen=True, slots=True)
class Odometry:
    """The controller's odometry and state from one SIP."""

    t_s: float
    x_mm: float
    y_mm: float
    heading_deg: float  # continuous, CCW positive
    left_vel_mm_s: float
    right_vel_mm_s: float
    battery_v: float
    motors_enabled: bool
    stalled: bool


@dataclass(frozen=True, slots=True)
class EncoderTicks:
    """Accumulated raw encoder ticks of the left and right wheels (ENCODERpac)."""

    t_s: float
    left_ticks: int
    right_ticks: int


@dataclass(frozen=True, slots=True)
class GyroReadings:
    """The gyro's readings since the last event: (rate_raw, temperature_raw) pairs, rate_raw a
    10-bit ADC count (≈ 512 at rest, above: clockwise), in the order they were taken."""

    t_s: float
    readings: tuple[tuple[int, int], ...]


@dataclass(frozen=True, slots=True)
class TruePose:
    """Ground truth from a simulator (SIMSTAT): true position (mm) and heading (degrees)."""

    t_s: float
    x_mm: float
    y_mm: float
    heading_deg: float


@dataclass(frozen=True, slots=True)
class LinkState:
    """The link to the base came up or was lost (`reason` says why)."""

    t_s: float
    up: bool
    reason: str = ""
