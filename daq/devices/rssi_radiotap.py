"""Radiotap backends: pcap files (offline) and a live monitor interface over AF_PACKET.

Each frame's radiotap header gives the combined signal, per-chain values, noise, channel and
TSFT; the 802.11 header gives the transmitter (addr2) and sequence number; an unprotected data
frame carrying our beacon over UDP gives tx_id and seq. With `ta=` only frames transmitted by
that MAC with FromDS clear are kept (drops the AP's re-broadcast of the TX robot's frames).
Unicast retries reuse the 802.11 sequence number: the first is kept, the rest are counted.
"""

from __future__ import annotations

import os
import select
import socket
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from daq.clock import Clock
from daq.devices.rssi import (
    RssiReading,
    RssiSourceError,
    host_times,
    interface_info,
    peer_option,
    spec_option,
)
from daq.protocols.beacon import BeaconFormatError, decode_beacon, is_beacon
from daq.protocols.pcap import (
    LINKTYPE_IEEE802_11_RADIOTAP,
    PcapError,
    iter_pcap,
    parse_pcap_header,
    pcap_file_header,
    pcap_record,
)
from daq.protocols.radiotap import (
    Dot11Error,
    RadiotapError,
    parse_dot11,
    parse_radiotap,
    udp_in_dot11,
)

ETH_P_ALL = 0x0003
ARPHRD_IEEE80211_RADIOTAP = 803


class FrameFilter:
    """Turns raw radiotap frames into samples: TA filter, bad-FCS drop, retry dedupe, counters.

    A frame whose radiotap header does not parse gives a sample without signal flagged
    `parse_error: ...` (never an exception), unless a TA filter is set (then it is dropped).
    """

    def __init__(self, source: str, *, ta: str | None = None, port: int | None = None,
                 iface: str | None = None) -> None:
        self.source = source
        self.ta = ta.lower() if ta else None
        self.port = port
        self.iface = iface
        self.counts = {"frames": 0, "parse_errors": 0, "bad_fcs": 0, "filtered": 0, "retries": 0}
        self._last_seq: dict[str, int] = {}
        self.last_error: str | None = None

    def sample(self, frame: bytes, t_s: float, t_host_ns: int = 0, t_mono_ns: int = 0) -> RssiReading | None:
        """The sample for one frame, or None when it is dropped (reason counted)."""
        self.counts["frames"] += 1
        try:
            rt = parse_radiotap(frame)
        except RadiotapError as exc:
            self.counts["parse_errors"] += 1
            self.last_error = str(exc)
            if self.ta is not None:  # the transmitter is unknown: cannot pass the filter
                return None
            return RssiReading(t_s=t_s, rssi_dbm=None, source=self.source, t_host_ns=t_host_ns or int(t_s * 1e9),
                              t_mono_ns=t_mono_ns, iface=self.iface, flags=(f"parse_error: {exc}",),
                              raw=bytes(frame))
        if rt.bad_fcs:
            self.counts["bad_fcs"] += 1
            return None
        flags: list[str] = []
        tx_mac = wlan_seq = tx_id = seq = None
        try:
            dot = parse_dot11(frame[rt.length:], fcs_at_end=rt.fcs_at_end, data_pad=bool(rt.flags & 0x20))
        except Dot11Error:
            dot = None
            flags.append("short_802.11")
        if dot is not None:
            tx_mac, wlan_seq = dot.addr2, dot.seq
            if self.ta is not None and (tx_mac != self.ta or dot.from_ds):
                self.counts["filtered"] += 1
                return None
            if dot.retry and tx_mac is not None and self._last_seq.get(tx_mac) == wlan_seq:
                self.counts["retries"] += 1
                return None
            if tx_mac is not None and wlan_seq is not None:
                self._last_seq[tx_mac] = wlan_seq
            udp = udp_in_dot11(dot)
            if udp is not None and (self.port is None or udp.dst_port == self.port) and is_beacon(udp.payload):
                try:
                    b = decode_beacon(udp.payload)
                    tx_id, seq = b.tx_id, b.seq
                except BeaconFormatError:
                    flags.append("bad_beacon")
        elif self.ta is not None:
            self.counts["filtered"] += 1
            return None
        if rt.stopped_at_bit is not None:
            flags.append(f"radiotap_stop_bit_{rt.stopped_at_bit}")
        return RssiReading(
            t_s=t_s, rssi_dbm=rt.signal_dbm, source=self.source, t_host_ns=t_host_ns or int(t_s * 1e9),
            t_mono_ns=t_mono_ns, chain_rssi_dbm=rt.chains_dbm,
            antenna=rt.antenna if not rt.chains else None, noise_dbm=rt.noise_dbm, channel_mhz=rt.channel_mhz,
            rate_mbps=rt.rate_mbps, iface=self.iface, tx_mac=tx_mac, tx_id=tx_id, seq=seq, wlan_seq=wlan_seq,
            t_dev_us=rt.tsft_us, flags=tuple(flags), raw=bytes(frame),
        )


class PcapReader:
    """Samples from a classic pcap file of linktype 127 (radiotap)."""

    def __init__(self, spec: str, path: str, *, ta: str | None = None, port: int | None = None,
                 clock: Clock | None = None) -> None:
        self.spec = spec
        self.clock = clock
        self.path = Path(path)
        self.filter = FrameFilter("pcap", ta=ta, port=port)
        self._data: bytes | None = None
        self._closed = False

    def open(self) -> None:
        try:
            self._data = self.path.read_bytes()
        except OSError as exc:
            raise RssiSourceError(f"{self.spec}: cannot read {self.path}: {exc.strerror or exc}") from None
        try:
            hdr = parse_pcap_header(self._data)
        except PcapError as exc:
            raise RssiSourceError(f"{self.spec}: {exc}") from None
        if hdr.linktype != LINKTYPE_IEEE802_11_RADIOTAP:
            raise RssiSourceError(f"{self.spec}: link type {hdr.linktype} is not 127 (IEEE802_11_RADIOTAP); "
                                  "capture on a monitor interface")

    def close(self) -> None:
        self._closed = True

    def samples(self) -> Iterator[RssiReading]:
        if self._data is None:
            self.open()
        assert self._data is not None
        try:
            for rec in iter_pcap(self._data):
                if self._closed:
                    return
                mono_ns = int(self.clock.now() * 1e9) if self.clock is not None else 0
                s = self.filter.sample(rec.data, rec.t_s, t_mono_ns=mono_ns)
                if s is not None:
                    yield s
        except PcapError as exc:
            raise RssiSourceError(f"{self.spec}: {exc}") from None

    def describe(self) -> dict[str, Any]:
        return {"backend": "pcap", "file": str(self.path), **self.filter.counts}


class RadiotapLiveReader:
    """Frames from a monitor interface via an AF_PACKET raw socket (needs CAP_NET_RAW)."""

    def __init__(self, spec: str, iface: str, *, ta: str | None = None, port: int | None = None,
                 save: str | None = None, clock: Clock, sock: socket.socket | None = None) -> None:
        """`sock`: an already open datagram socket delivering radiotap frames (skips the checks)."""
        self.spec = spec
        self.iface = iface
        self.clock = clock
        self.filter = FrameFilter("radiotap", ta=ta, port=port, iface=iface)
        self.save = Path(save) if save else None
        self._sock: socket.socket | None = sock
        self._save_fh: Any = None
        self._stop = threading.Event()

    def open(self) -> None:
        if self._sock is not None:
            self._open_save()
            return
        sys_dir = Path("/sys/class/net", self.iface)
        if not sys_dir.exists():
            raise RssiSourceError(f"{self.spec}: no network interface {self.iface} "
                                  "(create one: iw phy phy0 interface add mon0 type monitor)")
        try:
            arphrd = int((sys_dir / "type").read_text().strip())
        except (OSError, ValueError):
            arphrd = None
        if arphrd is not None and arphrd != ARPHRD_IEEE80211_RADIOTAP:
            raise RssiSourceError(f"{self.spec}: {self.iface} is not a monitor interface "
                                  f"(link type {arphrd}, need {ARPHRD_IEEE80211_RADIOTAP} radiotap)")
        try:
            sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
        except PermissionError:
            raise RssiSourceError(f"{self.spec}: permission denied: raw capture needs CAP_NET_RAW "
                                  "(setcap cap_net_raw+ep on the interpreter or run the capture service)") from None
        except OSError as exc:
            raise RssiSourceError(f"{self.spec}: cannot open a raw socket: {exc.strerror or exc}") from None
        try:
            sock.bind((self.iface, 0))
        except OSError as exc:
            sock.close()
            raise RssiSourceError(f"{self.spec}: cannot bind to {self.iface}: {exc.strerror or exc}") from None
        self._sock = sock
        self._open_save()

    def _open_save(self) -> None:
        if self.save is not None and self._save_fh is None:
            try:
                self._save_fh = open(self.save, "wb")
            except OSError as exc:
                raise RssiSourceError(f"{self.spec}: cannot write {self.save}: {exc.strerror or exc}") from None
            self._save_fh.write(pcap_file_header())

    def close(self) -> None:
        self._stop.set()
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self._save_fh is not None:
            self._save_fh.close()
            self._save_fh = None

    def samples(self) -> Iterator[RssiReading]:
        if self._sock is None:
            self.open()
        while not self._stop.is_set() and self._sock is not None:
            try:
                ready, _, _ = select.select([self._sock], [], [], 0.2)
                if not ready:
                    continue
                frame = self._sock.recv(65535)
            except (OSError, ValueError) as exc:  # ValueError: closed by close() from another thread
                if self._stop.is_set():
                    return
                raise RssiSourceError(f"{self.spec}: capture failed: {getattr(exc, 'strerror', None) or exc}") from None
            t, host_ns, mono_ns = host_times(self.clock)
            if self._save_fh is not None:
                self._save_fh.write(pcap_record(t, frame))
                self._save_fh.flush()
            s = self.filter.sample(frame, t, host_ns, mono_ns)
            if s is not None:
                yield s

    def describe(self) -> dict[str, Any]:
        return {"backend": "radiotap", "pid": os.getpid(), **interface_info(self.iface), **self.filter.counts}


def open_pcap_spec(spec: str, target: str, options: dict[str, str], clock: Clock) -> PcapReader:
    """`pcap:FILE[?ta=&port=]` (registered in `daq.devices.rssi.READERS`)."""
    return PcapReader(spec, target, ta=peer_option(options),
                      port=spec_option(options, "port", spec, int, None), clock=clock)


def open_live_spec(spec: str, target: str, options: dict[str, str],
                   clock: Clock) -> RadiotapLiveReader:
    """`radiotap:IFACE[?ta=&port=&save=]` (registered in `daq.devices.rssi.READERS`)."""
    return RadiotapLiveReader(spec, target, ta=peer_option(options),
                              port=spec_option(options, "port", spec, int, None),
                              save=options.get("save"), clock=clock)
