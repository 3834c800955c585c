"""Open a Pioneer for the calibration tools, with timeouts that survive a sped-up simulator.

The driver counts its timeouts on the clock it is given; against a simulator running faster
than real time, one real second of host stall would be many seconds of silence. Every timeout
is therefore kept at least `min_real_s` real seconds (`Clock.timeout_s`; unchanged in real and
virtual time).
"""

from __future__ import annotations

from typing import Any

from daq.clock import Clock, RealClock
from daq.devices.pioneer import Pioneer


def open_robot(url: str, clock: Clock | float | None = None, *, min_real_s: float = 1.0,
               **kwargs: Any) -> Pioneer:
    """Connect to the Pioneer at `url` on `clock` (a number: a RealClock of that time scale)."""
    if clock is None or isinstance(clock, (int, float)):
        clock = RealClock(float(clock or 1.0))
    kwargs.setdefault("link_timeout_s", clock.timeout_s(8.0, min_real_s=3.0 * min_real_s))
    kwargs.setdefault("reply_timeout_s", clock.timeout_s(1.0, min_real_s=min_real_s))
    kwargs.setdefault("config_timeout_s", clock.timeout_s(1.0, min_real_s=min_real_s))
    return Pioneer.open(url, clock=clock, **kwargs)
