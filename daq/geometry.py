"""Angles of the plane, one convention for the whole package: degrees folded into (−180, 180]."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

__all__ = ["wrap_deg", "wrap_deg_array"]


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
    return np.where(a > 180.0, a - 360.0, a)
