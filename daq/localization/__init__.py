"""Localisation: gyro + encoder fusion with resets, and the calibration procedures.

Modules: `fusion` (gated complementary filter), `gyro` (conversion, bias, Allan, temperature),
`odometry` (wheel increments to pose), `umbmark` (Borenstein & Feng formulas), `tracker` (feeds the
filter from a Pioneer driver), `pilot` (closed-loop moves on the toolkit's pose), `truth` (operator
or SIMSTAT ground truth), `procedures` (the calibration plans), `calibration_file`
(`calibration/<robot>.yaml`), `apply` (controller working values).
"""

from daq.localization.calibration_file import (
    CalibrationFileError,
    OdometryCalibration,
    load_odometry_calibration,
    save_odometry_calibration,
)
from daq.localization.fusion import FusionConfig, FusionFilter
from daq.localization.odometry import Pose2D

__all__ = [
    "CalibrationFileError",
    "FusionConfig",
    "FusionFilter",
    "OdometryCalibration",
    "Pose2D",
    "load_odometry_calibration",
    "save_odometry_calibration",
]
