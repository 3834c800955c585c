"""`daq pioneer info/drive/rotate/monitor` against the simulator, in-process and as subprocesses.

The CLI makes its own real-time clock, so these go over a real pty or TCP link in real time
(the real-time server path): no timing is asserted, and waits are generous.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from click.testing import CliRunner

from daq.cli import main

from .conftest import REALTIME_WAIT_S, SimRobot, serve

DAQ = str(Path(sys.executable).parent / "daq")
TRACE = Path(__file__).parents[1] / "data" / "p2os" / "aria-amrisim-session.txt"


def run(*args: str) -> dict[str, object]:
    result = CliRunner().invoke(main, ["pioneer", *args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return json.loads(result.output.strip().splitlines()[-1])


def test_info_prints_identity_config_pose_battery(sim_realtime: SimRobot) -> None:
    sim = sim_realtime
    out = run("info", "--url", sim.url)
    assert (out["name"], out["type"], out["subtype"], out["serial"]) == ("daqsim", "Pioneer", "p3at", "SIM")
    config = out["config"]
    assert isinstance(config, dict) and config["watchdog_ms"] == 2000 and "ticks_mm" in config
    assert out["pose"] == {"x_mm": 0.0, "y_mm": 0.0, "th_deg": 0.0}
    assert out["battery_v"] == pytest.approx(13.0, abs=1.0)
    assert not sim.snapshot()["motors_enabled"]  # info never enables the motors


def test_drive_then_rotate_print_the_final_pose(sim_realtime: SimRobot) -> None:
    sim = sim_realtime
    out = run("drive", "--url", sim.url, "--distance-mm", "600", "--speed-mm-s", "400")
    assert set(out) == {"x_mm", "y_mm", "th_deg", "residual_mm"}
    assert out["x_mm"] == pytest.approx(600, abs=15)
    assert out["x_mm"] + out["residual_mm"] == pytest.approx(600, abs=2)
    out = run("rotate", "--url", sim.url, "--deg", "-90")
    assert out["th_deg"] == pytest.approx(-90, abs=1.5)
    assert out["th_deg"] + out["residual_deg"] == pytest.approx(-90, abs=0.5)
    sim.wait_until(lambda: sim.snapshot()["wheel_velocities_mm_s"] == (0.0, 0.0))


def test_monitor_streams_sip_fields(sim_realtime: SimRobot) -> None:
    result = CliRunner().invoke(main, ["pioneer", "monitor", "--url", sim_realtime.url,
                                       "--count", "3", "--json"])
    assert result.exit_code == 0, result.output
    rows = [json.loads(line) for line in result.output.strip().splitlines()]
    assert len(rows) == 3
    assert {"x_mm", "left_vel_mm_s", "battery_v", "motors_enabled", "front_bumpers", "flags"} <= set(rows[0])


def test_monitor_live_table_renders(sim_realtime: SimRobot) -> None:
    result = CliRunner().invoke(main, ["pioneer", "monitor", "--url", sim_realtime.url,
                                       "--count", "2"])
    assert result.exit_code == 0, result.output
    assert "left_vel_mm_s" in result.output and "battery_v" in result.output


def test_info_from_a_replayed_wire_log(tmp_path: Path) -> None:
    out = run("info", "--url", f"replay:{TRACE}")
    assert (out["name"], out["subtype"], out["serial"]) == ("AMRISim", "p3at", "SIM")


def test_record_writes_a_wire_log_that_replays(sim_realtime: SimRobot, tmp_path: Path) -> None:
    log = tmp_path / "wire.txt"
    result = CliRunner().invoke(main, ["pioneer", "monitor", "--url", sim_realtime.url,
                                       "--count", "10", "--json", "--record", str(log)])
    assert result.exit_code == 0, result.output
    lines = log.read_text().splitlines()
    assert lines[0].split()[1:] == ["C2R", "fa", "fb", "03", "00", "00", "00"]
    assert any(" R2C fa fb " in line for line in lines)
    # the log's times are real seconds: replay them at speed 1
    out = run("info", "--url", f"replay:{log}?speed=1")
    assert out["name"] == "daqsim"


@pytest.mark.parametrize(
    ("args", "message"),
    [(["info", "--url", "socket://127.0.0.1:1"], "cannot connect to socket://127.0.0.1:1"),
     (["info", "--url", "ftp://x"], "unknown transport URL"),
     (["drive", "--url", "loop://", "--distance-mm", "1", "--speed-mm-s", "-3"], "must be > 0")],
)
def test_errors_are_one_clear_line(args: list[str], message: str) -> None:
    result = CliRunner().invoke(main, ["pioneer", *args])
    assert result.exit_code != 0
    assert message in result.output


@pytest.fixture
def sim_subprocess() -> Iterator[str]:
    proc = subprocess.Popen([DAQ, "sim", "pioneer", "--pty"], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    url = proc.stdout.readline().strip()
    yield url
    proc.send_signal(signal.SIGTERM)
    proc.wait(REALTIME_WAIT_S)
    proc.stdout.close()


def test_commands_against_daq_sim_pioneer_on_a_pty(sim_subprocess: str) -> None:
    url = sim_subprocess
    assert url.startswith("/dev/")
    out = subprocess.run([DAQ, "pioneer", "drive", "--url", url, "--distance-mm", "300"],
                         capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["x_mm"] == pytest.approx(300, abs=15)


def test_ctrl_c_stops_the_robot() -> None:
    sim = serve("tcp", seed=5)
    try:
        proc = subprocess.Popen([DAQ, "pioneer", "drive", "--url", sim.url, "--distance-mm", "100000"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 2 * REALTIME_WAIT_S
        while sim.snapshot()["wheel_velocities_mm_s"][0] < 200:
            assert time.monotonic() < deadline and proc.poll() is None, proc.stderr
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGINT)
        proc.communicate(timeout=REALTIME_WAIT_S)
        assert proc.returncode != 0
        sim.wait_until(lambda: sim.snapshot()["wheel_velocities_mm_s"] == (0.0, 0.0))
        snap = sim.snapshot()
        assert not snap["connected"] and not snap["motors_enabled"] and not snap["watchdog_tripped"]
    finally:
        sim.stop()
