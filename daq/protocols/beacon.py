"""The TX beacon's UDP payload (sans-IO).

Little-endian, fixed length (default 100 bytes): magic `RSB1` (4 B), version u8 (1), tx_id u8,
reserved u16, seq u32, tx_time_ns u64 (CLOCK_REALTIME), then the TX pose x_mm i32, y_mm i32,
heading_cdeg i16 (centidegrees), pose_valid u8; zero padding to the configured length.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from daq.errors import DataError

MAGIC = b"RSB1"
VERSION = 1
_HEAD = struct.Struct("<4sBBHIQ")  # 20 bytes
_POSE = struct.Struct("<iihB")  # 11 bytes
MIN_LENGTH = _HEAD.size + _POSE.size
DEFAULT_LENGTH = 100


class BeaconFormatError(DataError, ValueError):
    """A payload that is not one of our beacons (wrong magic, version or length)."""


@dataclass(frozen=True)
class Beacon:
    """One beacon: who sent it, its sequence number, when (ns since epoch) and from where."""

    tx_id: int
    seq: int
    tx_time_ns: int
    x_mm: int = 0
    y_mm: int = 0
    heading_cdeg: int = 0
    pose_valid: bool = False

    @property
    def tx_xy_m(self) -> tuple[float, float] | None:
        return (self.x_mm / 1000.0, self.y_mm / 1000.0) if self.pose_valid else None


def encode_beacon(beacon: Beacon, length: int = DEFAULT_LENGTH) -> bytes:
    """The payload bytes of `beacon`, zero-padded to `length` (at least 31)."""
    if length < MIN_LENGTH:
        raise BeaconFormatError(f"beacon length {length} < minimum {MIN_LENGTH} bytes")
    if not 0 <= beacon.tx_id <= 255:
        raise BeaconFormatError(f"tx_id {beacon.tx_id} does not fit in a byte (0..255)")
    head = _HEAD.pack(MAGIC, VERSION, beacon.tx_id, 0, beacon.seq & 0xFFFFFFFF, beacon.tx_time_ns)
    pose = _POSE.pack(beacon.x_mm, beacon.y_mm, beacon.heading_cdeg, 1 if beacon.pose_valid else 0)
    return (head + pose).ljust(length, b"\0")


def decode_beacon(payload: bytes) -> Beacon:
    """Decode a beacon payload; raise `BeaconFormatError` if it is not one."""
    payload = bytes(payload)
    if len(payload) < _HEAD.size:
        raise BeaconFormatError(f"beacon payload truncated: {len(payload)} bytes, need {_HEAD.size}")
    magic, version, tx_id, _res, seq, t_ns = _HEAD.unpack_from(payload)
    if magic != MAGIC:
        raise BeaconFormatError(f"not a beacon: magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise BeaconFormatError(f"beacon version {version} unsupported (expected {VERSION})")
    if len(payload) >= MIN_LENGTH:
        x, y, h, valid = _POSE.unpack_from(payload, _HEAD.size)
        return Beacon(tx_id, seq, t_ns, x, y, h, bool(valid))
    return Beacon(tx_id, seq, t_ns)


def is_beacon(payload: bytes) -> bool:
    return len(payload) >= _HEAD.size and payload[:4] == MAGIC
