"""Open a Pioneer for the calibration tools, with timeouts that survive a sped-up simulator.

The driver counts its timeouts on the clock it is given; against a simulator running `time_scale`
times faster, one real second of host stall would be `time_scale` seconds of silence. Every
timeout is therefore kept at least `min_real_s` real seconds (unchanged at time_scale 1).
"""

from __future__ import annotations

from typing import Any

from daq.clock import RealClock
from daq.devices.pioneer import Pioneer


def open_robot(url: str, time_scale: float = 1.0, *, min_real_s: float = 1.0, **kwargs: Any) -> Pioneer:
    """Connect to the Pioneer at `url` with a RealClock(time_scale) and scaled timeouts."""
    floor = min_real_s * time_scale
    kwargs.setdefault("link_timeout_s", max(8.0, 3.0 * floor))
    kwargs.setdefault("reply_timeout_s", max(1.0, floor))
    kwargs.setdefault("config_timeout_s", max(1.0, floor))
    return Pioneer.open(url, clock=RealClock(time_scale), **kwargs)
