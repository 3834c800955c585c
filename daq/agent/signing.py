"""MAVLink 2 message signing: verification that cannot be poisoned, and outgoing timestamps.

pymavlink's own check updates a stream's timestamp *before* it compares the signature, so one
forged frame with a far-future timestamp would make every later genuine frame look replayed.
Here the signature is checked first and the timestamp recorded only for authentic frames.
Timestamps are in units of 10 µs since 2015-01-01 00:00:00 UTC (MAVLink signing spec).

Stream identity: every robot's traffic is signed on link id = the robot's MAVLink system id, in
both directions; the direction is the source system (the robot's id downlink, the supervisor's
uplink). The signature covers the link id, so a frame relayed from one robot's link to another
is authentic but on the wrong stream, and `accept` rejects it (`Verdict.WRONG_STREAM`).
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import json
import logging
import os
import struct
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

SIGNATURE_BLOCK_LEN = 13
MAVLINK_IFLAG_SIGNED = 0x01
EPOCH_2015_UNIX_S = 1420070400
TICKS_PER_S = 100_000
NEW_STREAM_WINDOW_TICKS = 60 * TICKS_PER_S  # a new stream may be at most one minute behind

log = logging.getLogger(__name__)


def signing_timestamp(unix_time_s: float) -> int:
    """MAVLink signing timestamp (10 µs ticks since 2015-01-01) for a UNIX time in seconds."""
    return int((unix_time_s - EPOCH_2015_UNIX_S) * TICKS_PER_S)


class Verdict(enum.Enum):
    """Outcome of checking one received frame."""

    OK = "ok"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad_signature"
    REPLAYED = "replayed"
    STALE_STREAM = "stale_stream"
    WRONG_STREAM = "wrong_stream"


def robot_link_id(system_id: int) -> int:
    """The signing link id of the robot with MAVLink `system_id` (1-254), both directions."""
    if not 1 <= system_id <= 254:
        raise ValueError(f"a robot's MAVLink system id is 1-254, got {system_id}")
    return system_id


def frame_stream(msgbuf: bytes) -> tuple[int, int, int]:
    """(link id, source system, source component) of a signed MAVLink 2 frame."""
    buf = bytes(msgbuf)
    return buf[-13], buf[5], buf[6]


@dataclass
class SignatureVerifier:
    """Checks signed MAVLink 2 frames against one shared key and rejects replays."""

    key: bytes
    stream_timestamps: dict[tuple[int, int, int], int] = field(default_factory=dict)
    counts: Counter[str] = field(default_factory=Counter)
    accept: Callable[[int, int], bool] | None = None
    """(link id, source system) -> whether an authentic frame is on a stream this end serves."""

    def check(self, msgbuf: bytes, *, now_unix_s: float) -> Verdict:
        """Verdict on one whole frame (header to signature) received at `now_unix_s`."""
        verdict = self._check(bytes(msgbuf), now_unix_s)
        self.counts[verdict.value] += 1
        return verdict

    def _check(self, buf: bytes, now_unix_s: float) -> Verdict:
        if len(buf) < 10 + 2 + SIGNATURE_BLOCK_LEN or buf[0] != 0xFD or not buf[2] & MAVLINK_IFLAG_SIGNED:
            return Verdict.UNSIGNED
        expected = hashlib.sha256(self.key + buf[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, buf[-6:]):
            return Verdict.BAD_SIGNATURE
        link_id = buf[-13]
        low, high = struct.unpack("<IH", buf[-12:-6])
        timestamp = low | (high << 32)
        src_system, src_component = buf[5], buf[6]
        if self.accept is not None and not self.accept(link_id, src_system):
            return Verdict.WRONG_STREAM
        stream = (link_id, src_system, src_component)
        last = self.stream_timestamps.get(stream)
        if last is not None:
            if timestamp <= last:
                return Verdict.REPLAYED
        elif timestamp + NEW_STREAM_WINDOW_TICKS < signing_timestamp(now_unix_s):
            return Verdict.STALE_STREAM
        self.stream_timestamps[stream] = timestamp
        return Verdict.OK


def save_stream_timestamps(verifier: SignatureVerifier, path: str | Path) -> None:
    """Write the last authentic timestamp of every stream (atomically), so that a restarted
    agent still rejects frames recorded before its restart."""
    path = Path(path)
    data = {f"{link},{system},{component}": ts
            for (link, system, component), ts in dict(verifier.stream_timestamps).items()}
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as handle:
        json.dump(data, handle)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def load_stream_timestamps(verifier: SignatureVerifier, path: str | Path) -> int:
    """Restore saved stream timestamps (a missing file is an empty history); returns the count."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return 0
    except (OSError, ValueError) as exc:
        raise ValueError(f"replay-protection state {path} is unreadable: {exc}; delete it to start afresh") from exc
    for key, ts in data.items():
        link, system, component = (int(v) for v in key.split(","))
        stream = (link, system, component)
        verifier.stream_timestamps[stream] = max(int(ts), verifier.stream_timestamps.get(stream, 0))
    return len(data)
