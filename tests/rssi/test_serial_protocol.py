"""Serial sensor formats: our CRC line protocol, multi-Spin frames, esp-csi rows."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daq.protocols.rssi_serial import (
    MultiSpinDecoder,
    RssiLineDecoder,
    SensorReading,
    SerialFormatError,
    crc8,
    encode_rssi_line,
    encode_spin_frame,
    parse_esp_csi,
    parse_rssi_line,
)


def test_crc8_check_value() -> None:
    assert crc8(b"123456789") == 0xF4  # CRC-8/SMBUS check value


def test_line_round_trip_and_bad_crc() -> None:
    r = SensorReading(123456, "02:00:00:00:00:07", 42, -63, -95, 6)
    line = encode_rssi_line(r)
    assert line.startswith(b"RSSI,123456,02:00:00:00:00:07,42,-63,-95,6*") and line.endswith(b"\n")
    assert parse_rssi_line(line) == r
    bad = line.replace(b"-63", b"-64")
    with pytest.raises(SerialFormatError, match="CRC mismatch"):
        parse_rssi_line(bad)
    none = SensorReading(1, "02:00:00:00:00:07", 1, None, None, 11)
    assert parse_rssi_line(encode_rssi_line(none)) == none


def test_line_decoder_resyncs_after_garbage() -> None:
    good = [SensorReading(i, "02:00:00:00:00:07", i, -60 - i, -95, 6) for i in range(5)]
    stream = b"\x00\xffnoise" + encode_rssi_line(good[0]) + b"RSSI,garbage*00\n"
    stream += b"".join(encode_rssi_line(g) for g in good[1:])
    dec = RssiLineDecoder()
    got = []
    for i in range(0, len(stream), 7):
        got += [r for r, _ in dec.feed(stream[i : i + 7])]
    assert got == good and dec.bad_lines == 1


def test_multispin_frames_with_beef_in_payload() -> None:
    # RSS -17 followed by -66 is EF BE inside the payload
    f1 = encode_spin_frame(1, 2, [-17, -66, None, -40], [100, 101, 0, 99], 15)
    f2 = encode_spin_frame(2, 3, [-50, -17, -66, -45], [90, 91, 92, 93], 26)
    assert b"\xef\xbe" in f1[:-2] and b"\xef\xbe" in f2[:-2]
    dec = MultiSpinDecoder(4)
    frames = dec.feed(b"\x01\x02\xef\xbe\x09" + f1 + f2[:5])
    frames += dec.feed(f2[5:])
    assert [(f.counter, f.tx_id, f.rss_dbm, f.channel) for f in frames] == [
        (1, 2, (-17, -66, None, -40), 15),
        (2, 3, (-50, -17, -66, -45), 26),
    ]
    assert frames[0].corr == (100, 101, 0, 99) and dec.dropped_bytes == 5


def test_multispin_old_layout_without_corr() -> None:
    f = encode_spin_frame(7, 1, [-30, -31], None, 11)
    (got,) = MultiSpinDecoder(2, with_corr=False).feed(f)
    assert got.rss_dbm == (-30, -31) and got.corr == ()


HEADER_ID = ("type,id,mac,rssi,rate,sig_mode,mcs,bandwidth,smoothing,not_sounding,aggregation,stbc,"
             "fec_coding,sgi,noise_floor,ampdu_cnt,channel,secondary_channel,local_timestamp,ant,"
             "sig_len,rx_state,len,first_word,data")
LINE = ('CSI_DATA,0,94:d9:b3:80:8c:81,-30,11,1,6,1,0,1,0,1,0,0,-93,0,13,2,2751923,0,67,0,128,1,'
        '"[96,0,3,0,-4,2]"')


def test_esp_csi_both_header_variants() -> None:
    for header in (HEADER_ID, HEADER_ID.replace(",id,", ",seq,")):
        row = parse_esp_csi(LINE, header)
        assert (row.rssi_dbm, row.noise_floor_dbm, row.channel, row.seq) == (-30, -93, 13, 0)
        assert row.mac == "94:d9:b3:80:8c:81" and row.local_timestamp_us == 2751923
    with pytest.raises(SerialFormatError):
        parse_esp_csi("CSI_DATA,0,1", HEADER_ID)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_line_parser_random_bytes_only_raise_format_error(data: bytes) -> None:
    try:
        parse_rssi_line(data)
    except SerialFormatError:
        pass
    RssiLineDecoder().feed(data)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 65535), st.integers(0, 4),
                          st.lists(st.integers(-100, 20), min_size=4, max_size=4),
                          st.integers(11, 26)), max_size=6),
       st.binary(max_size=20), st.integers(1, 13))
def test_multispin_garbage_then_frames_decode_exactly(frames, junk, chunk) -> None:
    data = b"".join(encode_spin_frame(c, t, list(r), [0, 0, 0, 0], ch) for c, t, r, ch in frames)
    dec = MultiSpinDecoder(4)
    out = []
    stream = data
    for i in range(0, len(stream), chunk):
        out += dec.feed(stream[i : i + chunk])
    assert [(f.counter, f.tx_id, list(f.rss_dbm), f.channel) for f in out] == [
        (c, t, [None if v == 127 else v for v in r], ch) for c, t, r, ch in frames
    ]
    MultiSpinDecoder(4).feed(junk + data)  # never raises


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200))
def test_esp_csi_random_rows_only_raise_format_error(text: str) -> None:
    for line in (text, "CSI_DATA," + text):
        try:
            parse_esp_csi(line, HEADER_ID)
        except SerialFormatError:
            pass
