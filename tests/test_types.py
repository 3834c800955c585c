"""The type checker as part of the suite: the pure and bottom layers (codecs, transports, the
store, the clock, geometry and errors) check under mypy --strict (configuration in
pyproject.toml: libraries without type information are Any)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STRICT = ["daq/protocols", "daq/transport", "daq/store", "daq/clock.py", "daq/errors.py",
          "daq/geometry.py"]


def test_bottom_layers_pass_mypy_strict(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "mypy", "--strict", "--cache-dir", str(tmp_path / "cache"),
         "--no-error-summary", *STRICT],
        cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
