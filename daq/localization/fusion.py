"""Gated complementary filter: gyro heading in turns, gyro/encoder blend on straights
(docs/guide/calibration.md#fusion).

Mode A (GyroType 1, client fusion): GYROpac readings are buffered as they arrive and consumed with
the next ENCODERpac (which follows each SIP): the wheel increments give distance and encoder heading,
the gyro readings (25 ms each) the gyro heading. Mode B (GyroType 2, firmware fusion): the SIP pose
already contains the gyro; the filter re-anchors it so the same reset hooks work.

Units: mm, degrees (heading continuous, CCW positive), seconds; gyro in raw counts.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from daq.geometry import wrap_deg
from daq.localization.calibration_file import OdometryCalibration
from daq.localization.gyro import (
    DEADBAND_COUNTS,
    DEG_S_PER_COUNT_PER_SCALER,
    GYRO_SAMPLE_PERIOD_S,
    AtRestBiasEstimator,
)
from daq.localization.odometry import EncoderOdometry, Pose2D, advance

MODE_CLIENT = "client"
MODE_FIRMWARE = "firmware"


def mode_for_gyro_type(gyro_type: int | None) -> str:
    """CONFIGpac GyroType → fusion mode: 2 (and 3, 4) firmware, otherwise client."""
    return MODE_FIRMWARE if gyro_type in (2, 3, 4) else MODE_CLIENT


@dataclass(frozen=True)
class FusionConfig:
    """Gates and weights of the filter.

    turning: commanded |ω| above `command_turn_deg_s` or gyro |ω| above `gyro_turn_deg_s`; then only
    the gyro counts. On straights Δθ = w·Δθ_g + (1 − w)·Δθ_e with w = `gyro_weight`; a sample with
    |Δθ_g − Δθ_e| > `slip_threshold_deg` is flagged (bump or slip) and takes the gyro alone.
    Bias at stops: each rest's mean is combined with the earlier estimate weighted by reading
    counts; the calibrated bias starts with `bias_prior_readings`, the memory is capped at
    `bias_memory_readings` (10 s at 40 Hz) so a drifting bias is followed.
    """

    command_turn_deg_s: float = 2.0
    gyro_turn_deg_s: float = 6.0
    gyro_weight: float = 0.7
    slip_threshold_deg: float = 0.6
    at_rest_velocity_mm_s: float = 1.0
    at_rest_rot_velocity_deg_s: float = 1.0
    residual_bias_deg_s: float = 0.05
    residual_scale_error: float = 0.002
    reset_heading_limit_deg: float = 1.0
    bias_prior_readings: float = 200.0
    bias_memory_readings: float = 400.0


@dataclass(frozen=True)
class SlipEvent:
    """A straight-line sample where gyro and wheels disagreed: time s, both increments in degrees."""

    t_s: float
    gyro_dth_deg: float
    encoder_dth_deg: float


@dataclass(frozen=True)
class ResetEvent:
    """A pose or heading reset: time, pose before and after, bias in counts at that moment, reason."""

    t_s: float
    before: Pose2D
    after: Pose2D
    bias_counts: float
    reason: str


@dataclass(frozen=True)
class BiasUpdate:
    """A bias adopted at a stop: time s, counts, readings used, mean raw temperature."""

    t_s: float
    bias_counts: float
    n_readings: int
    temperature_raw: float


@dataclass
class FusionStep:
    """What one encoder update did: increments (mm, degrees), whether it counted as a turn / rest."""

    t_s: float
    ds_mm: float
    dth_deg: float
    gyro_dth_deg: float
    encoder_dth_deg: float
    turning: bool
    at_rest: bool
    slip: bool


@dataclass
class _MotionBudget:
    motion_s: float = 0.0
    turned_deg: float = 0.0


class FusionFilter:
    """Pose from encoders and gyro with bias re-estimation at stops and reset hooks."""

    def __init__(
        self,
        calibration: OdometryCalibration,
        config: FusionConfig = FusionConfig(),
        mode: str = MODE_CLIENT,
        start: Pose2D = Pose2D(),
        cycle_s: float = 0.1,
    ) -> None:
        if mode not in (MODE_CLIENT, MODE_FIRMWARE):
            raise ValueError(f"fusion mode must be {MODE_CLIENT!r} or {MODE_FIRMWARE!r}, got {mode!r}")
        self.calibration = calibration
        self.config = config
        self.mode = mode
        self.cycle_s = cycle_s
        self.pose = start
        self.encoder = EncoderOdometry(calibration.geometry, start)
        self.gyro_heading_deg = start.th_deg
        self.bias_counts = calibration.gyro_bias_counts
        self._prior_bias = calibration.gyro_bias_counts
        self._prior_n = config.bias_prior_readings
        self._rest_stats: tuple[float, int] | None = None
        self._bias_temperature_raw = calibration.gyro_temp_ref_raw
        self._bias_estimator = AtRestBiasEstimator(
            max_velocity_mm_s=config.at_rest_velocity_mm_s, max_rot_velocity_deg_s=config.at_rest_rot_velocity_deg_s
        )
        self._pending_gyro: list[tuple[int, int]] = []
        self._last_t: float | None = None
        self._command_rot_deg_s = 0.0
        self._command_v_mm_s = 0.0
        self._fw_anchor: tuple[Pose2D, Pose2D] | None = None
        self._fw_last_th: float | None = None
        self._fw_th_unwrapped = 0.0
        self._fw_last_pose: Pose2D | None = None
        self._budget = _MotionBudget()
        self.velocity_mm_s = 0.0
        self.rot_velocity_deg_s = 0.0
        self.at_rest = False
        self.slip_events: list[SlipEvent] = []
        self.resets: list[ResetEvent] = []
        self.bias_updates: list[BiasUpdate] = []
        self.gyro_log: list[tuple[float, int, int]] = []
        self.log_gyro = False
        self.listeners: list[Callable[[FusionStep], None]] = []

    # --- inputs ---------------------------------------------------------------------------

    def set_command(self, velocity_mm_s: float, rot_velocity_deg_s: float) -> None:
        """The velocities last commanded (a commanded turn gates the wheels out)."""
        self._command_v_mm_s = velocity_mm_s
        self._command_rot_deg_s = rot_velocity_deg_s

    def on_gyro(self, readings: Sequence[tuple[int, int]], t_s: float) -> None:
        """Buffer GYROpac readings (counts, temperature byte); consumed by the next encoder update."""
        self._pending_gyro.extend((int(c), int(tmp)) for c, tmp in readings)
        if self.log_gyro:
            self.gyro_log.extend((t_s, int(c), int(tmp)) for c, tmp in readings)

    def on_encoder(self, left_ticks: int, right_ticks: int, t_s: float) -> FusionStep | None:
        """Integrate one ENCODERpac (accumulated ticks, one per SIP cycle) with the buffered gyro readings."""
        inc = self.encoder.wheel_increments(left_ticks, right_ticks)
        readings, self._pending_gyro = self._pending_gyro, []
        self._last_t = t_s
        if inc is None:
            return None
        # One ENCODERpac per SIP cycle: the controller's cycle is the interval, not the receive-time
        # difference (a busy host receives packets in bursts).
        dt = self.cycle_s
        ds_l, ds_r = inc
        ds = (ds_l + ds_r) / 2.0
        dth_e = math.degrees((ds_r - ds_l) / self.calibration.wheelbase_mm)
        self.velocity_mm_s = ds / dt
        self.rot_velocity_deg_s = dth_e / dt
        # ARIA's at-rest test on measured velocities, and nothing commanded: a creeping 1 °/s turn
        # must neither feed the bias nor fall into the deadband.
        self.at_rest = (
            abs(self.velocity_mm_s) < self.config.at_rest_velocity_mm_s
            and abs(self.rot_velocity_deg_s) < self.config.at_rest_rot_velocity_deg_s
            and self._command_v_mm_s == 0.0
            and self._command_rot_deg_s == 0.0
        )
        self.encoder.pose = advance(self.encoder.pose, ds, dth_e)
        self.encoder.distance_mm += abs(ds)
        dth_g = self._consume_gyro(readings, t_s)
        if self.mode == MODE_FIRMWARE:
            return FusionStep(t_s, ds, dth_e, dth_g, dth_e, False, self.at_rest, False)
        have_gyro = bool(readings)
        turning = abs(self._command_rot_deg_s) > self.config.command_turn_deg_s or (
            have_gyro and abs(dth_g) / dt > self.config.gyro_turn_deg_s
        )
        slip = False
        if not have_gyro:
            dth = dth_e
        elif turning:
            dth = dth_g
        elif abs(dth_g - dth_e) > self.config.slip_threshold_deg:
            slip = True
            dth = dth_g
            self.slip_events.append(SlipEvent(t_s, dth_g, dth_e))
        else:
            w = self.config.gyro_weight
            dth = w * dth_g + (1.0 - w) * dth_e
        self.pose = advance(self.pose, ds, dth)
        if not self.at_rest:
            self._budget.motion_s += dt
        if turning:
            self._budget.turned_deg += abs(dth)
        step = FusionStep(t_s, ds, dth, dth_g, dth_e, turning, self.at_rest, slip)
        for listener in self.listeners:
            listener(step)
        return step

    def on_firmware_pose(self, x_mm: float, y_mm: float, th_deg: float, t_s: float) -> Pose2D:
        """Mode B: take the SIP pose (firmware-fused) and re-express it from the last reset."""
        if self._fw_last_th is None:
            self._fw_th_unwrapped = th_deg
        else:
            self._fw_th_unwrapped += wrap_deg(th_deg - self._fw_last_th)
        self._fw_last_th = th_deg
        fw = Pose2D(x_mm, y_mm, self._fw_th_unwrapped)
        self._fw_last_pose = fw
        if self._fw_anchor is None:
            self._fw_anchor = (fw, self.pose)
        fw0, anchor = self._fw_anchor
        new_pose = anchor.compose(fw.relative_to(fw0))
        if self.mode == MODE_FIRMWARE:
            self.pose = new_pose
        return new_pose

    # --- gyro ----------------------------------------------------------------------------

    def _bias_now(self, temperature_raw: int) -> float:
        coeff = self.calibration.gyro_temp_coeff_counts_per_unit
        if coeff and self._bias_temperature_raw is not None:
            return self.bias_counts + coeff * (temperature_raw - self._bias_temperature_raw)
        return self.bias_counts

    def _consume_gyro(self, readings: list[tuple[int, int]], t_s: float) -> float:
        total = 0.0
        for i, (counts, temp) in enumerate(readings):
            t_i = t_s - (len(readings) - 1 - i) * GYRO_SAMPLE_PERIOD_S
            if self.at_rest:
                self._bias_estimator.add(counts, t_i, self.velocity_mm_s, self.rot_velocity_deg_s, temp)
            else:
                self._bias_estimator.restart()
            if self._rest_stats is not None and self._bias_estimator.n_readings <= 1:
                self._fold_rest()
            bias = self._bias_now(temp)
            delta = -(counts - bias)
            if self.at_rest and abs(delta) < DEADBAND_COUNTS:
                continue
            k = self.calibration.gyro_scale_ccw if delta >= 0 else self.calibration.gyro_scale_cw
            total += delta * DEG_S_PER_COUNT_PER_SCALER * k * GYRO_SAMPLE_PERIOD_S
        est = self._bias_estimator
        if est.ready:
            self._rest_stats = (est.bias_counts, est.n_readings)
            n_c = est.n_readings
            self.bias_counts = (self._prior_n * self._prior_bias + n_c * est.bias_counts) / (self._prior_n + n_c)
            self._bias_temperature_raw = est.mean_temperature_raw
            if not self.bias_updates or self.bias_updates[-1].t_s < t_s - 0.5:
                self.bias_updates.append(
                    BiasUpdate(t_s, self.bias_counts, self._bias_estimator.n_readings, self._bias_temperature_raw)
                )
        self.gyro_heading_deg += total
        return total

    def _fold_rest(self) -> None:
        """A rest ended: its mean joins the prior (weights capped at the memory length)."""
        assert self._rest_stats is not None
        mean, n = self._rest_stats
        self._rest_stats = None
        self._prior_bias = (self._prior_n * self._prior_bias + n * mean) / (self._prior_n + n)
        self._prior_n = min(self._prior_n + n, self.config.bias_memory_readings)
        self.bias_counts = self._prior_bias

    def set_bias(self, bias_counts: float, n_readings: float) -> None:
        """Adopt a bias measured elsewhere (a calibration rest) with the weight of `n_readings`."""
        self._rest_stats = None
        self._prior_bias = bias_counts
        self._prior_n = min(float(n_readings), self.config.bias_memory_readings)
        self.bias_counts = bias_counts
        self._bias_estimator.restart()

    # --- resets --------------------------------------------------------------------------

    def reset_pose(self, pose: Pose2D, t_s: float, reason: str = "checkpoint") -> ResetEvent:
        """Re-anchor the fused and the encoder pose at a known point; restarts the drift budget."""
        event = ResetEvent(t_s, self.pose, pose, self.bias_counts, reason)
        self.pose = pose
        self.encoder.reset(pose)
        self.gyro_heading_deg = pose.th_deg
        if self._fw_last_pose is not None:
            self._fw_anchor = (self._fw_last_pose, pose)
        self._budget = _MotionBudget()
        self.resets.append(event)
        return event

    def reset_position(self, x_mm: float, y_mm: float, t_s: float, reason: str = "position checkpoint") -> ResetEvent:
        """Re-anchor the position only: heading and the heading drift budget are kept."""
        budget = self._budget
        event = self.reset_pose(Pose2D(x_mm, y_mm, self.pose.th_deg), t_s, reason)
        self._budget = budget
        return event

    def reset_heading(self, th_deg: float, t_s: float, reason: str = "heading checkpoint") -> ResetEvent:
        """Set the heading only (position kept)."""
        return self.reset_pose(Pose2D(self.pose.x_mm, self.pose.y_mm, th_deg), t_s, reason)

    # --- drift budget --------------------------------------------------------------------

    def predicted_heading_error_deg(self, extra_turn_deg: float = 0.0, extra_motion_s: float = 0.0) -> float:
        """|b_g|·T_motion + ε·Σ|Δθ_turn| since the last reset, with the configured residuals
        (docs/guide/calibration.md#drift-bound-and-resets);
        `extra_*` add the manoeuvres still to come before the measurement straight."""
        return (
            self.config.residual_bias_deg_s * (self._budget.motion_s + extra_motion_s)
            + self.config.residual_scale_error * (self._budget.turned_deg + abs(extra_turn_deg))
        )

    def needs_reset(self, extra_turn_deg: float = 0.0, extra_motion_s: float = 0.0) -> bool:
        """True when the predicted heading error at the start of the next straight (after the
        given turn and motion) reaches the limit (1° by default)."""
        return self.predicted_heading_error_deg(extra_turn_deg, extra_motion_s) >= self.config.reset_heading_limit_deg

    @property
    def motion_since_reset_s(self) -> float:
        return self._budget.motion_s

    @property
    def turned_since_reset_deg(self) -> float:
        return self._budget.turned_deg
