"""Noise-free kinematic reference for UMBmark (calibration spec §7.3): odometric straights and turns."""

from __future__ import annotations

import math


def arc(pose: tuple[float, float, float], s_left: float, s_right: float, wheelbase: float) -> tuple[float, float, float]:
    """Exact pose after wheel travels s_left, s_right (mm) on a track of `wheelbase` mm; θ in rad."""
    x, y, th = pose
    ds = (s_left + s_right) / 2.0
    dth = (s_right - s_left) / wheelbase
    if abs(dth) < 1e-12:
        return x + ds * math.cos(th), y + ds * math.sin(th), th
    r = ds / dth
    return x + r * (math.sin(th + dth) - math.sin(th)), y - r * (math.cos(th + dth) - math.cos(th)), th + dth


def square_error(
    direction: str,
    side_mm: float,
    wheelbase_true_mm: float,
    wheelbase_odo_mm: float,
    scale_left: float,
    scale_right: float,
) -> tuple[float, float]:
    """True stop position (mm) of a square the odometry closes; scale_* = true / odometric wheel travel."""
    sign = 1.0 if direction == "ccw" else -1.0
    pose = (0.0, 0.0, 0.0)
    for _ in range(4):
        pose = arc(pose, side_mm * scale_left, side_mm * scale_right, wheelbase_true_mm)
        a = sign * (math.pi / 2.0) * wheelbase_odo_mm / 2.0
        pose = arc(pose, -a * scale_left, a * scale_right, wheelbase_true_mm)
    return pose[0], pose[1]


def wheel_scales(wheel_ratio_true: float, wheel_ratio_odo: float = 1.0) -> tuple[float, float]:
    """(true/odometric) travel per wheel for true D_R/D_L and the ratio the odometry assumes (same mean)."""
    cl_t, cr_t = 2.0 / (wheel_ratio_true + 1.0), 2.0 / (1.0 / wheel_ratio_true + 1.0)
    cl_o, cr_o = 2.0 / (wheel_ratio_odo + 1.0), 2.0 / (1.0 / wheel_ratio_odo + 1.0)
    return cl_t / cl_o, cr_t / cr_o
