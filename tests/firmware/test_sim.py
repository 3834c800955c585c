"""The production ELF under simavr (batch harness, faster than real time): pulses and UART."""

from __future__ import annotations

import os
import random
import subprocess
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common  # noqa: E402

from daq.sim.simavr import BatchResult, run_batch  # noqa: E402

pytestmark = pytest.mark.simavr
HOST = common.MAVLink(None, srcSystem=255, srcComponent=190)
CYCLE_US = 1 / 16  # simavr places pin edges on whole CPU cycles (62.5 ns)


def set_servo(us: float) -> bytes:
    return HOST.command_long_encode(1, 140, 183, 0, 1, us, 0, 0, 0, 0, 0).pack(HOST)


def host_heartbeat() -> bytes:
    return HOST.heartbeat_encode(common.MAV_TYPE_GCS, common.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(HOST)


def messages(result: BatchResult) -> list[tuple[float, object]]:
    """Decoded TX messages with the simulated time (µs) of their last byte."""
    parser = common.MAVLink(None)
    out = []
    for t_us, byte in result.tx:
        msg = parser.parse_char(bytes([byte]))
        if msg is not None:
            assert msg.get_type() != "BAD_DATA", msg
            out.append((t_us, msg))
    return out


def of_type(msgs: list, name: str) -> list:
    return [(t, m) for t, m in msgs if m.get_type() == name]


@pytest.fixture(scope="module")
def run_1800(simavr_ready: Path) -> BatchResult:
    return run_batch(simavr_ready, 2500, [(1100, set_servo(1800))])


def test_timer1_fix_applied(run_1800: BatchResult) -> None:
    assert run_1800.timer1_fix == "applied"


def test_period_is_20_ms(run_1800: BatchResult) -> None:
    rises = [t for t, _ in run_1800.pulses]
    periods = [b - a for a, b in zip(rises, rises[1:], strict=False)]
    assert len(periods) > 50
    assert all(abs(p - 20_000.0) <= 0.1 for p in periods)


def test_pin_low_before_the_first_command_then_first_pulse_complete(run_1800: BatchResult) -> None:
    (end,) = run_1800.injection_ends_us
    first_rise, first_width = run_1800.pulses[0]
    assert first_rise > end  # nothing before the command
    assert first_rise - end <= 65_000
    assert first_width == pytest.approx(1800.0, abs=CYCLE_US)
    assert all(abs(w - 1800.0) <= CYCLE_US for w in run_1800.widths_us())  # soft start: no ramp


def test_ack_within_25_ms_then_heartbeat_1_s_and_output_0_1_s(run_1800: BatchResult) -> None:
    msgs = messages(run_1800)
    (end,) = run_1800.injection_ends_us
    (t_ack, ack), = of_type(msgs, "COMMAND_ACK")
    assert ack.result == common.MAV_RESULT_ACCEPTED and ack.command == 183
    assert 0 < t_ack - end <= 25_000
    # The UART model's byte timing depends on frame length (zeros are truncated), so the
    # cadence is checked to 1 ms; equal-length frames keep it to the microsecond.
    hb_times = [t for t, _ in of_type(msgs, "HEARTBEAT")]
    assert len(hb_times) == 2
    assert hb_times[1] - hb_times[0] == pytest.approx(1_000_000, abs=1000)
    sor = of_type(msgs, "SERVO_OUTPUT_RAW")
    gaps = [b[0] - a[0] for a, b in zip(sor, sor[1:], strict=False)]
    assert len(sor) >= 21 and all(abs(g - 100_000) <= 1000 for g in gaps)
    same_length = [t for t, m in sor if m.servo1_raw == 1800]
    assert all(abs(b - a - 100_000) <= 1 for a, b in zip(same_length, same_length[1:], strict=False))
    assert [m.servo1_raw for t, m in sor if t < end] == [0] * len([t for t, _ in sor if t < end])
    assert sor[-1][1].servo1_raw == 1800
    statuses = [m.system_status for _, m in of_type(msgs, "HEARTBEAT")]
    assert statuses == [common.MAV_STATE_STANDBY, common.MAV_STATE_ACTIVE]
    modes = [m.custom_mode for _, m in of_type(msgs, "HEARTBEAT")]
    assert [mode & 3 for mode in modes] == [0, 1]
    assert all((mode >> 8) & 0xFF == 0x01 for mode in modes)  # MCUSR: power-on reset
    assert all((mode >> 16) & 0xFF == 0 for mode in modes)  # no RX overflow


def test_slew_ramp_of_20_us_per_frame(simavr_ready: Path) -> None:
    result = run_batch(simavr_ready, 1500, [(100, set_servo(1500)), (400, set_servo(1800))])
    end = result.injection_ends_us[1]
    after = [(t, w) for t, w in result.pulses if t > end]
    before_widths = [w for t, w in result.pulses if t < end]
    assert before_widths and all(w == pytest.approx(1500.0, abs=CYCLE_US) for w in before_widths)
    first_changed = next(t for t, w in after if w > 1500.5)
    assert first_changed - end <= 45_000
    widths = [w for t, w in after if t >= first_changed]
    steps = [b - a for a, b in zip(widths, widths[1:], strict=False) if abs(b - a) > 1]
    assert widths[0] == pytest.approx(1520.0, abs=CYCLE_US)
    assert len(steps) == 14 and all(s == pytest.approx(20.0, abs=2 * CYCLE_US) for s in steps)
    assert all(w == pytest.approx(1800.0, abs=CYCLE_US) for w in widths[14:])
    assert len(widths) > 20


def test_failsafe_holds_and_host_heartbeat_restores(simavr_ready: Path) -> None:
    result = run_batch(simavr_ready, 6200, [(100, set_servo(1700)), (5000, host_heartbeat())])
    msgs = messages(result)
    hbs = [(t, m.system_status) for t, m in of_type(msgs, "HEARTBEAT")]
    # command ends at ~0.108 s; 150 silent frames later (~3.1 s) failsafe: CRITICAL at 4 s and 5 s
    assert [s for t, s in hbs] == [4, 4, 4, 5, 5, 4]
    assert all(w == pytest.approx(1700.0, abs=CYCLE_US) for w in result.widths_us())
    rises = [t for t, _ in result.pulses]
    assert rises[-1] > 6_100_000 and len(rises) == pytest.approx((6_200_000 - rises[0]) / 20_000, abs=1)


def test_garbage_flood_and_bad_commands_keep_the_pulse_train_steady(simavr_ready: Path) -> None:
    rng = random.Random(7)
    garbage = bytes(rng.randrange(256) for _ in range(3000))
    corrupt = bytearray(set_servo(900))
    corrupt[20] ^= 0x10
    unknown = HOST.system_time_encode(1, 2).pack(HOST) + HOST.param_request_list_encode(1, 140).pack(HOST)
    injections = [(100, set_servo(1600)), (200, garbage + unknown), (800, bytes(corrupt)),
                  (900, set_servo(3000)), (1000, set_servo(2000) * 20)]
    result = run_batch(simavr_ready, 2000, injections)
    rises = [t for t, _ in result.pulses]
    assert all(abs((b - a) - 20_000.0) <= 0.1 for a, b in zip(rises, rises[1:], strict=False))
    before_flood = [w for t, w in result.pulses if t < 1_000_000]
    assert all(w == pytest.approx(1600.0, abs=CYCLE_US) for w in before_flood)
    assert result.widths_us()[-1] == pytest.approx(2000.0, abs=CYCLE_US)
    results = [m.result for _, m in of_type(messages(result), "COMMAND_ACK")]
    assert results[:2] == [common.MAV_RESULT_ACCEPTED, common.MAV_RESULT_DENIED]
    assert results[2:] == [common.MAV_RESULT_ACCEPTED] * 20
    assert 0 < result.stack_bytes <= 768
    print(f"stack high-water {result.stack_bytes} B")


def test_unfixed_simavr_reproduces_the_timer1_bug(simavr_ready: Path) -> None:
    version = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "simavr"], capture_output=True,
                             text=True, check=False).stdout
    injections = [(100, set_servo(1600)), (400, set_servo(2000))]
    unfixed = run_batch(simavr_ready, 1500, injections, timer1_fix=False)
    assert unfixed.timer1_fix == "skipped"
    widths = unfixed.widths_us()
    assert widths
    if version.startswith(("1.6", "1.7")):
        assert len(set(widths)) == 1, f"simavr {version}: expected the mode-14 bug"
    else:  # fixed upstream (>= 1.8): the width tracks the command
        assert widths[-1] == pytest.approx(2000.0, abs=CYCLE_US)
    fixed = run_batch(simavr_ready, 1500, injections)
    assert fixed.widths_us()[-1] == pytest.approx(2000.0, abs=CYCLE_US)


def test_watchdog_resets_a_hung_loop_once_and_reports_it(simavr_ready: Path) -> None:
    """Test image identical to production but for a hang on a 2222 µs target."""
    elf = simavr_ready.parent / "servo_wdt.elf"
    result = run_batch(elf, 4000, [(100, set_servo(1500)), (500, set_servo(2222)),
                                   (2500, set_servo(1600))])
    hang_end = result.injection_ends_us[1]
    before = [(t, w) for t, w in result.pulses if t < 2_500_000]
    # Timer1 keeps pulsing the latched width while the loop hangs; the watchdog (250 ms) then
    # resets the MCU and the pin goes quiet until the next command.
    assert before[-1][0] - hang_end < 300_000
    assert all(w < 1541 for _, w in before)
    after = [w for t, w in result.pulses if t > 2_500_000]
    assert after and all(w == pytest.approx(1600.0, abs=CYCLE_US) for w in after)
    hbs = [(t, m) for t, m in of_type(messages(result), "HEARTBEAT")]
    assert [m.system_status for _, m in hbs] == [common.MAV_STATE_STANDBY, common.MAV_STATE_ACTIVE,
                                                 common.MAV_STATE_ACTIVE]
    assert hbs[0][0] > 1_000_000  # the first node's heartbeat (1 s) never came: it reset first
    assert all((m.custom_mode >> 8) & 0xFF == 0x08 for _, m in hbs)  # WDRF: watchdog reset
    gaps = [b[0] - a[0] for a, b in zip(hbs, hbs[1:], strict=False)]
    assert all(g == pytest.approx(1_000_000, abs=1000) for g in gaps)  # booted once, no loop
