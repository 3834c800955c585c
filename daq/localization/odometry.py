"""Encoder odometry of a differential (skid-steer) base: wheel increments to pose.

Pose units: x, y in mm, heading in degrees (continuous, not wrapped; CCW positive). Wheel increments
from raw encoder ticks through per-wheel mm-per-tick factors and an effective track b_eff.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from daq.geometry import PoseMm
from daq.localization.umbmark import wheel_split

DIFF_CONV_FACTOR_P3AT = 0.0034
"""ARIA's DiffConvFactor for the P3-AT: rotvel = (v_R − v_L)/2 · DiffConvFactor, so b_eff = 2/0.0034."""
NOMINAL_WHEELBASE_MM = 2.0 / DIFF_CONV_FACTOR_P3AT
"""Start value of the effective track: 588.2 mm (docs/guide/calibration.md#rotation-test)."""


Pose2D = PoseMm  # the calibration and fusion code's name for the one pose in mm


def int32_delta(previous: int, current: int) -> int:
    """Difference of two accumulated int32 counters, across a wrap."""
    return ((current - previous + 2**31) % 2**32) - 2**31


@dataclass(frozen=True)
class WheelGeometry:
    """Per-wheel mm per tick and the effective track in mm (Mode A: all in the toolkit)."""

    mm_per_tick_left: float
    mm_per_tick_right: float
    wheelbase_mm: float

    @classmethod
    def from_factors(
        cls, ticks_mm: float, distance_scale: float = 1.0, wheel_ratio: float = 1.0, wheelbase_mm: float = NOMINAL_WHEELBASE_MM
    ) -> WheelGeometry:
        """m_L = c_L·m_avg, m_R = c_R·m_avg with m_avg = E_s/TicksMM
        (docs/guide/calibration.md#robot-parameters)."""
        if ticks_mm <= 0 or distance_scale <= 0 or wheelbase_mm <= 0:
            raise ValueError(
                f"ticks_mm, distance_scale and wheelbase_mm must be > 0, got {ticks_mm}, {distance_scale}, {wheelbase_mm}"
            )
        c_l, c_r = wheel_split(wheel_ratio)
        m_avg = distance_scale / ticks_mm
        return cls(c_l * m_avg, c_r * m_avg, wheelbase_mm)


def advance(pose: Pose2D, ds_mm: float, dth_deg: float) -> Pose2D:
    """Midpoint-heading dead-reckoning step: translate ds along θ + Δθ/2, then turn Δθ."""
    mid = math.radians(pose.th_deg + dth_deg / 2.0)
    return Pose2D(pose.x_mm + ds_mm * math.cos(mid), pose.y_mm + ds_mm * math.sin(mid), pose.th_deg + dth_deg)


class EncoderOdometry:
    """Integrates accumulated encoder tick counters into a pose, encoder heading only."""

    def __init__(self, geometry: WheelGeometry, start: Pose2D = Pose2D()) -> None:
        self.geometry = geometry
        self.pose = start
        self._last: tuple[int, int] | None = None
        self.distance_mm = 0.0

    def with_geometry(self, geometry: WheelGeometry) -> EncoderOdometry:
        """A copy using new wheel factors, same pose, distance and tick baseline."""
        other = EncoderOdometry(geometry, self.pose)
        other._last = self._last
        other.distance_mm = self.distance_mm
        return other

    def reset(self, pose: Pose2D = Pose2D()) -> None:
        """Re-anchor the pose; the tick baseline is kept."""
        self.pose = pose

    def wheel_increments(self, left_ticks: int, right_ticks: int) -> tuple[float, float] | None:
        """(Δs_L, Δs_R) in mm since the previous call, None on the first (baseline) call."""
        last, self._last = self._last, (left_ticks, right_ticks)
        if last is None:
            return None
        return (
            int32_delta(last[0], left_ticks) * self.geometry.mm_per_tick_left,
            int32_delta(last[1], right_ticks) * self.geometry.mm_per_tick_right,
        )

    def update(self, left_ticks: int, right_ticks: int) -> Pose2D:
        """Integrate a new pair of accumulated counters; returns the new pose."""
        inc = self.wheel_increments(left_ticks, right_ticks)
        if inc is not None:
            ds_l, ds_r = inc
            ds = (ds_l + ds_r) / 2.0
            self.distance_mm += abs(ds)
            self.pose = advance(self.pose, ds, math.degrees((ds_r - ds_l) / self.geometry.wheelbase_mm))
        return self.pose
