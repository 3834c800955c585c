"""Recording wrapper and replay: the wire-log format written, parsed and played back."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from daq.clock import ManualClock, VirtualClock
from daq.transport import (
    LoopTransport,
    RecordingTransport,
    TransportClosed,
    TransportError,
    open_transport,
)
from daq.transport.replay import ReplayTransport
from daq.transport.wirelog import WireLogError, format_chunk, parse_line, read_wire_log

LOG = """\
0.000 C2R fa fb 03 00 00 00
0.083 R2C fa fb 03 00 00 00
0.154 C2R fa fb 03 01 00 01
0.183 R2C fa fb 03 01 00 01
0.300 R2C 01 02 03
"""


def test_format_matches_the_reference_capture() -> None:
    line = "0.284 R2C fa fb 18 02 41 4d 52 49 53 69 6d 00"
    chunk = parse_line(line)
    assert chunk is not None and chunk.t_s == pytest.approx(0.284) and chunk.direction == "R2C"
    assert format_chunk(chunk.t_s, chunk.direction, chunk.data) == line


@pytest.mark.parametrize(
    ("text", "message"),
    [("0.1 C2R", "expected '<t_seconds>"), ("x C2R fa", "bad time"), ("0.1 UP fa", "direction must be C2R or R2C"),
     ("0.1 R2C fz", "bad hex")],
)
def test_bad_lines_name_file_and_line(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.txt"
    path.write_text("0.000 C2R 00\n" + text + "\n")
    with pytest.raises(WireLogError, match=f"bad.txt:2: {message}"):
        read_wire_log(path)


def test_recording_writes_every_chunk_with_direction_and_time(tmp_path: Path) -> None:
    clock = ManualClock(100.0)
    path = tmp_path / "wire.txt"
    rec = RecordingTransport(LoopTransport(), path, clock=clock)
    rec.write(b"\xfa\xfb\x03\x00\x00\x00")
    clock.advance(0.0834)
    assert rec.read(100, timeout_s=0.1) == b"\xfa\xfb\x03\x00\x00\x00"
    rec.close()
    assert path.read_text().splitlines() == [
        "0.000 C2R fa fb 03 00 00 00",
        "0.083 R2C fa fb 03 00 00 00",
    ]


def test_open_transport_record_option(tmp_path: Path) -> None:
    path = tmp_path / "rec.txt"
    t = open_transport("loop://", record=path)
    t.write(b"\x01\x02")
    assert t.read(10, timeout_s=0.5) == b"\x01\x02"
    t.close()
    chunks = read_wire_log(path)
    assert [(c.direction, c.data) for c in chunks] == [("C2R", b"\x01\x02"), ("R2C", b"\x01\x02")]


def _read_all(t: ReplayTransport) -> bytes:
    out = bytearray()
    while True:
        try:
            out += t.read(4096, timeout_s=0.05)
        except TransportClosed:
            return bytes(out)


def test_replay_delivers_the_device_side_in_order(tmp_path: Path) -> None:
    path = tmp_path / "log.txt"
    path.write_text(LOG)
    t = ReplayTransport(path, speed=0)
    assert _read_all(t) == bytes.fromhex("fafb03000000 fafb03010001 010203")
    assert t.finished


def test_replay_keeps_recorded_timing(tmp_path: Path) -> None:
    path = tmp_path / "log.txt"
    path.write_text(LOG)
    clock = VirtualClock()  # the replay's waits are clock waits: exact, whatever the load
    try:
        t = ReplayTransport(path, speed=1.0, clock=clock)
        t.write(bytes.fromhex("fafb03000000"))  # the replay clock starts here
        assert t.read(100, timeout_s=0.01) == b""  # the echo is recorded 83 ms later
        assert clock.now() == pytest.approx(0.01)
        got = b""
        while not got:
            got = t.read(100, timeout_s=0.5)
        assert got == bytes.fromhex("fafb03000000")
        assert clock.now() == pytest.approx(0.083)
    finally:
        clock.detach()


def test_replay_on_real_time_is_never_early(tmp_path: Path) -> None:
    path = tmp_path / "log.txt"
    path.write_text(LOG)
    t = ReplayTransport(path, speed=1.0)  # RealClock: only a lower bound holds on a busy machine
    t.write(bytes.fromhex("fafb03000000"))
    start = time.monotonic()
    got = b""
    while not got:
        got = t.read(100, timeout_s=0.5)
    assert got == bytes.fromhex("fafb03000000")
    assert time.monotonic() - start >= 0.07


def test_replay_checks_writes_against_the_log(tmp_path: Path) -> None:
    path = tmp_path / "log.txt"
    path.write_text(LOG)
    loose = ReplayTransport(path, speed=0)
    loose.write(bytes.fromhex("fafb03000000"))
    loose.write(b"\x99")
    loose.write(bytes.fromhex("fafb03010001"))
    assert loose.mismatches == [(1, bytes.fromhex("fafb03010001"), b"\x99")]
    strict = open_transport(f"replay:{path}?speed=0&strict=1")
    with pytest.raises(TransportError, match="write #1 was 99, the log has fa fb 03 00 00 00"):
        strict.write(b"\x99")


def test_recording_replays_through_replay(tmp_path: Path) -> None:
    path = tmp_path / "rec.txt"
    a, b = LoopTransport.pair()
    rec = RecordingTransport(a, path)
    rec.write(b"\x00\x01")
    b.write(b"\xfa\xfb\x03\x00\x00\x00")
    assert rec.read(100, timeout_s=1) == b"\xfa\xfb\x03\x00\x00\x00"
    rec.close()
    replay = ReplayTransport(path, speed=0)
    replay.write(b"\x00\x01")
    assert replay.mismatches == []
    assert _read_all(replay) == b"\xfa\xfb\x03\x00\x00\x00"


def test_empty_log_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "empty.txt"
    path.write_text("")
    with pytest.raises(TransportError, match="empty"):
        ReplayTransport(path)
