"""A Python servo-node model served on a pty, on a clock running 10× real time."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from daq.clock import RealClock
from daq.sim.server import ByteModelServer
from daq.sim.servo import ServoNodeModel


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
    model: RecordingModel
    path: str
    clock: RealClock

    @property
    def url(self) -> str:
        return f"{self.path}?baud=57600"


@pytest.fixture
def fast_clock() -> RealClock:
    return RealClock(time_scale=10.0)


@pytest.fixture
def served_model(fast_clock: RealClock) -> Iterator[ServedModel]:
    model = RecordingModel()
    server = ByteModelServer(model, clock=fast_clock, name="servo-model")
    model.reset(fast_clock.now())
    path = server.serve_pty()
    yield ServedModel(server, model, path, fast_clock)
    server.stop()
