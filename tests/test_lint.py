"""The linter as part of the suite: pyflakes, bugbear, pyupgrade, isort and pep8-naming on the
package, its tests, benchmarks and scripts (rules in pyproject.toml, [tool.ruff.lint])."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_is_clean() -> None:
    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    assert ruff is not None, "ruff is not installed: it is in the test extra (.[test])"
    done = subprocess.run([ruff, "check", "--no-cache", "daq", "tests", "bench", "scripts"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-4000:]
