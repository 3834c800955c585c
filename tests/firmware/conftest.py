"""Fixtures that build the firmware pieces once (under a lock, so xdist workers share them).

A missing toolchain skips; with DAQ_REQUIRE_FIRMWARE=1 or under CI (CI=true) it fails instead,
so a skipped firmware suite never looks green.
"""

from __future__ import annotations

import ctypes
import fcntl
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware"
BUILD = FIRMWARE / "build"


def _missing(what: str) -> None:
    if os.environ.get("DAQ_REQUIRE_FIRMWARE") == "1" or os.environ.get("CI") == "true":
        pytest.fail(f"{what} (DAQ_REQUIRE_FIRMWARE=1 or CI=true forbids skipping)")
    pytest.skip(what)


def make(target: str) -> None:
    """`make -C firmware TARGET` under an exclusive lock; fails the test with make's output."""
    BUILD.mkdir(exist_ok=True)
    with open(BUILD / ".make.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        proc = subprocess.run(["make", "-s", "-C", str(FIRMWARE), target, f"PYTHON={sys.executable}"],
                              capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        pytest.fail(f"make {target} failed:\n{proc.stdout}\n{proc.stderr}")


@pytest.fixture(scope="session")
def host_build() -> Path:
    """Host shared libraries of the logic and node modules."""
    if shutil.which(os.environ.get("CC", "gcc")) is None:
        _missing("host gcc not found")
    make("host")
    return BUILD


@pytest.fixture(scope="session")
def logic_lib(host_build: Path) -> ctypes.CDLL:
    return ctypes.CDLL(str(host_build / "libservo_logic.so"))


@pytest.fixture(scope="session")
def node_lib(host_build: Path) -> ctypes.CDLL:
    return ctypes.CDLL(str(host_build / "libservo_node.so"))


@pytest.fixture(scope="session")
def avr_elf() -> Path:
    """The production image, built with avr-gcc (size budgets checked by the build)."""
    if shutil.which("avr-gcc") is None or shutil.which("avr-size") is None:
        _missing("avr-gcc/binutils-avr not installed (apt: gcc-avr avr-libc binutils-avr)")
    make("firmware")
    return BUILD / "servo.elf"


@pytest.fixture(scope="session")
def simavr_ready(avr_elf: Path) -> Path:
    """Builds the simavr harnesses; returns the ELF to simulate."""
    if not Path("/usr/include/simavr/sim_avr.h").exists():
        _missing("simavr headers not installed (apt: simavr libsimavr-dev)")
    make("sim")
    return avr_elf
