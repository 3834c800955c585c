"""Study: heading source and reset policy on the calibration spec's toy route (§10.3).

Route: 8 legs of 5 m at 0.3 m/s with 90° point turns at 30 °/s; residual gyro bias 0.05 °/s, gyro
scale error 0.1 %, wheel skid in turns 2 ± 3 % (encoders over-report the turn), calibrated wheels.
The same packet streams (ENCODERpac + GYROpac, 10 Hz / 40 Hz) feed three heading sources of
`daq.localization.fusion.FusionFilter`: encoders only, gyro only, and the gated fusion; each with
and without a pose reset at every leg start. The filter starts 0.05 °/s off and re-estimates the
bias at the 2 s stop before every leg, as it does on the robot; straights have no wheel error, so
"encoders with reset" is exact by construction (the spec's table adds wheel noise). Reports the median over seeds of the worst error per
metre of straight and of the final heading error. Prints a table, writes
out/fusion_route.json (an accuracy study, not a benchmark: it has no speed goal).
"""

from __future__ import annotations

import json
import math
import statistics
import sys
from pathlib import Path

import numpy as np

from daq.localization.calibration_file import OdometryCalibration
from daq.localization.fusion import FusionConfig, FusionFilter
from daq.localization.gyro import DEG_S_PER_COUNT_PER_SCALER, GYRO_SCALER_NOMINAL
from daq.localization.odometry import Pose2D, advance

RESULTS = Path(__file__).resolve().parents[1] / "out" / "fusion_route.json"
TICKS_MM = 138.0
WHEELBASE_MM = 588.0
LEGS, LEG_MM, SPEED_MM_S, TURN_DEG_S = 8, 5000.0, 300.0, 30.0
BIAS_DEG_S, SCALE_ERR, SKID_MEAN, SKID_SD = 0.05, 0.001, 0.02, 0.03
SEEDS = 40
SOURCES = {
    "encoders": None,
    "gyro": FusionConfig(gyro_weight=1.0, slip_threshold_deg=1e9),
    "gated fusion": FusionConfig(),
}


def run(source: str, reset_each_leg: bool, seed: int) -> tuple[float, float]:
    """(worst lateral error per metre of straight in cm/m, final heading error in degrees)."""
    rng = np.random.default_rng(seed)
    cal = OdometryCalibration(ticks_mm_basis=TICKS_MM, wheelbase_mm=WHEELBASE_MM, gyro_bias_counts=512.0)
    config = SOURCES[source] or FusionConfig()
    f = FusionFilter(cal, config)
    lsb = DEG_S_PER_COUNT_PER_SCALER * GYRO_SCALER_NOMINAL
    bias_counts = 512.0 - BIAS_DEG_S / lsb
    true = Pose2D()
    ticks = [0.0, 0.0]
    t = 0.0
    f.on_encoder(0, 0, t)

    def pose() -> Pose2D:
        return f.encoder.pose if source == "encoders" else f.pose

    def cycle(ds_true: float, dth_true_deg: float, dth_wheels_deg: float, cmd_rot: float) -> None:
        nonlocal true, t
        rate = dth_true_deg / 0.1
        k = 1.0 + SCALE_ERR
        counts = bias_counts - rate / (lsb * k)
        f.set_command(SPEED_MM_S if ds_true else 0.0, cmd_rot)
        f.on_gyro([(int(round(counts + rng.normal(0, 0.5))), 30) for _ in range(4)], t)
        half = math.radians(dth_wheels_deg) * WHEELBASE_MM / 2.0
        ticks[0] += (ds_true - half) * TICKS_MM
        ticks[1] += (ds_true + half) * TICKS_MM
        t += 0.1
        f.on_encoder(int(round(ticks[0])), int(round(ticks[1])), t)
        true = advance(true, ds_true, dth_true_deg)

    worst = 0.0
    for leg in range(LEGS):
        for _ in range(20):  # 2 s stop: bias update
            cycle(0.0, 0.0, 0.0, 0.0)
        if reset_each_leg:
            f.reset_pose(true, t, "leg start")
        start_err = math.hypot(pose().x_mm - true.x_mm, pose().y_mm - true.y_mm)
        for _ in range(int(LEG_MM / SPEED_MM_S / 0.1)):
            cycle(SPEED_MM_S * 0.1, 0.0, 0.0, 0.0)
        end_err = math.hypot(pose().x_mm - true.x_mm, pose().y_mm - true.y_mm)
        worst = max(worst, (end_err - start_err) / 10.0 / (LEG_MM / 1000.0))
        if leg < LEGS - 1:
            skid = 1.0 + rng.normal(SKID_MEAN, SKID_SD)
            n = int(90.0 / TURN_DEG_S / 0.1)
            for _ in range(n):
                step = TURN_DEG_S * 0.1
                cycle(0.0, step, step * skid, TURN_DEG_S)
    return worst, abs(pose().th_deg - true.th_deg)


def main() -> int:
    rows = []
    for source in SOURCES:
        for reset in (False, True):
            out = [run(source, reset, seed) for seed in range(SEEDS)]
            rows.append({
                "heading_source": source, "reset_each_leg": reset,
                "worst_cm_per_m_median": statistics.median(o[0] for o in out),
                "final_heading_error_deg_median": statistics.median(o[1] for o in out),
                "seeds": SEEDS,
            })
    print(f"{'heading source':<14} {'reset':<6} {'worst cm/m (median)':>20} {'final heading ° (median)':>25}")
    for r in rows:
        print(f"{r['heading_source']:<14} {'yes' if r['reset_each_leg'] else 'no':<6} "
              f"{r['worst_cm_per_m_median']:>20.2f} {r['final_heading_error_deg_median']:>25.2f}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"route": {"legs": LEGS, "leg_mm": LEG_MM, "bias_deg_s": BIAS_DEG_S,
                                             "scale_error": SCALE_ERR, "skid_mean": SKID_MEAN, "skid_sd": SKID_SD},
                                   "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
