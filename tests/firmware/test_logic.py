"""Host unit tests of firmware/src/servo_logic.c, compiled as a shared library (ctypes)."""

from __future__ import annotations

import ctypes
import math

import pytest

ACCEPTED, DENIED = 0, 1


class Config(ctypes.Structure):
    _fields_ = [(name, ctypes.c_uint16) for name in (
        "min_us", "max_us", "accept_min_us", "accept_max_us", "slew_us_per_frame",
        "timeout_frames")]


class Servo:
    """One logic instance in a buffer of `servo_state_size()` bytes (layout never assumed)."""

    def __init__(self, lib: ctypes.CDLL, **overrides: int) -> None:
        _bind(lib)
        self.lib = lib
        self.cfg = Config()
        lib.servo_default_config(ctypes.byref(self.cfg))
        for key, value in overrides.items():
            setattr(self.cfg, key, value)
        self.state = ctypes.create_string_buffer(lib.servo_state_size())
        lib.servo_init(self.state, ctypes.byref(self.cfg))

    def command(self, us: float) -> int:
        return self.lib.servo_command(self.state, us)

    def frame(self) -> int:
        return self.lib.servo_frame(self.state)

    def frames(self, n: int) -> list[int]:
        return [self.frame() for _ in range(n)]

    @property
    def current_us(self) -> int:
        return self.lib.servo_current_us(self.state)

    @property
    def target_us(self) -> int:
        return self.lib.servo_target_us(self.state)

    @property
    def failsafe(self) -> bool:
        return bool(self.lib.servo_failsafe(self.state))

    @property
    def enabled(self) -> bool:
        return bool(self.lib.servo_enabled(self.state))

    @property
    def frames_since_host(self) -> int:
        return self.lib.servo_frames_since_host(self.state)


def _bind(lib: ctypes.CDLL) -> None:
    p, u16, b = ctypes.c_void_p, ctypes.c_uint16, ctypes.c_bool
    signatures = {
        "servo_state_size": ([], ctypes.c_uint),
        "servo_default_config": ([p], None),
        "servo_init": ([p, p], None),
        "servo_command": ([p, ctypes.c_float], ctypes.c_int),
        "servo_host_seen": ([p], None),
        "servo_frame": ([p], u16),
        "servo_current_us": ([p], u16),
        "servo_target_us": ([p], u16),
        "servo_frames_since_host": ([p], u16),
        "servo_enabled": ([p], b),
        "servo_failsafe": ([p], b),
        "servo_us_to_ocr": ([u16], u16),
        "uart_ubrr": ([ctypes.c_uint32, ctypes.c_uint32, b], u16),
        "uart_baud_error_ppm": ([ctypes.c_uint32, ctypes.c_uint32, b], ctypes.c_int32),
    }
    for name, (args, res) in signatures.items():
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res


def test_defaults_match_the_spec(logic_lib: ctypes.CDLL) -> None:
    cfg = Servo(logic_lib).cfg
    assert (cfg.min_us, cfg.max_us, cfg.accept_min_us, cfg.accept_max_us) == (750, 2250, 500, 2500)
    assert (cfg.slew_us_per_frame, cfg.timeout_frames) == (20, 150)


@pytest.mark.parametrize("us", [math.nan, 499.9, 2500.1, 0.0, -1500.0, math.inf, 1e9])
def test_out_of_range_commands_are_denied_without_state_change(logic_lib: ctypes.CDLL,
                                                               us: float) -> None:
    s = Servo(logic_lib)
    assert s.command(us) == DENIED
    assert (s.enabled, s.frame()) == (False, 0)
    assert s.command(1600) == ACCEPTED
    s.frames(3)
    before = (s.current_us, s.target_us, s.frames_since_host)
    assert s.command(us) == DENIED
    assert (s.current_us, s.target_us, s.frames_since_host) == before


@pytest.mark.parametrize(("us", "clamped"), [(600, 750), (2400, 2250), (500, 750), (2500, 2250),
                                             (1799.4, 1799), (1799.5, 1800)])
def test_accepted_commands_are_rounded_and_clamped(logic_lib: ctypes.CDLL, us: float,
                                                   clamped: int) -> None:
    s = Servo(logic_lib)
    assert s.command(us) == ACCEPTED
    assert s.frame() == clamped


def test_no_pulse_before_the_first_command_then_soft_start_unramped(logic_lib: ctypes.CDLL) -> None:
    s = Servo(logic_lib)
    assert s.frames(200) == [0] * 200
    assert not s.failsafe  # nothing to hold yet
    assert s.command(2100) == ACCEPTED
    assert s.frame() == 2100


def test_slew_is_limited_and_ends_exactly_on_target(logic_lib: ctypes.CDLL) -> None:
    s = Servo(logic_lib)
    s.command(1500)
    assert s.frame() == 1500
    s.command(1800)
    assert s.frames(16) == list(range(1520, 1801, 20)) + [1800]
    s.command(1791)
    assert s.frames(2) == [1791, 1791]
    s.command(750)
    ramp = s.frames(60)
    assert all(0 < a - b <= 20 for a, b in zip([1791, *ramp], ramp, strict=False) if b != 750)
    assert ramp[-1] == 750 and ramp.index(750) == math.ceil((1791 - 750) / 20) - 1


def test_unlimited_slew_jumps(logic_lib: ctypes.CDLL) -> None:
    s = Servo(logic_lib, slew_us_per_frame=0)
    s.command(800)
    s.frame()
    s.command(2200)
    assert s.frame() == 2200


def test_failsafe_after_exactly_timeout_frames_holds_last_target(logic_lib: ctypes.CDLL) -> None:
    s = Servo(logic_lib)
    s.command(1000)
    s.frame()
    s.command(2000)  # a slew of 50 frames that must complete during failsafe
    out = s.frames(149)
    assert not s.failsafe
    out.append(s.frame())
    assert s.failsafe and s.frames_since_host == 150
    out += s.frames(500)
    assert out[-1] == 2000 and 0 not in out and 1500 not in out[60:]
    assert out[:50] == list(range(1020, 2001, 20))
    logic_lib.servo_host_seen(s.state)
    assert not s.failsafe and s.frames_since_host == 0
    assert s.frame() == 2000


def test_failsafe_cleared_by_a_command_and_counter_saturates(logic_lib: ctypes.CDLL) -> None:
    s = Servo(logic_lib)
    s.command(1500)
    s.frames(70000)
    assert s.frames_since_host == 0xFFFF and s.failsafe and s.current_us == 1500
    assert s.command(1600) == ACCEPTED
    assert not s.failsafe
    assert s.frames(6) == [1520, 1540, 1560, 1580, 1600, 1600]


def test_denied_command_does_not_count_as_host_traffic(logic_lib: ctypes.CDLL) -> None:
    s = Servo(logic_lib)
    s.command(1500)
    s.frames(150)
    assert s.failsafe
    s.command(math.nan)
    assert s.failsafe


@pytest.mark.parametrize(("us", "ocr"), [(1500, 2999), (750, 1499), (2250, 4499), (1, 1)])
def test_us_to_ocr(logic_lib: ctypes.CDLL, us: int, ocr: int) -> None:
    _bind(logic_lib)
    assert logic_lib.servo_us_to_ocr(us) == ocr


def test_uart_divisor_and_error(logic_lib: ctypes.CDLL) -> None:
    _bind(logic_lib)
    f_cpu = 16_000_000
    assert logic_lib.uart_ubrr(f_cpu, 57600, True) == 34
    err_u2x = logic_lib.uart_baud_error_ppm(f_cpu, 57600, True)
    assert abs(err_u2x) < 10_000 and err_u2x == pytest.approx(-7937, abs=2)
    assert logic_lib.uart_ubrr(f_cpu, 57600, False) == 16
    assert logic_lib.uart_baud_error_ppm(f_cpu, 57600, False) == pytest.approx(21242, abs=2)
    assert logic_lib.uart_baud_error_ppm(f_cpu, 115200, True) == pytest.approx(21242, abs=2)
    assert logic_lib.uart_ubrr(f_cpu, 9600, False) == 103
