"""`replay:FILE`: play back the device side (R2C) of a wire log; check writes against its C2R side."""

from __future__ import annotations

import threading
from pathlib import Path

from daq.clock import Clock, RealClock
from daq.transport.base import TransportClosed, TransportError
from daq.transport.wirelog import C2R, R2C, WireLogError, read_wire_log

# How far ahead in the recorded C2R sequence a write may match (commands the host skipped).
_LOOKAHEAD = 4


class ReplayTransport:
    """Delivers the recorded R2C chunks at their recorded times (scaled by `speed`).

    The replay clock starts at the first read or write. `speed` 0 delivers everything at
    once. Writes are compared, in order, with the recorded C2R chunks: matches advance the
    cursor, others are counted in `mismatches` (or raise `TransportError` when `strict`).
    After the last R2C chunk has been read, reads raise `TransportClosed` (end of log).
    """

    is_serial = False

    def __init__(self, path: str | Path, *, speed: float = 1.0, strict: bool = False,
                 clock: Clock | None = None, url: str | None = None) -> None:
        if speed < 0:
            raise TransportError(f"replay speed must be >= 0, got {speed}")
        self.path = Path(path)
        self.url = url or f"replay:{self.path}"
        chunks = read_wire_log(self.path)
        if not chunks:
            raise TransportError(f"{self.url}: the wire log is empty")
        self._rx = [c for c in chunks if c.direction == R2C]
        self._expected = [c.data for c in chunks if c.direction == C2R]
        self.speed = float(speed)
        self.strict = strict
        self._clock = clock or RealClock()
        self._t0: float | None = None
        self._next_rx = 0
        self._pending = bytearray()
        self._cursor = 0
        self.written: list[bytes] = []
        self.mismatches: list[tuple[int, bytes | None, bytes]] = []
        self._closed = False
        self._lock = threading.Lock()
        self._wake = self._clock.event()

    def _elapsed_log_s(self) -> float:
        now = self._clock.now()
        if self._t0 is None:
            self._t0 = now
        if self.speed == 0:
            return float("inf")
        return (now - self._t0) * self.speed

    def _release_due(self) -> float | None:
        """Move due chunks to the pending buffer; clock seconds until the next one (None: none left)."""
        elapsed = self._elapsed_log_s()
        while self._next_rx < len(self._rx) and self._rx[self._next_rx].t_s <= elapsed:
            self._pending += self._rx[self._next_rx].data
            self._next_rx += 1
        if self._next_rx >= len(self._rx):
            return None
        wait_log_s = self._rx[self._next_rx].t_s - elapsed
        return wait_log_s / self.speed

    def write(self, data: bytes) -> None:
        if self._closed:
            raise TransportClosed(f"{self.url}: transport is closed")
        data = bytes(data)
        with self._lock:
            self._elapsed_log_s()
            self.written.append(data)
            window = self._expected[self._cursor:self._cursor + _LOOKAHEAD]
            if data in window:
                self._cursor += window.index(data) + 1
                return
            expected = self._expected[self._cursor] if self._cursor < len(self._expected) else None
            self.mismatches.append((len(self.written) - 1, expected, data))
        if self.strict:
            want = expected.hex(" ") if expected is not None else "nothing (log ended)"
            raise TransportError(f"{self.url}: write #{len(self.written)} was {data.hex(' ')}, "
                                 f"the log has {want}")

    def read(self, max_bytes: int = 4096, timeout_s: float | None = 0.1) -> bytes:
        if self._closed:
            raise TransportClosed(f"{self.url}: transport is closed")
        with self._lock:
            wait_s = self._release_due()
            if not self._pending and wait_s is None:
                raise TransportClosed(f"{self.url}: end of the wire log")
        if wait_s is not None and not self._pending:
            # timeout_s is real seconds, as for every transport
            limit = wait_s if timeout_s is None else min(wait_s, self._clock.from_real_s(timeout_s))
            self._wake.wait(max(limit, 0.0))
            with self._lock:
                self._release_due()
        with self._lock:
            if self._closed:
                raise TransportClosed(f"{self.url}: transport is closed")
            chunk = bytes(self._pending[:max_bytes])
            del self._pending[:max_bytes]
            return chunk

    @property
    def finished(self) -> bool:
        """True once every recorded R2C chunk has been read."""
        return self._next_rx >= len(self._rx) and not self._pending

    def set_baud(self, baud: int) -> None:
        raise TransportError(f"{self.url}: a replayed log has no baud rate (asked for {baud})")

    def close(self) -> None:
        self._closed = True
        self._wake.set()


def open_url(url: str, target: str, options: dict[str, str]) -> ReplayTransport:
    """`replay:FILE[?speed=1&strict=0]` (registered in `daq.transport.TRANSPORTS`)."""
    try:
        speed = float(options.get("speed", "1"))
    except ValueError:
        raise TransportError(f"{url}: speed must be a number, got {options['speed']!r}") from None
    strict = options.get("strict", "0").lower() in ("1", "true", "yes")
    try:
        return ReplayTransport(target, speed=speed, strict=strict, url=url)
    except WireLogError as exc:
        raise TransportError(f"{url}: {exc}") from exc
