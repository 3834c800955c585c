"""The pure Pioneer model, driven by decoded commands at chosen model times (no I/O)."""

from __future__ import annotations

import math
from itertools import pairwise
from pathlib import Path

import pytest

from daq.protocols.p2os import (
    ARGINT,
    Cmd,
    CommandPacket,
    ConfigPacket,
    EncoderPacket,
    GyroPacket,
    ServerPacket,
    ServerPacketDecoder,
    SimStatPacket,
    Sip,
    SyncReply,
    encode_command,
    encode_sim_set_pose,
    encode_vel2,
    parse_command,
    th_raw_to_deg,
    unwrap_delta_15bit,
)
from daq.sim.pioneer import (
    GYRO_LSB_DEG_S,
    PioneerErrors,
    PioneerErrorsError,
    PioneerModel,
)


class Harness:
    """Feeds commands into a model and advances its time, decoding every frame it emits."""

    def __init__(self, model: PioneerModel | None = None) -> None:
        self.m = model if model is not None else PioneerModel()
        self.t = 0.0
        self.dec = ServerPacketDecoder()
        self.packets: list[tuple[float, ServerPacket]] = []
        self.last_cmd_t = 0.0
        self._take(self.m.step(0.0))

    def _take(self, frames: list[bytes]) -> list[ServerPacket]:
        got = []
        for f in frames:
            got += self.dec.feed(f)
        self.packets += [(self.t, p) for p in got]
        return got

    def send_raw(self, raw: bytes) -> list[ServerPacket]:
        self.last_cmd_t = self.t
        return self._take(self.m.handle(parse_command(raw[3:-2]), self.t))

    def send(self, cmd: int, arg: int | None = None) -> list[ServerPacket]:
        return self.send_raw(encode_command(cmd, arg))

    def run(self, duration_s: float, *, keepalive: bool = True, dt: float = 0.05) -> None:
        end = self.t + duration_s
        while self.t < end - 1e-9:
            self.t = min(end, self.t + dt)
            if keepalive and self.t - self.last_cmd_t >= 0.5:
                self.send(Cmd.PULSE)
            self._take(self.m.step(self.t))

    def connect(self) -> None:
        for n in (0, 1, 2):
            self.send(n)
        self.send(Cmd.OPEN, 1)
        self.send(Cmd.ENABLE, 1)

    def sips(self) -> list[Sip]:
        return [p for _t, p in self.packets if isinstance(p, Sip)]

    def of(self, kind: type) -> list:
        return [p for _t, p in self.packets if isinstance(p, kind)]


def test_handshake_out_of_order_and_arg_forms() -> None:
    h = Harness()
    assert h.send(1) == [SyncReply(1)]  # out of order: adopt the client's number
    assert h.send(0) == [SyncReply(0)]
    assert h.send(2) == [SyncReply(2, "daqsim", "Pioneer", "p3at")]
    assert h.send(Cmd.OPEN) == []  # bare OPEN
    (cfg,) = h.send(Cmd.CONFIG)
    assert isinstance(cfg, ConfigPacket)
    assert (cfg.robot_type, cfg.subtype, cfg.serial_num, cfg.name) == ("Pioneer", "p3at", "SIM",
                                                                      "daqsim")
    assert cfg.gyro_type == 1 and cfg.auto_baud == 0 and cfg.watchdog_ms == 2000
    assert cfg.ticks_mm == 138 and cfg.sip_cycle_ms == 100
    assert isinstance(h.send(Cmd.CONFIG, 1)[0], ConfigPacket)
    assert h.send(Cmd.BATTERYINFO, 1) == [] and h.send(200, 7) == [] and h.send(17) == []
    h.run(0.35)
    assert len(h.sips()) == 3 and h.m.connected and not h.m.motors_enabled
    assert h.m.ignored_commands[200] == 1


def test_open_with_int_arg_and_close() -> None:
    h = Harness(PioneerModel(subclass="p3at-sh", gyro=False))
    for n in (0, 1, 2):
        h.send(n)
    h.send(Cmd.OPEN, 1)
    (cfg,) = h.send(Cmd.CONFIG, 1)
    assert cfg.subtype == "p3at-sh" and cfg.gyro_type == 0 and cfg.ticks_mm == 164
    h.run(0.25)
    h.send(Cmd.CLOSE, 1)
    n = len(h.sips())
    h.run(0.5)
    assert len(h.sips()) == n and not h.m.connected
    assert h.send(0) == [SyncReply(0)]  # a closed robot syncs again


def test_client_dropped_after_too_many_sync_attempts_or_10_s() -> None:
    h = Harness()
    for _ in range(10):
        h.send(0)
    assert not h.m.drop_client
    h.send(0)
    assert h.m.drop_client
    h2 = Harness()
    h2.send(0)
    h2.run(10.5, keepalive=False)
    assert h2.m.drop_client


def test_sip_types_at_rest_and_moving_and_accel_limit() -> None:
    h = Harness()
    h.connect()
    h.send(Cmd.SETA, 250)
    h.run(0.5)
    assert {s.packet_type for s in h.sips()} == {0x32}
    h.send(Cmd.VEL, 500)
    h.run(1.0)
    v1 = h.sips()[-1]
    assert v1.packet_type == 0x33
    assert (v1.left_vel_mm_s + v1.right_vel_mm_s) / 2 == pytest.approx(250, abs=15)
    h.run(1.5)
    assert h.sips()[-1].left_vel_mm_s == 500
    h.send(Cmd.STOP)
    h.run(0.3)
    assert 0 < h.sips()[-1].left_vel_mm_s < 500  # STOP decelerates (300 mm/s² default)
    h.send(Cmd.VEL, 500)
    h.run(1.0)
    h.send(Cmd.E_STOP)
    h.run(0.2)
    assert h.sips()[-1].left_vel_mm_s == 0 and h.sips()[-1].packet_type == 0x32


def test_move_and_headings_on_odometry() -> None:
    h = Harness()
    h.connect()
    h.send(Cmd.SETV, 400)
    h.send(Cmd.MOVE, 1000)
    h.run(5.0)
    x, y, _th = h.m.odometry_pose
    assert x == pytest.approx(1000, abs=2) and y == pytest.approx(0, abs=1e-6)
    assert h.m.true_pose[0] == pytest.approx(x, abs=0.5)
    h.send(Cmd.MOVE, -300)
    h.run(3.0)
    assert h.m.odometry_pose[0] == pytest.approx(700, abs=2)
    h.send(Cmd.HEAD, 90)
    h.run(4.0)
    assert h.m.odometry_pose[2] == pytest.approx(90, abs=0.7)
    h.send(Cmd.DHEAD, -135)
    h.run(5.0)
    assert h.m.odometry_pose[2] == pytest.approx(-45, abs=0.7)
    assert th_raw_to_deg(h.sips()[-1].th_raw) == pytest.approx(-45, abs=0.7)


@pytest.mark.parametrize("form", ["negative", "positive"])
def test_vel2_both_sign_forms(form: str) -> None:
    h = Harness()
    h.connect()
    if form == "negative":
        h.send_raw(encode_vel2(-1, 5))  # ARIA: (−1 << 8) + 5 = −251 -> 0x1B FB 00
    else:
        h.m.handle(CommandPacket(Cmd.VEL2, ARGINT, 0xFF05, b""), h.t)
    h.run(1.0)
    s = h.sips()[-1]
    assert (s.left_vel_mm_s, s.right_vel_mm_s) == (-20, 100)
    assert s.rotvel_deg_s == pytest.approx(math.degrees(120 / 588.235), abs=0.2)


def test_seto_resets_odometry_not_truth() -> None:
    h = Harness()
    h.connect()
    h.send(Cmd.VEL, 300)
    h.run(2.0)
    h.send(Cmd.SETO)
    assert h.m.odometry_pose == (0.0, 0.0, 0.0)
    assert h.m.true_pose[0] > 400


def test_watchdog_in_model_keeps_setpoints() -> None:
    h = Harness()
    h.connect()
    h.send(Cmd.VEL, 300)
    h.run(1.5)
    h.send(Cmd.PULSE)
    h.run(1.9, keepalive=False)
    assert not h.m.watchdog_tripped
    h.run(0.2, keepalive=False)
    assert h.m.watchdog_tripped
    h.run(1.1, keepalive=False)
    assert h.sips()[-1].left_vel_mm_s == 0
    h.send(Cmd.PULSE)
    h.run(1.5)
    assert h.sips()[-1].left_vel_mm_s == 300 and not h.m.watchdog_tripped


def drive_straight(errors: PioneerErrors, distance_mm: float = 3000, **cmds: int) -> Harness:
    h = Harness(PioneerModel(errors=errors, seed=2))
    h.connect()
    for name, value in cmds.items():
        h.send(Cmd[name], value)
    h.send(Cmd.SETV, 500)
    h.send(Cmd.MOVE, int(distance_mm))
    h.run(distance_mm / 500 + 3)
    return h


def test_wheel_diameter_error_curves_truth_and_driftfactor_corrects() -> None:
    h = drive_straight(PioneerErrors(left_wheel_scale=1.02))
    assert h.m.odometry_pose[1] == pytest.approx(0, abs=1e-6)
    assert h.m.true_pose[1] < -50  # bigger left wheel: the robot really curves right
    fixed = drive_straight(PioneerErrors(left_wheel_scale=1.02), DRIFTFACTOR=164)
    assert abs(fixed.m.true_pose[1]) < 5


def test_ticks_mm_error_and_ticksmm_correction() -> None:
    h = drive_straight(PioneerErrors(ticks_mm_scale=1.05))
    assert h.m.odometry_pose[0] == pytest.approx(3000, abs=2)
    assert h.m.true_pose[0] == pytest.approx(3000 / 1.05, abs=3)
    fixed = drive_straight(PioneerErrors(ticks_mm_scale=1.05), TICKSMM=round(138 * 1.05))
    assert fixed.m.true_pose[0] == pytest.approx(3000, rel=0.004)
    assert fixed.m.config().ticks_mm == 145


def test_wheelbase_error_and_revcount_correction() -> None:
    def spin(**cmds: int) -> float:
        h = Harness(PioneerModel(errors=PioneerErrors(wheelbase_scale=0.8)))
        h.connect()
        for name, value in cmds.items():
            h.send(Cmd[name], value)
        h.send(Cmd.DHEAD, 90)
        h.run(4.0)
        assert h.m.odometry_pose[2] == pytest.approx(90, abs=0.7)
        return h.m.true_pose[2]

    assert spin() == pytest.approx(90 / 0.8, abs=1)
    assert spin(REVCOUNT=round(32550 * 0.8)) == pytest.approx(90, abs=1)


def test_gyro_readings_follow_ariás_conversion() -> None:
    errors = PioneerErrors(gyro_bias_deg_s=1.0, gyro_scale_ccw=1.02, gyro_scale_cw=0.98)
    h = Harness(PioneerModel(errors=errors))
    h.connect()
    h.send(Cmd.GYRO, 1)
    h.run(1.0)
    rest = [c for g in h.of(GyroPacket)[1:] for c, _ in g.readings]
    assert set(rest) == {round(512 - 1.0 / GYRO_LSB_DEG_S)}
    assert {t for g in h.of(GyroPacket) for _, t in g.readings} == {25}
    n0 = len(h.of(GyroPacket))
    th0 = math.radians(h.m.true_pose[2])
    h.send(Cmd.SETRA, 300)
    h.send(Cmd.SETRA, -300)
    h.send(Cmd.RVEL, 40)
    h.run(3.0)
    h.send(Cmd.RVEL, -40)
    h.run(3.0)
    h.send(Cmd.RVEL, 0)
    h.run(1.0)
    # Integrate as ARIA does (fixed 25 ms), bias known, scaler 1.626 × the per-direction scale.
    total = 0.0
    for g in h.of(GyroPacket)[n0:]:
        for c, _t in g.readings:
            counts = c - (512 - 1.0 / GYRO_LSB_DEG_S)
            rate = -counts * GYRO_LSB_DEG_S
            rate *= 1.02 if rate > 0 else 0.98
            total += rate * 0.025
    truth = math.degrees(math.radians(h.m.true_pose[2]) - th0)
    assert total == pytest.approx(truth, abs=1.5)
    assert all(len(g.readings) == 4 for g in h.of(GyroPacket)[1:])


def test_encoder_packets_once_and_continuous() -> None:
    h = Harness()
    h.connect()
    h.send(Cmd.ENCODER, 1)
    h.run(0.5)
    assert len(h.of(EncoderPacket)) == 1
    h.send(Cmd.ENCODER, 2)
    h.send(Cmd.VEL, -200)
    h.run(1.0)
    enc = h.of(EncoderPacket)
    assert len(enc) == 11
    assert enc[-1].left_ticks < 0 and enc[-1] == EncoderPacket(*h.m.encoder_ticks)
    h.send(Cmd.ENCODER, 0)
    h.run(0.5)
    assert len(h.of(EncoderPacket)) == 11


def test_encoder_ticks_per_mm() -> None:
    h = drive_straight(PioneerErrors(), 1000)
    left, right = h.m.encoder_ticks
    assert h.m.odometry_pose[0] == pytest.approx(1000, abs=2)
    assert left == right == pytest.approx(h.m.odometry_pose[0] * 138, abs=1)


def test_sim_commands() -> None:
    h = Harness(PioneerModel(start_pose=(100, 200, 30)))
    h.connect()
    (stat,) = h.send(Cmd.SIM_STAT, 1)
    assert isinstance(stat, SimStatPacket)
    assert (stat.true_x_mm, stat.true_y_mm, stat.true_th_deg) == (100, 200, 30)
    assert stat.flags == 0
    h.send_raw(encode_sim_set_pose(-1000, 2500, -90))
    assert h.m.true_pose == pytest.approx((-1000, 2500, -90))
    assert h.m.odometry_pose == (0, 0, 0)
    h.send(Cmd.SIM_STAT, 2)
    h.run(0.3)
    assert len(h.of(SimStatPacket)) == 4
    h.send(Cmd.SIM_STAT, 0)
    h.run(0.3)
    assert len(h.of(SimStatPacket)) == 4
    h.send(Cmd.VEL, 200)
    h.run(1.0)
    h.send(Cmd.SIM_RESET)
    assert h.m.true_pose == pytest.approx((100, 200, 30)) and h.m.odometry_pose == (0, 0, 0)
    h.send(Cmd.SIM_EXIT, 0)
    assert h.m.exit_code == 0


def test_long_drive_across_15_bit_wrap() -> None:
    for signed in (False, True):
        h = Harness(PioneerModel(signed_positions=signed))
        h.connect()
        h.send(Cmd.SETA, 1000)
        h.send(Cmd.SETV, 1500)
        h.send(Cmd.VEL, 1200)
        h.run(16.0)  # > 0x7FFF × 0.465 mm ≈ 15.2 m
        h.send(Cmd.E_STOP)
        h.run(0.3)
        sips = h.sips()
        assert max(s.x_raw & 0x7FFF for s in sips) > 0x7000
        assert any(b.x_raw & 0x7FFF < a.x_raw & 0x7FFF for a, b in pairwise(sips))
        assert signed == any(s.x_raw > 0x7FFF for s in sips)
        steps = sum(unwrap_delta_15bit(a.x_raw, b.x_raw) for a, b in pairwise(sips))
        x = (sips[0].x_raw + steps) * 0.465
        assert x == pytest.approx(h.m.odometry_pose[0], abs=1)
        assert x > 15_500


def test_deterministic_noise_by_seed() -> None:
    errors = PioneerErrors(slip_fraction=0.02, encoder_noise_ticks=3, gyro_noise_deg_s=0.5)

    def run(seed: int) -> tuple[tuple[float, float, float], tuple[int, int]]:
        h = Harness(PioneerModel(errors=errors, seed=seed))
        h.connect()
        h.send(Cmd.VEL, 300)
        h.send(Cmd.RVEL, 10)
        h.run(2.0)
        return h.m.true_pose, h.m.encoder_ticks

    assert run(7) == run(7)
    assert run(7) != run(8)


def test_errors_yaml(tmp_path: Path) -> None:
    good = tmp_path / "errors.yaml"
    good.write_text("left_wheel_scale: 1.01\ngyro_bias_deg_s: -0.2\n")
    e = PioneerErrors.from_yaml(good)
    assert e.left_wheel_scale == 1.01 and e.gyro_bias_deg_s == -0.2 and e.right_wheel_scale == 1.0
    bad = tmp_path / "bad.yaml"
    bad.write_text("left_wheel_scal: 1.01\n")
    with pytest.raises(PioneerErrorsError, match=r"bad\.yaml.*'left_wheel_scal'"):
        PioneerErrors.from_yaml(bad)
    neg = tmp_path / "neg.yaml"
    neg.write_text("wheelbase_scale: -1\n")
    with pytest.raises(PioneerErrorsError, match="neg.yaml: wheelbase_scale must be > 0"):
        PioneerErrors.from_yaml(neg)
    text = tmp_path / "text.yaml"
    text.write_text("slip_fraction: lots\n")
    with pytest.raises(PioneerErrorsError, match="slip_fraction must be a finite number"):
        PioneerErrors.from_yaml(text)
    with pytest.raises(PioneerErrorsError, match="expected a mapping"):
        PioneerErrors.from_mapping([1, 2], source="x")


def test_unknown_subclass_refused() -> None:
    with pytest.raises(ValueError, match="mysim"):
        PioneerModel(subclass="mysim")


def test_commands_before_open_are_ignored() -> None:
    h = Harness()
    h.send(Cmd.VEL, 300)
    h.send(Cmd.ENABLE, 1)
    h.run(1.0, keepalive=False)
    assert h.m.true_pose == (0.0, 0.0, 0.0) and h.sips() == []


def test_battery_stop_button_stall_and_bumpers() -> None:
    h = Harness()
    h.connect()
    h.send(250, 118)  # BATTEST, 0.1 V
    h.run(0.2)
    s = h.sips()[-1]
    assert s.battery_v == 11.8 and s.battery_x10_v == 11.8
    h.send(250, 0)
    h.run(0.2)
    assert h.sips()[-1].battery_v == 13.0
    h.m.stop_button = True
    h.m.left_stall = True
    h.m.front_bumpers = 0b00101
    h.m.rear_bumpers = 0b10000
    h.send(Cmd.VEL, 300)
    h.run(1.0)
    s = h.sips()[-1]
    assert s.stop_button and s.left_stall and not s.right_stall
    assert s.front_bumpers == 0b00101 and s.rear_bumpers == 0b10000
    assert s.left_vel_mm_s == 0  # the STOP button holds the robot
    h.m.stop_button = False
    h.run(1.5)
    assert h.sips()[-1].left_vel_mm_s == 300


def test_commands_sent_too_fast_are_lost_when_asked() -> None:
    from daq.sim.pioneer import PioneerWire

    wire = PioneerWire(PioneerModel())
    wire.faults.min_command_gap_s = 0.004
    t = 0.0
    for n in (0, 1, 2):
        wire.on_bytes(encode_command(n), t)
        t += 0.01
    wire.on_bytes(encode_command(Cmd.OPEN, 1), t)
    t += 0.01
    wire.on_bytes(encode_command(Cmd.ENABLE, 1) + encode_command(Cmd.VEL, 300), t)  # together
    assert wire.faults.commands_lost == 1
    assert wire.model.motors_enabled
    wire.poll(t + 1.0)
    assert wire.model.wheel_velocities_mm_s == (0.0, 0.0)


def test_gyro_bias_walk_grows_with_time_even_between_streams() -> None:
    """A Wiener bias: its spread after T seconds is q·√T whether or not GYROpacs were sent."""
    q = 0.05
    finals = []
    for seed in range(40):
        h = Harness(PioneerModel(errors=PioneerErrors(gyro_bias_walk_deg_s_per_sqrt_s=q),
                                 seed=seed))
        h.connect()
        h.send(Cmd.GYRO, 1)
        h.run(0.2)
        h.send(Cmd.CLOSE, 1)
        h.run(99.8, keepalive=False, dt=1.0)  # 100 s of walk, 99.6 s without readings sent
        h.connect()
        h.send(Cmd.GYRO, 1)
        h.run(0.2)
        counts = [c for c, _t in h.of(GyroPacket)[-1].readings]
        finals.append((512 - sum(counts) / len(counts)) * GYRO_LSB_DEG_S)
    spread = (sum(f * f for f in finals) / len(finals)) ** 0.5
    assert 0.6 * q * 10 < spread < 1.5 * q * 10


def test_vel_and_rvel_run_up_to_the_setv_and_setrv_limits() -> None:
    h = Harness()
    h.connect()
    h.send(Cmd.SETA, 2000)
    h.send(Cmd.VEL, 1200)
    h.run(1.0)
    assert h.sips()[-1].left_vel_mm_s == 750  # CONFIGpac TransVelMax until SETV says otherwise
    h.send(Cmd.SETV, 400)
    h.send(Cmd.SETA, -2000)
    h.run(1.0)
    assert h.sips()[-1].left_vel_mm_s == 400
    h.send(Cmd.SETV, 5000)
    h.run(1.0)
    assert h.sips()[-1].left_vel_mm_s == 1200
    assert h.m.config().trans_vel_max == 1500  # clamped to TransVelTop
    h.send(Cmd.VEL, 0)
    h.send(Cmd.SETRA, 300)
    h.send(Cmd.SETRV, 40)
    h.send(Cmd.RVEL, 90)
    h.run(2.0)
    assert h.sips()[-1].rotvel_deg_s == pytest.approx(40, abs=0.5)


def test_ignored_commands_go_unanswered() -> None:
    from daq.sim.pioneer import PioneerWire

    wire = PioneerWire(PioneerModel())
    wire.faults.ignore_commands = frozenset({18})
    dec = ServerPacketDecoder()
    out = []
    for n in (0, 1, 2):
        out += wire.on_bytes(encode_command(n), 0.0)
    out += wire.on_bytes(encode_command(Cmd.OPEN, 1), 0.0)
    out += wire.on_bytes(encode_command(Cmd.CONFIG, 1), 0.0)
    out += wire.poll(0.35)
    kinds = [type(p) for f in out for p in dec.feed(f)]
    assert ConfigPacket not in kinds and kinds.count(Sip) == 3
    assert wire.faults.commands_lost == 1


def test_revcount_above_32767_travels_as_twos_complement() -> None:
    h = Harness()
    h.connect()
    h.send(Cmd.REVCOUNT, 33201 - 65536)  # 0x1B + 32335: the u16 word 33201
    assert h.m.rev_count == 33201 and h.m.config().rev_count == 33201
    h.send(Cmd.TICKSMM, 140)
    assert h.m.ticks_mm == 140
    h.send(Cmd.TICKSMM, 0)
    assert h.m.ticks_mm == 140  # zero ticks per mm is refused
