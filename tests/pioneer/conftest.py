"""The simulator for driver-vs-simulator tests.

`sim`: the simulator served in-process (`inproc://`) on a `VirtualClock` shared with the driver,
so a test's outcome does not depend on how fast or busy the machine is.
`sim_realtime`: the real-time server path, over a real pty and over TCP, at real time (scale 1).
Tests on it must not assert on timing, and wait generously (in clock seconds).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest

from daq.clock import Clock, RealClock, VirtualClock
from daq.devices.pioneer import Pioneer
from daq.sim.pioneer import PioneerModel, PioneerSimServer

# Generous waits for the real-time links (clock seconds = real seconds there).
REALTIME_WAIT_S = 30.0


@dataclass
class SimRobot:
    server: PioneerSimServer
    url: str
    kind: str  # "inproc" (virtual time), "pty" or "tcp" (real time)
    clock: Clock
    robots: list[Pioneer] = field(default_factory=list)

    @property
    def virtual(self) -> bool:
        return isinstance(self.clock, VirtualClock)

    def open(self, url: str | None = None, **kwargs: Any) -> Pioneer:
        """The driver on this simulator's clock (closed at teardown if the test did not)."""
        robot = Pioneer.open(url or self.url, clock=self.clock, **kwargs)
        self.robots.append(robot)
        return robot

    def snapshot(self) -> dict[str, Any]:
        return self.server.snapshot()

    def wait_until(self, predicate: Callable[[], object], timeout_s: float = 5.0) -> None:
        """Poll `predicate` on the clock (virtual time moves while this waits)."""
        if not self.virtual:
            timeout_s = max(timeout_s, REALTIME_WAIT_S)
        deadline = self.clock.now() + timeout_s
        while not predicate():
            if self.clock.now() > deadline:
                raise AssertionError(f"condition not reached within {timeout_s:g} clock seconds")
            self.clock.sleep(0.005)

    def stop(self) -> None:
        """Close leftover drivers, stop the server; the main thread leaves a virtual clock."""
        for robot in self.robots:
            try:
                robot.close()
            except Exception:  # noqa: BLE001 (teardown of a test that already failed)
                pass
        self.server.stop()
        if isinstance(self.clock, VirtualClock):
            self.clock.detach()


def serve(kind: str = "inproc", *, clock: Clock | None = None, **model_kwargs: Any) -> SimRobot:
    """A simulator on `kind`: "inproc" on a (new) VirtualClock, or "pty"/"tcp" in real time."""
    model = PioneerModel(**model_kwargs)
    if kind == "inproc":
        clock = clock if clock is not None else VirtualClock()
        server = PioneerSimServer(model, clock=clock)
        url = server.serve_inproc()
    else:
        clock = clock if clock is not None else RealClock()
        server = PioneerSimServer(model, clock=clock)
        if kind == "pty":
            url = server.serve_pty()
        elif kind == "tcp":
            host, port = server.serve_tcp("127.0.0.1", 0)
            url = f"socket://{host}:{port}"
        else:
            raise ValueError(f"unknown link kind {kind!r}")
    return SimRobot(server, url, kind, clock)


@pytest.fixture
def sim() -> Iterator[SimRobot]:
    """The simulator in-process on virtual time, shared with the driver."""
    robot = serve("inproc", seed=1)
    try:
        yield robot
    finally:
        robot.stop()


@pytest.fixture(params=["pty", "tcp"])
def sim_realtime(request: pytest.FixtureRequest) -> Iterator[SimRobot]:
    """The real-time server over a real pty and over TCP (no time scale)."""
    robot = serve(request.param, seed=1)
    try:
        yield robot
    finally:
        robot.stop()
