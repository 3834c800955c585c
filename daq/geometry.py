"""Geometry of the plane, one convention for the whole package: angles in degrees (CCW from +x)
folded into (−180, 180] by `wrap_deg`, and one pose type per unit: `PoseMm` (odometry, the
drivers and calibration: millimetres) and `PoseM` (the world of campaigns and antennas: metres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

__all__ = ["PoseM", "PoseMm", "wrap_deg", "wrap_deg_array"]


def wrap_deg(angle_deg: float) -> float:
    """Angle folded into (−180, 180] degrees."""
    a = math.fmod(angle_deg, 360.0)
    if a <= -180.0:
        a += 360.0
    elif a > 180.0:
        a -= 360.0
    return a


def wrap_deg_array(angle_deg: np.ndarray) -> np.ndarray:
    """`wrap_deg` element-wise (float array in, float array out)."""
    import numpy as np  # here, so that the drivers and the CLI start without numpy

    a = np.fmod(np.asarray(angle_deg, float), 360.0)
    a = np.where(a <= -180.0, a + 360.0, a)
    out: np.ndarray = np.where(a > 180.0, a - 360.0, a)
    return out


@dataclass(frozen=True)
class PoseMm:
    """x, y in mm; th_deg counter-clockwise. Continuous (accumulated across turns) where the
    producer says so (calibration, fusion), folded into (−180, 180] where it says that (the
    driver's `Pioneer.pose`)."""

    x_mm: float = 0.0
    y_mm: float = 0.0
    th_deg: float = 0.0

    @property
    def heading_deg(self) -> float:
        """Heading folded into (−180, 180]."""
        return wrap_deg(self.th_deg)

    def relative_to(self, origin: PoseMm) -> PoseMm:
        """This pose expressed in the frame of `origin` (x forward, y left)."""
        c, s = math.cos(math.radians(origin.th_deg)), math.sin(math.radians(origin.th_deg))
        dx, dy = self.x_mm - origin.x_mm, self.y_mm - origin.y_mm
        return PoseMm(c * dx + s * dy, -s * dx + c * dy, self.th_deg - origin.th_deg)

    def compose(self, delta: PoseMm) -> PoseMm:
        """The pose reached by applying `delta` (in this pose's frame)."""
        c, s = math.cos(math.radians(self.th_deg)), math.sin(math.radians(self.th_deg))
        return PoseMm(
            self.x_mm + c * delta.x_mm - s * delta.y_mm,
            self.y_mm + s * delta.x_mm + c * delta.y_mm,
            self.th_deg + delta.th_deg,
        )


@dataclass(frozen=True)
class PoseM:
    """Position in metres and heading in degrees (CCW from world +x)."""

    x_m: float
    y_m: float
    heading_deg: float

    @property
    def xy_m(self) -> tuple[float, float]:
        return (self.x_m, self.y_m)
