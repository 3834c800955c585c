"""The gated complementary filter on synthetic packet streams (100 ms cycles, 4 gyro readings each)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from daq.localization.calibration_file import OdometryCalibration
from daq.localization.fusion import MODE_FIRMWARE, FusionConfig, FusionFilter, mode_for_gyro_type
from daq.localization.gyro import DEG_S_PER_COUNT_PER_SCALER, GYRO_SCALER_NOMINAL
from daq.localization.odometry import Pose2D, int32_delta

TICKS_MM = 138.0
WHEELBASE = 588.0


class Synth:
    """Feeds a filter with packets of a robot whose wheels and gyro we define per cycle."""

    def __init__(self, filt: FusionFilter, gyro_bias: float = 512.0, noise: float = 0.0, seed: int = 0) -> None:
        self.filt = filt
        self.ticks = [0.0, 0.0]
        self.t = 0.0
        self.bias = gyro_bias
        self.rng = np.random.default_rng(seed)
        self.noise = noise
        self.temperature = 30
        self.true_th_deg = 0.0
        filt.on_encoder(0, 0, self.t)

    def cycle(self, ds_left_mm: float, ds_right_mm: float, true_rate_deg_s: float) -> None:
        counts = self.bias - true_rate_deg_s / (DEG_S_PER_COUNT_PER_SCALER * GYRO_SCALER_NOMINAL)
        readings = [(int(round(counts + self.rng.normal(0, self.noise))), self.temperature) for _ in range(4)]
        self.t += 0.1
        self.filt.on_gyro(readings, self.t - 0.01)
        self.ticks[0] += ds_left_mm * TICKS_MM
        self.ticks[1] += ds_right_mm * TICKS_MM
        self.filt.on_encoder(int(round(self.ticks[0])), int(round(self.ticks[1])), self.t)

    def straight(self, distance_mm: float, speed_mm_s: float = 250.0) -> None:
        n = int(round(distance_mm / speed_mm_s / 0.1))
        for _ in range(n):
            self.cycle(speed_mm_s * 0.1, speed_mm_s * 0.1, 0.0)

    def turn(self, angle_deg: float, rate_deg_s: float = 30.0, true_wheelbase: float = WHEELBASE) -> None:
        lsb = DEG_S_PER_COUNT_PER_SCALER * GYRO_SCALER_NOMINAL
        w = math.copysign(round(rate_deg_s / lsb) * lsb, angle_deg)  # a whole number of counts
        n = int(round(abs(angle_deg) / abs(w) / 0.1))
        self.true_th_deg += n * 0.1 * w
        self.filt.set_command(0.0, w)
        for _ in range(n):
            d = math.radians(w) * 0.1 * true_wheelbase / 2
            self.cycle(-d, d, w)
        self.filt.set_command(0.0, 0.0)

    def rest(self, duration_s: float) -> None:
        for _ in range(int(round(duration_s / 0.1))):
            self.cycle(0.0, 0.0, 0.0)


def make_filter(**kwargs: object) -> FusionFilter:
    cal = OdometryCalibration(ticks_mm_basis=TICKS_MM, wheelbase_mm=WHEELBASE, gyro_bias_counts=512.0)
    return FusionFilter(cal, FusionConfig(), **kwargs)  # type: ignore[arg-type]


def test_straight_then_turn_uses_gyro_heading_in_skid_turn() -> None:
    f = make_filter()
    s = Synth(f)
    s.straight(1000.0)
    assert f.pose.x_mm == pytest.approx(1000.0, abs=1.0) and abs(f.pose.y_mm) < 1.0
    s.turn(90.0, true_wheelbase=WHEELBASE * 1.4)  # wheels slide: encoders over-report the turn by 40 %
    assert s.true_th_deg == pytest.approx(90.0, abs=1.5)
    assert f.encoder.pose.th_deg == pytest.approx(1.4 * s.true_th_deg, abs=0.1)
    assert f.pose.th_deg == pytest.approx(s.true_th_deg, abs=1e-6)
    s.straight(1000.0)
    th = math.radians(s.true_th_deg)
    assert f.pose.x_mm == pytest.approx(1000.0 + 1000.0 * math.cos(th), abs=1.0)
    assert f.pose.y_mm == pytest.approx(1000.0 * math.sin(th), abs=1.0)


def test_slip_on_a_straight_is_flagged_and_gated_out() -> None:
    f = make_filter()
    s = Synth(f)
    s.straight(600.0)
    s.cycle(30.0, 60.0, 0.0)  # right wheel spins on a cable: 2.9° of fake encoder turn
    s.straight(600.0)
    assert len(f.slip_events) == 1
    assert abs(f.pose.th_deg) < 0.05
    assert f.encoder.pose.th_deg > 2.5


def test_bias_is_re_estimated_at_every_stop() -> None:
    f = make_filter()
    s = Synth(f, gyro_bias=513.4, noise=0.7, seed=2)
    s.straight(500.0)
    s.rest(3.0)
    assert f.bias_updates, "a 3 s stop must update the bias"
    assert 512.2 < f.bias_counts < 513.4  # moved towards the truth, weighed against the calibrated prior
    for _ in range(12):  # every stop adds its mean: the estimate converges
        s.straight(250.0)
        s.rest(3.0)
    assert f.bias_counts == pytest.approx(513.4, abs=0.15)
    th_before = f.pose.th_deg
    s.rest(10.0)  # with the bias known and the deadband, heading stays put at rest
    assert f.pose.th_deg == pytest.approx(th_before, abs=0.2)


def test_uncorrected_bias_drifts_without_stops() -> None:
    f = make_filter()
    s = Synth(f, gyro_bias=514.0)
    s.straight(5000.0)  # 20 s of motion with a 2-count (1.9 °/s) bias
    assert abs(f.gyro_heading_deg) > 30.0


def test_reset_hooks_and_drift_budget() -> None:
    f = make_filter()
    s = Synth(f)
    s.straight(2500.0)  # 10 s of motion: 0.5° predicted
    assert f.predicted_heading_error_deg() == pytest.approx(0.5, abs=0.02)
    assert not f.needs_reset()
    s.straight(2500.0)
    assert f.needs_reset()  # 20 s at 0.05 °/s reaches 1°
    ev = f.reset_pose(Pose2D(100.0, 200.0, 45.0), s.t, "surveyed point P3")
    assert ev.before.x_mm == pytest.approx(5000.0, abs=1.0) and ev.after == Pose2D(100.0, 200.0, 45.0)
    assert not f.needs_reset() and f.resets == [ev]
    s.straight(1000.0)
    assert f.pose.x_mm == pytest.approx(100.0 + 1000.0 / math.sqrt(2), abs=1.0)
    assert f.pose.y_mm == pytest.approx(200.0 + 1000.0 / math.sqrt(2), abs=1.0)
    f.reset_heading(0.0, s.t)
    assert f.pose.th_deg == 0.0


def test_turns_count_into_the_budget() -> None:
    f = make_filter()
    s = Synth(f)
    for _ in range(5):
        s.turn(90.0)
    assert f.turned_since_reset_deg == pytest.approx(s.true_th_deg, abs=1e-6)
    assert f.predicted_heading_error_deg() >= 0.9


def test_firmware_mode_re_anchors_the_sip_pose() -> None:
    f = make_filter(mode=MODE_FIRMWARE)
    f.on_firmware_pose(500.0, 0.0, 170.0, 0.0)
    f.on_firmware_pose(400.0, 0.0, -170.0, 0.1)  # wrapped heading: +20°
    assert f.pose.th_deg == pytest.approx(20.0)
    f.reset_pose(Pose2D(0.0, 0.0, 0.0), 0.2)
    f.on_firmware_pose(400.0 + 100 * math.cos(math.radians(-170)), 100 * math.sin(math.radians(-170)), -170.0, 0.3)
    assert f.pose.x_mm == pytest.approx(100.0, abs=1e-6) and f.pose.y_mm == pytest.approx(0.0, abs=1e-6)
    assert mode_for_gyro_type(2) == MODE_FIRMWARE and mode_for_gyro_type(1) == "client"


def test_temperature_model_is_applied_between_stops() -> None:
    cal = OdometryCalibration(
        ticks_mm_basis=TICKS_MM, gyro_bias_counts=512.0, gyro_temp_coeff_counts_per_unit=0.5, gyro_temp_ref_raw=30.0
    )
    f = FusionFilter(cal)
    s = Synth(f, gyro_bias=512.0)
    s.temperature = 34
    s.bias = 514.0  # the gyro warmed by 4 units: +2 counts, as the model says
    s.straight(3000.0)
    assert abs(f.gyro_heading_deg) < 0.01


def test_int32_wrap() -> None:
    assert int32_delta(2**31 - 5, -(2**31) + 5) == 10
    assert int32_delta(5, -5) == -10


def test_bad_mode_is_named() -> None:
    with pytest.raises(ValueError, match="fusion mode"):
        make_filter(mode="magic")


def test_reset_prediction_includes_the_coming_turn() -> None:
    f = make_filter()
    s = Synth(f)
    s.straight(3750.0)  # 15 s of motion: 0.75° predicted
    assert not f.needs_reset()
    assert f.needs_reset(extra_turn_deg=180.0, extra_motion_s=6.0)  # + 0.36° + 0.3°
    assert f.predicted_heading_error_deg(90.0, 3.0) == pytest.approx(0.75 + 0.18 + 0.15, abs=0.02)


@pytest.mark.parametrize("gyro_weight", [0.7, 0.2])
def test_straights_blend_gyro_and_encoder_heading_with_the_configured_weights(gyro_weight: float) -> None:
    """On a straight (below the turn and slip gates) the heading increment is w·Δθ_gyro +
    (1 − w)·Δθ_encoder; gyro and wheels disagree here, so swapping the weights shows."""
    cal = OdometryCalibration(ticks_mm_basis=TICKS_MM, wheelbase_mm=WHEELBASE, gyro_bias_counts=512.0)
    f = FusionFilter(cal, FusionConfig(gyro_weight=gyro_weight))
    s = Synth(f)
    lsb = DEG_S_PER_COUNT_PER_SCALER * GYRO_SCALER_NOMINAL
    gyro_rate = 2 * lsb  # °/s: two counts, under the 6 °/s turn gate
    encoder_rate = -1.0  # °/s from a small wheel-speed difference
    d_mm = math.radians(encoder_rate) * 0.1 * WHEELBASE / 2
    n = 50
    for _ in range(n):
        s.cycle(25.0 - d_mm, 25.0 + d_mm, gyro_rate)
    assert not f.slip_events
    gyro_deg, encoder_deg = n * 0.1 * gyro_rate, f.encoder.pose.th_deg
    assert encoder_deg == pytest.approx(n * 0.1 * encoder_rate, abs=0.02)
    expected = gyro_weight * gyro_deg + (1 - gyro_weight) * encoder_deg
    assert f.pose.th_deg == pytest.approx(expected, abs=0.02)
    swapped = (1 - gyro_weight) * gyro_deg + gyro_weight * encoder_deg
    assert abs(expected - swapped) > 0.5  # the case tells the two apart
