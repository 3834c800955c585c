"""An in-process kinematic robot for the runner's control-flow tests.

It implements the `Robot` seam with simple physics (constant speed on the run clock) and a
log-distance RSSI; the end-to-end tests use the real drivers against the simulators instead.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

import pytest

from daq.campaign.robot import (
    DeviceNotResponding,
    Interrupt,
    Robot,
    RobotHealth,
    RobotLinkLost,
    RobotPose,
)
from daq.clock import Clock
from daq.store.sample import RssiSample


class KinematicRobot(Robot):
    def __init__(self, name: str, clock: Clock, start_xy: tuple[float, float],
                 tx_xy: Callable[[], tuple[float, float]] | None = None,
                 sample_rate_hz: float = 20.0) -> None:
        self.name = name
        self.clock = clock
        self.x, self.y = start_xy
        self.heading = 0.0
        self.tx_xy = tx_xy
        self.rate = sample_rate_hz
        self.battery_v = 12.6
        self.link_ok = True
        self.answer_connect = True
        self.stops = 0
        self.closed = False
        self.moving = False
        self.servo_deg: float | None = None
        self._last_read = clock.now()
        self._seq = 0
        self._lock = threading.Lock()
        self.recover_after_s: float | None = None
        self._lost_since: float | None = None

    def connect(self) -> None:
        if not self.answer_connect:
            raise DeviceNotResponding(f"{self.name}: no robot responding on fake://")
        self._last_read = self.clock.now()

    def pose(self) -> RobotPose:
        with self._lock:
            return RobotPose(self.x, self.y, self.heading, self.clock.now())

    def move_to(self, xy_m: tuple[float, float], speed_m_s: float, *, interrupt: Interrupt,
                allow_reverse: bool = True) -> bool:
        self.moving = True
        last = self.clock.now()
        try:
            while True:
                if not self.link_ok:
                    raise RobotLinkLost(f"{self.name}: link lost")
                if interrupt():
                    self.stop()
                    return False
                now = self.clock.now()
                dt, last = now - last, now
                with self._lock:
                    dx, dy = xy_m[0] - self.x, xy_m[1] - self.y
                    d = math.hypot(dx, dy)
                    if d < 1e-3:
                        return True
                    self.heading = math.degrees(math.atan2(dy, dx))
                    f = min(1.0, speed_m_s * dt / d)
                    self.x += f * dx
                    self.y += f * dy
                self.clock.sleep(0.02)
        finally:
            self.moving = False

    def turn_to(self, heading_deg: float, *, interrupt: Interrupt) -> bool:
        if interrupt():
            self.stop()
            return False
        self.heading = heading_deg
        return True

    def point_antenna(self, servo_deg: float) -> float | None:
        self.servo_deg = servo_deg
        return servo_deg

    def read_rssi(self) -> list[RssiSample]:
        if self.tx_xy is None:
            return []
        now = self.clock.now()
        n = int((now - self._last_read) * self.rate)
        if n <= 0:
            return []
        self._last_read += n / self.rate
        tx = self.tx_xy()
        d = max(0.1, math.dist(tx, (self.x, self.y)))
        out = []
        for _ in range(n):
            self._seq += 1
            out.append(RssiSample(now, -40.0 - 20.0 * math.log10(d), seq=self._seq))
        return out

    def health(self) -> RobotHealth:
        if not self.link_ok and self.recover_after_s is not None:
            if self._lost_since is None:
                self._lost_since = self.clock.now()
        return RobotHealth(self.battery_v, self.link_ok, False, "" if self.link_ok else "fake")

    def recover(self) -> bool:
        if (not self.link_ok and self.recover_after_s is not None and self._lost_since is not None
                and self.clock.now() - self._lost_since > self.recover_after_s):
            self.link_ok = True
            self._lost_since = None
        return self.link_ok

    def stop(self) -> None:
        self.stops += 1

    def close(self) -> None:
        self.stops += 1
        self.closed = True


@pytest.fixture
def kinematic_robot() -> type[KinematicRobot]:
    return KinematicRobot
