"""In-process byte pipes: `loop://` echoes writes back (as pyserial's loop://); `pair()` connects two
ends. Waits are waits of the clock the pipe is made with, so a driver and a simulated device on a
`VirtualClock` exchange bytes on virtual time."""

from __future__ import annotations

from typing import Any

from daq.clock import Clock, RealClock
from daq.transport.base import TransportClosed, TransportError


class _Buffer:
    """A byte FIFO with a clock condition; `closed` means the writer side went away."""

    def __init__(self, clock: Clock, cond: Any = None) -> None:
        self.data = bytearray()
        self.cond = cond if cond is not None else clock.condition()
        self.closed = False


class LoopTransport:
    """An in-memory transport: what is written to it is read from `rx` of its peer."""

    is_serial = False

    def __init__(self, url: str = "loop://", *, rx: _Buffer | None = None,
                 tx: _Buffer | None = None, clock: Clock | None = None) -> None:
        self.url = url
        self.clock: Clock = clock if clock is not None else RealClock()
        self._rx = rx if rx is not None else _Buffer(self.clock)
        self._tx = tx if tx is not None else self._rx
        self._closed = False

    @classmethod
    def pair(cls, url: str = "loop://pair", *, clock: Clock | None = None,
             cond_b: Any = None) -> tuple[LoopTransport, LoopTransport]:
        """Two connected ends: bytes written to one are read from the other. `cond_b` is the
        condition end b's reads wait on (a server multiplexing its links passes one of its own)."""
        clock = clock if clock is not None else RealClock()
        a_to_b, b_to_a = _Buffer(clock, cond_b), _Buffer(clock)
        return (cls(url, rx=b_to_a, tx=a_to_b, clock=clock),
                cls(url, rx=a_to_b, tx=b_to_a, clock=clock))

    @property
    def closed(self) -> bool:
        return self._closed

    def readable(self) -> bool:
        """True when a read would return at once (bytes waiting, or the link closed)."""
        return bool(self._rx.data) or self._closed or self._rx.closed

    def write(self, data: bytes) -> None:
        if self._closed:
            raise TransportClosed(f"{self.url}: transport is closed")
        with self._tx.cond:
            if self._tx.closed and self._tx is not self._rx:
                raise TransportClosed(f"{self.url}: peer closed")
            self._tx.data += bytes(data)
            self._tx.cond.notify_all()

    def read(self, max_bytes: int = 4096, timeout_s: float | None = 0.1) -> bytes:
        """Up to `max_bytes`; b"" after `timeout_s` clock seconds (None: block)."""
        if max_bytes <= 0:
            raise TransportError(f"{self.url}: max_bytes must be > 0, got {max_bytes}")
        with self._rx.cond:
            if not self.readable():
                self._rx.cond.wait_for(self.readable, timeout_s)
            if self._closed:
                raise TransportClosed(f"{self.url}: transport is closed")
            if not self._rx.data:
                if self._rx.closed:
                    raise TransportClosed(f"{self.url}: peer closed")
                return b""
            chunk = bytes(self._rx.data[:max_bytes])
            del self._rx.data[:max_bytes]
            return chunk

    def set_baud(self, baud: int) -> None:
        raise TransportError(f"{self.url}: an in-process loop has no baud rate (asked for {baud})")

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for buf in (self._rx, self._tx):
            with buf.cond:
                if buf is self._tx:
                    buf.closed = True
                buf.cond.notify_all()


def open_url(url: str, target: str, options: dict[str, str]) -> LoopTransport:
    """`loop://` (registered in `daq.transport.TRANSPORTS`)."""
    return LoopTransport(url)
