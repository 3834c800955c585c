"""`daq sim pioneer` as a real process: first stdout line, serving, SIGTERM, SIM_EXIT, bad input."""

from __future__ import annotations

import select
import signal
import subprocess
import sys
from pathlib import Path

from click.testing import CliRunner

from daq.cli.sim_pioneer import sim_pioneer
from daq.protocols.p2os import Cmd, ConfigPacket, Sip, SyncReply

from .conftest import RawClient

LAUNCH = [sys.executable, "-c", "from daq.cli import main; main()", "sim", "pioneer"]


def start(*args: str) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen([*LAUNCH, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    assert proc.stdout is not None
    readable, _, _ = select.select([proc.stdout], [], [], 20)
    assert readable, "no first line from daq sim pioneer"
    return proc, proc.stdout.readline().strip()


def talk(url: str) -> None:
    c = RawClient(url)
    try:
        for n in (0, 1, 2):
            c.command(n)
            c.wait_for(SyncReply, 2.0)
        c.command(Cmd.OPEN, 1)
        c.command(Cmd.CONFIG, 1)
        cfg = c.wait_for(ConfigPacket, 2.0).packet
        assert cfg.serial_num == "SIM" and cfg.subtype == "p3at-sh"
        assert c.wait_for(Sip, 2.0)
    finally:
        c.close()


def test_pty_first_line_then_serves_until_sigterm() -> None:
    proc, path = start("--pty", "--subclass", "p3at-sh", "--seed", "4")
    try:
        assert Path(path).exists() and path.startswith("/dev/")
        talk(path)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()  # type: ignore[union-attr]
        proc.stderr.close()  # type: ignore[union-attr]


def test_tcp_serves_and_sim_exit_sets_exit_code(tmp_path: Path) -> None:
    errors = tmp_path / "errors.yaml"
    errors.write_text("left_wheel_scale: 1.01\n")
    proc, url = start("--tcp", "127.0.0.1:0", "--subclass", "p3at-sh", "--errors", str(errors),
                      "--time-scale", "2", "--ignore-command", "62")
    try:
        assert url.startswith("socket://127.0.0.1:")
        talk(url)
        c = RawClient(url)  # a second client after the first left
        c.command(Cmd.SIM_EXIT, 5)
        assert proc.wait(10) == 5
        c.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()  # type: ignore[union-attr]
        proc.stderr.close()  # type: ignore[union-attr]


def test_sigint_exits_cleanly() -> None:
    proc, _path = start("--pty")
    try:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()  # type: ignore[union-attr]
        proc.stderr.close()  # type: ignore[union-attr]


def test_bad_arguments(tmp_path: Path) -> None:
    runner = CliRunner()
    r = runner.invoke(sim_pioneer, [])
    assert r.exit_code == 2 and "exactly one of --tcp" in r.output
    r = runner.invoke(sim_pioneer, ["--tcp", "nowhere"])
    assert r.exit_code == 2 and "HOST:PORT" in r.output
    bad = tmp_path / "e.yaml"
    bad.write_text("wheel_scale: 2\n")
    r = runner.invoke(sim_pioneer, ["--pty", "--errors", str(bad)])
    assert r.exit_code == 2 and "'wheel_scale'" in r.output and "e.yaml" in r.output
    r = runner.invoke(sim_pioneer, ["--pty", "--time-scale", "0"])
    assert r.exit_code == 2 and "--time-scale" in r.output
