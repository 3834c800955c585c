"""Opt-in checks against a real Pioneer (or MobileSim/AMRISim): `pytest -m hardware
--device-url /dev/ttyUSB0?baud=9600` or `--device-url socket://127.0.0.1:8101`.

Read-only: the motors stay disabled, nothing is written to FLASH.
"""

from __future__ import annotations

import pytest

from daq.devices.pioneer import Pioneer
from daq.protocols.p2os import Sip
from daq.transport import parse_url

pytestmark = pytest.mark.hardware


def _pioneer_urls(urls: list[str]) -> list[str]:
    return [u for u in urls if parse_url(u)[0] in ("serial", "socket")]


def test_real_robot_handshake_and_sips(device_urls: list[str]) -> None:
    urls = _pioneer_urls(device_urls)
    if not urls:
        pytest.skip("no serial or socket:// --device-url given")
    for url in urls:
        with Pioneer.open(url, enable_on_connect=False) as robot:
            assert robot.identity is not None and robot.identity.robot_class.lower() == "pioneer"
            sips = [robot.wait_for(Sip, timeout_s=2.0) for _ in range(20)]
            assert all(isinstance(s, Sip) for s in sips)
            assert robot.battery_v is not None and 9.0 < robot.battery_v < 16.0
            assert not robot.link_lost
            stats = robot.decoder_stats
            assert stats.bad_checksum <= 1, f"{stats}: a flaky USB-serial adapter?"
