"""Our driver against the reference robot emulator AMRISim (MobileSim's successor), where it is
installed: `AMRISim --no-gui --nomap -R p3at` serves one P3-AT on TCP 8101 (an X display is
needed, so it runs under xvfb-run when there is none). Skipped otherwise."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator

import pytest

from daq.devices.pioneer import Pioneer
from daq.protocols.p2os import SimStatPacket

AMRISIM = shutil.which("AMRISim")
PORT = 8101

pytestmark = pytest.mark.skipif(AMRISIM is None, reason="AMRISim is not installed")


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.fixture
def amrisim() -> Iterator[str]:
    if _port_open(PORT):
        pytest.skip(f"something already listens on port {PORT}")
    cmd = [str(AMRISIM), "--no-gui", "--nomap", "-R", "p3at"]
    if not os.environ.get("DISPLAY"):
        xvfb = shutil.which("xvfb-run")
        if xvfb is None:
            pytest.skip("AMRISim needs an X display and xvfb-run is not installed")
        cmd = [xvfb, "-a", *cmd]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 20
    while not _port_open(PORT):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.skip("AMRISim did not open its robot port")
        time.sleep(0.2)
    yield f"socket://127.0.0.1:{PORT}"
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def test_driver_connects_drives_and_reads_truth_from_amrisim(amrisim: str) -> None:
    robot = Pioneer.open(amrisim)
    try:
        assert robot.identity is not None and robot.identity.subclass == "p3at"
        assert robot.config is not None and robot.config.serial_num == "SIM"
        pose = robot.drive_distance(500, speed_mm_s=250)
        assert pose.x_mm == pytest.approx(500, abs=20)
        asked_s = robot.clock.now()
        robot.request_sim_stat(1)
        truth = robot.wait_for(SimStatPacket, timeout_s=3.0, after_s=asked_s)
        assert isinstance(truth, SimStatPacket) and truth.true_x_mm == pytest.approx(500, abs=60)
        robot.sim_exit(0)  # ends single-robot AMRISim cleanly
    finally:
        robot.close()
