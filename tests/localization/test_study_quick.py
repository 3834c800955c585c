"""The recovery property of the calibration study (§11.1) on two random truths, in the default run.

The full study (`test_study_slow.py`, `-m slow`) asks >= 95 % of 8 draws to recover every
parameter within tolerance; here two draws of the same distribution must both recover.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from test_study_slow import TOLERANCES, calibrate_one, draw

QUICK_SEEDS = (0, 1)


def test_recovery_on_two_random_truths() -> None:
    results = [calibrate_one(draw(seed), seed) for seed in QUICK_SEEDS]
    misses = [(seed, key, r[key], tol) for seed, r in zip(QUICK_SEEDS, results, strict=True)
              for key, tol in TOLERANCES.items() if r[key] > tol]
    assert misses == []
