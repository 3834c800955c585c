"""What the agent needs of the robot it owns: motion on fused odometry, the antenna, RSSI."""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Callable, Protocol


@dataclass(frozen=True)
class AgentSample:
    """One RSSI sample as the agent streams it (map frame, SI units)."""

    t_unix_s: float
    step: int
    rssi_dbm: float | None
    noise_dbm: float | None
    seq: int | None
    tx_id: int
    channel_mhz: int | None
    x_m: float
    y_m: float
    heading_deg: float
    antenna_deg: float


class RobotBackend(Protocol):
    """The robot an agent serves; every method is called from the agent's worker thread."""

    def pose(self) -> tuple[float, float, float]:
        """Fused pose: x_m, y_m, heading_deg (map frame, heading CCW from +x)."""
        ...

    def battery_v(self) -> float | None: ...

    def motors_enabled(self) -> bool: ...

    def go_to(
        self, x_m: float, y_m: float, heading_deg: float | None, speed_m_s: float, cancel: threading.Event
    ) -> None:
        """Drive to the pose; return when reached, raise on failure, return early when `cancel` is set."""
        ...

    def stop(self) -> None:
        """Stop the base now (safe to call from any thread, at any time)."""
        ...

    def antenna_limits_deg(self) -> tuple[float, float]:
        """The antenna azimuths (relative to the body) the servo can reach."""
        ...

    def set_antenna_deg(self, azimuth_deg: float) -> float:
        """Turn the antenna and wait until it settled; returns the settled azimuth."""
        ...

    def antenna_deg(self) -> float: ...

    def measure(
        self,
        step: int,
        packets: int,
        dwell_s: float,
        on_sample: Callable[[AgentSample], None],
        cancel: threading.Event,
    ) -> int:
        """Collect `packets` samples (or until `dwell_s`), calling `on_sample` for each; returns the count."""
        ...

    def close(self) -> None: ...
