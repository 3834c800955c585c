"""Classic libpcap files (both byte orders, micro- and nanosecond stamps): read and write (sans-IO).

Layout (https://www.ietf.org/archive/id/draft-ietf-opsawg-pcap-03.html): a 24-byte file header
(magic, version 2.4, thiszone, sigfigs, snaplen, linktype) then records of a 16-byte header
(ts_sec, ts_frac, caplen, origlen) and `caplen` bytes. The link type is the low 16 bits of its
field; the upper bits carry FCS information. Times are seconds since the epoch (float).
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass

from daq.errors import DataError

LINKTYPE_IEEE802_11_RADIOTAP = 127

_MAGICS = {
    b"\xd4\xc3\xb2\xa1": ("<", 1e-6),
    b"\xa1\xb2\xc3\xd4": (">", 1e-6),
    b"\x4d\x3c\xb2\xa1": ("<", 1e-9),
    b"\xa1\xb2\x3c\x4d": (">", 1e-9),
}


class PcapError(DataError, ValueError):
    """A pcap file that is not one, or is truncated; the message names the offset."""


@dataclass(frozen=True)
class PcapHeader:
    byte_order: str  # "<" or ">"
    ts_resolution_s: float
    version: tuple[int, int]
    snaplen: int
    linktype: int


@dataclass(frozen=True)
class PcapRecord:
    index: int  # 1-based frame number, as tcpdump -# prints it
    t_s: float
    orig_len: int
    data: bytes

    @property
    def truncated(self) -> bool:
        return len(self.data) < self.orig_len


def parse_pcap_header(buf: bytes) -> PcapHeader:
    """Parse the 24-byte file header."""
    if len(buf) < 24:
        raise PcapError(f"pcap file header truncated: {len(buf)} of 24 bytes")
    magic = bytes(buf[:4])
    if magic not in _MAGICS:
        if magic == b"\x0a\x0d\x0d\x0a":
            raise PcapError("this is a pcapng file; convert it with `editcap -F pcap in.pcapng out.pcap`")
        raise PcapError(f"not a pcap file (magic {magic.hex()})")
    order, res = _MAGICS[magic]
    major, minor, _zone, _sigfigs, snaplen, link = struct.unpack_from(order + "HHiIII", buf, 4)
    return PcapHeader(order, res, (major, minor), snaplen, link & 0xFFFF)


def iter_pcap(buf: bytes) -> Iterator[PcapRecord]:
    """Yield the records of a whole pcap file in memory; a truncated record raises `PcapError`."""
    hdr = parse_pcap_header(buf)
    fmt = hdr.byte_order + "IIII"
    off = 24
    index = 0
    while off < len(buf):
        index += 1
        if off + 16 > len(buf):
            raise PcapError(f"pcap record {index} header truncated at byte offset {off}")
        sec, frac, caplen, origlen = struct.unpack_from(fmt, buf, off)
        off += 16
        if caplen > max(hdr.snaplen, 262144) or off + caplen > len(buf):
            raise PcapError(
                f"pcap record {index} at byte offset {off - 16} claims {caplen} bytes, "
                f"{len(buf) - off} remain (file truncated?)"
            )
        yield PcapRecord(index, sec + frac * hdr.ts_resolution_s, origlen, bytes(buf[off : off + caplen]))
        off += caplen


def pcap_file_header(linktype: int = LINKTYPE_IEEE802_11_RADIOTAP, snaplen: int = 65535) -> bytes:
    """A little-endian microsecond pcap file header."""
    return struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, snaplen, linktype)


def pcap_record(t_s: float, data: bytes, orig_len: int | None = None) -> bytes:
    """One little-endian microsecond pcap record."""
    sec = int(t_s)
    usec = int(round((t_s - sec) * 1e6))
    if usec >= 1_000_000:
        sec, usec = sec + 1, usec - 1_000_000
    return struct.pack("<IIII", sec, usec, len(data), len(data) if orig_len is None else orig_len) + data
