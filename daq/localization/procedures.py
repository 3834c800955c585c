"""Calibration procedures: each a plan the robot drives through the driver, with a truth source.

Order (docs/guide/calibration.md#sequence): gyro bias at rest → straight (distance scale) → rotation
(effective track, gyro scale per direction) → UMBmark pass 1 → apply → pass 2 → apply. Encoder steps
drive on encoder-only odometry with the gyro logged; the check drives on the fused pose. Every
procedure returns a result with the values, their uncertainties and the raw measurements, and a new
OdometryCalibration with the result applied.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from daq.clock import Clock
from daq.errors import DeviceError
from daq.localization import umbmark
from daq.localization.calibration_file import OdometryCalibration
from daq.localization.gyro import (
    GYRO_RATE_HZ,
    GyroError,
    counts_to_rate_deg_s,
    estimate_bias,
    fit_bias_temperature,
    integrate_counts_deg,
    noise_terms,
    overlapping_adev,
    scale_from_turn,
)
from daq.localization.odometry import Pose2D
from daq.localization.pilot import Pilot, PilotConfig
from daq.localization.session_log import SessionLog
from daq.localization.tracker import RobotTracker
from daq.localization.truth import TruthSource


class ProcedureError(DeviceError, RuntimeError):
    """A procedure whose measurements cannot give a trustworthy result."""


@dataclass
class Session:
    """A connected robot, its tracker and pilot, a truth source and the calibration being built."""

    robot: Any
    tracker: RobotTracker
    truth: TruthSource
    calibration: OdometryCalibration
    clock: Clock
    pilot_config: PilotConfig = PilotConfig()
    say: Callable[[str], None] = print
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    log: SessionLog | None = None  # measurements saved as taken, and those of a resumed session

    @classmethod
    def start(
        cls,
        robot: Any,
        truth: TruthSource,
        calibration: OdometryCalibration,
        *,
        pilot_config: PilotConfig = PilotConfig(),
        say: Callable[[str], None] = print,
        seed: int = 0,
    ) -> Session:
        tracker = RobotTracker(robot, calibration)
        tracker.wait_update(5.0)
        return cls(robot, tracker, truth, calibration, robot.clock, pilot_config, say, np.random.default_rng(seed))

    def pilot(self, source: str = "encoder") -> Pilot:
        return Pilot(self.robot, self.tracker, self.pilot_config, source)

    def adopt(self, calibration: OdometryCalibration) -> None:
        """Make `calibration` the one the tracker integrates with from now on."""
        self.calibration = calibration
        self.tracker.set_calibration(calibration)

    def close(self) -> None:
        self.tracker.close()

    def measured(self, procedure: str, key: str, measure: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        """Run `key` of `procedure`: `measure()`, saved in the session log as soon as it is taken;
        in a resumed session, the values saved before (the robot does not repeat the run)."""
        if self.log is None:
            return measure()
        run, resumed = self.log.measured(procedure, key, measure)
        if resumed:
            self.say(f"{procedure} {key}: measured before, taken from {self.log.path.name}")
        return dict(run)


def _uncert(cal: OdometryCalibration, **values: float) -> dict[str, float]:
    out = dict(cal.uncertainties)
    out.update({k: float(v) for k, v in values.items()})
    return out


def _raw(cal: OdometryCalibration, key: str, value: Any) -> dict[str, Any]:
    out = dict(cal.raw)
    out[key] = value
    return out


# --- gyro bias --------------------------------------------------------------------------------


@dataclass
class BiasResult:
    bias_counts: float
    std_error_counts: float
    std_counts: float
    n_readings: int
    temperature_raw: float
    dithered: bool
    calibration: OdometryCalibration


def _rest_readings(session: Session, rest_s: float) -> list[tuple[float, int, int]]:
    pilot = session.pilot()
    pilot.stop()
    start = session.tracker.start_gyro_log()
    pilot.rest(rest_s)
    log = session.tracker.gyro_log(start)
    if len(log) < 10:
        raise ProcedureError(
            f"only {len(log)} gyro readings in {rest_s:.0f} s at rest: does the robot send GYROpac "
            "(FLASH HasGyro = 1, GYRO #58)?"
        )
    return log


def gyro_bias(session: Session, rest_s: float = 30.0) -> BiasResult:
    """Bias as the mean of the counts over a rest of `rest_s` seconds
    (docs/guide/calibration.md#gyro-bias-at-rest)."""
    log = _rest_readings(session, rest_s)
    est = estimate_bias([c for _, c, _ in log], [tmp for _, _, tmp in log])
    cal = dataclasses.replace(
        session.calibration,
        gyro_bias_counts=est.bias_counts,
        gyro_temp_ref_raw=est.temperature_raw if math.isfinite(est.temperature_raw) else None,
        uncertainties=_uncert(session.calibration, gyro_bias_counts=est.std_error_counts),
        raw=_raw(session.calibration, "gyro_bias", {
            "rest_s": rest_s, "n_readings": est.n_readings, "mean_counts": est.bias_counts,
            "std_counts": est.std_counts, "temperature_raw": est.temperature_raw,
        }),
    ).stamped("gyro_bias")
    session.adopt(cal)
    session.tracker.set_bias(est.bias_counts, est.n_readings)
    if not est.dithered:
        session.say(
            f"warning: at-rest gyro noise is only {est.std_counts:.2f} count rms (< 0.5): the bias mean may be "
            "off by up to ±0.5 count (≈ 0.5 °/s); consider a better gyro"
        )
    return BiasResult(est.bias_counts, est.std_error_counts, est.std_counts, est.n_readings, est.temperature_raw,
                      est.dithered, cal)


# --- straight (distance scale) --------------------------------------------------------------


def arc_length_mm(x_mm: float, y_mm: float) -> float:
    """Length of the circular arc that leaves the origin along +x and ends at (x, y)."""
    if abs(y_mm) < 1e-9:
        return abs(x_mm)
    phi = 2.0 * math.atan2(y_mm, x_mm)
    radius = (x_mm * x_mm + y_mm * y_mm) / (2.0 * y_mm)
    return abs(radius * phi)


@dataclass
class StraightResult:
    distance_scale_step: float
    distance_scale: float
    std_error: float
    ticks_mm: int
    runs: list[dict[str, float]]
    wheel_ratio_hint: float
    calibration: OdometryCalibration


def straight_test(session: Session, distance_mm: float = 3000.0, runs_each_way: int = 3, speed_mm_s: float | None = None) -> StraightResult:
    """Straights out and back along a line; Ê_s = mean(d_true/d_odo)
    (docs/guide/calibration.md#scale-test).

    The true length is the arc through the measured end point (tangent at the start), so a curved
    path from a wheel-diameter mismatch does not bias the scale.
    """
    if runs_each_way < 1 or distance_mm < 500:
        raise ProcedureError("the straight test needs ≥ 1 run each way of ≥ 500 mm (3–5 m recommended)")
    pilot = session.pilot("encoder")
    runs: list[dict[str, float]] = []
    for i in range(2 * runs_each_way):
        sign = 1.0 if i % 2 == 0 else -1.0
        label = f"straight run {i + 1}"

        def measure(sign: float = sign, label: str = label) -> dict[str, Any]:
            pilot.stop()
            session.truth.mark(label)
            start = pilot.pose
            pilot.straight(sign * distance_mm, heading_deg=start.th_deg, speed_mm_s=speed_mm_s)
            end = pilot.pose
            odo = end.relative_to(start)
            d_odo = arc_length_mm(sign * odo.x_mm, odo.y_mm)
            true = session.truth.displacement(label, Pose2D(odo.x_mm, odo.y_mm, odo.th_deg))
            d_true = arc_length_mm(sign * true.x_mm, true.y_mm)
            return {"direction": sign, "d_odo_mm": d_odo, "d_true_mm": d_true, "x_true_mm": true.x_mm,
                    "y_true_mm": true.y_mm, "x_odo_mm": odo.x_mm, "y_odo_mm": odo.y_mm}

        run = session.measured("straight", f"run {i + 1}", measure)
        runs.append(run)
        session.say(f"{label}: odometry {run['d_odo_mm']:.1f} mm, true {run['d_true_mm']:.1f} mm, "
                    f"lateral {run['y_true_mm']:+.1f} mm")
    ratios = np.array([r["d_true_mm"] / r["d_odo_mm"] for r in runs])
    step = float(ratios.mean())
    sem = float(ratios.std(ddof=1) / math.sqrt(ratios.size)) if ratios.size > 1 else math.nan
    cal0 = session.calibration
    total = cal0.distance_scale * step
    ticks_mm = int(round(cal0.ticks_mm_basis / total))
    # y_end ≈ (E_d − 1)·L²/(2 b) on forward runs driven with equal odometric wheel travel
    # (docs/guide/calibration.md#scale-test)
    fwd = [r for r in runs if r["direction"] > 0]
    y_mean = float(np.mean([r["y_true_mm"] - r["y_odo_mm"] for r in fwd]))
    hint = cal0.wheel_ratio * (1.0 + 2.0 * cal0.wheelbase_mm * y_mean / distance_mm**2)
    cal = dataclasses.replace(
        cal0, distance_scale=total, ticks_mm=ticks_mm,
        uncertainties=_uncert(cal0, distance_scale=total * sem if math.isfinite(sem) else 0.0),
        raw=_raw(cal0, "straight", {"distance_mm": distance_mm, "runs": runs}),
    ).stamped("straight")
    session.adopt(cal)
    return StraightResult(step, total, sem, ticks_mm, runs, hint, cal)


# --- rotation (effective track) and gyro scale per direction --------------------------------


@dataclass
class RotationResult:
    wheelbase_mm: float
    wheelbase_ccw_mm: float
    wheelbase_cw_mm: float
    gyro_scale_ccw: float
    gyro_scale_cw: float
    runs: list[dict[str, float]]
    calibration: OdometryCalibration


def _turn_run(session: Session, direction: float, turns: int, rot_speed_deg_s: float | None, rest_s: float,
              bias_before: float) -> tuple[dict[str, float], float]:
    """Turn `turns` full turns by encoder odometry, rest, and measure true and gyro angles; the
    gyro bias is the mean of the rests before and after
    (docs/guide/calibration.md#gyro-scale-factor). Returns (run, bias after)."""
    name = "ccw" if direction > 0 else "cw"
    label = f"rotation {name}"
    pilot = session.pilot("encoder")
    session.truth.mark(label)
    start = pilot.pose
    log_start = session.tracker.start_gyro_log()
    pilot.turn_by(direction * 360.0 * turns, rot_speed_deg_s)
    end = pilot.pose
    log = session.tracker.gyro_log(log_start)
    theta_odo = end.th_deg - start.th_deg
    theta_true = session.truth.rotation_deg(label, theta_odo)
    bias_after = gyro_bias_quick(session, rest_s)
    bias = (bias_before + bias_after) / 2.0
    scaler = session.calibration.gyro_scale_ccw if direction > 0 else session.calibration.gyro_scale_cw
    theta_gyro = integrate_counts_deg([c for _, c, _ in log], bias, scaler)
    session.say(f"{label}: odometry {theta_odo:.1f}°, true {theta_true:.1f}°, gyro {theta_gyro:.1f}°")
    run = {"direction": direction, "theta_odo_deg": theta_odo, "theta_true_deg": theta_true,
           "theta_gyro_deg": theta_gyro, "bias_before_counts": bias_before, "bias_after_counts": bias_after,
           "scaler_used": scaler, "n_gyro": len(log)}
    return run, bias_after


def gyro_bias_quick(session: Session, rest_s: float) -> float:
    """Bias from a short rest, adopted by the tracker; counts."""
    log = _rest_readings(session, rest_s)
    bias = float(np.mean([c for _, c, _ in log]))
    session.tracker.set_bias(bias, len(log))
    return bias


def rotation_test(
    session: Session, turns: int = 5, rot_speed_deg_s: float | None = None, rest_s: float = 30.0,
    update_wheelbase: bool = True, update_gyro: bool = True,
) -> RotationResult:
    """N full turns each way: b₁ = b·θ_odo/θ_true and k̂ = k·θ_true/θ_gyro
    (docs/guide/calibration.md#rotation-test)."""
    if turns < 1:
        raise ProcedureError("the rotation test needs at least one full turn each way (5 recommended)")
    procedure = "rotation" if update_wheelbase else "gyro_scale"
    bias: float | None = None
    runs = []
    for d in (1.0, -1.0):

        def measure(d: float = d) -> dict[str, Any]:
            nonlocal bias
            if bias is None:
                bias = gyro_bias_quick(session, rest_s)
            run, _ = _turn_run(session, d, turns, rot_speed_deg_s, rest_s, bias)
            return run

        run = session.measured(procedure, "ccw" if d > 0 else "cw", measure)
        bias = float(run["bias_after_counts"])
        runs.append(run)
    b = session.calibration.wheelbase_mm
    b_dir = [b * r["theta_odo_deg"] / r["theta_true_deg"] for r in runs]
    try:
        k_dir = [scale_from_turn(r["theta_true_deg"], r["theta_gyro_deg"], r["scaler_used"]) for r in runs]
    except GyroError as exc:
        raise ProcedureError(f"gyro scale: {exc}") from exc
    cal0 = session.calibration
    changes: dict[str, Any] = {}
    unc: dict[str, float] = {}
    reading_err_deg = 0.5
    if update_wheelbase:
        changes["wheelbase_mm"] = float(np.mean(b_dir))
        unc["wheelbase_mm"] = float(max(abs(b_dir[0] - b_dir[1]) / 2.0, b * reading_err_deg / (360.0 * turns)))
    if update_gyro:
        changes["gyro_scale_ccw"], changes["gyro_scale_cw"] = k_dir
        unc["gyro_scale_ccw"] = unc["gyro_scale_cw"] = float(k_dir[0] * reading_err_deg / (360.0 * turns))
    cal = dataclasses.replace(
        cal0, **changes, uncertainties=_uncert(cal0, **unc),
        raw=_raw(cal0, "rotation" if update_wheelbase else "gyro_scale", {"turns": turns, "runs": runs}),
    ).stamped("rotation" if update_wheelbase else "gyro_scale")
    session.adopt(cal)
    return RotationResult(float(np.mean(b_dir)), b_dir[0], b_dir[1], k_dir[0], k_dir[1], runs, cal)


# --- UMBmark --------------------------------------------------------------------------------


@dataclass
class UmbmarkPassResult:
    result: umbmark.UmbmarkResult
    runs: list[umbmark.SquareRun]
    calibration: OdometryCalibration


def _square(session: Session, direction: str, side_mm: float, speed_mm_s: float | None) -> None:
    pilot = session.pilot("encoder")
    turn = 1.0 if direction == "ccw" else -1.0
    corners = [(side_mm, 0.0), (side_mm, turn * side_mm), (0.0, turn * side_mm), (0.0, 0.0)]
    for x, y in corners:
        pilot.go_to(x, y, speed_mm_s)
    pilot.turn_to(turn * 360.0)


def umbmark_pass(session: Session, side_mm: float = 2000.0, runs_each_way: int = 5, first_pass: bool = True,
                 speed_mm_s: float | None = None) -> UmbmarkPassResult:
    """One UMBmark pass: `runs_each_way` CW and CCW squares closed on encoder odometry
    (docs/guide/calibration.md#umbmark)."""
    if runs_each_way < 1:
        raise ProcedureError("UMBmark needs at least one run each way (5 recommended)")
    label = "umbmark start"
    pilot = session.pilot("encoder")
    pilot.stop()
    session.truth.mark(label)
    runs: list[umbmark.SquareRun] = []
    for i in range(runs_each_way):
        for direction in ("cw", "ccw"):

            def measure(direction: str = direction) -> dict[str, Any]:
                session.truth.return_to_mark(label)
                session.tracker.reset_pose(Pose2D(), "umbmark start")
                _square(session, direction, side_mm, speed_mm_s)
                odo = session.tracker.pose("encoder")
                true = session.truth.displacement(label, Pose2D(odo.x_mm, odo.y_mm, odo.th_deg))
                return dataclasses.asdict(
                    umbmark.SquareRun(direction, true.x_mm - odo.x_mm, true.y_mm - odo.y_mm))

            key = f"pass {1 if first_pass else 2} {direction} {i + 1}"
            run = umbmark.SquareRun(**session.measured("umbmark", key, measure))
            runs.append(run)
            session.say(f"umbmark {direction} run {i + 1}: error x {run.error_x_mm:+.1f} mm, y {run.error_y_mm:+.1f} mm")
    cal0 = session.calibration
    res = umbmark.evaluate(runs, side_mm, cal0.wheelbase_mm)
    if first_pass:
        try:
            umbmark.check_first_pass(res)
        except umbmark.UmbmarkError as exc:
            raise ProcedureError(str(exc)) from exc
    ratio, wheelbase = umbmark.apply_correction(cal0.wheel_ratio, cal0.wheelbase_mm, res)
    name = "umbmark pass 1" if first_pass else "umbmark pass 2"
    raw = {"side_mm": side_mm, "runs": [dataclasses.asdict(r) for r in runs],
           "e_max_syst_mm": res.e_max_syst_mm, "wheel_ratio_step": res.wheel_ratio,
           "wheelbase_ratio_step": res.wheelbase_ratio}
    cal = dataclasses.replace(
        cal0, wheel_ratio=ratio, wheelbase_mm=wheelbase,
        uncertainties=_uncert(cal0, umbmark_scatter_mm=max(res.scatter_cw_mm, res.scatter_ccw_mm)),
        raw=_raw(cal0, name.replace(" ", "_"), raw),
    ).stamped(name.replace(" ", "_"))
    session.adopt(cal)
    session.tracker.reset_pose(Pose2D(), "after umbmark")
    return UmbmarkPassResult(res, runs, cal)


# --- Allan variance and temperature -----------------------------------------------------------


@dataclass
class AllanRunResult:
    taus_s: list[float]
    adev_deg_s: list[float]
    arw_deg_rt_s: float
    bias_instability_deg_s: float
    rrw_deg_s_rt_s: float
    temperature_coeff_counts_per_unit: float | None
    calibration: OdometryCalibration


def allan_run(session: Session, duration_s: float = 7200.0, window_s: float = 60.0) -> AllanRunResult:
    """Log the gyro at rest for `duration_s`; Allan deviation and, when the temperature moved, the
    bias against temperature from `window_s` windows (docs/guide/calibration.md#allan-deviation,
    #temperature)."""
    log = _rest_readings(session, duration_s)
    counts = np.array([c for _, c, _ in log], dtype=float)
    temps = np.array([tmp for _, _, tmp in log], dtype=float)
    bias = float(counts.mean())
    rate = counts_to_rate_deg_s(counts, bias, session.calibration.gyro_scale_ccw, session.calibration.gyro_scale_cw)
    res = overlapping_adev(np.asarray(rate), GYRO_RATE_HZ)
    terms = noise_terms(res)
    per = max(int(window_s * GYRO_RATE_HZ), 1)
    n_win = counts.size // per
    coeff: float | None = None
    changes: dict[str, Any] = {}
    if n_win >= 3:
        wb = counts[: n_win * per].reshape(n_win, per).mean(axis=1)
        wt = temps[: n_win * per].reshape(n_win, per).mean(axis=1)
        if np.ptp(wt) > 0.5:
            fit = fit_bias_temperature(wt, wb)
            coeff = fit.coeff_counts_per_unit
            changes = {"gyro_temp_coeff_counts_per_unit": coeff, "gyro_temp_ref_raw": fit.t0_raw,
                       "gyro_bias_counts": fit.bias0_counts}
    cal0 = session.calibration
    cal = dataclasses.replace(
        cal0, **changes,
        raw=_raw(cal0, "allan", {
            "duration_s": duration_s, "taus_s": res.taus_s.tolist(), "adev_deg_s": res.adev_deg_s.tolist(),
            "arw_deg_rt_s": terms.arw_deg_rt_s, "bias_instability_deg_s": terms.bias_instability_deg_s,
            "rrw_deg_s_rt_s": terms.rrw_deg_s_rt_s, "temperature_span_raw": float(np.ptp(temps)),
        }),
    ).stamped("allan")
    session.adopt(cal)
    return AllanRunResult(res.taus_s.tolist(), res.adev_deg_s.tolist(), terms.arw_deg_rt_s,
                          terms.bias_instability_deg_s, terms.rrw_deg_s_rt_s, coeff, cal)


# --- verification ----------------------------------------------------------------------------


@dataclass
class CheckResult:
    errors_mm: list[float]
    lengths_mm: list[float]
    resets: int
    limit_mm_per_m: float

    @property
    def errors_per_m_mm(self) -> list[float]:
        return [e / (length / 1000.0) for e, length in zip(self.errors_mm, self.lengths_mm, strict=True)]

    @property
    def max_mm_per_m(self) -> float:
        return float(max(self.errors_per_m_mm))

    @property
    def median_mm_per_m(self) -> float:
        return float(np.median(self.errors_per_m_mm))

    @property
    def passed(self) -> bool:
        return self.max_mm_per_m < self.limit_mm_per_m


def check(session: Session, n: int = 20, length_mm: float = 1000.0, rest_s: float = 2.0,
          limit_mm_per_m: float = 25.0, reset_policy: bool = True, random_turns: bool = True) -> CheckResult:
    """N random 1 m straights on the fused pose, each error measured against truth
    (docs/guide/calibration.md#check).

    With a truth source that knows the world pose (a simulator), every segment starts with a rest
    (bias update) and a position reset; the heading is reset too when the drift budget predicted for
    the start of the straight, after the coming random turn, reaches the limit (`reset_policy`). With the operator, each segment
    starts on fresh floor marks.
    """
    pilot = session.pilot("fused")
    world = session.truth.world_pose()
    errors: list[float] = []
    lengths: list[float] = []
    resets = 0
    if world is not None:
        surveyed = session.truth.surveyed_pose()
        assert surveyed is not None
        session.tracker.reset_pose(surveyed, "check start on a surveyed point")
    for i in range(n):
        pilot.rest(rest_s)
        label = f"check {i + 1}"
        if world is not None:
            turn_deg = float(session.rng.uniform(-180.0, 180.0)) if random_turns else 0.0
            turn_s = abs(turn_deg) / session.pilot_config.rot_speed_deg_s
            if reset_policy and session.tracker.filter.needs_reset(turn_deg, turn_s):
                surveyed = session.truth.surveyed_pose()
                assert surveyed is not None
                session.tracker.reset_pose(surveyed, "heading reset (drift budget)")
                resets += 1
            else:
                here = session.truth.world_pose()
                assert here is not None
                session.tracker.reset_position(here.x_mm, here.y_mm, "position reset")
            if random_turns:
                pilot.turn_by(turn_deg)
                pilot.rest(rest_s)
            start = pilot.pose
            pilot.straight(length_mm)
            end = pilot.pose
            true_end = session.truth.world_pose()
            assert true_end is not None
            err = math.hypot(end.x_mm - true_end.x_mm, end.y_mm - true_end.y_mm)
            travelled = math.hypot(true_end.x_mm - start.x_mm, true_end.y_mm - start.y_mm)
        else:
            session.truth.mark(label)
            session.tracker.reset_pose(Pose2D(), "segment start on floor marks")
            pilot.straight(length_mm)
            end = pilot.pose
            true = session.truth.displacement(label, end)
            err = math.hypot(end.x_mm - true.x_mm, end.y_mm - true.y_mm)
            travelled = math.hypot(true.x_mm, true.y_mm)
        errors.append(err)
        lengths.append(max(travelled, 1.0))
        session.say(f"{label}: error {err:.1f} mm over {travelled:.0f} mm")
    return CheckResult(errors, lengths, resets, limit_mm_per_m)


# --- DriftFactor sign check (docs/guide/calibration.md#robot-parameters) ---------------------


@dataclass
class DriftSignResult:
    """Lateral end offsets (mm, left positive) with DriftFactor 0 and with the computed value, the
    sign that reduced the offset (+1: formula as is, −1: flip it) and the DriftFactor to use."""

    y_end_zero_mm: float
    y_end_formula_mm: float
    sign: int
    drift_factor: int
    calibration: OdometryCalibration


def drift_factor_sign_check(session: Session, drift_factor: int, distance_mm: float = 5000.0,
                            speed_mm_s: float = 300.0) -> DriftSignResult:
    """Drive a straight on the controller's own odometry (MOVE) with DriftFactor 0, then with
    `drift_factor`; if the lateral offset grew, the sign is the other way round. Leaves the
    controller with the DriftFactor that was confirmed."""
    robot = session.robot
    if drift_factor == 0:
        raise ProcedureError("DriftFactor is 0: the wheels match, there is no sign to check")

    def lateral(df: int, label: str) -> float:
        robot.set_drift_factor(df)
        session.pilot().stop()
        session.truth.mark(label)
        robot.drive_distance(distance_mm, speed_mm_s)
        session.pilot().stop()
        if robot.last_residual_mm is not None and abs(robot.last_residual_mm) >= 1.0:
            session.say(f"{label}: the robot stopped {robot.last_residual_mm:+.1f} mm short of "
                        f"{distance_mm:.0f} mm (within {robot.move_done_mm:.0f} mm)")
        end = session.truth.displacement(label, Pose2D(distance_mm, 0.0, 0.0))
        session.truth.return_to_mark(label)
        return end.y_mm

    y0 = lateral(0, "drift factor 0")
    y1 = lateral(drift_factor, f"drift factor {drift_factor}")
    sign = 1 if abs(y1) < abs(y0) else -1
    chosen = drift_factor * sign
    robot.set_drift_factor(chosen)
    session.say(f"DriftFactor 0: lateral {y0:+.1f} mm; {drift_factor}: {y1:+.1f} mm; using {chosen}")
    cal0 = session.calibration
    cal = dataclasses.replace(
        cal0, drift_factor=chosen,
        raw=_raw(cal0, "drift_factor_sign", {"distance_mm": distance_mm, "y_end_zero_mm": y0,
                                             "y_end_formula_mm": y1, "sign": sign}),
    ).stamped("drift_factor_sign")
    session.calibration = cal
    return DriftSignResult(y0, y1, sign, chosen, cal)


# --- bias against temperature (docs/guide/calibration.md#temperature) ------------------------


@dataclass
class TemperatureResult:
    """Rest biases (counts) at their mean temperatures (raw GYROpac units) and the fitted line."""

    temperatures_raw: list[float]
    biases_counts: list[float]
    coeff_counts_per_unit: float
    coeff_std_error: float
    calibration: OdometryCalibration


def temperature_test(session: Session, rests: int = 6, rest_s: float = 30.0, interval_s: float = 600.0) -> TemperatureResult:
    """A rest of `rest_s` every `interval_s` (standing still in between, e.g. from a cold start
    through the warm-up); fits bias(T) = b₀ + c·(T − T₀) and stores it in the calibration."""
    if rests < 2:
        raise ProcedureError("a temperature fit needs at least two rests at different temperatures")
    temps: list[float] = []
    biases: list[float] = []
    pilot = session.pilot()
    for i in range(rests):
        if i:
            pilot.rest(max(interval_s - rest_s, 0.0))
        log = _rest_readings(session, rest_s)
        biases.append(float(np.mean([c for _, c, _ in log])))
        temps.append(float(np.mean([tmp for _, _, tmp in log])))
        session.say(f"rest {i + 1}/{rests}: bias {biases[-1]:.3f} counts at temperature {temps[-1]:.1f}")
    try:
        fit = fit_bias_temperature(temps, biases)
    except GyroError as exc:
        raise ProcedureError(f"temperature fit: {exc}") from exc
    cal0 = session.calibration
    cal = dataclasses.replace(
        cal0, gyro_temp_coeff_counts_per_unit=fit.coeff_counts_per_unit, gyro_temp_ref_raw=fit.t0_raw,
        gyro_bias_counts=fit.bias0_counts,
        uncertainties=_uncert(cal0, gyro_temp_coeff_counts_per_unit=fit.coeff_std_error),
        raw=_raw(cal0, "temperature", {"temperatures_raw": temps, "biases_counts": biases,
                                       "rest_s": rest_s, "interval_s": interval_s}),
    ).stamped("temperature")
    session.adopt(cal)
    return TemperatureResult(temps, biases, fit.coeff_counts_per_unit, fit.coeff_std_error, cal)
