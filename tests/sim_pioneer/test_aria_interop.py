"""Optional: the reference ARIA client (AriaCoda examples) against our simulator.

AriaCoda is not on PyPI or Debian; these run only where its examples are built and
ARIA_EXAMPLES_DIR names the folder holding simpleConnect / simpleMotionCommands.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from daq.clock import RealClock
from daq.sim.pioneer import PioneerModel, PioneerSimServer

EXAMPLES = Path(os.environ.get("ARIA_EXAMPLES_DIR", "/nonexistent"))


def _example(name: str) -> Path:
    exe = EXAMPLES / name
    if not (exe.is_file() and os.access(exe, os.X_OK)):
        pytest.skip(f"AriaCoda example {name} not found: set ARIA_EXAMPLES_DIR to run it")
    return exe


def test_simple_connect() -> None:
    exe = _example("simpleConnect")
    model = PioneerModel(seed=1)
    with PioneerSimServer(model, clock=RealClock()) as server:
        host, port = server.serve_tcp("127.0.0.1", 0)
        r = subprocess.run([str(exe), "-rh", host, "-rrtp", str(port)], capture_output=True,
                           text=True, timeout=60, check=False)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert "Connected to robot." in out
    assert "Subtype: p3at" in out
    assert "Connected to simulator, not connecting to additional hardware components." in out


def test_simple_motion_commands() -> None:
    exe = _example("simpleMotionCommands")
    model = PioneerModel(seed=1)
    with PioneerSimServer(model, clock=RealClock()) as server:
        host, port = server.serve_tcp("127.0.0.1", 0)
        r = subprocess.run([str(exe), "-rh", host, "-rrtp", str(port)], capture_output=True,
                           text=True, timeout=120, check=False)
        x, y, th = model.odometry_pose
    assert r.returncode == 0, r.stdout + r.stderr
    # VEL 250 for 5 s, turns of +50° and -100°, VEL 150 for 5 s (cf. the AMRISim trace's end).
    assert 1200 < x < 2300 and -900 < y < -200 and -60 < th < -35
