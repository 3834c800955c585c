"""The type checker as part of the suite: the whole package checks under mypy as configured in
pyproject.toml ([tool.mypy]: libraries without type information are Any), and the pure and
bottom layers (codecs, transports, the store, the clock, geometry and errors) under --strict."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STRICT = ["daq/protocols", "daq/transport", "daq/store", "daq/clock.py", "daq/errors.py",
          "daq/geometry.py"]
ERROR_LINE = re.compile(r"^(?P<file>[^:\s]+\.py):\d+: error: ", re.MULTILINE)


def _mypy(*args: str, cache: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mypy", "--cache-dir", str(cache), "--no-error-summary", *args],
        cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_package_passes_mypy(tmp_path: Path) -> None:
    done = _mypy("daq", cache=tmp_path / "cache")
    assert done.returncode in (0, 1) and not done.stderr, done.stdout[-2000:] + done.stderr[-2000:]
    found = [(m["file"], line) for line in done.stdout.splitlines()
             if (m := ERROR_LINE.match(line))]
    assert found or done.returncode == 0, done.stdout[-2000:]  # a failure we could not parse
    errors = [line for _, line in found]
    assert errors == [], "\n".join(errors[:60])


def test_bottom_layers_pass_mypy_strict(tmp_path: Path) -> None:
    done = _mypy("--strict", *STRICT, cache=tmp_path / "cache")
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
