"""Opt-in bench test on a real servo node: pytest -m hardware --device-url /dev/ttyACM0?baud=57600.

Checks port-open-to-HEARTBEAT time, a move with its ACK and reported output, the denial of an
out-of-range pulse, and parks the antenna. Scope checks (50 Hz, 1500.0 µs) stay manual.
"""

from __future__ import annotations

import time

import pytest

from daq.devices.servo import NoHeartbeat, ServoController, ServoDenied, WrongDevice
from daq.transport import TransportError, open_transport

pytestmark = pytest.mark.hardware


def _servo_urls(urls: list[str]) -> list[str]:
    return [u for u in urls if "57600" in u] or urls


def test_real_node_moves_and_denies(device_urls: list[str]) -> None:
    for url in _servo_urls(device_urls):
        try:
            transport = open_transport(url)
        except TransportError:
            continue
        node = ServoController(transport)
        opened = time.monotonic()
        try:
            node.connect(timeout_s=5)
        except (NoHeartbeat, WrongDevice):
            node.close()
            continue
        try:
            boot_s = time.monotonic() - opened
            print(f"{url}: first HEARTBEAT {boot_s:.2f} s after opening the port")
            assert boot_s < 5
            assert node.set_pulse_us(1600) == 1600
            assert node.status.output_us == 1600
            with pytest.raises(ServoDenied):
                node.set_pulse_us(3000)
        finally:
            node.close(park=True)
        return
    pytest.skip("no servo node answered on the given --device-url")
