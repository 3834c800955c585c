"""The driver against our simulator.

Most tests run the simulator in-process on a `VirtualClock` shared with the driver, so they are
deterministic and do not depend on the machine's speed or load. The `test_realtime_*` tests go
over a real pty and TCP in real time (the real-time server path): they assert no timing and
wait generously.
"""

from __future__ import annotations

import itertools

import pytest

from daq.clock import RealClock, VirtualClock
from daq.devices.pioneer import LinkLost, NoRobotResponding, Pioneer, PioneerError
from daq.protocols.p2os import (
    Cmd,
    EncoderPacket,
    GyroPacket,
    SimStatPacket,
    Sip,
    encode_command,
)
from daq.sim.pioneer import PioneerErrors
from daq.transport import open_pty_pair, open_transport
from daq.transport.inproc import serial_line

from .conftest import REALTIME_WAIT_S, SimRobot, serve

# ------------------------------------------------------------------ in-process, virtual time


def test_handshake_identity_config_enable_and_close(sim: SimRobot) -> None:
    robot = sim.open()
    assert robot.identity is not None
    assert (robot.identity.robot_class, robot.identity.subclass) == ("Pioneer", "p3at")
    assert robot.config is not None and robot.config.serial_num == "SIM"
    assert robot.dist_conv_factor == 0.465
    robot.wait_for(Sip, timeout_s=8.0)
    sim.wait_until(lambda: robot.motors_enabled)
    assert robot.battery_v is not None and robot.battery_v > 10
    assert sim.snapshot()["connected"]
    robot.close()
    sim.wait_until(lambda: not sim.snapshot()["connected"])
    assert robot.decoder_stats.bad_checksum == 0


def test_drive_and_rotate_land_on_target(sim: SimRobot) -> None:
    with sim.open() as robot:
        pose = robot.drive_distance(1000, speed_mm_s=400)
        assert pose.x_mm == pytest.approx(1000, abs=15)
        assert abs(pose.y_mm) < 5 and abs(pose.th_deg) < 1
        pose = robot.rotate(90, rot_speed_deg_s=45)
        assert pose.th_deg == pytest.approx(90, abs=1.5)
        pose = robot.drive_distance(-300)  # backwards, facing +Y
        assert pose.x_mm == pytest.approx(1000, abs=20) and pose.y_mm == pytest.approx(-300, abs=15)
        odo = sim.snapshot()["odometry_pose"]
        assert robot.pose.x_mm == pytest.approx(odo[0], abs=1) and robot.pose.y_mm == pytest.approx(odo[1], abs=1)
    sim.wait_until(lambda: not sim.snapshot()["motors_enabled"] and not sim.snapshot()["connected"])


def test_moves_that_stop_short_finish_within_arias_tolerances() -> None:
    """Position control that ends 18 mm / 2° before the target (as AMRISim's and ARCOS's may):
    the motion is done within ARIA's 40 mm / 3°, and the residual is reported."""
    sim = serve("inproc", seed=1, errors=PioneerErrors(move_stop_short_mm=18.0,
                                                        head_stop_short_deg=2.0))
    try:
        robot = sim.open()
        pose = robot.drive_distance(1000, speed_mm_s=400)
        assert robot.last_residual_mm == pytest.approx(18.0, abs=3.0)
        assert pose.x_mm == pytest.approx(1000 - robot.last_residual_mm, abs=1.0)
        pose = robot.rotate(90, rot_speed_deg_s=45)
        assert robot.last_residual_deg == pytest.approx(2.0, abs=1.0)
        assert pose.th_deg == pytest.approx(90 - robot.last_residual_deg, abs=0.5)
        # a tolerance tighter than what the controller does: a clear error, not a hang
        with pytest.raises(PioneerError, match="short of the target"):
            robot.drive_distance(500, speed_mm_s=400, tolerance_mm=5.0)
        robot.close()
    finally:
        sim.stop()


def test_long_drive_across_the_15_bit_wrap(sim: SimRobot) -> None:
    with sim.open() as robot:
        robot.set_limits(max_velocity_mm_s=1500, accel_mm_s2=1500, decel_mm_s2=1500)
        robot.set_velocity(1200)
        # p3at positions wrap every 32768 × 0.465 mm ≈ 15.2 m
        sim.wait_until(lambda: robot.pose.x_mm > 16500, timeout_s=60)
        robot.stop()
        robot.wait_for(Sip, timeout_s=8.0)
        sim.wait_until(lambda: sim.snapshot()["wheel_velocities_mm_s"] == (0.0, 0.0), timeout_s=10)
        robot.wait_for(Sip, timeout_s=8.0)
        robot.wait_for(Sip, timeout_s=8.0)
        odo_x, odo_y, _ = sim.snapshot()["odometry_pose"]
        assert odo_x > 15300
        assert robot.pose.x_mm == pytest.approx(odo_x, abs=1.0)
        assert robot.pose.y_mm == pytest.approx(odo_y, abs=1.0)
        assert robot.decoder_stats.bad_checksum == 0


def test_watchdog_stops_a_frozen_driver_and_setpoints_resume(sim: SimRobot) -> None:
    with sim.open() as robot:
        robot.set_velocity(300)
        sim.wait_until(lambda: sim.snapshot()["wheel_velocities_mm_s"][0] > 250)
        with robot._write_lock:  # the driver is frozen: nothing reaches the robot
            sim.wait_until(lambda: sim.snapshot()["watchdog_tripped"], timeout_s=5)
            sim.wait_until(lambda: sim.snapshot()["wheel_velocities_mm_s"] == (0.0, 0.0), timeout_s=5)
        # thawed: the first thing out is the velocity setpoint again, and the robot drives on
        sim.wait_until(lambda: sim.snapshot()["wheel_velocities_mm_s"][0] > 250)
        assert not sim.snapshot()["watchdog_tripped"]


def test_idle_driver_keeps_a_set_velocity_alive(sim: SimRobot) -> None:
    with sim.open() as robot:
        robot.set_velocity(200)
        start = robot.clock.now()
        while robot.clock.now() - start < 10.0:  # 10 simulated seconds without API calls
            sim.clock.sleep(0.05)
            assert not sim.snapshot()["watchdog_tripped"]
        times = [t for t, _ in robot.sent if t >= start]
        gaps = sorted(b - a for a, b in itertools.pairwise(times) if b - a > 0.1)  # VEL+RVEL pairs
        assert gaps[len(gaps) // 2] == pytest.approx(0.5, abs=0.06)
        assert gaps[-1] < robot.watchdog_s
        assert sim.snapshot()["wheel_velocities_mm_s"][0] == pytest.approx(200, abs=1)


def test_streams_encoder_gyro_and_simstat(sim: SimRobot) -> None:
    with sim.open() as robot:
        got: list[object] = []
        robot.subscribe(EncoderPacket, lambda p, t: got.append(p))
        robot.request_encoder_packets()
        robot.request_gyro_packets()
        assert isinstance(robot.wait_for(EncoderPacket, timeout_s=10.0), EncoderPacket)
        gyro = robot.wait_for(GyroPacket, timeout_s=10.0)
        assert isinstance(gyro, GyroPacket) and gyro.readings
        robot.sim_set_pose(1000, 2000, 45)
        asked_s = robot.clock.now()
        robot.request_sim_stat(1)
        stat = robot.wait_for(SimStatPacket, timeout_s=10.0, after_s=asked_s)
        assert isinstance(stat, SimStatPacket)
        assert (stat.true_x_mm, stat.true_y_mm, stat.true_th_deg) == (1000, 2000, 45)
        assert got


def test_reset_odometry_rebaselines(sim: SimRobot) -> None:
    with sim.open() as robot:
        robot.drive_distance(500)
        robot.reset_odometry()
        assert abs(robot.pose.x_mm) < 1 and abs(robot.pose.y_mm) < 1
        robot.drive_distance(200)
        assert robot.pose.x_mm == pytest.approx(200, abs=15)


def test_link_loss_detected_then_reconnect(sim: SimRobot) -> None:
    robot = sim.open(link_timeout_s=3.0)
    robot.wait_for(Sip, timeout_s=8.0)
    sim.server.set_faults(mute=True)  # the robot goes silent (and keeps running)
    sim.wait_until(lambda: robot.link_warnings >= 1, timeout_s=3)
    sim.wait_until(lambda: robot.link_lost, timeout_s=3)
    with pytest.raises(LinkLost):
        robot.set_velocity(100)
    sim.server.set_faults(mute=False)
    robot.reconnect()
    assert robot.connected and not robot.link_lost
    robot.drive_distance(100)
    robot.close()


def test_link_loss_when_the_simulator_goes_away(sim: SimRobot) -> None:
    robot = sim.open(link_timeout_s=2.0)
    robot.wait_for(Sip, timeout_s=8.0)
    sim.server.stop()
    sim.wait_until(lambda: robot.link_lost, timeout_s=3)
    with pytest.raises(LinkLost):
        robot.wait_for(Sip, timeout_s=8.0)
    robot.close()


def test_corrupt_frames_are_counted_and_cost_nothing_else(sim: SimRobot) -> None:
    with sim.open() as robot:
        robot.wait_for(Sip, timeout_s=8.0)
        sim.server.set_faults(corrupt_next=5)
        pose = robot.drive_distance(400)
        assert robot.decoder_stats.bad_checksum == 5
        assert pose.x_mm == pytest.approx(400, abs=10) and not robot.link_lost


def test_dropped_sips_warn_but_keep_the_link(sim: SimRobot) -> None:
    with sim.open() as robot:
        robot.wait_for(Sip, timeout_s=8.0)
        sim.server.set_faults(drop_next=4)
        sim.wait_until(lambda: robot.link_warnings >= 1, timeout_s=3)
        robot.wait_for(Sip, timeout_s=3.0)
        assert not robot.link_lost
        assert robot.drive_distance(200).x_mm == pytest.approx(200, abs=10)


def test_a_stalling_adapter_bursts_and_the_pose_stays_continuous(sim: SimRobot) -> None:
    with sim.open() as robot:
        robot.set_velocity(300)
        sim.wait_until(lambda: robot.pose.x_mm > 100)
        sim.server.hold_output(1.5)  # nothing for 1.5 s, then everything at once
        sim.wait_until(lambda: robot.link_warnings >= 1, timeout_s=3)
        robot.stop()
        sim.wait_until(lambda: sim.snapshot()["wheel_velocities_mm_s"] == (0.0, 0.0), timeout_s=5)
        robot.wait_for(Sip, timeout_s=3.0)
        robot.wait_for(Sip, timeout_s=3.0)
        odo_x = sim.snapshot()["odometry_pose"][0]
        assert robot.pose.x_mm == pytest.approx(odo_x, abs=1.0)
        assert not robot.link_lost and robot.decoder_stats.bad_checksum == 0


def test_sim_exit_ends_the_simulator(sim: SimRobot) -> None:
    robot = sim.open()
    robot.sim_exit(7)
    assert sim.server.wait(5.0)
    assert sim.server.model.exit_code == 7
    robot.close()


def test_nothing_answering_fails_in_bounded_time() -> None:
    clock = VirtualClock()
    url, device_end, line = serial_line(clock)  # a line with nothing on the other end
    try:
        with pytest.raises(NoRobotResponding, match=f"no robot responding on {url}"):
            Pioneer.open(url, clock=clock)
        assert 5.5 <= clock.now() <= 9.0  # ARIA gives up after ≈ 6.4 s
        sent = device_end.read(65536, timeout_s=0.1)
        assert sent.count(encode_command(0)) == 6
    finally:
        line.close()
        clock.detach()


# ------------------------------------------------------------------ real pty / TCP, real time


def test_realtime_handshake_drive_rotate_and_close(sim_realtime: SimRobot) -> None:
    sim = sim_realtime
    robot = sim.open(link_timeout_s=REALTIME_WAIT_S)
    assert robot.identity is not None and robot.identity.subclass == "p3at"
    assert robot.config is not None and robot.config.serial_num == "SIM"
    robot.wait_for(Sip, timeout_s=REALTIME_WAIT_S)
    sim.wait_until(lambda: robot.motors_enabled)
    assert sim.snapshot()["connected"]
    # MOVE and DHEAD run on the robot's own odometry, so host latency does not move the result
    assert robot.drive_distance(300).x_mm == pytest.approx(300, abs=15)
    assert robot.rotate(45, rot_speed_deg_s=45).th_deg == pytest.approx(45, abs=1.5)
    robot.close()
    sim.wait_until(lambda: not sim.snapshot()["connected"] and not sim.snapshot()["motors_enabled"])
    assert robot.decoder_stats.bad_checksum == 0


def test_realtime_recovery_when_the_robot_was_left_open() -> None:
    sim = serve("pty", seed=3)  # a serial line: the robot stays open when its client dies
    try:
        crashed = open_transport(sim.url)
        for packet in (encode_command(0), encode_command(1), encode_command(2)):
            crashed.write(packet)
            sim.clock.sleep(0.05)
        crashed.write(encode_command(Cmd.OPEN, 1))
        sim.wait_until(lambda: sim.snapshot()["connected"])
        crashed.close()  # the client dies without CLOSE; the robot keeps streaming SIPs
        robot = sim.open(link_timeout_s=REALTIME_WAIT_S)
        sent = [p for _, p in robot.sent]
        assert encode_command(Cmd.CLOSE, 1) in sent[:sent.index(encode_command(Cmd.OPEN, 1))]
        assert robot.drive_distance(100).x_mm == pytest.approx(100, abs=10)
        robot.close()
    finally:
        sim.stop()


def test_realtime_hostbaud_switch_on_a_serial_line() -> None:
    sim = serve("pty", seed=6)
    try:
        with sim.open(f"{sim.url}?baud=9600", link_timeout_s=REALTIME_WAIT_S) as robot:
            assert robot.transport.baud == 9600  # the simulator says AutoBaud 0
            assert robot.switch_baud(115200)
            assert robot.transport.baud == 115200
            assert robot.drive_distance(100).x_mm == pytest.approx(100, abs=10)
    finally:
        sim.stop()


def test_realtime_nothing_answering_names_port_and_baud() -> None:
    master, slave = open_pty_pair()
    try:
        with pytest.raises(NoRobotResponding, match=f"no robot responding on {slave}\\?baud=9600 at 9600 baud"):
            # short reply timeouts: nothing answers anyway (the bounded time is checked above)
            Pioneer.open(f"{slave}?baud=9600", clock=RealClock(), reply_timeout_s=0.2)
        sent = master.read(65536, timeout_s=1.0)
        assert sent.count(encode_command(0)) == 6
    finally:
        master.close()
