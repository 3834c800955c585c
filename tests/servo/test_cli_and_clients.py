"""`daq servo` and `daq sim servo --model`, and a plain pymavlink client against the model."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from click.testing import CliRunner

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from daq.cli import main  # noqa: E402
from daq.sim.servo import serve_servo_model  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[2] / "calibration" / "example-robot.yaml"

# pymavlink and the CLI need a real link: the model runs in real time on a pty here. Waits are
# generous (they end as soon as the answer is there), so a loaded machine does not fail them.
WAIT_S = 30.0


@pytest.fixture
def model_pty() -> Iterator[str]:
    server, path = serve_servo_model()
    yield path
    server.stop()


def plain_client_sets_servo(path: str) -> list[int]:
    """What any MAVLink tool does: wait for a heartbeat, COMMAND_LONG, watch SERVO_OUTPUT_RAW."""
    conn = mavutil.mavlink_connection(path, baud=57600, source_system=255, source_component=190)
    try:
        hb = conn.wait_heartbeat(timeout=WAIT_S)
        assert hb is not None and conn.target_system == 1  # locked on: autopilot GENERIC
        conn.mav.command_long_send(1, 140, mavutil.mavlink.MAV_CMD_DO_SET_SERVO, 0, 1, 1800,
                                   0, 0, 0, 0, 0)
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=WAIT_S)
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
        seen: list[int] = []
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline and (not seen or seen[-1] != 1800):
            msg = conn.recv_match(type="SERVO_OUTPUT_RAW", blocking=True, timeout=1)
            if msg is not None:
                seen.append(msg.servo1_raw)
        return seen
    finally:
        conn.close()


def test_plain_pymavlink_client_against_the_model(model_pty: str) -> None:
    assert plain_client_sets_servo(model_pty)[-1] == 1800


def test_sim_servo_model_command_prints_the_pty_first() -> None:
    proc = subprocess.Popen([sys.executable, "-c", "from daq.cli import main; main()", "sim",
                             "servo", "--model", "--pty"], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/pts/")
        assert plain_client_sets_servo(path)[-1] == 1800
    finally:
        proc.terminate()
        assert proc.wait(timeout=WAIT_S) == 0
        if proc.stdout is not None:
            proc.stdout.close()


def test_sim_servo_needs_one_source() -> None:
    result = CliRunner().invoke(main, ["sim", "servo", "--pty"])
    assert result.exit_code == 2 and "--firmware" in result.output


def test_servo_set_us_prints_the_settled_pulse(model_pty: str) -> None:
    result = CliRunner().invoke(main, ["servo", "set", "--url", model_pty, "--us", "1800"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output) == {"output_us": 1800, "output_deg": None}


def test_servo_set_deg_and_info(model_pty: str) -> None:
    runner = CliRunner()
    result = runner.invoke(main, ["servo", "set", "--url", model_pty, "--deg", "19.9",
                                  "--calibration", str(EXAMPLE)])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["output_us"] == 1750
    result = runner.invoke(main, ["servo", "info", "--url", model_pty])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert info["system_status"] == "ACTIVE" and info["output_us"] == 1750


def test_servo_sweep_in_degrees(model_pty: str) -> None:
    result = CliRunner().invoke(main, ["servo", "sweep", "--url", model_pty, "--from", "-20.6",
                                       "--to", "19.9", "--step", "20.2", "--calibration",
                                       str(EXAMPLE)], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    rows = [json.loads(line) for line in result.output.splitlines()]
    assert [r["output_us"] for r in rows] == [1250, 1500, 1749]


def test_servo_sweep_as_the_issue_writes_it_uses_the_nominal_table_and_says_so(model_pty: str) -> None:
    result = CliRunner().invoke(main, ["servo", "sweep", "--url", model_pty, "--from", "-60",
                                       "--to", "60", "--step", "10"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert "nominal" in result.stderr and "measure the real servo" in result.stderr
    rows = [json.loads(line) for line in result.stdout.splitlines()]
    assert [r["value"] for r in rows] == [float(v) for v in range(-60, 61, 10)]
    assert [r["output_us"] for r in rows] == [750 + 125 * i for i in range(13)]


def test_servo_cli_errors_are_clear(model_pty: str) -> None:
    runner = CliRunner()
    result = runner.invoke(main, ["servo", "set", "--url", model_pty, "--us", "3000"])
    assert result.exit_code == 1 and "denied 3000" in result.output
    result = runner.invoke(main, ["servo", "set", "--url", model_pty, "--deg", "200",
                                  "--calibration", str(EXAMPLE)])
    assert result.exit_code == 1 and "200" in result.output
    result = runner.invoke(main, ["servo", "info", "--url", "/dev/nonexistent-servo", "--timeout",
                                  "0.2"])
    assert result.exit_code == 1 and "nonexistent-servo" in result.output
