"""The real driver and a plain MAVLink client against the firmware in simavr, over a pty.

Real time (the pty harness keeps simavr's real-time sleep): about 15 s in all.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common  # noqa: E402

from daq.devices.servo import ServoController, ServoDenied  # noqa: E402
from daq.sim.simavr import SimavrBridge  # noqa: E402
from daq.transport import open_transport  # noqa: E402

pytestmark = pytest.mark.simavr

# Real time: simavr falls behind it on a loaded machine. Waits end as soon as the answer is
# there, so they can be generous; nothing here asserts on timing.
WAIT_S = 30.0


@pytest.fixture
def bridge(simavr_ready: Path) -> Iterator[SimavrBridge]:
    with SimavrBridge(simavr_ready) as b:
        yield b


def test_driver_against_the_firmware(bridge: SimavrBridge) -> None:
    node = ServoController(open_transport(f"{bridge.slave_path}?baud=57600"), ack_timeout_s=2.0,
                           move_margin_s=WAIT_S)
    try:
        status = node.connect(timeout_s=WAIT_S)
        assert status.system_status == common.MAV_STATE_STANDBY and status.heartbeats == 1
        first_c2r = next(t for t, d, _ in bridge.traffic if d == "C2R")
        parser = common.MAVLink(None)
        before = b"".join(data for t, d, data in bridge.traffic if d == "R2C" and t < first_c2r)
        assert "HEARTBEAT" in [m.get_type() for m in parser.parse_buffer(before) or []]

        assert node.set_pulse_us(1800) == 1800  # from the resumed 1500 µs, slewing
        assert node.status.output_us == 1800 and node.status.system_status in (3, 4)
        with pytest.raises(ServoDenied):
            node.set_pulse_us(3000)

        node.pause_heartbeat()
        assert node.wait_until(lambda: node.status.system_status == common.MAV_STATE_CRITICAL, WAIT_S)
        assert node.status.output_us == 1800  # failsafe holds
        node.resume_heartbeat()
        assert node.wait_until(lambda: node.status.system_status == common.MAV_STATE_ACTIVE, WAIT_S)

        assert bridge.alive
        bridge.restart()  # node reset, as DTR does on a real port open
        assert bridge.alive
        assert node.wait_until(lambda: bool(node.resets), WAIT_S)
        assert node.wait_until(lambda: node.status.output_enabled and node.status.output_us == 1800, WAIT_S)
    finally:
        node.close()


def test_plain_mavutil_client_through_daq_sim_servo_firmware(simavr_ready: Path) -> None:
    proc = subprocess.Popen([sys.executable, "-c", "from daq.cli import main; main()", "sim",
                             "servo", "--firmware", str(simavr_ready), "--pty"],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/pts/")
        conn = mavutil.mavlink_connection(path, baud=57600, source_system=255, source_component=190)
        try:
            hb = conn.wait_heartbeat(timeout=WAIT_S)
            assert hb is not None and conn.target_system == 1
            assert hb.autopilot == common.MAV_AUTOPILOT_GENERIC
            conn.mav.command_long_send(1, 140, mavutil.mavlink.MAV_CMD_DO_SET_SERVO, 0, 1, 1800,
                                       0, 0, 0, 0, 0)
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=WAIT_S)
            assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
            seen = []
            deadline = time.monotonic() + WAIT_S
            while time.monotonic() < deadline and (not seen or seen[-1] != 1800):
                msg = conn.recv_match(type="SERVO_OUTPUT_RAW", blocking=True, timeout=1)
                if msg is not None:
                    seen.append(msg.servo1_raw)
            assert seen and seen[-1] == 1800
        finally:
            conn.close()
    finally:
        proc.terminate()
        assert proc.wait(timeout=WAIT_S) == 0
        if proc.stdout is not None:
            proc.stdout.close()
