"""Radiotap headers and the 802.11 / LLC / IPv4 / UDP layers beneath them (sans-IO).

Radiotap (https://www.radiotap.org) is little-endian: `it_version` u8 (0), `it_pad` u8,
`it_len` u16 (whole header), then `it_present` u32 words chained by bit 31. Fields follow in
bit order, each aligned to its natural size relative to the start of the header. Bit 29 makes
the next word restart a radiotap namespace at bit 0 (multi-chain drivers: one namespace per
chain with antenna signal + antenna index); bit 30 starts a vendor namespace whose data begins
with OUI, sub-namespace and `skip_length`; bit 31 alone continues the same namespace at bits
32–63, where nothing is defined: parsing stops at the first such bit, as tcpdump does
(`[bit 32]`). Signals are dBm (s8), frequencies MHz, TSFT microseconds.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from daq.errors import DataError

FLAG_FCS_AT_END = 0x10
FLAG_DATA_PAD = 0x20
FLAG_BAD_FCS = 0x40

# bit -> (size bytes, alignment bytes, name); names are what `_store` understands.
FIELDS: dict[int, tuple[int, int, str]] = {
    0: (8, 8, "tsft"),
    1: (1, 1, "flags"),
    2: (1, 1, "rate"),
    3: (4, 2, "channel"),
    4: (2, 1, "fhss"),
    5: (1, 1, "dbm_antsignal"),
    6: (1, 1, "dbm_antnoise"),
    7: (2, 2, "lock_quality"),
    8: (2, 2, "tx_attenuation"),
    9: (2, 2, "db_tx_attenuation"),
    10: (1, 1, "dbm_tx_power"),
    11: (1, 1, "antenna"),
    12: (1, 1, "db_antsignal"),
    13: (1, 1, "db_antnoise"),
    14: (2, 2, "rx_flags"),
    15: (2, 2, "tx_flags"),
    16: (1, 1, "rts_retries"),
    17: (1, 1, "data_retries"),
    18: (8, 4, "xchannel"),
    19: (3, 1, "mcs"),
    20: (8, 4, "ampdu_status"),
    21: (12, 2, "vht"),
    22: (12, 8, "timestamp"),
    23: (12, 2, "he"),
    24: (12, 2, "he_mu"),
    25: (6, 2, "he_mu_other_user"),
    26: (1, 1, "zero_length_psdu"),
    27: (4, 2, "lsig"),
}
BIT_TLV = 28
BIT_RADIOTAP_NS = 29
BIT_VENDOR_NS = 30
BIT_EXT = 31


class RadiotapError(DataError, ValueError):
    """A radiotap header that cannot be parsed (truncated, bad version, fields past `it_len`)."""


@dataclass(frozen=True)
class Radiotap:
    """The decoded fields of one radiotap header (units in names; None when absent)."""

    length: int
    present: tuple[int, ...]
    tsft_us: int | None = None
    flags: int = 0
    rate_mbps: float | None = None
    channel_mhz: int | None = None
    channel_flags: int | None = None
    signal_dbm: int | None = None  # combined: the antenna signal of the first namespace
    noise_dbm: int | None = None
    antenna: int | None = None  # antenna index of the first namespace's single value
    chains: tuple[tuple[int | None, int], ...] = ()  # (antenna, dBm) of later namespaces
    tx_power_dbm: int | None = None
    mcs_index: int | None = None
    stopped_at_bit: int | None = None  # first bit we could not interpret (undefined or TLV)
    vendor_namespaces: int = 0

    @property
    def chains_dbm(self) -> tuple[int, ...]:
        return tuple(v for _, v in self.chains)

    @property
    def fcs_at_end(self) -> bool:
        return bool(self.flags & FLAG_FCS_AT_END)

    @property
    def bad_fcs(self) -> bool:
        return bool(self.flags & FLAG_BAD_FCS)


@dataclass
class _Namespace:
    kind: str  # "radiotap" | "vendor"
    words: list[int] = field(default_factory=list)


def parse_radiotap(buf: bytes) -> Radiotap:
    """Parse the radiotap header at the start of `buf`; raise `RadiotapError` on bad input."""
    buf = bytes(buf)
    if len(buf) < 8:
        raise RadiotapError(f"radiotap header truncated: {len(buf)} bytes, need at least 8")
    version, _pad, it_len = struct.unpack_from("<BBH", buf, 0)
    if version != 0:
        raise RadiotapError(f"radiotap version {version} unsupported (only 0 exists)")
    if it_len < 8:
        raise RadiotapError(f"radiotap it_len {it_len} < 8")
    if it_len > len(buf):
        raise RadiotapError(f"radiotap it_len {it_len} beyond the {len(buf)} captured bytes")
    # Present words, grouped into namespaces.
    namespaces = [_Namespace("radiotap")]
    words: list[int] = []
    off = 4
    while True:
        if off + 4 > it_len:
            raise RadiotapError(f"radiotap present bitmap runs past it_len {it_len}")
        (word,) = struct.unpack_from("<I", buf, off)
        off += 4
        words.append(word)
        namespaces[-1].words.append(word)
        if not word & (1 << BIT_EXT):
            break
        if word & (1 << BIT_RADIOTAP_NS):
            namespaces.append(_Namespace("radiotap"))
        elif word & (1 << BIT_VENDOR_NS):
            namespaces.append(_Namespace("vendor"))
    out: dict[str, object] = {}
    chains: list[tuple[int | None, int]] = []
    stopped: int | None = None
    vendor = 0
    for ns_index, ns in enumerate(namespaces):
        if ns.kind == "vendor":
            off = _align(off, 2)
            if off + 6 > it_len:
                raise RadiotapError(f"radiotap vendor namespace header runs past it_len {it_len}")
            (skip,) = struct.unpack_from("<H", buf, off + 4)
            off += 6 + skip
            if off > it_len:
                raise RadiotapError(f"radiotap vendor namespace skip_length {skip} runs past it_len")
            vendor += 1
            continue
        values: dict[str, object] = {}
        for w_index, word in enumerate(ns.words):
            for bit in range(BIT_TLV + 1):
                if not word & (1 << bit):
                    continue
                if w_index > 0 or bit == BIT_TLV:
                    stopped = bit + 32 * w_index
                    break
                size, align, name = FIELDS[bit]
                off = _align(off, align)
                if off + size > it_len:
                    raise RadiotapError(
                        f"radiotap field {name} (bit {bit}) at offset {off} runs past it_len {it_len}"
                    )
                values[name] = buf[off : off + size]
                off += size
            if stopped is not None:
                break
        if ns_index == 0:
            out = values
        elif "dbm_antsignal" in values:
            ant = values.get("antenna")
            chains.append((ant[0] if isinstance(ant, bytes) else None, _s8(values["dbm_antsignal"])))
        if stopped is not None:
            break
    return _build(it_len, tuple(words), out, tuple(chains), stopped, vendor)


def _align(off: int, align: int) -> int:
    return (off + align - 1) // align * align


def _s8(raw: object) -> int:
    assert isinstance(raw, bytes)
    value: int = struct.unpack("<b", raw)[0]
    return value


def _build(
    it_len: int,
    words: tuple[int, ...],
    v: dict[str, object],
    chains: tuple[tuple[int | None, int], ...],
    stopped: int | None,
    vendor: int,
) -> Radiotap:
    def raw(name: str) -> bytes | None:
        r = v.get(name)
        return r if isinstance(r, bytes) else None

    tsft = raw("tsft")
    flags = raw("flags")
    rate = raw("rate")
    chan = raw("channel")
    sig = raw("dbm_antsignal")
    noise = raw("dbm_antnoise")
    ant = raw("antenna")
    txp = raw("dbm_tx_power")
    mcs = raw("mcs")
    freq, chan_flags = struct.unpack("<HH", chan) if chan else (None, None)
    return Radiotap(
        length=it_len,
        present=words,
        tsft_us=struct.unpack("<Q", tsft)[0] if tsft else None,
        flags=flags[0] if flags else 0,
        rate_mbps=rate[0] * 0.5 if rate else None,
        channel_mhz=freq,
        channel_flags=chan_flags,
        signal_dbm=_s8(sig) if sig else None,
        noise_dbm=_s8(noise) if noise else None,
        antenna=ant[0] if ant else None,
        chains=chains,
        tx_power_dbm=_s8(txp) if txp else None,
        mcs_index=mcs[2] if mcs and mcs[0] & 0x02 else None,  # known-bit 0x02: MCS index valid
        stopped_at_bit=stopped,
        vendor_namespaces=vendor,
    )


# ---- 802.11 ----------------------------------------------------------------------------
class Dot11Error(DataError, ValueError):
    """An 802.11 frame too short for the header its frame control announces."""


@dataclass(frozen=True)
class Dot11:
    """The 802.11 MAC header fields we need and the body after it (FCS removed)."""

    type: int  # 0 management, 1 control, 2 data
    subtype: int
    to_ds: bool
    from_ds: bool
    retry: bool
    protected: bool
    addr1: str
    addr2: str | None  # transmitter; control frames such as ACK have none
    addr3: str | None
    addr4: str | None
    seq: int | None  # 12-bit sequence number
    body: bytes


def _mac(b: bytes) -> str:
    return ":".join(f"{x:02x}" for x in b)


def parse_dot11(frame: bytes, *, fcs_at_end: bool = False, data_pad: bool = False) -> Dot11:
    """Parse an 802.11 MAC header; `fcs_at_end` strips 4 bytes, `data_pad` pads it to 4."""
    frame = bytes(frame)
    if fcs_at_end:
        if len(frame) < 4:
            raise Dot11Error("802.11 frame shorter than its FCS")
        frame = frame[:-4]
    if len(frame) < 10:
        raise Dot11Error(f"802.11 frame truncated: {len(frame)} bytes")
    fc0, fc1 = frame[0], frame[1]
    ftype = (fc0 >> 2) & 0x3
    subtype = (fc0 >> 4) & 0xF
    to_ds, from_ds = bool(fc1 & 0x01), bool(fc1 & 0x02)
    retry, protected, order = bool(fc1 & 0x08), bool(fc1 & 0x40), bool(fc1 & 0x80)
    addr1 = _mac(frame[4:10])
    if ftype == 1:  # control: ACK/CTS carry only addr1, RTS/BA also addr2
        addr2 = _mac(frame[10:16]) if len(frame) >= 16 and subtype in (8, 9, 10, 11, 14, 15) else None
        return Dot11(ftype, subtype, to_ds, from_ds, retry, protected, addr1, addr2, None, None,
                     None, b"")
    hdr = 24
    if ftype == 2 and to_ds and from_ds:
        hdr += 6
    qos = ftype == 2 and bool(subtype & 0x8)
    if qos:
        hdr += 2
        if order:
            hdr += 4
    if len(frame) < hdr:
        raise Dot11Error(f"802.11 frame truncated: {len(frame)} bytes, header needs {hdr}")
    addr4 = _mac(frame[24:30]) if ftype == 2 and to_ds and from_ds else None
    (seqctl,) = struct.unpack_from("<H", frame, 22)
    body_off = _align(hdr, 4) if data_pad else hdr
    return Dot11(
        ftype, subtype, to_ds, from_ds, retry, protected,
        addr1, _mac(frame[10:16]), _mac(frame[16:22]), addr4, seqctl >> 4, frame[body_off:],
    )


@dataclass(frozen=True)
class Udp:
    """An IPv4/UDP datagram found in an 802.11 data frame body."""

    src_ip: str
    dst_ip: str
    src_port: int
    dst_port: int
    payload: bytes


_SNAP_IPV4 = b"\xaa\xaa\x03\x00\x00\x00\x08\x00"


def udp_in_dot11(frame: Dot11) -> Udp | None:
    """The UDP datagram in an unprotected data frame (LLC/SNAP + IPv4), else None."""
    if frame.type != 2 or frame.protected or frame.subtype & 0x4:  # 0x4: null/no-data subtypes
        return None
    body = frame.body
    if len(body) < 8 + 20 + 8 or body[:8] != _SNAP_IPV4:
        return None
    ip = body[8:]
    if ip[0] >> 4 != 4:
        return None
    ihl = (ip[0] & 0xF) * 4
    if ihl < 20 or ip[9] != 17 or len(ip) < ihl + 8:
        return None
    (frag,) = struct.unpack_from(">H", ip, 6)
    if frag & 0x1FFF:  # a non-first fragment has no UDP header
        return None
    src_port, dst_port, udp_len = struct.unpack_from(">HHH", ip, ihl)
    payload = ip[ihl + 8 : ihl + max(udp_len, 8)]
    src = ".".join(str(x) for x in ip[12:16])
    dst = ".".join(str(x) for x in ip[16:20])
    return Udp(src, dst, src_port, dst_port, payload)
