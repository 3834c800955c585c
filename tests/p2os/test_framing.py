"""Framing and resync (spec §5, §14): garbage, lone FA, FA FA FB, bad checksums, stalls."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from daq.protocols.p2os import (
    Cmd,
    CommandDecoder,
    FrameDecoder,
    ServerPacketDecoder,
    Sip,
    checksum,
    encode_command,
    encode_sip,
    frame,
)

VALID = [
    encode_command(Cmd.SYNC0),
    encode_command(Cmd.VEL, 300),
    encode_command(Cmd.RVEL, -10),
    encode_command(42, "hi"),
    encode_command(Cmd.REVCOUNT, 32550),
]


def bodies(raw: list[bytes]) -> list[bytes]:
    return [r[3:-2] for r in raw]


def feed_bytewise(dec: FrameDecoder, data: bytes) -> list[bytes]:
    out = []
    for b in data:
        out += dec.feed(bytes((b,)))
    return out


def test_garbage_lone_fa_and_fa_fa_fb() -> None:
    stream = (
        b"\x00\x11garbage\xfa" + VALID[0] + b"\xfa" + b"\xfa\xfa" + VALID[1]
        + b"\xfa" + VALID[2] + b"\xfb\xfb\xfa\x12" + VALID[3] + VALID[4]
    )
    want = bodies(VALID)
    assert FrameDecoder().feed(stream) == want
    assert feed_bytewise(FrameDecoder(), stream) == want


def test_fa_fa_fb_header() -> None:
    raw = b"\xfa" + VALID[1]  # FA FA FB ...
    assert raw[:3] == b"\xfa\xfa\xfb"
    dec = FrameDecoder()
    assert dec.feed(raw) == bodies(VALID[1:2])
    assert dec.stats.garbage_bytes == 1


def test_split_at_every_boundary() -> None:
    stream = b"".join(VALID)
    for cut in range(len(stream) + 1):
        dec = FrameDecoder()
        assert dec.feed(stream[:cut]) + dec.feed(stream[cut:]) == bodies(VALID)


def test_bad_checksum_dropped_next_delivered() -> None:
    bad = bytearray(VALID[1])
    bad[5] ^= 0x01
    dec = FrameDecoder()
    assert dec.feed(bytes(bad) + VALID[2]) == bodies(VALID[2:3])
    assert dec.stats.bad_checksum == 1 and dec.stats.frames == 1


def test_corrupt_count_costs_only_its_packet() -> None:
    for new_count in (0, 1, 2, 0x05, 0x40, 0xFF):
        bad = bytearray(VALID[1])
        bad[2] = new_count
        dec = FrameDecoder()
        out = dec.feed(bytes(bad) + VALID[2] + VALID[3], now_s=0.0)
        # A too-large count waits for bytes that never come; the stall is noticed at the
        # inter-byte timeout and the buffered packets are recovered.
        out += dec.feed(b"", now_s=1.0)
        out += dec.feed(VALID[4], now_s=1.0)
        assert out == bodies(VALID[2:5]), new_count


def test_too_large_count_recovered_by_later_data_without_timing() -> None:
    bad = bytearray(VALID[1])
    bad[2] = 0x40
    dec = FrameDecoder()
    out = dec.feed(bytes(bad) + VALID[2] + VALID[3])
    out += dec.feed(b"\x00" * 80 + VALID[4])
    assert out == bodies(VALID[2:5])


def test_corrupt_last_byte_rejected() -> None:
    """P2OS's Check() precedence bug let any packet with a non-zero last byte through."""
    for raw in VALID:
        bad = bytearray(raw)
        bad[-1] ^= 0x40
        dec = FrameDecoder()
        assert dec.feed(bytes(bad)) == []
        assert dec.stats.bad_checksum == 1


def test_stalled_body_discarded_after_timeout() -> None:
    dec = FrameDecoder(inter_byte_timeout_s=0.1)
    assert dec.feed(VALID[1][:5], now_s=10.0) == []
    assert dec.feed(VALID[2], now_s=10.5) == bodies(VALID[2:3])
    assert dec.stats.timeouts == 1
    # Without timing the same bytes are one long garbled frame (no timeout logic).
    dec2 = FrameDecoder()
    dec2.feed(VALID[1][:5])
    assert dec2.feed(VALID[2] + VALID[3])[-1] == VALID[3][3:-2]


def test_slow_but_in_time_is_not_a_timeout() -> None:
    dec = FrameDecoder(inter_byte_timeout_s=0.1)
    out = []
    for i, b in enumerate(VALID[1]):
        out += dec.feed(bytes((b,)), now_s=i * 0.09)
    assert out == bodies(VALID[1:2]) and dec.stats.timeouts == 0


def test_max_count_of_command_decoder() -> None:
    big = frame(bytes([42, 0x2B, 240]) + b"x" * 240 + b"\x00")  # N = 246 <= 249
    huge = frame(bytes([42, 0x2B, 250]) + b"y" * 250)  # N = 255 > 249: dropped
    dec = CommandDecoder()
    got = dec.feed(huge + big)
    assert [p.data for p in got] == [b"x" * 240]
    assert dec.stats.bad_count == 1


def test_server_decoder_malformed_known_type_counted() -> None:
    dec = ServerPacketDecoder()
    (pkt,) = dec.feed(frame(b"\x32\x01\x02"))
    assert type(pkt).__name__ == "UnknownPacket" and dec.stats.malformed == 1


# ----------------------------------------------------------------------------- properties


@st.composite
def chunked(draw: st.DrawFn, data: bytes) -> list[bytes]:
    cuts = sorted(draw(st.lists(st.integers(0, len(data)), max_size=20)))
    out, prev = [], 0
    for c in cuts + [len(data)]:
        out.append(data[prev:c])
        prev = c
    return out


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=600), cuts=st.data())
def test_any_bytes_any_chunking_never_raise_never_bad(data: bytes, cuts: st.DataObject) -> None:
    dec = ServerPacketDecoder()
    cdec = CommandDecoder()
    for i, chunk in enumerate(cuts.draw(chunked(data))):
        for body in dec.frames.feed(chunk, now_s=i * 0.03):
            assert 1 <= len(body) <= 253
        cdec.feed(chunk)
    # Raw frame bodies the decoder delivers always carry a valid checksum.
    fd = FrameDecoder()
    stream = data
    pos = 0
    for body in fd.feed(stream):
        raw = frame(body)
        pos = stream.find(raw, pos)
        assert pos >= 0
        pos += 1


_frames = st.one_of(
    st.builds(lambda v: encode_command(Cmd.VEL, v), st.integers(-32767, 32767)),
    st.builds(lambda s: encode_command(42, s), st.binary(max_size=40)),
    st.builds(lambda b: frame(b), st.binary(min_size=1, max_size=60)),
)


@settings(max_examples=300, deadline=None)
@given(
    parts=st.lists(st.tuples(st.binary(max_size=12), _frames), max_size=12),
    tail=st.binary(max_size=12),
    cuts=st.data(),
)
def test_valid_frames_interleaved_with_garbage_all_come_out(
    parts: list[tuple[bytes, bytes]], tail: bytes, cuts: st.DataObject
) -> None:
    # Garbage without 0xFA can never fake or break a frame: every frame must come out, in order.
    parts = [(g.replace(b"\xfa", b"\x00"), f) for g, f in parts]
    stream = b"".join(g + f for g, f in parts) + tail.replace(b"\xfa", b"\x00")
    dec = FrameDecoder()
    out = []
    for chunk in cuts.draw(chunked(stream)):
        out += dec.feed(chunk)
    assert out == [f[3:-2] for _, f in parts]


@settings(max_examples=200, deadline=None)
@given(frames=st.lists(_frames, min_size=1, max_size=8), garbage=st.binary(max_size=30))
def test_arbitrary_garbage_prefix_then_frames_recover(frames: list[bytes], garbage: bytes) -> None:
    """With arbitrary garbage (0xFA included) only frames overlapping a fake header may be lost;
    after a clean separator every later frame comes out."""
    sep = b"\x00" * 256  # longer than any count byte: ends any fake frame
    dec = FrameDecoder()
    out = dec.feed(garbage + sep + b"".join(frames))
    assert out[-len(frames):] == [f[3:-2] for f in frames]


@settings(max_examples=300, deadline=None)
@given(
    raw=_frames,
    bit=st.integers(min_value=0),
)
def test_any_single_bit_flip_detected(raw: bytes, bit: int) -> None:
    # Flip one bit in bytes 3 .. N+2 (body and checksum): the frame must not be delivered.
    span = len(raw) - 3
    k = 3 + (bit // 8) % span
    bad = bytearray(raw)
    bad[k] ^= 1 << (bit % 8)
    body = bytes(bad[3:-2])
    assert checksum(body) != (bad[-2] << 8 | bad[-1])
    assert FrameDecoder().feed(bytes(bad)) == []


def test_sip_roundtrip_through_decoder() -> None:
    sip = Sip(0x33, 0x7FF0, 0x0010, -2047, 300, 310, 12.4, 0, 0, 1, 0, ((3, 800),),
              rotvel_deg_s=-1.5)
    dec = ServerPacketDecoder()
    assert dec.feed(encode_sip(sip)) == [
        Sip(0x33, 0x7FF0, 0x0010, -2047, 300, 310, 12.4, 0, 0, 1, 0, ((3, 800),),
            grip_state=0, anport=0, analog=0, digin=0, digout=0, battery_x10_v=0.0,
            charge_state=0, rotvel_deg_s=-1.5)
    ]
