"""Golden byte vectors of spec §4 and the §9.3 SIP, encoded and decoded."""

from __future__ import annotations

import pytest

from daq.protocols.p2os import (
    ARGINT,
    ARGNINT,
    ARGSTR,
    Cmd,
    CommandPacket,
    P2osError,
    Sip,
    SyncReply,
    checksum,
    encode_command,
    encode_sim_set_pose,
    encode_sip,
    encode_sync_reply,
    encode_vel2,
    frame,
    parse_command,
    parse_server_packet,
    th_raw_to_deg,
)


def hx(s: str) -> bytes:
    return bytes.fromhex(s)


GOLDEN = [
    (Cmd.SYNC0, None, "FA FB 03 00 00 00"),
    (Cmd.SYNC1, None, "FA FB 03 01 00 01"),
    (Cmd.SYNC2, None, "FA FB 03 02 00 02"),
    (Cmd.CONFIG, None, "FA FB 03 12 00 12"),
    (Cmd.SETO, None, "FA FB 03 07 00 07"),
    (Cmd.OPEN, 1, "FA FB 06 01 3B 01 00 02 3B"),
    (Cmd.CLOSE, 1, "FA FB 06 02 3B 01 00 03 3B"),
    (Cmd.CONFIG, 1, "FA FB 06 12 3B 01 00 13 3B"),
    (Cmd.BATTERYINFO, 1, "FA FB 06 3E 3B 01 00 3F 3B"),
    (Cmd.ENABLE, 1, "FA FB 06 04 3B 01 00 05 3B"),
    (Cmd.VEL, -100, "FA FB 06 0B 1B 64 00 6F 1B"),
    (Cmd.VEL, 300, "FA FB 06 0B 3B 2C 01 37 3C"),
    (Cmd.RVEL, -10, "FA FB 06 15 1B 0A 00 1F 1B"),
    (Cmd.ENCODER, 2, "FA FB 06 13 3B 02 00 15 3B"),
    (Cmd.GYRO, 1, "FA FB 06 3A 3B 01 00 3B 3B"),
    (Cmd.REVCOUNT, 32550, "FA FB 06 58 3B 26 7F 7E BA"),
    (42, "hi", "FA FB 08 2A 2B 02 68 69 00 95 93"),
]


@pytest.mark.parametrize("cmd,arg,wire", GOLDEN, ids=[g[2] for g in GOLDEN])
def test_golden_command_encodes_and_decodes(cmd: int, arg: int | str | None, wire: str) -> None:
    raw = hx(wire)
    assert encode_command(cmd, arg) == raw
    pkt = parse_command(raw[3:-2])
    assert pkt.command == int(cmd)
    if arg is None:
        assert pkt.arg_type is None and pkt.value is None
    elif isinstance(arg, int):
        assert pkt.value == arg
        assert pkt.arg_type == (ARGINT if arg >= 0 else ARGNINT)
    else:
        assert pkt.arg_type == ARGSTR and pkt.data == arg.encode()


def test_body_checksum_odd_and_even() -> None:
    assert frame(hx("01 02 03")) == hx("FA FB 05 01 02 03 01 01")
    assert checksum(hx("01 02 03")) == 0x0101
    assert checksum(b"\x00") == 0
    assert checksum(hx("0B 3B 2C 01")) == 0x373C


def test_vel2_packing_and_both_sign_forms() -> None:
    raw = encode_vel2(-1, 5)
    assert raw == hx("FA FB 06 20 1B FB 00 1B 1B")  # 0xFF05 = -251; checksum sum wraps
    pkt = parse_command(raw[3:-2])
    u = pkt.u16()
    assert u == 0xFF05
    # The simulator rebuilds the same u16 from the positive form of the same bit pattern.
    assert CommandPacket(32, ARGINT, 0xFF05, b"").u16() == 0xFF05


def test_vel2_clamps() -> None:
    assert encode_vel2(500, -500) == encode_vel2(127, -127)


def test_string_forms() -> None:
    assert encode_command(42, "hi", string_nul=False) == frame(hx("2A 2B 02 68 69"))
    for nul in (True, False):
        pkt = parse_command(encode_command(42, "hi", string_nul=nul)[3:-2])
        assert pkt.data == b"hi"


@pytest.mark.parametrize("bad", [32768, -32768, 10**6])
def test_out_of_range_int_refused(bad: int) -> None:
    with pytest.raises(P2osError, match="outside"):
        encode_command(Cmd.VEL, bad)


def test_n_over_200_refused() -> None:
    encode_command(42, "x" * 194)  # N = 1 + 2 + 194 + 1 + 2 = 200
    with pytest.raises(P2osError, match="N = 201"):
        encode_command(42, "x" * 195)


def test_bad_argument_type_refused() -> None:
    with pytest.raises(P2osError, match="float"):
        encode_command(Cmd.VEL, 1.5)  # type: ignore[arg-type]


def test_sim_set_pose_layout() -> None:
    raw = encode_sim_set_pose(1000, -2000, 90)
    assert raw[3] == 224 and raw[2] == 1 + 1 + 12 + 2
    pkt = parse_command(raw[3:-2])
    assert pkt.command == Cmd.SIM_SET_POSE and pkt.arg_type == 0
    import struct

    assert struct.unpack("<iii", pkt.data) == (1000, -2000, 90)


def test_sync2_reply_golden() -> None:
    wire = hx(
        "FA FB 18 02 41 4D 52 49 53 69 6D 00 50 69 6F 6E 65 65 72 00 70 33 61 74 00 E7 BA"
    )
    assert encode_sync_reply(2, "AMRISim", "Pioneer", "p3at") == wire
    assert parse_server_packet(wire[3:-2]) == SyncReply(2, "AMRISim", "Pioneer", "p3at")
    assert encode_sync_reply(0) == hx("FA FB 03 00 00 00")
    assert encode_sync_reply(1) == hx("FA FB 03 01 00 01")


SIP_93 = hx(
    "FA FB 56 32 4A 0A 00 00 3E 01 33 00 CD FF 82 00 00 00 00 1F 00 00 10"
    " 00 88 13 01 88 13 02 88 13 03 88 13 04 88 13 05 88 13 06 88 13 07 88 13"
    " 08 88 13 09 88 13 0A 88 13 0B 88 13 0C 88 13 0D 88 13 0E 88 13 0F 88 13"
    " 00 00 00 FF FF 82 00 00 9C FF 00 00 00 00 81 00 90 B2"
)


def test_example_sip_decodes_every_value() -> None:
    assert len(SIP_93) == 89
    sip = parse_server_packet(SIP_93[3:-2])
    assert isinstance(sip, Sip)
    assert (sip.packet_type, sip.x_raw, sip.y_raw, sip.th_raw) == (0x32, 2634, 0, 318)
    assert th_raw_to_deg(sip.th_raw) == pytest.approx(27.95, abs=0.01)
    assert (sip.left_vel_mm_s, sip.right_vel_mm_s, sip.battery_v) == (51, -51, 13.0)
    assert (sip.stall_bumpers, sip.control, sip.flags) == (0, 0, 0x001F)
    assert sip.motors_enabled and not sip.stop_button and not sip.left_stall
    assert sip.compass_deg == 0
    assert sip.sonar == tuple((i, 5000) for i in range(16))
    assert (sip.grip_state, sip.anport, sip.analog, sip.digin, sip.digout) == (0, 0, 0, 255, 255)
    assert sip.battery_x10_v == 13.0 and sip.charge_state == 0
    assert sip.rotvel_deg_s == pytest.approx(-10.0)
    assert (sip.fault_flags, sip.latvel_mm_s, sip.temperature_c, sip.state_of_charge_pct) == (
        0, 0, -127, 0,
    )
    assert sip.uc_time_us is None and sip.flags3 is None
    assert encode_sip(sip) == SIP_93


def test_example_sip_cut_after_digout_and_after_sonar() -> None:
    body = SIP_93[3:-2]
    after_digout = parse_server_packet(body[: 1 + 70 + 5 - 3])
    assert isinstance(after_digout, Sip)
    assert after_digout.digout == 255 and after_digout.battery_x10_v is None
    assert after_digout.rotvel_deg_s is None
    after_sonar = parse_server_packet(body[: 1 + 70 - 3])
    assert isinstance(after_sonar, Sip)
    assert len(after_sonar.sonar) == 16 and after_sonar.grip_state is None
    assert after_sonar.digout is None
    assert encode_sip(after_digout)[3:-2] == body[: 1 + 72]


def test_sip_bit_properties() -> None:
    sip = parse_server_packet(SIP_93[3:-2])
    assert isinstance(sip, Sip)
    from dataclasses import replace

    s = replace(sip, stall_bumpers=0x0101 | (0x15 << 9) | (0x0A << 1), flags=0x0020)
    assert s.left_stall and s.right_stall
    assert s.front_bumpers == 0x15 and s.rear_bumpers == 0x0A
    assert s.stop_button and not s.motors_enabled
