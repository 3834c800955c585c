"""`daq agent serve` over the real Pioneer driver and simulator, driven by the supervisor's AgentRobot."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from daq.agent.keys import generate_key_file
from daq.agent.robot import AgentRobot
from daq.campaign.robot import DeviceNotResponding
from daq.clock import RealClock
from daq.sim.pioneer import PioneerModel, PioneerSimServer

TIME_SCALE = 4.0


def wait_until(predicate, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


@pytest.fixture
def sim() -> Iterator[PioneerSimServer]:
    server = PioneerSimServer(PioneerModel(seed=3), clock=RealClock(TIME_SCALE))
    server.serve_tcp("127.0.0.1", 0)
    yield server
    server.stop()


def stop_agent(proc: subprocess.Popen[str]) -> str:
    """SIGTERM the agent, wait, close its pipes; returns what it wrote to stderr."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=15)
    return err


def start_agent(tmp_path: Path, base_url: str, scheme: str = "udp") -> tuple[subprocess.Popen[str], str, Path]:
    key = generate_key_file(tmp_path / "rx1.key")
    config = tmp_path / "rx1-agent.yaml"
    config.write_text(
        "system_id: 2\n"
        f"listen: {scheme}:127.0.0.1:0\n"
        "key_file: rx1.key\n"
        "robot:\n"
        "  name: rx1\n"
        "  role: rx\n"
        f"  base: {{url: '{base_url}'}}\n"
        "  start_pose: {x_m: 1.0, y_m: 2.0, heading_deg: 0.0}\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", "daq.cli", "agent", "serve", "--config", str(config),
         "--time-scale", str(TIME_SCALE)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()
    if not line.startswith("listening on "):
        proc.kill()
        _, err = proc.communicate(timeout=15)
        raise AssertionError(f"agent did not start: {line!r} {err}")
    address = line.removeprefix("listening on ")
    s, host, port = address.split(":")
    return proc, f"mavlink+{s}://{host}:{port}", key


@pytest.mark.parametrize("scheme", ["udp", "tcp"])
def test_supervisor_drives_a_simulated_robot_through_its_agent(sim, tmp_path, scheme) -> None:
    proc, url, key = start_agent(tmp_path, sim.url(), scheme)
    robot = AgentRobot("rx1", url, str(key), clock=RealClock(TIME_SCALE))
    try:
        robot.connect()
        start = robot.pose()
        assert start.xy_m == pytest.approx((1.0, 2.0), abs=0.01)
        assert robot.move_to((1.6, 2.0), 0.4, interrupt=lambda: False)
        assert wait_until(lambda: robot.pose().x_m == pytest.approx(1.6, abs=0.03))
        true_x_mm, true_y_mm, _ = sim.snapshot()["true_pose"]
        assert true_x_mm == pytest.approx(600.0, abs=40.0)  # the simulator started at its own origin
        assert robot.turn_to(90.0, interrupt=lambda: False)
        assert wait_until(lambda: abs(robot.pose().heading_deg - 90.0) < 2.0)
        health = robot.health()
        assert health.link_ok and health.battery_v is not None and health.battery_v > 10.0
    finally:
        robot.close()
        err = stop_agent(proc)
    assert proc.returncode == 0, err
    assert wait_until(lambda: not sim.snapshot()["connected"] or sim.snapshot()["wheel_velocities_mm_s"] == (0.0, 0.0))


def test_cutting_the_supervisor_stops_the_robot_within_the_watchdog(sim, tmp_path) -> None:
    proc, url, key = start_agent(tmp_path, sim.url())
    robot = AgentRobot("rx1", url, str(key), clock=RealClock(TIME_SCALE))
    try:
        robot.connect()
        client = robot.client
        assert client is not None
        d = client.dialect
        client._send(d.MAVLink_command_long_message(2, 0, d.MAV_CMD_DAQ_GOTO, 0, 9.0, 2.0, math.nan, 0.5, 1, 0, 0))
        assert wait_until(lambda: abs(sim.snapshot()["wheel_velocities_mm_s"][0]) > 100.0)
        client.close()  # the link is cut: no stop command, no more heartbeats
        robot.client = None
        cut = time.monotonic()
        assert wait_until(lambda: sim.snapshot()["wheel_velocities_mm_s"] == (0.0, 0.0), timeout_s=6.0)
        stopped_after_s = time.monotonic() - cut  # the link watchdog runs on real time
        assert stopped_after_s < 2.0 + 1.0  # watchdog 2 s + deceleration and a loaded machine
    finally:
        stop_agent(proc)


def test_agent_refuses_a_key_readable_by_others(sim, tmp_path) -> None:
    key = generate_key_file(tmp_path / "k.key")
    os.chmod(key, 0o640)
    config = tmp_path / "a.yaml"
    config.write_text(f"system_id: 2\nlisten: udp:127.0.0.1:0\nkey_file: k.key\nrobot:\n  name: r\n"
                      f"  role: rx\n  base: {{url: '{sim.url()}'}}\n")
    result = subprocess.run([sys.executable, "-m", "daq.cli", "agent", "serve", "--config", str(config)],
                            capture_output=True, text=True, timeout=30)
    assert result.returncode != 0
    assert "chmod 600" in result.stderr
    assert not sim.snapshot()["connected"]


def test_agent_config_errors_name_file_line_and_field(tmp_path) -> None:
    config = tmp_path / "bad.yaml"
    config.write_text("system_id: 2\nlisten: serial:/dev/x\nkey_file: k\nrobot: {name: r, role: rx, base: {url: x}}\n")
    result = subprocess.run([sys.executable, "-m", "daq.cli", "agent", "serve", "--config", str(config)],
                            capture_output=True, text=True, timeout=30)
    assert result.returncode != 0
    assert f"{config}:2: listen:" in result.stderr


def test_supervisor_reports_an_absent_agent(tmp_path) -> None:
    key = generate_key_file(tmp_path / "k.key")
    robot = AgentRobot("rx1", "mavlink+udp://127.0.0.1:9", str(key), connect_timeout_s=1.0)
    with pytest.raises(DeviceNotResponding, match="no signed heartbeat"):
        robot.connect()
