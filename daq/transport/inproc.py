"""`inproc://NAME`: connections to a simulated device served in this process (python-can's
virtual bus, for byte pipes).

A simulator calls `listen(NAME, clock)` and accepts connections from the returned listener;
`open_transport("inproc://NAME")` connects to it and gets a `LoopTransport` end whose waits are
the listener's clock (virtual time when the world is simulated in one process). Each connection
is a fresh pipe, as a TCP connection is, so a driver's reconnect reaches the device again.
"""

from __future__ import annotations

import itertools
import threading
from typing import Any

from daq.clock import Clock
from daq.transport.base import Transport, TransportError
from daq.transport.loop import LoopTransport

_registry: dict[str, InprocListener] = {}
_registry_lock = threading.Lock()
_names = itertools.count(1)


class InprocListener:
    """Pending connections of one in-process endpoint; server ends wake `cond`."""

    def __init__(self, name: str, clock: Clock) -> None:
        self.name = name
        self.clock = clock
        self.cond = clock.condition()
        self.url = f"inproc://{name}"
        self._pending: list[LoopTransport] = []
        self.closed = False

    def connect(self) -> LoopTransport:
        """A new connection: the client end; the server end waits in `accept()`."""
        with self.cond:
            if self.closed:
                raise TransportError(f"{self.url}: nobody listens there any more")
            client, server = LoopTransport.pair(self.url, clock=self.clock, cond_b=self.cond)
            self._pending.append(server)
            self.cond.notify_all()
        return client

    def has_pending(self) -> bool:
        return bool(self._pending)

    def accept(self) -> LoopTransport | None:
        """The oldest pending server end, or None (does not wait: wait on `cond`)."""
        with self.cond:
            return self._pending.pop(0) if self._pending else None

    def close(self) -> None:
        with _registry_lock:
            if _registry.get(self.name) is self:
                del _registry[self.name]
        with self.cond:
            self.closed = True
            for end in self._pending:
                end.close()
            self._pending.clear()
            self.cond.notify_all()


class _LineListener(InprocListener):
    """A serial line: one fixed pipe whose device end exists before anybody connects."""

    def __init__(self, name: str, clock: Clock) -> None:
        super().__init__(name, clock)
        self._client, self.device_end = LoopTransport.pair(self.url, clock=clock)
        self._taken = False

    def connect(self) -> LoopTransport:
        with self.cond:
            if self.closed or self._taken:
                raise TransportError(f"{self.url}: the line is already open (one reader at a time)")
            self._taken = True
        return self._client


def _register(name: str | None, prefix: str, make: type[InprocListener], clock: Clock) -> Any:
    """Make and register a listener under `name` (None: `prefix-N`, unique in this process)."""
    with _registry_lock:
        if name is None:
            name = f"{prefix}-{next(_names)}"
        if name in _registry:
            raise TransportError(f"inproc://{name} is already served in this process")
        listener = make(name, clock)
        _registry[name] = listener
    return listener


def serial_line(clock: Clock, name: str | None = None) -> tuple[str, LoopTransport, InprocListener]:
    """A device's serial line in this process: (URL a reader opens, the device's end, its
    listener to close when done)."""
    listener = _register(name, "line", _LineListener, clock)
    return listener.url, listener.device_end, listener


def listen(name: str | None, clock: Clock) -> InprocListener:
    """Register an endpoint (`name` None: a new unique one) on `clock`."""
    listener = _register(name, "sim", InprocListener, clock)
    assert isinstance(listener, InprocListener)
    return listener


def connect(name: str) -> Any:
    """Connect to `inproc://name`; TransportError when nobody serves it in this process."""
    with _registry_lock:
        listener = _registry.get(name)
    if listener is None:
        raise TransportError(f"inproc://{name}: no simulated device of that name in this process "
                             f"(inproc:// reaches only devices simulated in the same process)")
    return listener.connect()


def open_url(url: str, target: str, options: dict[str, str]) -> Transport:
    """`inproc://NAME` (registered in `daq.transport.TRANSPORTS`)."""
    transport: Transport = connect(target)
    return transport
