"""The one clock abstraction: real time, or scaled time for simulated runs.

Every module that needs "now" or "sleep" takes a `Clock`; nothing else reads the wall clock
where a simulated run could need another. Times are seconds (float).
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    """What modules need of time: a monotonic `now()` and a `sleep()`, both in seconds."""

    time_scale: float

    def now(self) -> float:
        """Monotonic time in (simulated) seconds."""
        ...

    def sleep(self, duration_s: float) -> None:
        """Sleep for `duration_s` (simulated) seconds."""
        ...

    def wall_time(self) -> float:
        """Seconds since the Unix epoch in (simulated) time, for document timestamps."""
        ...


class RealClock:
    """Real time, optionally sped up: simulated seconds = real seconds × `time_scale`."""

    def __init__(self, time_scale: float = 1.0) -> None:
        if time_scale <= 0:
            raise ValueError(f"time_scale must be > 0, got {time_scale}")
        self.time_scale = float(time_scale)
        self._mono0 = time.monotonic()
        self._wall0 = time.time()

    def now(self) -> float:
        return (time.monotonic() - self._mono0) * self.time_scale

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            time.sleep(duration_s / self.time_scale)

    def wall_time(self) -> float:
        return self._wall0 + self.now()


class ManualClock:
    """A clock that only moves when told to (`advance`); `sleep` advances it. For tests."""

    def __init__(self, start_s: float = 0.0) -> None:
        self.time_scale = 1.0
        self._now = float(start_s)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._now

    def advance(self, duration_s: float) -> None:
        with self._lock:
            self._now += duration_s

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            self.advance(duration_s)

    def wall_time(self) -> float:
        return 1.7e9 + self.now()
