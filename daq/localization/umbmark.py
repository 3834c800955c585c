"""UMBmark (Borenstein & Feng 1996; [BF96] in docs/references.md): square test and corrections.

Frame: x along the first leg, y to the left; a CW run makes right turns. Errors ε are the true stop
position minus the odometric one (odometry closes the square at its start), millimetres. Angles in
radians inside the formulas (docs/guide/calibration.md#umbmark).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from daq.errors import DataError


class UmbmarkError(DataError, ValueError):
    """UMBmark data or results that must not be used."""


MAX_PASS1_WHEELBASE_ERROR = 0.2
"""Refuse a first pass with |E_b − 1| beyond this: the wheelbase was far off
(docs/guide/calibration.md#umbmark)."""
MAX_PASS1_WHEEL_RATIO_ERROR = 0.2
"""Tyres differing by 20 % are not a calibration problem: such an E_d comes from a bad run."""


@dataclass(frozen=True)
class SquareRun:
    """One UMBmark run: direction ("cw"/"ccw") and stop error (true − odometry) in mm."""

    direction: str
    error_x_mm: float
    error_y_mm: float

    def __post_init__(self) -> None:
        if self.direction not in ("cw", "ccw"):
            raise UmbmarkError(f"run direction must be 'cw' or 'ccw', got {self.direction!r}")


@dataclass(frozen=True)
class UmbmarkResult:
    """Centres of gravity (mm), E_max,syst (mm), α, β (rad), E_d = D_R/D_L, E_b = b_true/b, and the
    scatter of the runs around each centre (mm rms)."""

    side_mm: float
    wheelbase_mm: float
    x_cw_mm: float
    y_cw_mm: float
    x_ccw_mm: float
    y_ccw_mm: float
    e_max_syst_mm: float
    alpha_rad: float
    beta_rad: float
    wheel_ratio: float
    wheelbase_ratio: float
    scatter_cw_mm: float
    scatter_ccw_mm: float
    n_cw: int
    n_ccw: int

    @property
    def c_left(self) -> float:
        """D_L,new / D_avg."""
        return 2.0 / (self.wheel_ratio + 1.0)

    @property
    def c_right(self) -> float:
        """D_R,new / D_avg."""
        return 2.0 / (1.0 / self.wheel_ratio + 1.0)


def wheel_split(wheel_ratio: float) -> tuple[float, float]:
    """(c_L, c_R): left and right diameters over the mean for D_R/D_L = `wheel_ratio`."""
    if not math.isfinite(wheel_ratio) or wheel_ratio <= 0:
        raise UmbmarkError(f"wheel ratio must be finite and > 0, got {wheel_ratio}")
    return 2.0 / (wheel_ratio + 1.0), 2.0 / (1.0 / wheel_ratio + 1.0)


def corrections(
    x_cw_mm: float, y_cw_mm: float, x_ccw_mm: float, y_ccw_mm: float, side_mm: float, wheelbase_mm: float
) -> tuple[float, float, float, float]:
    """(α, β, E_d, E_b) from the four centres of gravity ([BF96])."""
    four_l = -4.0 * side_mm
    alpha = 0.5 * ((x_cw_mm + x_ccw_mm) / four_l + (y_cw_mm - y_ccw_mm) / four_l)
    beta = 0.5 * ((x_cw_mm - x_ccw_mm) / four_l + (y_cw_mm + y_ccw_mm) / four_l)
    if beta == 0.0:
        e_d = 1.0
    else:
        radius = (side_mm / 2.0) / math.sin(beta / 2.0)
        denom = radius - wheelbase_mm / 2.0
        e_d = (radius + wheelbase_mm / 2.0) / denom if denom != 0 else math.inf
    e_b = (math.pi / 2.0) / (math.pi / 2.0 - alpha)
    return alpha, beta, e_d, e_b


def evaluate(runs: Sequence[SquareRun], side_mm: float, wheelbase_mm: float) -> UmbmarkResult:
    """Centres of gravity, E_max,syst and the correction factors of a set of CW and CCW runs."""
    if side_mm <= 0 or wheelbase_mm <= 0:
        raise UmbmarkError(f"side and wheelbase must be > 0 mm, got {side_mm}, {wheelbase_mm}")
    cw = np.array([(r.error_x_mm, r.error_y_mm) for r in runs if r.direction == "cw"], dtype=float).reshape(-1, 2)
    ccw = np.array([(r.error_x_mm, r.error_y_mm) for r in runs if r.direction == "ccw"], dtype=float).reshape(-1, 2)
    if len(cw) == 0 or len(ccw) == 0:
        raise UmbmarkError(f"UMBmark needs CW and CCW runs, got {len(cw)} CW and {len(ccw)} CCW")
    if not (np.all(np.isfinite(cw)) and np.all(np.isfinite(ccw))):
        raise UmbmarkError("a UMBmark stop error is NaN or inf")
    g_cw, g_ccw = cw.mean(axis=0), ccw.mean(axis=0)
    alpha, beta, e_d, e_b = corrections(g_cw[0], g_cw[1], g_ccw[0], g_ccw[1], side_mm, wheelbase_mm)

    def scatter(points: np.ndarray, centre: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.sum((points - centre) ** 2, axis=1))))

    return UmbmarkResult(
        side_mm=side_mm,
        wheelbase_mm=wheelbase_mm,
        x_cw_mm=float(g_cw[0]),
        y_cw_mm=float(g_cw[1]),
        x_ccw_mm=float(g_ccw[0]),
        y_ccw_mm=float(g_ccw[1]),
        e_max_syst_mm=float(max(np.hypot(*g_cw), np.hypot(*g_ccw))),
        alpha_rad=alpha,
        beta_rad=beta,
        wheel_ratio=e_d,
        wheelbase_ratio=e_b,
        scatter_cw_mm=scatter(cw, g_cw),
        scatter_ccw_mm=scatter(ccw, g_ccw),
        n_cw=len(cw),
        n_ccw=len(ccw),
    )


def check_first_pass(result: UmbmarkResult) -> None:
    """Refuse a pass-1 result that the small-angle formulas cannot have produced correctly."""
    if not math.isfinite(result.wheel_ratio) or abs(result.wheel_ratio - 1.0) > MAX_PASS1_WHEEL_RATIO_ERROR:
        raise UmbmarkError(
            f"UMBmark gave an impossible wheel ratio E_d = {result.wheel_ratio}: the wheelbase is far off, "
            "run rotation test first (daq calibrate rotation)"
        )
    if abs(result.wheelbase_ratio - 1.0) > MAX_PASS1_WHEELBASE_ERROR:
        raise UmbmarkError(
            f"UMBmark pass 1 gave E_b = {result.wheelbase_ratio:.3f} (more than "
            f"{MAX_PASS1_WHEELBASE_ERROR:.0%} off): run rotation test first (daq calibrate rotation)"
        )


def apply_correction(wheel_ratio_old: float, wheelbase_mm_old: float, result: UmbmarkResult) -> tuple[float, float]:
    """(new D_R/D_L, new wheelbase mm): both corrected multiplicatively (two passes)."""
    return wheel_ratio_old * result.wheel_ratio, wheelbase_mm_old * result.wheelbase_ratio
