"""Pioneer odometry from SIP positions: the 15-bit unwrap, SETO re-baselining, continuous heading."""

from __future__ import annotations

from daq.geometry import PoseMm, wrap_deg
from daq.protocols.p2os import th_raw_to_deg, unwrap_delta_15bit

# A per-SIP step this large (> 1.9 m at 0.465 mm/unit in 100 ms) is a reset, not motion.
DISCONTINUITY_UNITS = 0x1000
# After SETO the first SIP within this many units of the origin shows the reset.
RESET_WINDOW_UNITS = 0x200
RESET_WINDOW_DEG = 10.0


Pose = PoseMm  # the driver's odometry: heading folded into (−180, 180]


def signed15(raw: int) -> int:
    """A 15-bit position read as a signed value in [-0x4000, 0x4000)."""
    raw &= 0x7FFF
    return raw - 0x8000 if raw >= 0x4000 else raw


class PoseTracker:
    """Turns raw SIP positions (robot units) into unwrapped millimetres.

    The first SIP anchors the pose at the raw position read as signed 15-bit (so a robot
    reset to the origin reads (0, 0)); later SIPs integrate ARIA's 15-bit unwrapped step
    times `dist_conv_factor` (mm per unit). A step of 0x1000 units or more is treated as a
    discontinuity (SETO, controller reset) and re-baselined rather than integrated.
    """

    def __init__(self, dist_conv_factor: float) -> None:
        self.dist_conv_factor = float(dist_conv_factor)
        self.discontinuities = 0
        self._x_mm = 0.0
        self._y_mm = 0.0
        self._th_deg = 0.0
        self._th_continuous_deg = 0.0
        self._prev_xy: tuple[int, int] | None = None
        self._prev_th_deg: float | None = None
        self._anchor_to_raw = True
        self._reset_pending = False

    def continue_from_here(self) -> None:
        """Keep the current pose; take the next SIP as the new raw baseline (after a reconnect)."""
        self._prev_xy = None
        self._prev_th_deg = None
        self._anchor_to_raw = False

    def expect_reset(self) -> None:
        """SETO was sent: re-baseline on the first SIP that shows the robot at its origin."""
        self._reset_pending = True

    @property
    def reset_pending(self) -> bool:
        return self._reset_pending

    @property
    def pose(self) -> Pose:
        return Pose(self._x_mm, self._y_mm, self._th_deg)

    @property
    def heading_continuous_deg(self) -> float:
        """Heading accumulated over turns (not wrapped), degrees."""
        return self._th_continuous_deg

    def update(self, x_raw: int, y_raw: int, th_raw: int) -> Pose:
        """Feed one SIP's XPOS, YPOS (u16 or signed, masked here) and THPOS; returns the pose."""
        x15, y15 = x_raw & 0x7FFF, y_raw & 0x7FFF
        th_deg = th_raw_to_deg(th_raw)
        f = self.dist_conv_factor
        if self._reset_pending and self._looks_reset(x15, y15, th_deg):
            self._reset_pending = False
            self._x_mm, self._y_mm = signed15(x15) * f, signed15(y15) * f
            self._th_continuous_deg = th_deg
        elif self._prev_xy is None:
            if self._anchor_to_raw:
                self._x_mm, self._y_mm = signed15(x15) * f, signed15(y15) * f
                self._th_continuous_deg = th_deg
            self._anchor_to_raw = False
        else:
            dx = unwrap_delta_15bit(self._prev_xy[0], x15)
            dy = unwrap_delta_15bit(self._prev_xy[1], y15)
            if abs(dx) >= DISCONTINUITY_UNITS or abs(dy) >= DISCONTINUITY_UNITS:
                self.discontinuities += 1
            else:
                self._x_mm += dx * f
                self._y_mm += dy * f
        if self._prev_th_deg is not None:
            self._th_continuous_deg += wrap_deg(th_deg - self._prev_th_deg)
        self._prev_xy = (x15, y15)
        self._prev_th_deg = th_deg
        self._th_deg = th_deg
        return self.pose

    @staticmethod
    def _looks_reset(x15: int, y15: int, th_deg: float) -> bool:
        return (abs(signed15(x15)) <= RESET_WINDOW_UNITS and abs(signed15(y15)) <= RESET_WINDOW_UNITS
                and abs(th_deg) <= RESET_WINDOW_DEG)
