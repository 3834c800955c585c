"""Map a toolkit calibration onto controller working values and write them, with confirmation.

TICKSMM (#93), REVCOUNT (#88) and DRIFTFACTOR (#89) are working values until the controller is
reset (only ARCOScf writes FLASH); GYROCALCW/CCW (#38/#39) only matter with firmware gyro fusion.
Formulas (docs/guide/calibration.md#robot-parameters):
  DriftFactor = 8192·(1/E_d − 1), assuming ARCOS scales the left count by (1 + DF/8192) — the sign
  is UNCONFIRMED on hardware: run the DriftFactor sign check before trusting it;
  TicksMM = 1/m_R (right wheel mm per tick; with that DriftFactor the mean scale is right);
  RevCount = RevCount_basis·b_eff/b₀ (ratio only: b₀ = 2/DiffConvFactor is taken to be the track
  the basis RevCount stands for; RevCount's absolute unit is UNCONFIRMED);
  GyroCW/CCW = basis·k̂_dir/k_nom.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from daq.localization.calibration_file import OdometryCalibration
from daq.localization.gyro import GYRO_SCALER_NOMINAL
from daq.localization.odometry import NOMINAL_WHEELBASE_MM

DRIFT_FACTOR_SIGN_NOTE = "DriftFactor sign assumed (left count × (1 + DF/8192)); confirm on hardware"


MAX_COMMAND_ARG = 32767
"""P2OS int arguments carry a 15-bit magnitude: larger working values cannot be sent."""


@dataclass(frozen=True)
class ControllerChange:
    """One working value: its name, the value the controller reported, and the one to send."""

    name: str
    before: int | None
    after: int

    @property
    def sendable(self) -> bool:
        """Whether the value fits a P2OS int argument (|v| ≤ 32767, > 0 except DriftFactor)."""
        if self.name == "drift_factor":
            return abs(self.after) <= MAX_COMMAND_ARG
        return 0 < self.after <= MAX_COMMAND_ARG


def controller_values(
    calibration: OdometryCalibration,
    *,
    rev_count_basis: int | None,
    gyro_cw_basis: int | None = None,
    gyro_ccw_basis: int | None = None,
) -> OdometryCalibration:
    """A copy of `calibration` with ticks_mm, rev_count, drift_factor (and gyro_cw/ccw) filled in."""
    g = calibration.geometry
    drift = round(8192.0 * (1.0 / calibration.wheel_ratio - 1.0))
    ticks_mm = round(1.0 / g.mm_per_tick_right)
    changes: dict[str, Any] = {"drift_factor": int(drift), "ticks_mm": int(ticks_mm)}
    if rev_count_basis:
        changes["rev_count"] = int(round(rev_count_basis * calibration.wheelbase_mm / NOMINAL_WHEELBASE_MM))
    if gyro_cw_basis:
        changes["gyro_cw"] = int(round(gyro_cw_basis * calibration.gyro_scale_cw / GYRO_SCALER_NOMINAL))
    if gyro_ccw_basis:
        changes["gyro_ccw"] = int(round(gyro_ccw_basis * calibration.gyro_scale_ccw / GYRO_SCALER_NOMINAL))
    return dataclasses.replace(calibration, **changes)


def plan_changes(calibration: OdometryCalibration, config: Any, *, include_gyro: bool = False) -> list[ControllerChange]:
    """Working values to send, in the order ARCOS wants them: TicksMM, RevCount, DriftFactor."""
    out: list[ControllerChange] = []
    pairs = [("ticks_mm", calibration.ticks_mm), ("rev_count", calibration.rev_count),
             ("drift_factor", calibration.drift_factor)]
    if include_gyro:
        pairs += [("gyro_cw", calibration.gyro_cw), ("gyro_ccw", calibration.gyro_ccw)]
    for name, value in pairs:
        if value is None:
            continue
        before = getattr(config, name, None) if config is not None else None
        out.append(ControllerChange(name, before, int(value)))
    return out


def format_changes(changes: list[ControllerChange]) -> str:
    """A small before/after table."""
    lines = [f"{'value':<14}{'before':>10}{'after':>10}"]
    for c in changes:
        before = "?" if c.before is None else str(c.before)
        lines.append(f"{c.name:<14}{before:>10}{c.after:>10}")
    return "\n".join(lines)


def apply_changes(
    robot: Any,
    changes: list[ControllerChange],
    confirm: Callable[[str], bool],
    say: Callable[[str], None] = print,
) -> bool:
    """Show the table, ask `confirm`, then send each value through the driver; False if declined."""
    if not changes:
        say("nothing to write to the controller")
        return False
    say(format_changes(changes))
    for c in changes:
        if not c.sendable:
            say(f"warning: {c.name} = {c.after} cannot be sent as a working value (limit {MAX_COMMAND_ARG})")
    if any(c.name == "drift_factor" for c in changes):
        say(DRIFT_FACTOR_SIGN_NOTE)
    if not confirm("Write these working values to the robot controller?"):
        say("controller left unchanged")
        return False
    senders: dict[str, Callable[[int], None]] = {
        "ticks_mm": robot.set_ticks_mm,
        "rev_count": robot.set_rev_count,
        "drift_factor": robot.set_drift_factor,
    }
    for name in ("gyro_cw", "gyro_ccw"):
        sender = getattr(robot, f"set_{name}", None)
        if sender is not None:
            senders[name] = sender
    for c in changes:
        sender = senders.get(c.name)
        if not c.sendable:
            say(f"{c.name} = {c.after} not sent: outside the command's range (1..{MAX_COMMAND_ARG}); "
                "set it in FLASH with ARCOScf")
            continue
        if sender is None:
            say(f"{c.name} not sent: this driver has no command for it (recorded in the calibration file)")
            continue
        sender(c.after)
    say("written (working values: they last until the controller is reset)")
    return True
