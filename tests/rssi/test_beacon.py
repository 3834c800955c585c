"""Beacon over real UDP, the CLI, and RX pairing by (tx_id, seq) with loss, reordering, duplicates."""

from __future__ import annotations

import json
import socket
from dataclasses import replace

import pytest
from click.testing import CliRunner

from daq.cli import main
from daq.clock import ManualClock
from daq.devices.beacon import BeaconError, BeaconSender, pair_by_seq, seq_loss, unwrap_seq
from daq.devices.rssi import RssiReading
from daq.protocols.beacon import Beacon, decode_beacon, encode_beacon
from daq.protocols.beacon import BeaconFormatError as PayloadError


@pytest.fixture
def udp_rx():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    yield s
    s.close()


def test_sender_over_udp_with_pose(udp_rx) -> None:
    port = udp_rx.getsockname()[1]
    clock = ManualClock()
    sender = BeaconSender("127.0.0.1", port, tx_id=7, rate_hz=50, clock=clock, pose=lambda: (1.25, -2.0, 90.0),
                          start_seq=0xFFFFFFFE)
    sent = []
    sender.run(3, on_send=sent.append)
    sender.close()
    got = [decode_beacon(udp_rx.recv(2048)) for _ in range(3)]
    assert [b.seq for b in got] == [0xFFFFFFFE, 0xFFFFFFFF, 0]  # u32 wrap
    assert got == sent and got[0].tx_id == 7 and got[0].tx_xy_m == (1.25, -2.0) and got[0].heading_cdeg == 9000
    assert got[1].tx_time_ns - got[0].tx_time_ns == 20_000_000  # one period of the injected clock


def test_cli_send(udp_rx) -> None:
    port = udp_rx.getsockname()[1]
    res = CliRunner().invoke(main, ["beacon", "send", "--to", f"127.0.0.1:{port}", "--rate-hz", "500",
                                    "--tx-id", "2", "--count", "4"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output)
    assert summary["sent"] == 4 and summary["last_seq"] == 3
    payloads = [udp_rx.recv(2048) for _ in range(4)]
    assert all(len(p) == 100 for p in payloads)
    assert [decode_beacon(p).seq for p in payloads] == [0, 1, 2, 3]
    bad = CliRunner().invoke(main, ["beacon", "send", "--to", "nowhere"])
    assert bad.exit_code == 2 and "ADDR:PORT" in bad.output


def test_payload_codec_errors() -> None:
    with pytest.raises(PayloadError, match="magic"):
        decode_beacon(b"XXXX" + bytes(30))
    with pytest.raises(PayloadError, match="truncated"):
        decode_beacon(b"RSB1")
    with pytest.raises(PayloadError, match="tx_id"):
        encode_beacon(Beacon(300, 1, 1))
    with pytest.raises(BeaconError, match="port"):
        BeaconSender("127.0.0.1", 0)


def test_seq_loss_gap_and_wrap() -> None:
    seqs = [s for s in range(100) if s not in (10, 11, 12)] + [100, 101, 102]
    r = seq_loss(seqs, first=0, last=102)
    assert r.expected == 103 and r.lost == 3 and r.missing == (10, 11, 12)
    r = seq_loss([s for s in range(100) if s not in (40, 41, 42)], first=0, last=99)
    assert r.loss_ratio == 0.03
    start = 0xFFFFFFFF - 49
    wrapped = [(start + k) & 0xFFFFFFFF for k in range(100) if k not in (48, 50, 51)]
    r = seq_loss(wrapped)
    assert r.expected == 100 and r.loss_ratio == 0.03 and r.missing == (0xFFFFFFFF - 1, 0, 1)
    assert unwrap_seq([0xFFFFFFFF, 0, 1])[-1] == 0xFFFFFFFF + 2


def test_pairing_by_seq_ignores_clock_offsets() -> None:
    tx = [Beacon(1, s, 1_000_000_000 * s) for s in range(20)] + [Beacon(2, s, 5) for s in range(5)]
    base = RssiReading(t_s=0.0, rssi_dbm=-60, source="radiotap")
    rx_order = [0, 1, 3, 2, 4, 4, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]  # 5 lost, 2↔3, dup 4
    # RX clock 1 hour off and non-monotonic: pairing must not care
    rx = [replace(base, tx_id=1, seq=s, t_s=3600.0 - 0.01 * s) for s in rx_order]
    rx += [replace(base, tx_id=2, seq=s) for s in (0, 1, 4)]
    rx += [replace(base, tx_id=None, seq=None)]
    p = pair_by_seq(tx, rx)
    assert all(t.seq == r.seq and t.tx_id == r.tx_id for t, r in p.pairs)
    assert len(p.pairs) == 19 + 3 and p.duplicates == 1 and len(p.unmatched_rx) == 1
    assert sorted((b.tx_id, b.seq) for b in p.lost) == [(1, 5), (2, 2), (2, 3)]
    r1 = p.per_tx[1]
    assert (r1.expected, r1.lost, r1.duplicates, r1.reordered) == (20, 1, 1, 1)
    assert p.per_tx[2].loss_ratio == pytest.approx(0.4)
