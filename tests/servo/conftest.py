"""The Python servo-node model served in-process (`inproc://`) on a `VirtualClock`.

The driver runs on the same clock, so these tests do not depend on the machine's speed or load.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import pytest

from daq.clock import VirtualClock
from daq.sim.server import ByteModelServer
from daq.sim.servo import ServoNodeModel, serve_servo_model


class RecordingModel(ServoNodeModel):
    """The node model, remembering when bytes arrived and when it sent its first HEARTBEAT."""

    def __init__(self) -> None:
        super().__init__()
        self.received: list[tuple[float, bytes]] = []
        self.first_heartbeat_s: float | None = None

    def on_bytes(self, data: bytes, now_s: float) -> list[bytes]:
        self.received.append((now_s, data))
        return super().on_bytes(data, now_s)

    def frame(self) -> list[bytes]:
        out = super().frame()
        if self.first_heartbeat_s is None and self.frames % self.config.hb_every == 0:
            self.first_heartbeat_s = self.boot_s + self.frames * 0.02
        return out


@dataclass
class ServedModel:
    server: ByteModelServer
    url: str
    clock: VirtualClock

    @property
    def model(self) -> ServoNodeModel:
        return self.server.model  # type: ignore[return-value]

    def wait_until(self, predicate: Callable[[], object], timeout_s: float) -> bool:
        """Poll `predicate` on the clock (virtual time moves while this waits)."""
        deadline = self.clock.now() + timeout_s
        while not predicate():
            if self.clock.now() > deadline:
                return False
            self.clock.sleep(0.01)
        return True


def _served(server: ByteModelServer, url: str, clock: VirtualClock) -> Iterator[ServedModel]:
    try:
        yield ServedModel(server, url, clock)
    finally:
        server.stop()
        clock.detach()


@pytest.fixture
def served_model() -> Iterator[ServedModel]:
    """The node model as `daq sim servo --model` serves it, in-process on virtual time."""
    clock = VirtualClock()
    server, url = serve_servo_model(clock=clock, inproc=True)
    yield from _served(server, url, clock)


@pytest.fixture
def recording_model() -> Iterator[ServedModel]:
    """As `served_model`, with a model that records what it received and when."""
    clock = VirtualClock()
    server = ByteModelServer(RecordingModel(), clock=clock, name="servo-model")
    server.model.reset(clock.now())  # type: ignore[attr-defined]
    yield from _served(server, server.serve_inproc(), clock)
