"""Procedures against the simulator through the real driver, on virtual time: refusal, controller
mapping, operator truth, Allan/temperature, reset policy."""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from simrig import SPEC_ERRORS, Truth, served, truth_of

from daq.devices.pioneer import Pioneer
from daq.localization import procedures as proc
from daq.localization.apply import apply_changes, controller_values, plan_changes
from daq.localization.calibration_file import OdometryCalibration
from daq.localization.link import open_robot
from daq.localization.odometry import Pose2D
from daq.localization.truth import OperatorTruth, SimTruth
from daq.protocols.p2os import Sip
from daq.sim.pioneer import PioneerErrors, PioneerSimServer


def calibrated(truth: Truth, ticks_mm: float = 138.0) -> OdometryCalibration:
    return OdometryCalibration(
        ticks_mm_basis=ticks_mm, distance_scale=truth.distance_scale, wheel_ratio=truth.wheel_ratio,
        wheelbase_mm=truth.wheelbase_mm, gyro_bias_counts=truth.gyro_bias_counts,
        gyro_scale_ccw=truth.gyro_scale_ccw, gyro_scale_cw=truth.gyro_scale_cw,
    )


@contextmanager
def session_on(errors: PioneerErrors, calibration: OdometryCalibration | None = None, *,
               operator: OperatorTruth | None = None) -> Iterator[tuple[proc.Session, PioneerSimServer, Pioneer]]:
    with served(errors) as (server, url, clock):
        robot = open_robot(url, clock)
        sim_truth = SimTruth(robot, robot.clock)
        truth = operator if operator is not None else sim_truth
        session = proc.Session.start(robot, truth, calibration or OdometryCalibration(), say=lambda _m: None)
        try:
            yield session, server, robot
        finally:
            session.close()
            sim_truth.close()
            robot.close()


def test_umbmark_from_the_geometric_track_is_refused() -> None:
    errors = PioneerErrors(gyro_noise_deg_s=0.5)
    start = OdometryCalibration(wheelbase_mm=400.0)  # geometric track; the effective one is 588 mm
    with session_on(errors, start) as (s, _srv, _robot):
        with pytest.raises(proc.ProcedureError, match="run rotation test first"):
            proc.umbmark_pass(s, side_mm=2000.0, runs_each_way=1)


def test_controller_values_round_trip_through_the_simulated_firmware() -> None:
    errors = dataclasses.replace(SPEC_ERRORS, gyro_noise_deg_s=0.0, wheelbase_scale=0.95)
    truth = truth_of(errors)
    with session_on(errors) as (_s, _srv, robot):
        sim = SimTruth(robot, robot.clock)

        def firmware_errors() -> tuple[float, float]:
            """Relative error of a 2 m straight and of a full turn, both on the controller's odometry."""
            sim.mark("fw straight")
            p0 = robot.pose
            robot.drive_distance(2000.0)
            for _ in range(3):
                robot.wait_for(Sip, timeout_s=20.0)
            p1 = robot.pose
            true = sim.displacement("fw straight", Pose2D())
            odo = math.hypot(p1.x_mm - p0.x_mm, p1.y_mm - p0.y_mm)
            dist_err = abs(math.hypot(true.x_mm, true.y_mm) / odo - 1.0)
            sim.mark("fw turn")
            h0 = robot.heading_continuous_deg
            robot.rotate(180.0)
            robot.rotate(180.0)
            for _ in range(3):  # settled: read odometry and truth at rest
                robot.wait_for(Sip, timeout_s=20.0)
            turned = robot.heading_continuous_deg - h0
            rot_err = abs(sim.rotation_deg("fw turn", turned) / turned - 1.0)
            return dist_err, rot_err

        before = firmware_errors()
        cal = controller_values(calibrated(truth), rev_count_basis=robot.config.rev_count)
        changes = plan_changes(cal, robot.config)
        assert [c.name for c in changes] == ["ticks_mm", "rev_count", "drift_factor"]
        assert changes[2].after == round(8192 * (1 / truth.wheel_ratio - 1))
        said: list[str] = []
        assert not apply_changes(robot, changes, lambda _q: False, said.append)  # declined: nothing sent
        assert apply_changes(robot, changes, lambda _q: True, said.append)
        assert any("confirm on hardware" in t for t in said)
        after = firmware_errors()
        sim.close()
    assert before[0] > 0.01 and before[1] > 0.02, before
    assert after[0] < 0.004  # TicksMM is whole ticks per mm: 0.36 % steps
    assert after[1] < 0.006  # the same TicksMM step, plus a 0.5° SIMSTAT reading over 360°


def test_a_rev_count_beyond_the_command_range_is_reported_not_sent() -> None:
    cal = controller_values(calibrated(truth_of(SPEC_ERRORS)), rev_count_basis=32550)
    changes = plan_changes(cal, None)
    rev = next(c for c in changes if c.name == "rev_count")
    assert rev.after > 32767 and not rev.sendable
    sent: list[tuple[str, int]] = []

    class Recorder:
        def set_ticks_mm(self, v: int) -> None:
            sent.append(("ticks_mm", v))

        def set_rev_count(self, v: int) -> None:
            sent.append(("rev_count", v))

        def set_drift_factor(self, v: int) -> None:
            sent.append(("drift_factor", v))

    said: list[str] = []
    assert apply_changes(Recorder(), changes, lambda _q: True, said.append)
    assert [name for name, _ in sent] == ["ticks_mm", "drift_factor"]
    assert any("ARCOScf" in t for t in said)


def test_straight_test_with_an_operator_reading_the_tape() -> None:
    errors = PioneerErrors(left_wheel_scale=1.02, right_wheel_scale=1.02, gyro_noise_deg_s=0.5)
    state: dict[str, tuple[float, float, float]] = {}
    server_box: list[PioneerSimServer] = []
    answers: list[str] = []

    def ask(prompt: str) -> str:
        with server_box[0].lock:
            x, y, th = server_box[0].model.true_pose
        if "marks are on the floor" in prompt:
            state["mark"] = (x, y, th)
            return ""
        if not answers:
            mx, my, mth = state["mark"]
            c, s_ = math.cos(math.radians(mth)), math.sin(math.radians(mth))
            dx, dy = x - mx, y - my
            answers.extend([f"{(c * dx + s_ * dy) / 1000:.4f} m", f"{(-s_ * dx + c * dy) / 10:.2f} cm"])
        return answers.pop(0)

    operator = OperatorTruth(ask, lambda _t: None)
    with served(errors) as (server, url, clock):
        server_box.append(server)
        robot = open_robot(url, clock)
        s = proc.Session.start(robot, operator, OdometryCalibration(), say=lambda _m: None)
        try:
            result = proc.straight_test(s, 2000.0, runs_each_way=1)
        finally:
            s.close()
            robot.close()
    assert result.distance_scale == pytest.approx(1.02, abs=1e-3)
    assert result.ticks_mm == round(138 / 1.02)


def test_allan_and_temperature_from_a_rest() -> None:
    n_noise = 0.5  # °/s per 25 ms reading ⇒ ARW = 0.5·√0.025 °/√s
    errors = PioneerErrors(gyro_noise_deg_s=n_noise, gyro_temp_coeff_deg_s_per_c=0.05, temperature_ramp_c_per_h=120.0)
    with session_on(errors) as (s, _srv, _robot):
        result = proc.allan_run(s, duration_s=400.0, window_s=40.0)
    lsb = 0.954
    expected = math.sqrt((n_noise * math.sqrt(0.025)) ** 2 + lsb**2 / 12 / 40)
    assert result.arw_deg_rt_s == pytest.approx(expected, rel=0.15)
    assert result.temperature_coeff_counts_per_unit == pytest.approx(-0.05 / lsb, rel=0.25)
    assert result.calibration.raw["allan"]["taus_s"][0] == pytest.approx(0.025)


def test_skipping_heading_resets_makes_the_check_fail() -> None:
    errors = dataclasses.replace(SPEC_ERRORS, gyro_bias_walk_deg_s_per_sqrt_s=0.006)
    truth = truth_of(errors)
    with session_on(errors, calibrated(truth)) as (s, _srv, _robot):
        with_resets = proc.check(s, n=12)
        without = proc.check(s, n=20, reset_policy=False)
    assert with_resets.passed and with_resets.resets >= 1, with_resets.errors_mm
    assert not without.passed and without.resets == 0, without.errors_mm


def test_drift_factor_sign_check_confirms_the_formula_on_the_simulated_firmware() -> None:
    errors = PioneerErrors(left_wheel_scale=0.985, right_wheel_scale=1.005, gyro_noise_deg_s=0.5)
    truth = truth_of(errors)
    df = controller_values(calibrated(truth), rev_count_basis=None).drift_factor
    assert df is not None and df < 0  # D_R > D_L: the left count must shrink
    with session_on(errors) as (s, srv, _robot):
        result = proc.drift_factor_sign_check(s, df, distance_mm=3000.0)
        with srv.lock:
            applied = srv.model.drift_factor
    assert result.sign == 1 and applied == df
    assert abs(result.y_end_formula_mm) < 0.2 * abs(result.y_end_zero_mm)
    with pytest.raises(proc.ProcedureError, match="no sign"):
        proc.drift_factor_sign_check(s, 0)


def test_firmware_fusion_mode_follows_the_sip_pose_and_re_anchors() -> None:
    from daq.localization.tracker import RobotTracker

    errors = PioneerErrors(gyro_noise_deg_s=0.5)
    with session_on(errors) as (s, _srv, robot):
        tracker = RobotTracker(robot, OdometryCalibration(), mode="firmware")
        try:
            tracker.wait_update()
            tracker.reset_pose(Pose2D(1000.0, 2000.0, 90.0), "surveyed point")
            s.pilot("encoder").straight(800.0)
            for _ in range(3):
                tracker.wait_update()
            fw = tracker.pose()
            enc = tracker.pose("encoder")  # ENCODERpac still integrated on the side
        finally:
            tracker.close()
    # 800 mm along +y from the anchor
    assert fw.x_mm == pytest.approx(1000.0, abs=5.0) and fw.y_mm == pytest.approx(2800.0, abs=10.0)
    assert enc.x_mm == pytest.approx(fw.x_mm, abs=3.0) and enc.y_mm == pytest.approx(fw.y_mm, abs=3.0)


class TapeOperator:
    """An operator who reads the simulator's true pose off the floor marks with a tape (mm)."""

    def __init__(self, server: PioneerSimServer) -> None:
        self.server = server
        self.mark: tuple[float, float, float] | None = None
        self.pending: list[str] = []

    def ask(self, prompt: str) -> str:
        with self.server.lock:
            x, y, th = self.server.model.true_pose
        if "marks are on the floor" in prompt or "sits on the marks" in prompt:
            if "marks are on the floor" in prompt:
                self.mark = (x, y, th)
            return ""
        if not self.pending:
            assert self.mark is not None
            mx, my, mth = self.mark
            c, s_ = math.cos(math.radians(mth)), math.sin(math.radians(mth))
            dx, dy = x - mx, y - my
            self.pending = [f"{(c * dx + s_ * dy) / 1000:.4f} m", f"{(-s_ * dx + c * dy) / 10:.2f} cm"]
        return self.pending.pop(0)


def test_check_with_an_operator_measuring_each_straight() -> None:
    errors = dataclasses.replace(SPEC_ERRORS, ticks_mm_scale=1.04)
    with served(errors) as (server, url, clock):
        operator = TapeOperator(server)
        robot = open_robot(url, clock)
        s = proc.Session.start(robot, OperatorTruth(operator.ask, lambda _t: None), calibrated(truth_of(errors)),
                               say=lambda _m: None)
        try:
            good = proc.check(s, n=3)
            s.adopt(OdometryCalibration(gyro_bias_counts=truth_of(errors).gyro_bias_counts))
            bad = proc.check(s, n=3)
        finally:
            s.close()
            robot.close()
    assert good.passed and good.max_mm_per_m < 10.0, good.errors_mm
    assert not bad.passed, bad.errors_mm  # nominal wheel factors: the 4 % scale error shows


def test_temperature_fit_from_rests_during_a_warm_up() -> None:
    # 0.1 °/s per °C, warming 60 °C/h: six 20 s rests a minute apart span 5 °C
    errors = PioneerErrors(gyro_noise_deg_s=0.5, gyro_temp_coeff_deg_s_per_c=0.1, temperature_ramp_c_per_h=60.0)
    with session_on(errors) as (s, _srv, _robot):
        result = proc.temperature_test(s, rests=6, rest_s=20.0, interval_s=60.0)
    assert max(result.temperatures_raw) - min(result.temperatures_raw) >= 4.0
    assert result.coeff_counts_per_unit == pytest.approx(-0.1 / 0.954, rel=0.15)
    assert result.calibration.procedure[-1] == "temperature"
