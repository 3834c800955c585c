"""Fixtures for agent tests: a key, a recording robot backend, an agent served on loopback."""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pytest

from daq.agent.backend import AgentSample
from daq.agent.dialect import load_dialect
from daq.agent.keys import generate_key_file, load_key_file
from daq.agent.link import LinkAddress, MavLink
from daq.agent.server import Agent


@dataclass
class KinematicBackend:
    """A point robot that moves at its commanded speed in real time; records what it was told."""

    x_m: float = 0.0
    y_m: float = 0.0
    heading_deg: float = 0.0
    antenna: float = 0.0
    calls: list[str] = field(default_factory=list)
    stops: int = 0
    moving: bool = False
    lock: threading.Lock = field(default_factory=threading.Lock)

    def pose(self) -> tuple[float, float, float]:
        with self.lock:
            return (self.x_m, self.y_m, self.heading_deg)

    def battery_v(self) -> float | None:
        return 12.9

    def motors_enabled(self) -> bool:
        return self.moving

    def go_to(self, x_m: float, y_m: float, heading_deg: float | None, speed_m_s: float,
              cancel: threading.Event) -> None:
        self.calls.append(f"go_to {x_m:.2f} {y_m:.2f}")
        self.moving = True
        try:
            while not cancel.is_set():
                with self.lock:
                    dx, dy = x_m - self.x_m, y_m - self.y_m
                    dist = math.hypot(dx, dy)
                    if dist < 1e-3:
                        if heading_deg is not None:
                            self.heading_deg = heading_deg
                        return
                    stepm = min(dist, speed_m_s * 0.02)
                    self.x_m += dx / dist * stepm
                    self.y_m += dy / dist * stepm
                    self.heading_deg = math.degrees(math.atan2(dy, dx))
                cancel.wait(0.02)
        finally:
            self.moving = False

    def stop(self) -> None:
        self.stops += 1
        self.moving = False

    def antenna_limits_deg(self) -> tuple[float, float]:
        return (-60.0, 60.0)

    def set_antenna_deg(self, azimuth_deg: float) -> float:
        self.calls.append(f"antenna {azimuth_deg:.1f}")
        self.antenna = azimuth_deg
        return azimuth_deg

    def antenna_deg(self) -> float:
        return self.antenna

    def measure(self, step: int, packets: int, dwell_s: float, on_sample: Callable[[AgentSample], None],
                cancel: threading.Event) -> int:
        self.calls.append(f"measure {step}")
        for seq in range(packets):
            x, y, h = self.pose()
            on_sample(AgentSample(1.7e9 + seq * 0.02, step, -50.0 - seq, None, seq, 1, 2437, x, y, h, self.antenna))
        return packets

    def close(self) -> None:
        pass


@pytest.fixture
def key_path(tmp_path: Path) -> Path:
    return generate_key_file(tmp_path / "robot.key")


@pytest.fixture
def backend() -> KinematicBackend:
    return KinematicBackend()


@pytest.fixture(params=["udp", "tcp"])
def served_agent(request: pytest.FixtureRequest, key_path: Path, backend: KinematicBackend) -> Iterator[tuple[Agent, str]]:
    scheme = request.param
    link = MavLink(load_dialect(), LinkAddress(scheme, "127.0.0.1", 0), server=True)
    agent = Agent(backend, link, load_key_file(key_path), system_id=7)
    thread = threading.Thread(target=agent.serve, daemon=True)
    thread.start()
    yield agent, f"mavlink+{scheme}://127.0.0.1:{link.bound_port}"
    agent.shutdown()
    thread.join(timeout=5)
    link.close()
