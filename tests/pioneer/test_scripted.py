"""Scripted protocol tests: the exact bytes each driver method sends, and what it does with replies."""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from daq.clock import ManualClock
from daq.devices.pioneer import (
    LinkLost,
    NoRobotResponding,
    Pioneer,
    PioneerError,
    WrongRobot,
)
from daq.protocols.p2os import (
    Cmd,
    ConfigPacket,
    Sip,
    encode_command,
    encode_sim_set_pose,
    encode_sip,
    encode_sync_reply,
)
from daq.transport.wirelog import read_wire_log

from .scripted import ScriptedTransport

TRACE = Path(__file__).parents[1] / "data" / "p2os" / "aria-amrisim-session.txt"


def h(text: str) -> bytes:
    return bytes.fromhex(text)


def trace_r2c(packet_type: int) -> bytes:
    """The first robot packet of a type in the ARIA/AMRISim capture."""
    for chunk in read_wire_log(TRACE):
        if chunk.direction == "R2C" and chunk.data[3] == packet_type:
            return chunk.data
    raise LookupError(packet_type)


SYNC0 = h("fafb03000000")
SYNC1 = h("fafb03010001")
SYNC2 = h("fafb03020002")
PULSE = SYNC0
OPEN1 = h("fafb06013b01 00023b".replace(" ", ""))
CONFIG1 = h("fafb06123b0100133b")
BATTERY1 = h("fafb063e3b01003f3b")
ENABLE1 = h("fafb06043b0100053b")
ENABLE0 = encode_command(Cmd.ENABLE, 0)
CLOSE1 = h("fafb06023b0100033b")
VEL0, RVEL0 = encode_command(Cmd.VEL, 0), encode_command(Cmd.RVEL, 0)
LIMITS = [encode_command(Cmd.SETV, 3000), encode_command(Cmd.SETA, 300), encode_command(Cmd.SETA, -300),
          encode_command(Cmd.SETRV, 150), encode_command(Cmd.SETRA, 100), encode_command(Cmd.SETRA, -100)]


def sync_script(sync2_reply: bytes | None = None) -> list[tuple[bytes, bytes]]:
    return [(SYNC0, SYNC0), (SYNC1, SYNC1), (SYNC2, sync2_reply or trace_r2c(0x02))]


def handshake_script() -> list[tuple[bytes, bytes]]:
    return [*sync_script(), (OPEN1, trace_r2c(0x32)), (CONFIG1, trace_r2c(0x20)), (BATTERY1, b""),
            *[(p, b"") for p in LIMITS], (ENABLE1, b"")]


CLOSE_SCRIPT = [(VEL0, b""), (RVEL0, b""), (ENABLE0, b""), (CLOSE1, b"")]


def connected(extra: list[tuple[bytes, bytes]], **kwargs: object) -> tuple[Pioneer, ScriptedTransport, ManualClock]:
    clock = ManualClock()
    t = ScriptedTransport([*handshake_script(), *extra, *CLOSE_SCRIPT], ignore=[PULSE])
    robot = Pioneer(t, clock=clock, **kwargs)  # type: ignore[arg-type]
    robot.connect()
    return robot, t, clock


def wait_until(predicate: Callable[[], bool], timeout_s: float = 30.0) -> None:
    """Poll `predicate` (real seconds: the driver's threads wait in real time on a ManualClock;
    the wait ends as soon as it holds, so it can be generous for a loaded machine)."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached")
        time.sleep(0.002)


def test_handshake_is_arias_and_reads_identity_and_config() -> None:
    robot, t, _ = connected([])
    assert robot.identity is not None
    assert (robot.identity.name, robot.identity.robot_class, robot.identity.subclass) == \
        ("AMRISim", "Pioneer", "p3at")
    assert isinstance(robot.config, ConfigPacket) and robot.config.serial_num == "SIM"
    assert robot.dist_conv_factor == 0.465
    assert robot.battery_v == pytest.approx(13.0)
    robot.close()
    t.assert_done()


def test_bare_form_sends_open_config_close_without_argument() -> None:
    clock = ManualClock()
    script = [*sync_script(), (encode_command(Cmd.OPEN), trace_r2c(0x32)),
              (encode_command(Cmd.CONFIG), trace_r2c(0x20)), (BATTERY1, b""),
              *[(p, b"") for p in LIMITS], (ENABLE1, b""),
              (VEL0, b""), (RVEL0, b""), (ENABLE0, b""), (encode_command(Cmd.CLOSE), b"")]
    t = ScriptedTransport(script, ignore=[PULSE])
    robot = Pioneer(t, clock=clock, arg_form=False)
    robot.connect()
    robot.close()
    t.assert_done()


@pytest.mark.parametrize(
    ("call", "expected"),
    [
        (lambda r: r.set_velocity(300, -10), [h("fafb060b3b2c01373c"), h("fafb06151b0a001f1b")]),
        (lambda r: r.set_velocity(-100), [h("fafb060b1b64006f1b"), RVEL0]),
        (lambda r: r.set_wheel_velocities(-20, 100), [h("fafb06201bfb001b1b")]),
        (lambda r: r.move(-250), [encode_command(Cmd.MOVE, -250)]),
        (lambda r: r.set_heading(-90), [encode_command(Cmd.HEAD, 270)]),
        (lambda r: r.turn(45), [encode_command(Cmd.DHEAD, 45)]),
        (lambda r: r.stop(), [VEL0, RVEL0]),
        (lambda r: r.e_stop(), [encode_command(Cmd.E_STOP, 1)]),
        (lambda r: r.enable_motors(False), [ENABLE0]),
        (lambda r: r.request_encoder_packets(), [h("fafb06133b0200153b")]),
        (lambda r: r.request_encoder_packets(False), [encode_command(Cmd.ENCODER, 0)]),
        (lambda r: r.request_gyro_packets(), [h("fafb063a3b01003b3b")]),
        (lambda r: r.request_sim_stat(2), [encode_command(Cmd.SIM_STAT, 2)]),
        (lambda r: r.sim_set_pose(1000, -2000, 90), [encode_sim_set_pose(1000, -2000, 90)]),
        (lambda r: r.sim_exit(3), [encode_command(Cmd.SIM_EXIT, 3)]),
        (lambda r: r.set_rev_count(32550), [h("fafb06583b267f7eba")]),
        (lambda r: r.set_ticks_mm(138), [encode_command(Cmd.TICKSMM, 138)]),
        (lambda r: r.set_drift_factor(-30), [encode_command(Cmd.DRIFTFACTOR, -30)]),
        (lambda r: r.set_limits(max_velocity_mm_s=750, decel_mm_s2=250, rot_accel_deg_s2=90),
         [encode_command(Cmd.SETV, 750), encode_command(Cmd.SETA, -250), encode_command(Cmd.SETRA, 90)]),
    ],
)
def test_each_command_sends_exactly_these_bytes(call: Callable[[Pioneer], None],
                                                expected: list[bytes]) -> None:
    robot, t, _ = connected([(p, b"") for p in expected])
    call(robot)
    robot.close()
    t.assert_done()


@pytest.mark.parametrize(
    ("call", "message"),
    [(lambda r: r.set_limits(accel_mm_s2=0), "accel_mm_s2 must be > 0"),
     (lambda r: r.request_sim_stat(3), "SIM_STAT mode must be 0, 1 or 2"),
     (lambda r: r.set_ticks_mm(0), "ticks_mm must be within"),
     (lambda r: r.set_velocity(40000), "outside")],
)
def test_bad_arguments_are_refused_before_anything_is_sent(call: Callable[[Pioneer], None],
                                                           message: str) -> None:
    robot, t, _ = connected([])
    with pytest.raises(ValueError, match=message):
        call(robot)
    robot.close()
    t.assert_done()


def test_reset_odometry_sends_seto_and_rebaselines_on_the_reset_sip() -> None:
    moved = Sip(0x32, 2000, 100, 300, 0, 0, 13.0, 0, 0, 0x1F, 0)
    at_origin = Sip(0x32, 0, 0, 0, 0, 0, 13.0, 0, 0, 0x1F, 0)
    robot, t, _ = connected([(encode_command(Cmd.SETO), encode_sip(moved) + encode_sip(at_origin))])
    robot.reset_odometry()
    assert robot.pose.x_mm == 0 and robot.pose.y_mm == 0 and robot.pose.th_deg == 0
    robot.close()
    t.assert_done()


def test_keepalive_pulse_after_half_a_second_of_silence() -> None:
    robot, t, clock = connected([])
    n = len(t.written)
    clock.advance(0.3)
    time.sleep(0.05)
    assert t.written[n:] == []
    clock.advance(0.25)
    wait_until(lambda: PULSE in t.written[n:])
    robot.close()
    t.assert_done()


def test_velocity_is_resent_every_half_second_while_set() -> None:
    resend = [(h("fafb060b3b2c01373c"), b""), (RVEL0, b"")]
    robot, t, clock = connected(resend * 3)
    robot.set_velocity(300)
    for left in (2, 0):
        clock.advance(0.5)
        wait_until(lambda left=left: len(t.script) == len(CLOSE_SCRIPT) + left)
    robot.close()
    t.assert_done()
    assert PULSE not in t.written[len(handshake_script()):]


def test_after_a_gap_longer_than_the_watchdog_setpoints_go_out_first() -> None:
    robot, t, clock = connected([(h("fafb060b3b2c01373c"), b""), (RVEL0, b"")] * 2)
    robot.set_velocity(300)
    with robot._write_lock:  # freeze the driver: nothing goes out for 3 s (> 2 s watchdog)
        clock.advance(3.0)
        sent_before = len(t.written)
    wait_until(lambda: len(t.written) >= sent_before + 2)
    assert t.written[sent_before:sent_before + 2] == [h("fafb060b3b2c01373c"), RVEL0]
    robot.close()
    t.assert_done()


def test_link_loss_warns_after_two_missed_sips_then_raises(caplog: pytest.LogCaptureFixture) -> None:
    robot, _t, clock = connected([])
    events: list[object] = []
    robot.subscribe(LinkLost, lambda e, _t: events.append(e))
    with caplog.at_level(logging.WARNING, logger="daq.devices.pioneer"):
        clock.advance(0.3)
        wait_until(lambda: robot.link_warnings == 1)
        assert not robot.link_lost
        clock.advance(8.0)
        wait_until(lambda: robot.link_lost and bool(events))
    assert "2 cycles missed" in caplog.text
    assert len(events) == 1 and isinstance(events[0], LinkLost)
    with pytest.raises(LinkLost, match="call reconnect"):
        robot.set_velocity(100)
    with pytest.raises(LinkLost):
        robot.wait_for(Sip)
    robot.close()


def test_subscribers_get_packets_with_receive_time_and_can_unsubscribe() -> None:
    robot, t, clock = connected([])
    got: list[tuple[object, float]] = []
    unsubscribe = robot.subscribe(Sip, lambda p, ts: got.append((p, ts)))
    clock.advance(1.0)
    t.push(trace_r2c(0x32))
    wait_until(lambda: len(got) == 1)
    assert isinstance(got[0][0], Sip) and got[0][1] == pytest.approx(clock.now())
    unsubscribe()
    t.push(trace_r2c(0x32))
    robot.wait_for(Sip)
    assert len(got) == 1
    robot.close()


def test_robot_still_open_is_closed_and_resynced() -> None:
    sip = trace_r2c(0x32)
    clock = ManualClock()
    script = [(SYNC0, sip + sip), (CLOSE1, b""), *handshake_script(), *CLOSE_SCRIPT]
    t = ScriptedTransport(script, ignore=[PULSE], idle_clock=clock)
    robot = Pioneer(t, clock=clock)
    robot.connect()
    assert robot.identity is not None and robot.identity.subclass == "p3at"
    robot.close()
    t.assert_done()


def test_out_of_order_sync_reply_restarts_at_sync0() -> None:
    clock = ManualClock()
    script = [(SYNC0, SYNC1), *handshake_script(), *CLOSE_SCRIPT]
    t = ScriptedTransport(script, ignore=[PULSE], idle_clock=clock)
    robot = Pioneer(t, clock=clock)
    robot.connect()
    robot.close()
    t.assert_done()


def test_silent_peer_fails_after_six_sync0s_naming_the_port() -> None:
    clock = ManualClock()
    t = ScriptedTransport([], ignore=[SYNC0, encode_command(Cmd.OPEN)], idle_clock=clock)
    robot = Pioneer(t, clock=clock)
    with pytest.raises(NoRobotResponding, match="no robot responding on scripted://robot"):
        robot.connect()
    assert t.written.count(SYNC0) == 6
    assert 5.5 <= clock.now() <= 7.5  # ARIA: ≈ 6.4 s


def test_unanswered_config_still_connects_after_a_second() -> None:
    clock = ManualClock()
    script = [*sync_script(), (OPEN1, trace_r2c(0x32)), (CONFIG1, b""), (BATTERY1, b""), (ENABLE1, b"")]
    t = ScriptedTransport(script, ignore=[PULSE], idle_clock=clock)
    robot = Pioneer(t, clock=clock)
    robot.connect()
    assert robot.config is None and robot.connected
    assert clock.now() >= 1.0
    t.assert_done()


@pytest.mark.parametrize(("robot_class", "subclass"), [("Pioneer", "mysim"), ("Seekur", "p3at")])
def test_wrong_robot_is_refused(robot_class: str, subclass: str) -> None:
    reply = encode_sync_reply(2, "other", robot_class, subclass)
    t = ScriptedTransport([*sync_script(reply), (CLOSE1, b"")])
    with pytest.raises(WrongRobot, match=f"robot answered as {robot_class}/{subclass}.*expected Pioneer/p3at"):
        Pioneer(t, clock=ManualClock()).connect()
    t.assert_done()


def test_unknown_subclass_accepted_when_configured() -> None:
    reply = encode_sync_reply(2, "mine", "Pioneer", "mysim")
    script = [*sync_script(reply), (OPEN1, b""), (CONFIG1, trace_r2c(0x20)), (BATTERY1, b""),
              *[(p, b"") for p in LIMITS], (ENABLE1, b"")]
    clock = ManualClock()
    t = ScriptedTransport(script, ignore=[PULSE], idle_clock=clock)
    robot = Pioneer(t, clock=clock, subclasses=("mysim",), dist_conv_factor=1.0)
    robot.connect()
    assert robot.identity is not None and robot.identity.subclass == "mysim"
    t.assert_done()


def test_commands_before_connect_are_refused() -> None:
    robot = Pioneer(ScriptedTransport([]), clock=ManualClock())
    with pytest.raises(PioneerError, match="not connected"):
        robot.set_velocity(100)


def test_context_manager_stops_on_exception() -> None:
    robot, t, _ = connected([(h("fafb060b3b2c01373c"), b""), (RVEL0, b"")])
    with pytest.raises(KeyboardInterrupt), robot:
        robot.set_velocity(300)
        raise KeyboardInterrupt
    t.assert_done()
    assert t.written[-4:] == [VEL0, RVEL0, ENABLE0, CLOSE1]


def test_writes_keep_a_gap_between_commands() -> None:
    robot, t, _clock = connected([(encode_command(Cmd.MOVE, 10), b"")] * 5)
    for _ in range(5):
        robot.move(10)
    times = [ts for ts, _ in robot.sent]
    assert all(b - a >= 0.004 - 1e-9 for a, b in itertools.pairwise(times))
    robot.close()
    t.assert_done()


def test_writer_lock_serialises_concurrent_commands() -> None:
    n = 20
    robot, t, _ = connected([(encode_command(Cmd.DHEAD, 5), b"")] * (2 * n))
    threads = [threading.Thread(target=lambda: [robot.turn(5) for _ in range(n)]) for _ in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    robot.close()
    t.assert_done()


class SerialScripted(ScriptedTransport):
    is_serial = True

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.baud = 9600
        self.bauds: list[int] = []

    def set_baud(self, baud: int) -> None:
        self.baud = baud
        self.bauds.append(baud)


def test_hostbaud_switch_reverts_without_a_sip_at_the_new_rate() -> None:
    clock = ManualClock()
    script = [*handshake_script(), (encode_command(Cmd.HOSTBAUD, 2), b"")]
    t = SerialScripted(script, ignore=[PULSE])
    robot = Pioneer(t, clock=clock, switch_to_baud=None)
    robot.connect()
    threading.Timer(0.05, lambda: clock.advance(1.0)).start()
    assert robot.switch_baud(38400) is False
    assert t.bauds == [38400, 9600] and t.baud == 9600
    t.assert_done()


def test_hostbaud_switch_happens_in_connect_when_autobaud_is_2() -> None:
    from dataclasses import replace

    from daq.protocols.p2os import encode_config, parse_server_packet

    cfg = parse_server_packet(trace_r2c(0x20)[3:-2])
    assert isinstance(cfg, ConfigPacket)
    autobaud = encode_config(replace(cfg, auto_baud=2))
    sip = trace_r2c(0x32)
    script = [*sync_script(), (OPEN1, sip), (CONFIG1, autobaud), (BATTERY1, b""),
              (encode_command(Cmd.HOSTBAUD, 2), b""), (PULSE, sip),
              *[(p, b"") for p in LIMITS], (ENABLE1, b"")]
    t = SerialScripted(script)
    robot = Pioneer(t, clock=ManualClock())
    robot.connect()
    assert t.bauds == [38400]
    t.assert_done()


def test_wait_for_inside_a_callback_is_refused() -> None:
    robot, t, _clock = connected([])
    errors: list[BaseException] = []

    def callback(_packet: object, _t_s: float) -> None:
        try:
            robot.wait_for(Sip)
        except PioneerError as exc:
            errors.append(exc)

    robot.subscribe(Sip, callback)
    t.push(trace_r2c(0x32))
    wait_until(lambda: bool(errors))
    assert "subscriber callback" in str(errors[0])
    robot.close()


def test_a_peer_that_never_syncs_fails_instead_of_looping() -> None:
    from daq.protocols.p2os import encode_encoder

    clock = ManualClock()
    noise = encode_encoder(1, 2)

    class Chatty(ScriptedTransport):
        def write(self, data: bytes) -> None:
            super().write(data)
            self.push(noise)  # answers everything with the wrong packet type

    t = Chatty([], ignore=[SYNC0], idle_clock=clock)
    with pytest.raises(PioneerError, match="does not follow the SYNC handshake"):
        Pioneer(t, clock=clock).connect()
