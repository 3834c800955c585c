"""RSSI backends end to end: pcap, procfs, iw, nl80211, serial over a pty, the simulated sensor, CLI."""

from __future__ import annotations

import json
import math
import re
import struct

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from daq.cli import main
from daq.clock import ManualClock
from daq.devices.rssi import RssiReading, RssiSourceError, open_reader, stop_stats
from daq.devices.rssi_iw import IwTextReader
from daq.devices.rssi_nl80211 import Nl80211Reader
from daq.devices.rssi_serial import SerialReader
from daq.protocols.beacon import Beacon, encode_beacon
from daq.protocols.pcap import pcap_file_header, pcap_record
from daq.protocols.rssi_serial import SensorReading, encode_rssi_line, encode_spin_frame
from daq.sim.channel import ChannelParams, ChannelWorld
from daq.sim.rssi_sensor import LinkPoses, SimRssiSensor
from daq.transport import open_pty_pair


def _take(reader, n):
    out = []
    for s in reader.samples():
        out.append(s)
        if len(out) >= n:
            break
    return out


def test_pcap_reader_matches_tcpdump(rssi_fixture) -> None:
    path = rssi_fixture("tcpdump/ieee802.11_exthdr.pcap")
    expected = [int(m.group(1)) if (m := re.search(r"(-?\d+)dBm signal", ln)) else None
                for ln in rssi_fixture("tcpdump/ieee802.11_exthdr.out").read_text().splitlines()]
    reader = open_reader(f"pcap:{path}")
    reader.open()
    got = list(reader.samples())
    assert [s.rssi_dbm for s in got] == expected
    assert all(s.source == "pcap" and s.raw and s.t_host_ns > 0 for s in got)
    assert got[0].noise_dbm == -86 and got[0].antenna == 1 and got[0].channel_mhz == 2412
    assert got[0].t_dev_us == 10016360


def test_pcap_reader_heapoverflow_gives_frame_without_signal(rssi_fixture) -> None:
    reader = open_reader(f"pcap:{rssi_fixture('tcpdump/radiotap-heapoverflow.pcap')}")
    reader.open()
    (s,) = list(reader.samples())
    assert s.rssi_dbm is None and s.flags[0].startswith("parse_error")


def _radiotap(signal: int, frame: bytes, flags: int = 0x10) -> bytes:
    body = struct.pack("<BBHI", 0, 0, 0, (1 << 1) | (1 << 5)) + bytes([flags]) + struct.pack("<b", signal)
    return body[:2] + struct.pack("<H", len(body)) + body[4:] + frame


def _data_frame(addr2: bytes, seq: int, payload: bytes, *, from_ds: bool = False, retry: bool = False) -> bytes:
    fc1 = (0x02 if from_ds else 0x01) | (0x08 if retry else 0)
    hdr = bytes([0x08, fc1]) + b"\0\0" + b"\xff" * 6 + addr2 + b"\x02\0\0\0\0\x09" + struct.pack("<H", seq << 4)
    udp = struct.pack(">HHHH", 4000, 5005, 8 + len(payload), 0) + payload
    ip = bytes([0x45, 0]) + struct.pack(">H", 20 + len(udp)) + b"\0\0\0\0" + bytes([64, 17]) + b"\0\0"
    ip += bytes([10, 0, 0, 2, 10, 0, 0, 255])
    return hdr + b"\xaa\xaa\x03\x00\x00\x00\x08\x00" + ip + udp + b"\0\0\0\0"


def test_pcap_reader_filters_ta_rebroadcast_retries_and_decodes_beacons(tmp_path) -> None:
    tx = b"\x02\0\0\0\0\x02"
    ap = b"\x02\0\0\0\0\xaa"
    frames = [
        _radiotap(-50, _data_frame(tx, 10, encode_beacon(Beacon(3, 100, 1)))),
        _radiotap(-49, _data_frame(ap, 11, encode_beacon(Beacon(3, 100, 1)), from_ds=True)),  # AP echo
        _radiotap(-51, _data_frame(tx, 10, encode_beacon(Beacon(3, 100, 1)), retry=True)),  # retry
        _radiotap(-52, _data_frame(tx, 12, encode_beacon(Beacon(3, 101, 2)))),
        _radiotap(-60, _data_frame(tx, 13, b"hello, not a beacon")),
        _radiotap(-70, _data_frame(tx, 14, encode_beacon(Beacon(3, 102, 3))), flags=0x50),  # bad FCS
    ]
    path = tmp_path / "cap.pcap"
    path.write_bytes(pcap_file_header() + b"".join(pcap_record(100 + i, f) for i, f in enumerate(frames)))
    reader = open_reader(f"pcap:{path}?ta=02:00:00:00:00:02&port=5005")
    reader.open()
    got = list(reader.samples())
    assert [(s.rssi_dbm, s.tx_id, s.seq, s.wlan_seq) for s in got] == [
        (-50, 3, 100, 10), (-52, 3, 101, 12), (-60, None, None, 13)]
    d = reader.describe()
    assert d["filtered"] == 1 and d["retries"] == 1 and d["bad_fcs"] == 1


def test_procfs_reader_on_fixture(rssi_fixture) -> None:
    clock = ManualClock()
    reader = open_reader(f"procfs:wlan1?path={rssi_fixture('procfs/net-wireless.txt')}&hz=10", clock=clock)
    reader.open()
    a, b = _take(reader, 2)
    assert a.rssi_dbm == 8 and a.noise_dbm == 7 and a.source == "procfs" and a.raw.startswith(" wlan1:")
    assert b.t_mono_ns - a.t_mono_ns == 100_000_000
    with pytest.raises(RssiSourceError, match="interface wlan9 not in .*wlan0, wlan1"):
        open_reader(f"procfs:wlan9?path={rssi_fixture('procfs/net-wireless.txt')}").open()


def test_iw_reader_dedupes_on_rx_packets_and_filters_peer(rssi_fixture) -> None:
    text = rssi_fixture("iw/station_dump_6.17.txt").read_text()
    outputs = [text, text, text, text.replace("rx packets:\t31613", "rx packets:\t31614")]
    calls = []

    def runner(argv):
        calls.append(argv)
        return 0, outputs[min(len(calls) - 1, len(outputs) - 1)], ""

    reader = IwTextReader("iw:wlan0", "wlan0", peer="02:ca:ff:ee:00:02", clock=ManualClock(), runner=runner)
    reader.open()  # first call: check
    got = _take(reader, 2)
    assert calls[0] == ["iw", "dev", "wlan0", "station", "dump"]
    assert got[0].rssi_dbm == -14 and got[0].chain_rssi_dbm == (-17, -18) and got[0].rx_packets == 31613
    assert got[1].rx_packets == 31614 and reader.duplicates == 1  # the unchanged poll emitted nothing
    assert all(s.tx_mac == "02:ca:ff:ee:00:02" for s in got)  # the other station was dropped

    link = IwTextReader("iw:wlan0?mode=link", "wlan0", mode="link", clock=ManualClock(),
                        runner=lambda argv: (0, rssi_fixture("iw/link_6.7.txt").read_text(), ""))
    (s,) = _take(link, 1)
    assert (s.rssi_dbm, s.channel_mhz, s.tx_mac) == (-50, 2447, "00:13:10:85:fe:01")
    failing = IwTextReader("iw:wlan5", "wlan5", clock=ManualClock(),
                           runner=lambda argv: (237, "", "command failed: No such device (-19)\n"))
    with pytest.raises(RssiSourceError, match="no interface wlan5"):
        failing.open()


def _nla(t: int, payload: bytes) -> bytes:
    n = 4 + len(payload)
    return struct.pack("<HH", n, t) + payload + b"\0" * ((4 - n % 4) % 4)


def _sta_msg(mac: str, signal: int, avg: int, rx_packets: int, chains: list[int]):
    from pyroute2.netlink.nl80211 import nl80211cmd

    chain = _nla(25, b"".join(_nla(i, bytes([c & 0xFF])) for i, c in enumerate(chains)))
    sta = (_nla(7, struct.pack("<b", signal)) + _nla(13, struct.pack("<b", avg))
           + _nla(9, struct.pack("<I", rx_packets)) + chain)
    body = struct.pack("<BBH", 19, 0, 0) + _nla(6, bytes.fromhex(mac.replace(":", ""))) + _nla(21, sta)
    msg = nl80211cmd(struct.pack("<IHHII", 16 + len(body), 0, 0, 0, 0) + body)
    msg.decode()
    return msg


def test_nl80211_messages_map_dedupe_and_drop_other_peers() -> None:
    polls = [
        [_sta_msg("02:ca:ff:ee:00:02", -52, -53, 1234, [-55, -58]), _sta_msg("02:ca:ff:ee:00:09", -70, -70, 5, [])],
        [_sta_msg("02:ca:ff:ee:00:02", -50, -53, 1234, [-55, -58])],  # rx_packets unchanged
        [_sta_msg("02:ca:ff:ee:00:02", -49, -52, 1240, [-51, -54])],
    ]
    it = iter(polls)
    reader = Nl80211Reader("nl80211:wlan0", "wlan0", peer="02:ca:ff:ee:00:02", clock=ManualClock(),
                           dumper=lambda: next(it))
    reader.open()
    a, b = _take(reader, 2)
    assert (a.rssi_dbm, a.rssi_avg_dbm, a.rx_packets, a.chain_rssi_dbm) == (-52, -53, 1234, (-55, -58))
    assert (b.rssi_dbm, b.rx_packets) == (-49, 1240) and reader.duplicates == 1
    assert a.raw and a.source == "nl80211"


def test_serial_reader_over_a_real_pty_with_the_simulated_sensor() -> None:
    master, slave = open_pty_pair()
    clock = ManualClock()
    world = ChannelWorld(ChannelParams(shadowing_sigma_db=0, nakagami_m=None), seed=1)
    sensor = SimRssiSensor(world, lambda: LinkPoses((0, 0, 1.5), (10, 0, 1.5)), master, clock=clock)
    reader = SerialReader("serial:" + slave, slave, fmt="line", clock=clock)
    reader.open()
    try:
        for _ in range(5):
            sensor.step()
            clock.advance(0.02)
        got = _take(reader, 5)
    finally:
        reader.close()
        master.close()
    assert [s.seq for s in got] == [0, 1, 2, 3, 4]
    assert all(s.rssi_dbm == -70 and s.tx_mac == "02:00:00:00:00:01" and s.channel_mhz == 2437 for s in got)
    assert got[1].t_dev_us - got[0].t_dev_us == 20000 and got[0].raw.startswith("RSSI,")


def test_serial_reader_multispin_and_esp_csi_feed() -> None:
    r = SerialReader("serial:x?fmt=multispin&n=3", "x", fmt="multispin", n_nodes=3, clock=ManualClock())
    got = r.feed(b"\x00\x01" + encode_spin_frame(9, 2, [-17, None, -66], [1, 2, 3], 26))
    assert [(s.antenna, s.rssi_dbm, s.tx_id, s.seq, s.channel_mhz) for s in got] == [
        (1, -17, 2, 9, 2480), (3, -66, 2, 9, 2480)]
    e = SerialReader("serial:y?fmt=esp-csi", "y", fmt="esp-csi", clock=ManualClock())
    header = b"type,seq,mac,rssi,rate,noise_floor,channel,local_timestamp,data\n"
    (s,) = e.feed(header + b'CSI_DATA,7,94:d9:b3:80:8c:81,-30,11,-93,13,2751923,"[1,2]"\n')
    assert (s.rssi_dbm, s.noise_dbm, s.channel_mhz, s.seq) == (-30, -93, 2472, 7)


def _simulate(seed: int, n: int = 1500, m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Drive the simulated sensor along a radial route and decode its lines with the serial reader."""
    master, _slave = open_pty_pair()
    world = ChannelWorld(ChannelParams(eta=3.0, shadowing_sigma_db=0.0, nakagami_m=m, sensitivity_dbm=None),
                         seed=seed)
    i = {"k": 0}
    d = np.linspace(2.0, 40.0, n)

    def poses() -> LinkPoses:
        return LinkPoses((0.0, 0.0, 1.0), (float(d[i["k"]]), 0.0, 1.0))

    lines = []

    class Capture:
        def write(self, data: bytes) -> None:
            lines.append(data)

    sensor = SimRssiSensor(world, poses, Capture(), clock=ManualClock())  # type: ignore[arg-type]
    for k in range(n):
        i["k"] = k
        sensor.step()
    master.close()
    reader = SerialReader("serial:cap", "cap", clock=ManualClock(), source="sim")
    samples = reader.feed(b"".join(lines))
    return d[[s.seq for s in samples]], np.array([s.rssi_dbm for s in samples], float)


def test_simulated_source_reproducible_rayleigh_and_path_loss() -> None:
    d1, r1 = _simulate(5)
    d2, r2 = _simulate(5)
    assert np.array_equal(r1, r2) and np.array_equal(d1, d2)
    eta_hat = -np.polyfit(10 * np.log10(d1), r1, 1)[0]
    # Rayleigh dB sd 5.57 over n_eff ≈ 38 m / (λ/2) ≈ 620 independent places, sd(10 log10 d) ≈ 3:
    # SE(η) ≈ 5.57 / (3 √620) ≈ 0.075; tolerance 4 SE
    assert abs(eta_hat - 3.0) < 0.3
    # Rayleigh at a fixed mean: dB mean ≈ 2.5 dB below the mW mean
    resid = r1 - np.polyval(np.polyfit(10 * np.log10(d1), r1, 1), 10 * np.log10(d1))
    st = stop_stats(resid)
    assert 1.8 < st.mean_mw_dbm - st.mean_db < 3.3


def test_stop_stats_values() -> None:
    st = stop_stats([-50, -60])
    assert st.mean_db == -55.0 and round(st.mean_mw_dbm, 1) == -52.6
    assert stop_stats([-50, None, float("nan")], expected=4).loss_ratio == 0.75


@pytest.mark.parametrize("spec,needle", [
    ("iw:nosuch0", "iw:nosuch0"), ("nl80211:nosuch0", "no network interface nosuch0"),
    ("procfs:nosuch0?path=/nonexistent/wireless", "does not exist"),
    ("radiotap:nosuch0", "no network interface nosuch0"), ("radiotap:lo", "not a monitor interface"),
    ("serial:/dev/nonexistent-tty", "cannot open"), ("pcap:/nonexistent.pcap", "cannot read"),
    ("sim:/nonexistent.yaml", "cannot read channel config"), ("bogus:x", "unknown RSSI source"),
    ("nl80211:wlan0?bad=1", "unknown option"),
])
def test_cli_live_sources_fail_with_one_line(spec: str, needle: str) -> None:
    res = CliRunner().invoke(main, ["rssi", "read", "--source", spec, "--count", "1"])
    assert res.exit_code == 1, res.output  # a device error (daq.errors.DeviceError)
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: ") and needle in lines[0]
    assert "Traceback" not in res.output


def test_cli_pcap_json_and_csv(rssi_fixture) -> None:
    path = rssi_fixture("tcpdump/ieee802.11_exthdr.pcap")
    res = CliRunner().invoke(main, ["rssi", "read", "--source", f"pcap:{path}", "--count", "3"])
    assert res.exit_code == 0
    rows = [json.loads(line) for line in res.output.splitlines()]
    assert [r["rssi_dbm"] for r in rows] == [-22, -19, None]
    res = CliRunner().invoke(main, ["rssi", "read", "--source", f"pcap:{path}", "--format", "csv"])
    lines = res.output.splitlines()
    assert lines[0].startswith("t_s,rssi_dbm,source") and len(lines) == 27
    assert lines[3].split(",")[1] == ""


def test_cli_sim_source(tmp_path) -> None:
    cfg = tmp_path / "sim.yaml"
    cfg.write_text("seed: 1\nchannel: {shadowing: {sigma_db: 0}, fading: {nakagami_m: null}}\n"
                   "sensor: {rate_hz: 200, tx_xyz: [0, 0, 1.5], rx_xyz: [10, 0, 1.5]}\n")
    res = CliRunner().invoke(main, ["rssi", "read", "--source", f"sim:{cfg}", "--count", "3"])
    assert res.exit_code == 0, res.output
    rows = [json.loads(line) for line in res.output.splitlines()]
    assert [r["seq"] for r in rows] == [0, 1, 2] and all(r["rssi_dbm"] == -70 and r["source"] == "sim" for r in rows)


def test_device_clock_fit_follows_the_lower_envelope() -> None:
    from daq.devices.rssi_serial import DeviceClockFit

    rng = np.random.default_rng(3)
    fit = DeviceClockFit()
    for k in range(400):
        t_dev = 0.02 * k
        delay = 0.004 + rng.exponential(0.01)  # minimum transport delay 4 ms plus buffering
        fit.add(t_dev, 1000.0 + 1.0001 * t_dev + delay)
    assert abs(fit.b - 1.0001) < 2e-4
    assert abs(fit.host_time(4.0) - (1000.0 + 1.0001 * 4.0 + 0.004)) < 0.003


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_frame_filter_never_raises_on_random_frames(data: bytes) -> None:
    from daq.devices.rssi_radiotap import FrameFilter

    frame = struct.pack("<BBH", 0, 0, 8) + struct.pack("<I", 0) + data  # valid empty header + junk
    for f in (FrameFilter("pcap"), FrameFilter("pcap", ta="02:00:00:00:00:02")):
        f.sample(frame, 1.0)
        f.sample(data, 1.0)


def test_live_radiotap_loop_filters_and_saves_a_replayable_pcap(tmp_path) -> None:
    import socket as _socket

    from daq.devices.rssi_radiotap import RadiotapLiveReader

    capture, feeder = _socket.socketpair(_socket.AF_UNIX, _socket.SOCK_DGRAM)
    tx = b"\x02\0\0\0\0\x02"
    frames = [_radiotap(-40 - k, _data_frame(tx, k, encode_beacon(Beacon(1, 500 + k, k)))) for k in range(3)]
    frames.insert(1, _radiotap(-90, _data_frame(b"\x02\0\0\0\0\x07", 9, b"other station")))
    for f in frames:
        feeder.send(f)
    saved = tmp_path / "live.pcap"
    reader = RadiotapLiveReader("radiotap:mon0", "mon0", ta="02:00:00:00:00:02", save=str(saved),
                                clock=ManualClock(), sock=capture)
    reader.open()
    got = _take(reader, 3)
    reader.close()
    feeder.close()
    assert [(s.rssi_dbm, s.tx_id, s.seq, s.iface) for s in got] == [(-40, 1, 500, "mon0"), (-41, 1, 501, "mon0"),
                                                                     (-42, 1, 502, "mon0")]
    assert reader.filter.counts["filtered"] == 1
    offline = open_reader(f"pcap:{saved}?ta=02:00:00:00:00:02")
    offline.open()
    assert [s.rssi_dbm for s in offline.samples()] == [-40, -41, -42]


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_text_parsers_raise_only_their_errors(text: str) -> None:
    from daq.protocols.iw_text import IwTextError, parse_iw_link, parse_station_dump
    from daq.protocols.procfs_wireless import ProcWirelessError, parse_proc_net_wireless

    for fn, err in ((parse_station_dump, IwTextError), (parse_iw_link, IwTextError),
                    (parse_proc_net_wireless, ProcWirelessError)):
        try:
            fn(text)
        except err:
            pass


def test_each_format_gives_its_run_clock_capture_time_once() -> None:
    clock = ManualClock()
    clock.advance(500.0)
    line = SerialReader("serial:x", "x", fmt="line", clock=clock)
    for k in range(3):  # a sensor clock 1000 s ahead of the reader's
        raw = encode_rssi_line(SensorReading(int((1500.0 + 0.02 * k) * 1e6), "02:00:00:00:00:01", k,
                                             -60, -95, 6))
        (r,) = line.feed(raw)
        clock.advance(0.02)
    assert r.t_clock_s == pytest.approx(500.04, abs=1e-6)  # fitted: captured when written
    assert r.to_sample(clock.now()).t_s == r.t_clock_s
    esp = SerialReader("serial:y?fmt=esp-csi", "y", fmt="esp-csi", clock=clock)
    header = b"type,seq,mac,rssi,rate,noise_floor,channel,local_timestamp,data\n"
    (e,) = esp.feed(header + b'CSI_DATA,7,94:d9:b3:80:8c:81,-30,11,-93,13,2751923,"[1,2]"\n')
    # an unfitted device time is not a run-clock time: the sample is stamped when read
    assert e.t_clock_s is None and e.to_sample(0.0).t_s == pytest.approx(clock.now())
    lost = RssiReading(t_s=0.0, rssi_dbm=None, source="radiotap", t_mono_ns=int(7e9)).to_sample(9.0)
    assert math.isnan(lost.rssi_dbm) and lost.lost and lost.t_s == 7.0
