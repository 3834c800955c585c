"""Fixtures for agent tests: a key, a recording robot backend, an agent served on loopback."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from daq.agent.dialect import load_dialect
from daq.agent.keys import generate_key_file, load_key_file
from daq.agent.link import LinkAddress, MavLink
from daq.agent.server import Agent
from daq.campaign.robot import Robot, RobotHealth, RobotPose
from daq.clock import RealClock
from daq.store.sample import RssiSample


class KinematicRobot(Robot):
    """A point robot moving at its commanded speed in real time; records what it was told.

    It stands in for the devices behind the agent so these tests exercise the MAVLink side
    alone; the end-to-end tests run the agent over the real drivers and simulators.
    """

    def __init__(self) -> None:
        self.name = "kin"
        self.x_m = self.y_m = self.heading_deg = 0.0
        self.calls: list[str] = []
        self.stops = 0
        self.moving = False
        self.pending_samples: list[RssiSample] = []
        self.lock = threading.Lock()
        self.clock = RealClock()
        self.link_ok = True

    def connect(self) -> None:
        pass

    def pose(self) -> RobotPose:
        with self.lock:
            return RobotPose(self.x_m, self.y_m, self.heading_deg, self.clock.now())

    def move_to(self, xy_m, speed_m_s, *, interrupt, allow_reverse=True) -> bool:
        self.calls.append(f"move_to {xy_m[0]:.2f} {xy_m[1]:.2f}")
        self.moving = True
        try:
            while not interrupt():
                with self.lock:
                    dx, dy = xy_m[0] - self.x_m, xy_m[1] - self.y_m
                    dist = math.hypot(dx, dy)
                    if dist < 1e-3:
                        return True
                    step_m = min(dist, speed_m_s * 0.02)
                    self.x_m += dx / dist * step_m
                    self.y_m += dy / dist * step_m
                    self.heading_deg = math.degrees(math.atan2(dy, dx))
                time.sleep(0.02)
            return False
        finally:
            self.moving = False

    def turn_to(self, heading_deg, *, interrupt) -> bool:
        self.calls.append(f"turn_to {heading_deg:.1f}")
        with self.lock:
            self.heading_deg = heading_deg
        return True

    def point_antenna(self, servo_deg: float) -> float | None:
        self.calls.append(f"antenna {servo_deg:.1f}")
        return servo_deg

    def read_rssi(self) -> list[RssiSample]:
        with self.lock:
            out, self.pending_samples = self.pending_samples, []
        return out

    def health(self) -> RobotHealth:
        return RobotHealth(12.9, self.link_ok, False, "" if self.link_ok else "base silent")

    def stop(self) -> None:
        self.stops += 1
        self.moving = False

    def close(self) -> None:
        pass


@pytest.fixture
def key_path(tmp_path: Path) -> Path:
    return generate_key_file(tmp_path / "robot.key")


@pytest.fixture
def backend() -> KinematicRobot:
    return KinematicRobot()


@pytest.fixture(params=["udp", "tcp"])
def served_agent(request: pytest.FixtureRequest, key_path: Path, backend: KinematicRobot) -> Iterator[tuple[Agent, str]]:
    scheme = request.param
    link = MavLink(load_dialect(), LinkAddress(scheme, "127.0.0.1", 0), server=True)
    agent = Agent(backend, link, load_key_file(key_path), system_id=7, antenna_limits_deg=(-60.0, 60.0))
    thread = threading.Thread(target=agent.serve, daemon=True)
    thread.start()
    yield agent, f"mavlink+{scheme}://127.0.0.1:{link.bound_port}"
    agent.shutdown()
    thread.join(timeout=5)
    link.close()
