"""Host tests of the MAVLink glue (node.c + logic + generated headers) against pymavlink."""

from __future__ import annotations

import ctypes
import math
import os
import random
import subprocess
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common  # noqa: E402

SINK = ctypes.CFUNCTYPE(ctypes.c_bool, ctypes.POINTER(ctypes.c_uint8), ctypes.c_uint16)
SET_SERVO = common.MAV_CMD_DO_SET_SERVO


class Node:
    """The C node behind a ctypes sink; `out` collects every frame it sends."""

    def __init__(self, lib: ctypes.CDLL, reset_cause: int = 0, accept: bool = True) -> None:
        self.lib = lib
        lib.node_init.argtypes = [SINK, ctypes.c_uint8]
        lib.node_rx_byte.argtypes = [ctypes.c_uint8]
        lib.node_frame.restype = ctypes.c_uint16
        lib.node_set_rx_overflows.argtypes = [ctypes.c_uint16]
        lib.node_tx_dropped.restype = ctypes.c_uint16
        lib.node_rx_dropped.restype = ctypes.c_uint16
        self.out = bytearray()
        self.accept = accept

        def sink(buf: ctypes.POINTER(ctypes.c_uint8), length: int) -> bool:  # type: ignore[valid-type]
            if not self.accept:
                return False
            self.out += bytes(buf[:length])
            return True

        self._sink = SINK(sink)  # keep a reference: C holds the pointer
        lib.node_init(self._sink, reset_cause)
        self.decoder = common.MAVLink(None)
        self.decoder.robust_parsing = True

    def feed(self, data: bytes) -> None:
        for byte in data:
            self.lib.node_rx_byte(byte)

    def frame(self) -> int:
        return self.lib.node_frame()

    def take(self) -> list[common.MAVLink_message]:
        """Decode and clear everything sent so far (bad frames would show as BAD_DATA)."""
        msgs = self.decoder.parse_buffer(bytes(self.out)) or []
        self.out.clear()
        return msgs


def host(sysid: int = 255, compid: int = 190) -> common.MAVLink:
    return common.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def set_servo(us: float, *, instance: float = 1, target: tuple[int, int] = (1, 140),
              command: int = SET_SERVO, confirmation: int = 0, mav: common.MAVLink | None = None
              ) -> bytes:
    mav = mav or host()
    return mav.command_long_encode(target[0], target[1], command, confirmation, instance, us,
                                   0, 0, 0, 0, 0).pack(mav)


def acks(msgs: list) -> list:
    return [m for m in msgs if m.get_type() == "COMMAND_ACK"]


@pytest.fixture
def node(node_lib: ctypes.CDLL) -> Node:
    return Node(node_lib)


def test_set_servo_gets_exactly_one_accepted_ack_to_the_sender(node: Node) -> None:
    frame = set_servo(1800)
    assert len(frame) == 44
    node.feed(frame)
    msgs = node.take()
    assert len(msgs) == 1
    ack = msgs[0]
    assert ack.get_type() == "COMMAND_ACK"
    assert (ack.command, ack.result) == (SET_SERVO, common.MAV_RESULT_ACCEPTED)
    assert (ack.target_system, ack.target_component) == (255, 190)
    assert (ack.get_srcSystem(), ack.get_srcComponent()) == (1, 140)
    assert node.frame() == 1800


def test_broadcast_component_is_accepted_wrong_target_is_ignored(node: Node) -> None:
    node.feed(set_servo(1700, target=(1, 0)))
    assert acks(node.take())[0].result == common.MAV_RESULT_ACCEPTED
    node.feed(set_servo(1200, target=(2, 140)) + set_servo(1200, target=(1, 141)))
    assert node.take() == []
    assert node.frame() == 1700


@pytest.mark.parametrize(("kwargs", "result"), [
    ({"command": common.MAV_CMD_DO_SET_RELAY}, common.MAV_RESULT_UNSUPPORTED),
    ({"instance": 2}, common.MAV_RESULT_DENIED),
    ({"instance": 0}, common.MAV_RESULT_DENIED),
])
def test_other_commands_and_instances(node: Node, kwargs: dict, result: int) -> None:
    node.feed(set_servo(1800, **kwargs))
    (ack,) = acks(node.take())
    assert ack.result == result and ack.command == kwargs.get("command", SET_SERVO)
    assert node.frame() == 0


@pytest.mark.parametrize("us", [math.nan, 3000, 499, -1])
def test_bad_pulses_are_denied(node: Node, us: float) -> None:
    node.feed(set_servo(us))
    (ack,) = acks(node.take())
    assert ack.result == common.MAV_RESULT_DENIED
    assert node.frame() == 0


def test_any_flipped_bit_makes_the_command_vanish(node: Node) -> None:
    frame = set_servo(1800)
    for bit in range(len(frame) * 8):
        corrupted = bytearray(frame)
        corrupted[bit // 8] ^= 1 << (bit % 8)
        node.feed(bytes(corrupted))
        node.feed(b"\x00" * 50)  # flush a parser left waiting for a longer frame
    assert node.take() == []
    assert node.frame() == 0


def test_resync_after_garbage_and_under_arbitrary_chunking(node: Node) -> None:
    rng = random.Random(3)
    stream = bytearray()
    expected = []
    for i in range(40):
        stream += bytes(rng.randrange(256) for _ in range(rng.randrange(0, 30)))
        stream += b"\xfd" * rng.randrange(0, 3)  # false starts
        # A false start swallows at most one maximal frame (76 B here); zeros end it.
        stream += b"\x00" * 80
        us = 1000 + 20 * i
        stream += set_servo(us)
        expected.append(us)
    pos = 0
    while pos < len(stream):
        n = rng.randrange(1, 60)
        node.feed(bytes(stream[pos:pos + n]))
        pos += n
    got = acks(node.take())
    assert len(got) == len(expected)
    assert all(a.result == common.MAV_RESULT_ACCEPTED for a in got)
    assert node.frame() == 1020  # soft start at the first command, then slewing to the last


def test_retransmission_is_executed_and_acked_again(node: Node) -> None:
    node.feed(set_servo(1600) + set_servo(1600, confirmation=1) + set_servo(1600, confirmation=2))
    assert [a.result for a in acks(node.take())] == [0, 0, 0]


def test_heartbeat_fields_and_state_machine(node: Node) -> None:
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255)  # for its classifier
    try:
        def heartbeats(frames: int) -> list:
            for _ in range(frames):
                node.frame()
            return [m for m in node.take() if m.get_type() == "HEARTBEAT"]

        (hb,) = heartbeats(50)
        assert hb.autopilot == common.MAV_AUTOPILOT_GENERIC
        assert hb.type == common.MAV_TYPE_GENERIC and hb.base_mode == 0
        assert hb.system_status == common.MAV_STATE_STANDBY and hb.custom_mode & 3 == 0
        assert conn.probably_vehicle_heartbeat(hb)
        node.feed(set_servo(1500))
        (hb,) = heartbeats(50)
        assert hb.system_status == common.MAV_STATE_ACTIVE and hb.custom_mode & 3 == 1
        node.take()
        hbs = heartbeats(150)  # 3 s silent
        assert hbs[-1].system_status == common.MAV_STATE_CRITICAL and hbs[-1].custom_mode & 3 == 3
        mav = host()
        node.feed(mav.heartbeat_encode(common.MAV_TYPE_GCS, common.MAV_AUTOPILOT_INVALID, 0, 0,
                                       0).pack(mav))
        (hb,) = heartbeats(50)
        assert hb.system_status == common.MAV_STATE_ACTIVE
    finally:
        conn.close()


def test_heartbeat_reports_reset_cause_and_overflows(node_lib: ctypes.CDLL) -> None:
    node = Node(node_lib, reset_cause=0x08)  # WDRF
    node_lib.node_set_rx_overflows(300)
    for _ in range(50):
        node.frame()
    (hb,) = [m for m in node.take() if m.get_type() == "HEARTBEAT"]
    assert (hb.custom_mode >> 8) & 0xFF == 0x08
    assert (hb.custom_mode >> 16) & 0xFF == 0xFF  # saturated


def test_servo_output_raw_every_5_frames_equals_the_logic_output(node: Node) -> None:
    node.feed(set_servo(1500))
    node.take()
    outputs = [node.frame() for _ in range(5)]
    node.feed(set_servo(1800))
    node.take()  # the ACK and the report of frame 5
    outputs += [node.frame() for _ in range(45)]
    sors = [m for m in node.take() if m.get_type() == "SERVO_OUTPUT_RAW"]
    assert [m.servo1_raw for m in sors] == [outputs[i] for i in range(9, 50, 5)]
    assert [m.time_usec for m in sors] == [20_000 * (i + 1) for i in range(9, 50, 5)]
    assert all(m.port == 0 and m.servo2_raw == 0 for m in sors)
    assert sors[-1].servo1_raw == 1800


def test_servo_output_raw_is_zero_before_the_first_command(node: Node) -> None:
    for _ in range(5):
        node.frame()
    (sor,) = node.take()
    assert sor.get_type() == "SERVO_OUTPUT_RAW" and sor.servo1_raw == 0


def test_full_tx_ring_drops_whole_frames(node_lib: ctypes.CDLL) -> None:
    node = Node(node_lib, accept=False)
    node.feed(set_servo(1500))
    for _ in range(50):
        node.frame()
    assert node_lib.node_tx_dropped() == 1 + 10 + 1  # ACK, 10 SERVO_OUTPUT_RAW, 1 HEARTBEAT


def test_own_echo_is_not_host_traffic(node: Node) -> None:
    node.feed(set_servo(1500))
    for _ in range(149):
        node.frame()
    node_echo = common.MAVLink(None, srcSystem=1, srcComponent=140)
    node.feed(node_echo.heartbeat_encode(0, 0, 0, 0, 3).pack(node_echo))
    node.frame()
    node.take()
    for _ in range(50):
        node.frame()
    hb = [m for m in node.take() if m.get_type() == "HEARTBEAT"][-1]
    assert hb.system_status == common.MAV_STATE_CRITICAL


def test_dialect_has_four_messages_wire_identical_to_common(host_build: Path) -> None:
    import xml.etree.ElementTree as ET

    root = ET.parse(host_build / "antenna.xml").getroot()
    names = [m.get("name") for m in root.iter("message")]
    assert names == ["HEARTBEAT", "SERVO_OUTPUT_RAW", "COMMAND_LONG", "COMMAND_ACK"]
    header = (host_build / "mavlink" / "antenna" / "antenna.h").read_text()
    crcs = {0: 50, 36: 222, 76: 152, 77: 143}
    for msgid, crc in crcs.items():
        assert f"{{{msgid}, {crc}," in header
        cls = common.mavlink_map[msgid]
        assert cls.crc_extra == crc


def test_git_tracks_no_generated_header() -> None:
    repo = Path(__file__).resolve().parents[2]
    tracked = subprocess.run(["git", "ls-files", "firmware"], cwd=repo, capture_output=True,
                             text=True, check=True).stdout.split()
    assert not [p for p in tracked if "mavlink" in Path(p).name or p.startswith("firmware/build")]


def test_unknown_messages_are_dropped_and_are_not_host_traffic(node: Node) -> None:
    node.feed(set_servo(1500))
    for _ in range(140):
        node.frame()
    mav = host()
    unknown = (mav.system_time_encode(123, 456).pack(mav)
               + mav.param_request_list_encode(1, 140).pack(mav))
    dropped_before = node.lib.node_rx_dropped()
    node.feed(unknown)
    assert node.lib.node_rx_dropped() == dropped_before + 2
    for _ in range(10):
        node.frame()
    hb = [m for m in node.take() if m.get_type() == "HEARTBEAT"][-1]
    assert hb.system_status == common.MAV_STATE_CRITICAL  # 150 frames since the command
    node.feed(set_servo(1600))
    assert acks(node.take())[0].result == common.MAV_RESULT_ACCEPTED  # parser still in sync
