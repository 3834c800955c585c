"""A transport wrapper that appends every chunk written and read to a wire log."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import IO

from daq.clock import Clock, RealClock
from daq.transport.base import Transport
from daq.transport.wirelog import C2R, R2C, format_chunk


class RecordingTransport:
    """Passes everything through to `inner` and logs each chunk with its time (wire-log format).

    Times count from the first chunk (s, 3 decimals). Each line is flushed as it is written,
    so a crash loses at most the line being written.
    """

    def __init__(self, inner: Transport, path: str | Path, *, clock: Clock | None = None) -> None:
        self.inner = inner
        self.url = inner.url
        self.is_serial = inner.is_serial
        self.path = Path(path)
        self._clock = clock or RealClock()
        self._file: IO[str] = self.path.open("a", encoding="ascii")
        self._lock = threading.Lock()
        self._t0: float | None = None

    @property
    def baud(self) -> int | None:
        return getattr(self.inner, "baud", None)

    def _log(self, direction: str, data: bytes) -> None:
        with self._lock:
            now = self._clock.now()
            if self._t0 is None:
                self._t0 = now
            if not self._file.closed:
                self._file.write(format_chunk(now - self._t0, direction, data) + "\n")
                self._file.flush()

    def write(self, data: bytes) -> None:
        self.inner.write(data)
        self._log(C2R, bytes(data))

    def read(self, max_bytes: int = 4096, timeout_s: float | None = 0.1) -> bytes:
        data = self.inner.read(max_bytes, timeout_s)
        if data:
            self._log(R2C, data)
        return data

    def set_baud(self, baud: int) -> None:
        self.inner.set_baud(baud)

    def close(self) -> None:
        try:
            self.inner.close()
        finally:
            with self._lock:
                self._file.close()
