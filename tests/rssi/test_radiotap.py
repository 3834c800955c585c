"""Radiotap, pcap and 802.11/UDP parsing against tcpdump's captures and synthetic frames."""

from __future__ import annotations

import math
import re
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daq.protocols.beacon import Beacon, decode_beacon, encode_beacon
from daq.protocols.pcap import PcapError, iter_pcap, pcap_file_header, pcap_record
from daq.protocols.radiotap import (
    Dot11Error,
    RadiotapError,
    parse_dot11,
    parse_radiotap,
    udp_in_dot11,
)


def _out_values(text: str) -> list[tuple[int | None, int | None, int | None]]:
    rows = []
    for line in text.splitlines():
        sig = re.search(r"(-?\d+)dBm signal", line)
        noise = re.search(r"(-?\d+)dBm noise", line)
        ant = re.search(r"antenna (\d+)", line)
        rows.append(tuple(int(m.group(1)) if m else None for m in (sig, noise, ant)))
    return rows


def test_exthdr_matches_tcpdump_output(rssi_fixture) -> None:
    records = list(iter_pcap(rssi_fixture("tcpdump/ieee802.11_exthdr.pcap").read_bytes()))
    expected = _out_values(rssi_fixture("tcpdump/ieee802.11_exthdr.out").read_text())
    assert len(records) == len(expected) == 26
    signals = []
    for rec, (sig, noise, ant) in zip(records, expected, strict=False):
        rt = parse_radiotap(rec.data)
        assert (rt.signal_dbm, rt.noise_dbm, rt.antenna) == (sig, noise, ant)
        signals.append(rt.signal_dbm)
        if sig is None:
            assert rt.tx_power_dbm == 27
        else:
            assert rt.channel_mhz == 2412 and rt.stopped_at_bit == 32 and rt.chains == ()
    assert signals == [-22, -19, None, -19, -18, None, -61, -46, None, -70, -57, None, -67, -73,
                       None, -72, -74, None, -14, -17, None, -18, -18, None, -22, -21]
    first = parse_radiotap(records[0].data)
    assert first.length == 89 and first.present == (0x8000486F, 0x107701F7)
    assert first.tsft_us == 10016360 and first.rate_mbps == 1.0 and first.fcs_at_end


def test_rx_stbc_matches_tcpdump_output(rssi_fixture) -> None:
    records = list(iter_pcap(rssi_fixture("tcpdump/ieee802.11_rx-stbc.pcap").read_bytes()))
    expected = _out_values(rssi_fixture("tcpdump/ieee802.11_rx-stbc.out").read_text())
    got = [parse_radiotap(r.data) for r in records]
    assert [(g.signal_dbm, g.noise_dbm, g.antenna) for g in got] == expected
    assert [g.signal_dbm for g in got] == [-51, -46, -45]
    assert all(g.channel_mhz == 2462 and g.mcs_index == 7 for g in got)
    dot11 = parse_dot11(records[0].data[got[0].length:], fcs_at_end=got[0].fcs_at_end)
    assert dot11.type == 2 and dot11.protected and udp_in_dot11(dot11) is None


def test_heapoverflow_is_a_clean_parse_error(rssi_fixture) -> None:
    records = list(iter_pcap(rssi_fixture("tcpdump/radiotap-heapoverflow.pcap").read_bytes()))
    assert len(records) == 1 and records[0].truncated and len(records[0].data) == 8
    with pytest.raises(RadiotapError):
        parse_radiotap(records[0].data)


def test_truncated_pcap_names_the_record(rssi_fixture) -> None:
    data = rssi_fixture("tcpdump/ieee802.11_rx-stbc.pcap").read_bytes()
    with pytest.raises(PcapError, match="record 3"):
        list(iter_pcap(data[:-10]))
    with pytest.raises(PcapError, match="not a pcap"):
        list(iter_pcap(b"hello world, this is not a capture"))


# ---- synthetic frames --------------------------------------------------------------------
def build(namespaces: list[list[tuple[int, bytes]]], *, continue_words: int = 0,
          vendor: bytes | None = None, tail: bytes = b"") -> bytes:
    """Radiotap bytes: each namespace is [(bit, value bytes)], fields aligned by bit size."""
    from daq.protocols.radiotap import FIELDS

    words = []
    for i, ns in enumerate(namespaces):
        w = 0
        for bit, _ in ns:
            w |= 1 << bit
        if i < len(namespaces) - 1:
            w |= (1 << 31) | (1 << 29)
        words.append(w)
    if vendor is not None:
        words[-1] |= (1 << 31) | (1 << 30)
        words.append(0x0)  # vendor namespace's own present word (its fields are skipped)
    if continue_words:
        words[0] |= 1 << 31
        words[0] &= ~((1 << 29) | (1 << 30))
        words = words[:1] + [1 << 31] * (continue_words - 2) + [0]
    body = bytearray(struct.pack("<BBH", 0, 0, 0) + b"".join(struct.pack("<I", w) for w in words))
    for ns in namespaces if not continue_words else namespaces[:1]:
        for bit, value in ns:
            _, align, _ = FIELDS[bit]
            while len(body) % align:
                body.append(0)
            body += value
    if vendor is not None:
        while len(body) % 2:
            body.append(0)
        body += b"\x00\x11\x22\x01" + struct.pack("<H", len(vendor)) + vendor
    struct.pack_into("<H", body, 2, len(body))
    return bytes(body) + tail


def s8(v: int) -> bytes:
    return struct.pack("<b", v)


def test_three_chain_twin() -> None:
    chains = [(-89, 0), (-83, 1), (-89, 2)]
    ns = [[(0, struct.pack("<Q", 89665551)), (1, b"\x10"), (2, b"\x0c"), (3, struct.pack("<HH", 2462, 0xA0)),
           (5, s8(-82)), (14, b"\0\0")]]
    ns += [[(5, s8(v)), (11, bytes([a]))] for v, a in chains]
    buf = build(ns)
    rt = parse_radiotap(buf)
    assert rt.length == 48 and rt.present == (0xA000402F, 0xA0000820, 0xA0000820, 0x00000820)
    assert buf[38] == (-82) & 0xFF and buf[42:48] == bytes([(-89) & 0xFF, 0, (-83) & 0xFF, 1, (-89) & 0xFF, 2])
    total_dbm = 10 * math.log10(sum(10 ** (v / 10) for v, _ in chains))
    assert round(total_dbm, 1) == -81.2
    assert rt.tsft_us == 89665551 and rt.channel_mhz == 2462 and rt.signal_dbm == -82
    assert rt.chains == ((0, -89), (1, -83), (2, -89)) and rt.chains_dbm == (-89, -83, -89)
    assert rt.antenna is None


@pytest.mark.parametrize("n_words", [1, 2, 3])
def test_tsft_alignment_after_n_present_words(n_words: int) -> None:
    ns = [[(0, struct.pack("<Q", 0x0102030405060708)), (5, s8(-40))]]
    buf = build(ns, continue_words=n_words) if n_words > 1 else build(ns)
    tsft_offset = 8 if n_words == 1 else (16 if n_words in (2, 3) else 0)
    assert buf[tsft_offset:tsft_offset + 8] == struct.pack("<Q", 0x0102030405060708)
    rt = parse_radiotap(buf)
    assert rt.tsft_us == 0x0102030405060708 and rt.signal_dbm == -40


def test_vendor_namespace_is_skipped_by_skip_length() -> None:
    ns = [[(1, b"\0"), (5, s8(-60))], [(5, s8(-61)), (11, b"\x00")]]
    rt = parse_radiotap(build(ns, vendor=b"\xde\xad\xbe\xef\x01"))
    assert rt.vendor_namespaces == 1 and rt.signal_dbm == -60 and rt.chains == ((0, -61),)
    # a vendor namespace first, then a radiotap one after it
    words = [(1 << 5) | (1 << 31) | (1 << 30), (1 << 31) | (1 << 29), (1 << 5) | (1 << 11)]
    body = struct.pack("<BBH", 0, 0, 0) + b"".join(struct.pack("<I", w) for w in words)
    body += s8(-50) + b"\0"  # signal, pad to 2
    body += b"\x00\x11\x22\x01" + struct.pack("<H", 3) + b"xyz"
    body += s8(-52) + b"\x01"
    body = body[:2] + struct.pack("<H", len(body)) + body[4:]
    rt = parse_radiotap(body)
    assert rt.signal_dbm == -50 and rt.chains == ((1, -52),)


def _data_frame(*, qos: bool = False, to_ds: bool = False, from_ds: bool = False,
                addr2: bytes = b"\x02\0\0\0\0\x02", seq: int = 7, payload: bytes = b"",
                retry: bool = False) -> bytes:
    fc0 = 0x08 | (0x80 if qos else 0)
    fc1 = (0x01 if to_ds else 0) | (0x02 if from_ds else 0) | (0x08 if retry else 0)
    hdr = bytes([fc0, fc1]) + b"\0\0" + b"\xff" * 6 + addr2 + b"\x02\0\0\0\0\x09"
    hdr += struct.pack("<H", seq << 4)
    if to_ds and from_ds:
        hdr += b"\x02\0\0\0\0\x04"
    if qos:
        hdr += b"\0\0"
    ip_payload = struct.pack(">HHHH", 4000, 5005, 8 + len(payload), 0) + payload
    ip = bytes([0x45, 0]) + struct.pack(">H", 20 + len(ip_payload)) + b"\0\0\0\0" + bytes([64, 17])
    ip += b"\0\0" + bytes([10, 0, 0, 1]) + bytes([10, 0, 0, 255])
    return hdr + b"\xaa\xaa\x03\x00\x00\x00\x08\x00" + ip + ip_payload


def test_dot11_udp_beacon_extraction_with_fcs_and_qos() -> None:
    beacon = Beacon(tx_id=3, seq=41, tx_time_ns=1_700_000_000_123_456_789, x_mm=1500, y_mm=-200,
                    heading_cdeg=9000, pose_valid=True)
    frame = _data_frame(qos=True, to_ds=True, payload=encode_beacon(beacon)) + b"FCS!"
    rt_bytes = build([[(1, b"\x10"), (5, s8(-47))]], tail=frame)
    rt = parse_radiotap(rt_bytes)
    dot = parse_dot11(rt_bytes[rt.length:], fcs_at_end=rt.fcs_at_end)
    assert dot.addr2 == "02:00:00:00:00:02" and dot.seq == 7 and dot.to_ds and not dot.from_ds
    udp = udp_in_dot11(dot)
    assert udp is not None and udp.dst_port == 5005 and udp.dst_ip == "10.0.0.255"
    got = decode_beacon(udp.payload)
    assert got == beacon and got.tx_xy_m == (1.5, -0.2)


def test_data_pad_and_four_address_frames() -> None:
    frame = _data_frame(qos=True, to_ds=True, from_ds=True, payload=encode_beacon(Beacon(1, 2, 3)))
    # with data pad a 32-byte QoS/4-address header is already a multiple of 4; a 26-byte one is not
    dot = parse_dot11(frame)
    assert dot.addr4 == "02:00:00:00:00:04" and decode_beacon(udp_in_dot11(dot).payload).seq == 2
    plain = _data_frame(qos=True, payload=encode_beacon(Beacon(1, 5, 3)))
    padded = plain[:26] + b"\0\0" + plain[26:]
    assert decode_beacon(udp_in_dot11(parse_dot11(padded, data_pad=True)).payload).seq == 5
    with pytest.raises(Dot11Error):
        parse_dot11(plain[:20])


def test_big_endian_nanosecond_pcap() -> None:
    rec = b"\x00\x00\x08\x00\x00\x00\x00\x00"
    data = struct.pack(">IHHiIII", 0xA1B23C4D, 2, 4, 0, 0, 65535, 127)
    data += struct.pack(">IIII", 10, 500_000_000, len(rec), len(rec)) + rec
    (r,) = list(iter_pcap(data))
    assert r.t_s == 10.5 and r.data == rec and parse_radiotap(r.data).length == 8


def test_pcap_writer_round_trip() -> None:
    data = pcap_file_header() + pcap_record(12.5, b"abc") + pcap_record(13.25, b"defg")
    recs = list(iter_pcap(data))
    assert [(r.index, r.t_s, r.data) for r in recs] == [(1, 12.5, b"abc"), (2, 13.25, b"defg")]


@settings(max_examples=400, deadline=None)
@given(st.binary(min_size=0, max_size=120))
def test_random_bytes_raise_only_the_parse_error(data: bytes) -> None:
    try:
        rt = parse_radiotap(data)
    except RadiotapError:
        return
    assert 8 <= rt.length <= len(data)


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=4, max_size=60), st.lists(st.integers(0, 2**32 - 1), min_size=1, max_size=4))
def test_random_present_words_raise_only_the_parse_error(tail: bytes, words: list[int]) -> None:
    words = [w | (1 << 31) for w in words[:-1]] + [words[-1] & 0x7FFFFFFF]
    body = b"".join(struct.pack("<I", w) for w in words) + tail
    buf = struct.pack("<BBH", 0, 0, 4 + len(body)) + body
    try:
        parse_radiotap(buf)
    except RadiotapError:
        pass
