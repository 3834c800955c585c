"""A scripted robot for PyMeasure-style protocol tests: an exact list of (sent, reply) pairs."""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Iterable

from daq.clock import ManualClock
from daq.transport import TransportClosed, TransportError


class ScriptedTransport:
    """Checks every write against the next expected packet and queues its scripted reply.

    `ignore` lists packets accepted at any time without consuming the script (e.g. PULSE)
    unless they are the next expected packet.
    With `idle_clock`, an empty read in the main thread advances that ManualClock by the read
    timeout, so the handshake's waits pass as they would in real time.
    """

    is_serial = False

    def __init__(self, script: Iterable[tuple[bytes, bytes]], *, ignore: Iterable[bytes] = (),
                 idle_clock: ManualClock | None = None, url: str = "scripted://robot") -> None:
        self.url = url
        self.script = deque(script)
        self.ignore = set(ignore)
        self.idle_clock = idle_clock
        self.written: list[bytes] = []
        self.errors: list[str] = []
        self._rx = bytearray()
        self._cond = threading.Condition()
        self._closed = False

    def push(self, data: bytes) -> None:
        """Unsolicited bytes from the robot."""
        with self._cond:
            self._rx += data
            self._cond.notify_all()

    def write(self, data: bytes) -> None:
        data = bytes(data)
        if self._closed:
            raise TransportClosed(f"{self.url}: closed")
        self.written.append(data)
        if data in self.ignore and (not self.script or self.script[0][0] != data):
            return
        if not self.script:
            self.errors.append(f"unexpected write {data.hex(' ')} after the script ended")
            raise TransportError(self.errors[-1])
        expected, reply = self.script.popleft()
        if data != expected:
            self.errors.append(f"wrote {data.hex(' ')}, script expected {expected.hex(' ')}")
            raise TransportError(self.errors[-1])
        self.push(reply)

    def read(self, max_bytes: int = 4096, timeout_s: float | None = 0.1) -> bytes:
        with self._cond:
            if not self._rx and not self._closed:
                self._cond.wait(timeout_s if self.idle_clock is None else min(timeout_s or 0.01, 0.001))
            if self._closed:
                raise TransportClosed(f"{self.url}: closed")
            if not self._rx:
                # only the caller's thread (the handshake) lets time pass; the driver's
                # reader thread must not race the clock ahead once connected
                if self.idle_clock is not None and timeout_s and \
                        threading.current_thread() is threading.main_thread():
                    self.idle_clock.advance(timeout_s)
                return b""
            out = bytes(self._rx[:max_bytes])
            del self._rx[:max_bytes]
            return out

    def set_baud(self, baud: int) -> None:
        raise TransportError("scripted transport has no baud")

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def assert_done(self) -> None:
        assert not self.errors, self.errors
        assert not self.script, f"{len(self.script)} scripted packets never sent, next: " \
                                f"{self.script[0][0].hex(' ')}"
