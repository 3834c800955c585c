"""One simulator fixture, served over a real pty and over TCP, for driver-vs-simulator tests."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from daq.clock import RealClock
from daq.sim.pioneer import PioneerModel, PioneerSimServer

# Simulated seconds per real second: the sim and the driver share this scale.
TIME_SCALE = 5.0


@dataclass
class SimRobot:
    server: PioneerSimServer
    url: str
    kind: str
    time_scale: float

    def clock(self) -> RealClock:
        return RealClock(self.time_scale)

    def snapshot(self) -> dict[str, object]:
        return self.server.snapshot()


def serve(kind: str, *, time_scale: float = TIME_SCALE, **model_kwargs: object) -> SimRobot:
    model = PioneerModel(**model_kwargs)  # type: ignore[arg-type]
    server = PioneerSimServer(model, clock=RealClock(time_scale))
    if kind == "pty":
        url = server.serve_pty()
    else:
        host, port = server.serve_tcp("127.0.0.1", 0)
        url = f"socket://{host}:{port}"
    return SimRobot(server, url, kind, time_scale)


@pytest.fixture(params=["pty", "tcp"])
def sim(request: pytest.FixtureRequest) -> Iterator[SimRobot]:
    robot = serve(request.param, seed=1)
    yield robot
    robot.server.stop()
