"""Recovery study over random truths from the spec's ranges (§11.1), on the simulator; opt-in (slow)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from simrig import served, truth_of

from daq.localization import procedures as proc
from daq.localization.calibration_file import OdometryCalibration
from daq.localization.link import open_robot
from daq.localization.truth import SimTruth
from daq.sim.pioneer import PioneerErrors

N_DRAWS = 8


def draw(seed: int) -> PioneerErrors:
    rng = np.random.default_rng(seed)
    ratio = rng.uniform(0.98, 1.02)
    mean = rng.uniform(0.985, 1.015)
    left = 2 * mean / (ratio + 1)
    return PioneerErrors(
        left_wheel_scale=left, right_wheel_scale=left * ratio, ticks_mm_scale=rng.uniform(0.985, 1.015),
        wheelbase_scale=rng.uniform(1.3, 1.6) / 1.47, gyro_bias_deg_s=rng.uniform(-4.5, 4.5),
        gyro_scale_cw=rng.uniform(0.97, 1.03), gyro_scale_ccw=rng.uniform(0.97, 1.03), gyro_noise_deg_s=0.5,
    )


def calibrate_one(errors: PioneerErrors, seed: int) -> dict[str, float]:
    truth = truth_of(errors)
    with served(errors, seed=seed) as (_server, url, clock):
        robot = open_robot(url, clock)
        sim = SimTruth(robot, robot.clock)
        s = proc.Session.start(robot, sim, OdometryCalibration(), say=lambda _m: None, seed=seed)
        try:
            proc.gyro_bias(s, 30.0)
            proc.straight_test(s, 3000.0, 1)
            proc.rotation_test(s, 5, rest_s=30.0)
            proc.umbmark_pass(s, 2000.0, 2, first_pass=True)
            proc.umbmark_pass(s, 2000.0, 2, first_pass=False)
            check = proc.check(s, 20)
        finally:
            s.close()
            sim.close()
            robot.close()
    c = s.calibration
    return {
        "distance_scale": abs(c.distance_scale - truth.distance_scale),
        "wheel_ratio": abs(c.wheel_ratio - truth.wheel_ratio),
        "wheelbase": abs(c.wheelbase_mm / truth.wheelbase_mm - 1),
        "k_ccw": abs(c.gyro_scale_ccw / truth.gyro_scale_ccw - 1),
        "k_cw": abs(c.gyro_scale_cw / truth.gyro_scale_cw - 1),
        "bias": abs(c.gyro_bias_counts - truth.gyro_bias_counts),
        "check_max_mm_per_m": check.max_mm_per_m,
    }


TOLERANCES = {"distance_scale": 1e-3, "wheel_ratio": 1e-3, "wheelbase": 3e-3, "k_ccw": 2e-3, "k_cw": 2e-3,
              "bias": 0.05, "check_max_mm_per_m": 25.0}


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_recovery_over_random_truths() -> None:
    results = [calibrate_one(draw(seed), seed) for seed in range(N_DRAWS)]
    for key, tol in TOLERANCES.items():
        values = [r[key] for r in results]
        print(f"{key:<20} median {np.median(values):.2e}  max {max(values):.2e}  tolerance {tol:.1e}")
    ok = sum(all(r[k] <= t for k, t in TOLERANCES.items()) for r in results)
    assert ok >= 0.95 * N_DRAWS, results
