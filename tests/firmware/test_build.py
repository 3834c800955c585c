"""The avr-gcc build: warnings as errors, flash and static RAM budgets."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware"


def _make(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["make", "-s", "-C", str(FIRMWARE), f"PYTHON={sys.executable}", *args],
                          capture_output=True, text=True, check=False)


def test_image_fits_the_budgets(avr_elf: Path) -> None:
    assert avr_elf.exists() and (avr_elf.parent / "servo.hex").exists()
    proc = _make("size")
    assert proc.returncode == 0, proc.stderr
    match = re.search(r"flash (\d+) B of 8192, static RAM (\d+) B of 1024", proc.stdout)
    assert match, proc.stdout
    flash, ram = int(match[1]), int(match[2])
    print(f"servo.elf flash {flash} B, static RAM {ram} B")
    assert 1000 < flash <= 8192 and 100 < ram <= 1024


def test_size_check_fails_beyond_a_budget(avr_elf: Path) -> None:
    proc = _make("size", "FLASH_BUDGET=1024")
    assert proc.returncode != 0 and "flash budget exceeded" in proc.stderr
    proc = _make("size", "RAM_BUDGET=64")
    assert proc.returncode != 0 and "static RAM budget exceeded" in proc.stderr


def test_build_uses_warnings_as_errors_and_section_gc(avr_elf: Path) -> None:
    proc = _make("-B", "-n", "build/servo.elf")
    assert proc.returncode == 0
    compile_lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("avr-gcc") and " -c " in ln]
    assert len(compile_lines) == 3
    for line in compile_lines:
        for flag in ("-mmcu=atmega328p", "-DF_CPU=16000000UL", "-Os", "-Wall", "-Wextra", "-Werror",
                     "-ffunction-sections", "-isystem build/mavlink"):
            assert flag in line
    assert any("--gc-sections" in ln for ln in proc.stdout.splitlines())


def test_hex_is_intel_hex_of_the_elf(avr_elf: Path) -> None:
    lines = (avr_elf.parent / "servo.hex").read_text().split()
    assert lines[0].startswith(":") and lines[-1] == ":00000001FF"
    data_bytes = sum(int(line[1:3], 16) for line in lines if line[7:9] == "00")
    proc = _make("size")
    flash = int(re.search(r"flash (\d+) B", proc.stdout)[1])  # type: ignore[index]
    assert data_bytes == flash
