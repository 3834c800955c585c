"""`daq.cli.allocator`: freed large blocks stay in the heap (for the next temporaries of a large
analysis) until released. Checked in a fresh process, by its resident memory (Linux /proc)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

PROBE = """
import json, sys
import numpy as np
from daq.cli import allocator

def rss_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024

keep = allocator.keep_freed_memory() if sys.argv[1] == "keep" else False
base = rss_mb()
block = np.ones(25_000_000)  # 200 MB, touched
del block
after_free = rss_mb() - base
released = allocator.release_freed_memory()
print(json.dumps({"keep": keep, "after_free_mb": after_free,
                  "after_release_mb": rss_mb() - base, "released": released}))
"""


def probe(mode: str) -> dict[str, float]:
    done = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True,
                          check=True, timeout=120)
    return json.loads(done.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc and /proc: Linux only")
def test_freed_blocks_stay_until_released() -> None:
    kept = probe("keep")
    assert kept["keep"] is True
    assert kept["after_free_mb"] > 150  # the 200 MB block is held for reuse
    assert kept["released"] and kept["after_release_mb"] < 50
    default = probe("default")
    assert default["after_free_mb"] < 50  # glibc unmaps a block this large at once


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc and /proc: Linux only")
def test_the_setting_ends_with_its_block() -> None:
    # inside: a freed 200 MB block is kept; after: released, and a new one is unmapped on free
    done = subprocess.run([sys.executable, "-c", """
import numpy as np
from daq.cli import allocator
def rss_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
with allocator.kept_freed_memory() as kept:
    base = rss_mb()
    block = np.ones(25_000_000)
    del block
    inside = rss_mb() - base
after = rss_mb() - base
block = np.ones(25_000_000)
del block
print(kept, inside > 150, after < 50, rss_mb() - base < 50)
"""], capture_output=True, text=True, check=True, timeout=120)
    assert done.stdout.split() == ["True", "True", "True", "True"]
