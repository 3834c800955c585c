"""15-bit unwrap and heading properties; server packet encoders round-trip through the parsers."""

from __future__ import annotations

from dataclasses import fields

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daq.protocols.p2os import (
    ANGLE_CONV_RAD,
    ConfigPacket,
    EncoderPacket,
    GyroPacket,
    P2osError,
    ServerPacketDecoder,
    SimStatPacket,
    deg_to_th_raw,
    encode_config,
    encode_encoder,
    encode_gyro,
    encode_simstat,
    parse_server_packet,
    th_raw_to_deg,
    unwrap_delta_15bit,
)


def unwrap_12bit_p2os(prev: int, raw: int, conv: float = 0.465) -> int:
    """The P2OS driver's rule, kept to show why it fails: mask 0xEFFF, modulo 4096, shortest
    way round, and steps over 100 mm dropped as "tainted"."""
    p, r = (prev & 0xEFFF) % 4096, (raw & 0xEFFF) % 4096
    d = r - p
    if d > 2048:
        d -= 4096
    elif d < -2048:
        d += 4096
    return 0 if abs(d * conv) > 100 else d


def integrate(steps: list[int], start: int, signed_form: bool, rule=unwrap_delta_15bit) -> int:
    truth = start
    prev_raw = start & (0xFFFF if signed_form else 0x7FFF)
    acc = 0
    for s in steps:
        truth += s
        raw = truth & (0xFFFF if signed_form else 0x7FFF)
        acc += rule(prev_raw, raw)
        prev_raw = raw
    return acc


@settings(max_examples=300, deadline=None)
@given(
    steps=st.lists(st.integers(-0x0FFF, 0x0FFF), min_size=1, max_size=200),
    start=st.sampled_from([0, 1, 0x7FFF, 0x7FFE, 0x4000, -1, -0x7FFF]),
    signed_form=st.booleans(),
)
def test_unwrap_recovers_truth(steps: list[int], start: int, signed_form: bool) -> None:
    assert integrate(steps, start, signed_form) == sum(steps)


def test_1200_mm_s_loses_nothing_and_12bit_fails() -> None:
    # p3at: 1200 mm/s for 100 ms = 120 mm = 258 units per SIP; 60 s straight across the wrap.
    step = round(120 / 0.465)
    steps = [step] * 600
    assert integrate(steps, 0x7F00, signed_form=False) == sum(steps)
    assert integrate(steps, 0x7F00, signed_form=True) == sum(steps)
    assert integrate(steps, 0x7F00, False, rule=unwrap_12bit_p2os) != sum(steps)
    # Below 100 mm per SIP the 12-bit rule happens to work; so the failure is the speed.
    slow = [round(90 / 0.465)] * 600
    assert integrate(slow, 0x7F00, False, rule=unwrap_12bit_p2os) == sum(slow)
    # Steps of 2048..4095 units (a few missed SIPs of a p3at-sh at speed) break 12 bits only.
    gap = [3000] * 40
    assert integrate(gap, 0, False) == sum(gap)
    assert integrate(gap, 0, False, rule=lambda a, b: unwrap_12bit_p2os(a, b, 0.01)) != sum(gap)


def test_discontinuity_is_visible() -> None:
    # SETO from 0x5000 to 0: |d| >= 0x1000 tells the caller to re-baseline.
    assert abs(unwrap_delta_15bit(0x5000, 0x0000)) >= 0x1000
    assert unwrap_delta_15bit(0x7FFF, 0x0000) == 1
    assert unwrap_delta_15bit(0x0000, 0xFFFF) == -1  # signed 16-bit form


@settings(max_examples=200, deadline=None)
@given(revs=st.integers(-50, 50), th=st.integers(-2047, 2048))
def test_heading_normalises_over_revolutions(revs: int, th: int) -> None:
    raw16 = ((th + 4096 * revs) + 0x8000) % 0x10000 - 0x8000  # any int16 on the wire
    deg = th_raw_to_deg(raw16)
    assert -180 < deg <= 180
    assert deg == pytest.approx(th * 360 / 4096)
    assert deg_to_th_raw(deg) == th


def test_angle_constants() -> None:
    assert th_raw_to_deg(318) == pytest.approx(318 * ANGLE_CONV_RAD * 180 / 3.141592653589793)
    assert th_raw_to_deg(2048) == 180.0 and th_raw_to_deg(-2048) == 180.0
    assert deg_to_th_raw(-90) == -1024 and deg_to_th_raw(270) == -1024


def test_config_defaults_roundtrip() -> None:
    cfg = ConfigPacket(serial_num="SIM", name="daqsim", subtype="p3at", gyro_type=1,
                       firmware_version="daq-1", bootloader_version="b1", config_flags=7,
                       gyro_fw_version=-3, high_temp_shutdown=-5)
    raw = encode_config(cfg)
    assert parse_server_packet(raw[3:-2]) == cfg


def test_config_cut_after_any_field_parses_with_zeros() -> None:
    cfg = ConfigPacket(serial_num="SIM", name="daqsim", firmware_version="1.0",
                       bootloader_version="b", config_flags=1, gyro_fw_version=2)
    names = [f.name for f in fields(ConfigPacket)][:-1]
    for n in range(len(names) + 1):
        cut = ConfigPacket(**{k: getattr(cfg, k) for k in names}, field_count=n)
        got = parse_server_packet(encode_config(cut)[3:-2])
        assert isinstance(got, ConfigPacket)
        assert got.field_count == n
        for i, name in enumerate(names):
            expected = getattr(cfg, name) if i < n else (
                "" if isinstance(getattr(cfg, name), str) else 0)
            assert getattr(got, name) == expected, (n, name)


@settings(max_examples=100, deadline=None)
@given(left=st.integers(-(2**31), 2**31 - 1), right=st.integers(-(2**31), 2**31 - 1))
def test_encoder_roundtrip_including_negative(left: int, right: int) -> None:
    assert parse_server_packet(encode_encoder(left, right)[3:-2]) == EncoderPacket(left, right)


def test_encoder_counters_wrap_as_int32() -> None:
    assert parse_server_packet(encode_encoder(2**31, -(2**31) - 1)[3:-2]) == EncoderPacket(
        -(2**31), 2**31 - 1)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 1023), st.integers(0, 255)), max_size=10))
def test_gyro_roundtrip(readings: list[tuple[int, int]]) -> None:
    dec = ServerPacketDecoder()
    assert dec.feed(encode_gyro(readings)) == [GyroPacket(tuple(readings))]


def test_gyro_bad_reading_refused() -> None:
    with pytest.raises(P2osError, match="GYROpac"):
        encode_gyro([(70000, 1)])


def test_simstat_roundtrip_short_and_long() -> None:
    short = SimStatPacket(4, 100, 100, 101, 1234, -567, 0, -45)
    assert parse_server_packet(encode_simstat(short)[3:-2]) == short
    long = SimStatPacket(2, 100, 100, 100, 1, 2, 3, 4, latitude_deg=0.0, longitude_deg=0.0,
                         altitude_m=0.0, gps_dop=-0.01, odom_error_x=0.0, odom_error_y=0.0,
                         odom_error_th=0.0)
    assert parse_server_packet(encode_simstat(long)[3:-2]) == long
    raw = encode_simstat(short)
    assert raw[3] == 0x62 and raw[4:6] == b"\x00\x00"
