"""A simulated device whose server dies is reported by the world, not left as a vanished port."""

from __future__ import annotations

import socket
import time

from daq.campaign.simulate import SimulatedWorld
from daq.campaign.spec import parse_campaign
from daq.clock import RealClock

CAMPAIGN = """\
campaign: world
floor_plan: {bounds_m: [0, 0, 8, 6]}
transmitter: {id: ap, position_m: [1, 1], antenna: {height_m: 1.5}}
robots:
  rx1: {role: rx, start_pose: {x_m: 1.0, y_m: 2.0}}
measurement: {mode: continuous, spacing_wavelengths: 0.25, sample_rate_hz: 20}
plan: {kind: survey, speed_m_s: 0.5, routes: [{name: a, points_m: [[1.0, 2.0], [2.0, 2.0]]}]}
"""


def test_a_base_simulator_that_stops_on_an_error_is_reported() -> None:
    spec = parse_campaign(CAMPAIGN, source="world.yaml")
    world = SimulatedWorld(spec, clock=RealClock(), seed=1)
    try:
        urls = world.start()
        assert world.failures() == []
        server = world.pioneers["rx1"]

        def broken(data: bytes, now_s: float) -> list[bytes]:
            raise RuntimeError("model bug")

        server.wire.on_bytes = broken  # type: ignore[method-assign]  (what the TCP server calls)
        host, port = urls["rx1"]["base"].removeprefix("socket://").rsplit(":", 1)
        with socket.create_connection((host, int(port))) as sock:
            sock.sendall(b"\xfa\xfb\x03\x00\x00\x00")
            deadline = time.monotonic() + 10
            while not world.failures() and time.monotonic() < deadline:
                time.sleep(0.02)
        assert world.failures() == ["rx1 base simulator stopped: RuntimeError: model bug"]
    finally:
        world.stop()
