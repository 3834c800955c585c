"""The captured AriaCoda <-> AMRISim session: every packet decodes, SIP/CONFIGpac re-encode."""

from __future__ import annotations

from collections import Counter
from itertools import pairwise
from pathlib import Path

import pytest

from daq.protocols.p2os import (
    DIST_CONV_FACTOR_MM,
    CommandDecoder,
    ConfigPacket,
    ServerPacketDecoder,
    Sip,
    SyncReply,
    encode_config,
    encode_sip,
    encode_sync_reply,
    th_raw_to_deg,
    unwrap_delta_15bit,
)

TRACE = Path(__file__).parent.parent / "data" / "p2os" / "aria-amrisim-session.txt"


def load_trace() -> list[tuple[float, str, bytes]]:
    rows = []
    for line in TRACE.read_text().splitlines():
        t, direction, hexbytes = line.split(" ", 2)
        rows.append((float(t), direction, bytes.fromhex(hexbytes)))
    return rows


def test_every_packet_decodes() -> None:
    rows = load_trace()
    assert len(rows) == 427
    c2r, r2c = CommandDecoder(), ServerPacketDecoder()
    commands, packets = [], []
    for t, direction, raw in rows:
        if direction == "C2R":
            got = c2r.feed(raw, t)
            commands += got
        else:
            got = r2c.feed(raw, t)
            packets += [(p, raw) for p in got]
        assert len(got) == 1, f"packet at t={t} did not decode"
    assert len(commands) == 122 and len(packets) == 305
    for dec in (c2r, r2c):
        assert dec.stats.bad_checksum == dec.stats.garbage_bytes == dec.stats.timeouts == 0
    types = Counter(type(p).__name__ for p, _ in packets)
    assert types == {"Sip": 301, "SyncReply": 3, "ConfigPacket": 1}
    cmd_counts = Counter(c.command for c in commands)
    assert cmd_counts == {0: 7, 1: 2, 2: 2, 4: 2, 5: 2, 6: 1, 10: 1, 11: 55, 18: 1, 21: 46, 23: 2,
                          62: 1}
    vels = Counter(c.value for c in commands if c.command == 11)
    assert vels == {250: 10, 0: 35, 150: 10}
    setas = sorted(c.value for c in commands if c.command == 5)  # type: ignore[type-var]
    assert setas == [-300, 300]


def test_reencoding_is_byte_identical() -> None:
    dec = ServerPacketDecoder()
    seen = Counter()
    for _t, direction, raw in load_trace():
        if direction != "R2C":
            continue
        (pkt,) = dec.feed(raw)
        if isinstance(pkt, Sip):
            assert encode_sip(pkt) == raw
        elif isinstance(pkt, ConfigPacket):
            assert encode_config(pkt) == raw
        elif isinstance(pkt, SyncReply):
            assert encode_sync_reply(
                pkt.sync, pkt.name or "", pkt.robot_class or "", pkt.subclass or ""
            ) == raw
        seen[type(pkt).__name__] += 1
    assert seen["Sip"] == 301 and seen["ConfigPacket"] == 1


def test_config_packet_contents() -> None:
    dec = ServerPacketDecoder()
    cfg = next(
        p for _t, d, raw in load_trace() if d == "R2C" for p in dec.feed(raw)
        if isinstance(p, ConfigPacket)
    )
    assert (cfg.robot_type, cfg.subtype, cfg.serial_num, cfg.name) == (
        "Pioneer", "p3at", "SIM", "AMRISim",
    )
    assert cfg.sip_cycle_ms == 100 and cfg.watchdog_ms == 2000
    assert cfg.trans_vel_max == 3000 and cfg.rot_vel_max == 150
    assert cfg.trans_accel == cfg.trans_decel == 300
    assert cfg.firmware_version == "S.0" and cfg.pwm_max == 400
    # Fields past the end of AMRISim's packet read as zero.
    assert cfg.pdb_port == 0 and cfg.bootloader_version == "" and cfg.gyro_fw_version == 0


def test_final_pose_and_motion() -> None:
    dec = ServerPacketDecoder()
    sips = [p for _t, d, raw in load_trace() if d == "R2C" for p in dec.feed(raw)
            if isinstance(p, Sip)]
    conv = DIST_CONV_FACTOR_MM["p3at"]
    x = y = 0.0
    for prev, cur in pairwise(sips):
        dx = unwrap_delta_15bit(prev.x_raw, cur.x_raw)
        dy = unwrap_delta_15bit(prev.y_raw, cur.y_raw)
        assert abs(dx) < 0x1000 and abs(dy) < 0x1000
        x += dx * conv
        y += dy * conv
    last = sips[-1]
    assert (last.x_raw, last.y_raw, last.th_raw) == (3735, 64356, -534)
    assert x == pytest.approx(1737, abs=1) and y == pytest.approx(-549, abs=1)
    assert th_raw_to_deg(last.th_raw) == pytest.approx(-46.9, abs=0.1)
    assert max(p.th_raw for p in sips) == 580
    assert not sips[0].motors_enabled and sips[0].flags == 0x1E
    assert any(p.flags == 0x1F for p in sips)
    assert {p.rotvel_deg_s for p in sips} >= {10.0, -10.0}
