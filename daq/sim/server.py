"""Serve a byte-oriented device model on a TCP port, a pseudo-terminal or an in-process endpoint
(`inproc://`, on the server's clock: virtual time when the world is simulated in one process),
in a background thread.

A model sees bytes in and returns bytes out; the server owns the socket/pty, the timing loop and
client turnover. TCP accepts one client at a time and a new one after the previous leaves; a pty
behaves like a serial line: device state survives the client closing the slave side, and bytes
sent while nobody has the slave open are lost, as on a cable with no listener.
"""

from __future__ import annotations

import errno
import logging
import os
import select
import socket
import threading
import time
import tty
from collections.abc import Callable
from types import TracebackType
from typing import Any, Protocol, Self

from daq.clock import Clock, RealClock
from daq.errors import DeviceError
from daq.transport.base import TransportError

log = logging.getLogger(__name__)

__all__ = ["ByteModel", "ByteModelServer", "ServerError"]

_IDLE_POLL_S = 0.02  # real seconds between checks when nothing is due (no client, pty closed)
_MAX_WAIT_S = 0.05  # longest real-time select wait, so stop() is honoured promptly
_MAX_TX_BACKLOG = 64 * 1024  # bytes queued for a client that does not read; beyond: dropped
TAKEOVER_IDLE_S = 2.0  # clock s: a TCP client silent this long gives way to one waiting to connect


class ServerError(DeviceError, RuntimeError):
    """The simulator server could not start or was used wrongly."""


class ByteModel(Protocol):
    """What a served model provides. Times are model (simulated) seconds from the server clock."""

    def on_connect(self, now_s: float, *, persistent_link: bool) -> list[bytes]:
        """A client connected (TCP accept, or a pty slave opened); ``persistent_link`` is True on
        a pty, where the device cannot tell one client from the next."""
        ...

    def on_disconnect(self, now_s: float, *, persistent_link: bool) -> None:
        """The client left; ``persistent_link`` is True on a pty (state should survive)."""
        ...

    def on_bytes(self, data: bytes, now_s: float) -> list[bytes]:
        """Bytes from the client; returns bytes to send back at once."""
        ...

    def poll(self, now_s: float) -> list[bytes]:
        """Periodic output due at ``now_s`` (e.g. status packets)."""
        ...

    def next_due_s(self) -> float | None:
        """Model time at which poll() next has something to do, or None."""
        ...

    @property
    def exit_code(self) -> int | None:
        """Set when the client asked the simulator to exit."""
        ...

    @property
    def drop_client(self) -> bool:
        """True when the model wants the current client disconnected (checked after each call;
        the model should clear it in on_disconnect)."""
        ...


class ByteModelServer:
    """Serve one ByteModel over TCP or a pty from a background thread (one link at a time).

    Like a robot's one serial port, the model has one link; over TCP further clients wait in
    the listen backlog, and one of them takes the link over once the current client has sent
    nothing for `TAKEOVER_IDLE_S` (an idle or half-dead connection never locks others out).

    Use ``serve_tcp()`` or ``serve_pty()``, then ``stop()`` (or the context manager). All model
    calls happen on the server thread under ``lock``; hold it to read model state consistently.
    """

    def __init__(self, model: ByteModel, *, clock: Clock | None = None, name: str = "sim") -> None:
        self.model = model
        self.clock: Clock = clock if clock is not None else RealClock()
        self.name = name
        self.lock = threading.RLock()
        self.address: tuple[str, int] | None = None
        self.pty_path: str | None = None
        self.clients_served = 0
        self.error: BaseException | None = None
        self._stop = self.clock.event()
        self._done = self.clock.event()
        self._thread: threading.Thread | None = None
        self._listen: socket.socket | None = None
        self._client: socket.socket | None = None
        self._master: int | None = None
        self._pty_listener = False
        self._tx = bytearray()
        self._listener: Any = None
        self.inproc_url: str | None = None
        self.bytes_dropped = 0  # output lost because the client did not read (overrun)
        self.takeovers = 0  # idle TCP clients replaced by a waiting one
        self._last_rx_s = 0.0

    # ------------------------------------------------------------------ public

    def serve_tcp(self, host: str = "127.0.0.1", port: int = 0) -> tuple[str, int]:
        """Listen on host:port (0 = a free port) and return the bound address."""
        self._check_unused()
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            sock.close()
            raise ServerError(f"{self.name}: cannot listen on {host}:{port}: {exc}") from exc
        sock.listen(8)
        sock.setblocking(False)
        self._listen = sock
        bound = sock.getsockname()
        self.address = (bound[0], bound[1])
        self._start(self._run_tcp)
        return self.address

    def serve_pty(self) -> str:
        """Create a pseudo-terminal (raw mode) and return the slave device path to open."""
        self._check_unused()
        master, slave = os.openpty()
        tty.setraw(slave)
        self.pty_path = os.ttyname(slave)
        os.close(slave)  # the client opens it; we never hold the slave side
        os.set_blocking(master, False)
        self._master = master
        self._start(self._run_pty)
        return self.pty_path

    def serve_inproc(self, name: str | None = None) -> str:
        """Serve `inproc://NAME` (None: a new unique name) on this server's clock; returns the URL.

        Like TCP: one client at a time, each connection a fresh link."""
        from daq.transport.inproc import listen

        self._check_unused()
        self._listener = listen(name, self.clock)
        self.inproc_url = self._listener.url
        self._start(self._run_inproc)
        return self.inproc_url

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop serving and release the socket/pty (idempotent)."""
        self._stop.set()
        listener = self._listener
        if listener is not None:
            with listener.cond:
                listener.cond.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        self._close_all()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the server stops (SIM_EXIT, stop(), or an error); True if it stopped."""
        return self._done.wait(timeout_s)

    @property
    def running(self) -> bool:
        return self._thread is not None and not self._done.is_set()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    # ------------------------------------------------------------------ internals

    def _check_unused(self) -> None:
        if self._thread is not None:
            raise ServerError(f"{self.name}: this server is already serving; create another")

    def _start(self, target: Callable[[], object]) -> None:
        self._thread = self.clock.thread(self._guard, args=(target,), name=f"{self.name}-server")
        self._thread.start()

    def _guard(self, target: Callable[[], object]) -> None:
        try:
            target()
        except BaseException as exc:  # noqa: BLE001  (reported through .error, never lost)
            self.error = exc
            log.error("%s: the simulator stopped on an error", self.name, exc_info=exc)
        finally:
            self._done.set()
            self._close_all()

    def _close_all(self) -> None:
        for sock in (self._client, self._listen):
            if sock is not None:
                try:
                    sock.close()
                except OSError:
                    pass
        self._client = self._listen = None
        if self._listener is not None:
            self._listener.close()
        if self._master is not None:
            try:
                os.close(self._master)
            except OSError:
                pass
            self._master = None

    def _now(self) -> float:
        return self.clock.now()

    def _until_due_s(self) -> float | None:
        """Clock seconds until the model's next due time (>= 0), or None."""
        with self.lock:
            due = self.model.next_due_s()
        return None if due is None else max(due - self._now(), 0.0)

    def _wait_s(self) -> float:
        """Real seconds until the model's next due time, bounded for select() (real links)."""
        until = self._until_due_s()
        if until is None:
            return _IDLE_POLL_S
        return min(self.clock.real_s(until), _MAX_WAIT_S)

    def _exit_requested(self) -> bool:
        return self._stop.is_set() or self.model.exit_code is not None

    # TCP ---------------------------------------------------------------

    def _run_tcp(self) -> None:
        assert self._listen is not None
        while not self._exit_requested():
            if self._client is None:
                readable, _, _ = select.select([self._listen], [], [], _MAX_WAIT_S)
                with self.lock:
                    self.model.poll(self._now())  # keep the model's time moving; no one to send to
                if not readable:
                    continue
                try:
                    client, _addr = self._listen.accept()
                except (BlockingIOError, InterruptedError):
                    continue
                except OSError as exc:  # aborted before accept, EMFILE: the listener stays
                    log.warning("%s: accept failed: %s", self.name, exc)
                    continue
                try:
                    client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    client.setblocking(False)
                except OSError as exc:  # reset between accept and here
                    log.info("%s: a client vanished as it connected: %s", self.name, exc)
                    client.close()
                    continue
                self._client = client
                self._tx.clear()
                self._last_rx_s = self._now()
                self.clients_served += 1
                with self.lock:
                    out = self.model.on_connect(self._now(), persistent_link=False)
                self._send_tcp(out)
                continue
            wlist = [self._client] if self._tx else []
            idle = self._now() - self._last_rx_s >= TAKEOVER_IDLE_S
            rlist = [self._client, self._listen] if idle else [self._client]
            readable, writable, _ = select.select(rlist, wlist, [], self._wait_s())
            if self._listen in readable and self._client not in readable:
                self.takeovers += 1  # someone waits and ours has gone quiet: hand the link over
                self._drop_tcp_client()
                continue
            if writable:
                self._flush_tcp()
                if self._client is None:
                    continue
            if readable:
                try:
                    data = self._client.recv(4096)
                except BlockingIOError:
                    continue
                except OSError:
                    data = b""
                if not data:
                    self._drop_tcp_client()
                    continue
                self._last_rx_s = self._now()
                with self.lock:
                    out = self.model.on_bytes(data, self._now())
                self._send_tcp(out)
            with self.lock:
                out = self.model.poll(self._now())
            self._send_tcp(out)
            if self._client is not None and self.model.drop_client:
                self._drop_tcp_client()

    def _send_tcp(self, frames: list[bytes]) -> None:
        """Queue frames and send what the socket takes now; never block on a slow client."""
        if not frames or self._client is None:
            return
        for f in frames:
            self._tx += f
        if len(self._tx) > _MAX_TX_BACKLOG:  # the client stopped reading: lose the oldest
            excess = len(self._tx) - _MAX_TX_BACKLOG
            del self._tx[:excess]
            self.bytes_dropped += excess
        self._flush_tcp()

    def _flush_tcp(self) -> None:
        if self._client is None or not self._tx:
            return
        try:
            sent = self._client.send(self._tx)
        except BlockingIOError:
            return
        except OSError:
            self._drop_tcp_client()
            return
        del self._tx[:sent]

    def _drop_tcp_client(self) -> None:
        if self._client is None:
            return
        try:
            self._client.close()
        except OSError:
            pass
        self._client = None
        self._tx.clear()
        with self.lock:
            self.model.on_disconnect(self._now(), persistent_link=False)

    # in-process --------------------------------------------------------

    def _run_inproc(self) -> None:
        listener = self._listener
        assert listener is not None
        client: Any = None

        def woken() -> bool:
            return (self._stop.is_set() or listener.has_pending()
                    or (client is not None and client.readable()))

        while not self._exit_requested():
            with listener.cond:
                if not woken():
                    listener.cond.wait_for(woken, self._until_due_s())
            if self._stop.is_set():
                break
            newcomer = listener.accept()
            if newcomer is not None:
                if client is not None:  # one link at a time: the new one replaces the old
                    client.close()
                    with self.lock:
                        self.model.on_disconnect(self._now(), persistent_link=False)
                client = newcomer
                self.clients_served += 1
                with self.lock:
                    out = self.model.on_connect(self._now(), persistent_link=False)
                client = self._send_inproc(client, out)
            if client is not None and client.readable():
                try:
                    data = client.read(4096, timeout_s=0.0)
                except TransportError:
                    data = b""
                if not data:
                    self._drop_inproc(client)
                    client = None
                else:
                    with self.lock:
                        out = self.model.on_bytes(data, self._now())
                    client = self._send_inproc(client, out)
            with self.lock:
                out = self.model.poll(self._now())
            client = self._send_inproc(client, out)
            if client is not None and self.model.drop_client:
                self._drop_inproc(client)
                client = None
        if client is not None:
            client.close()

    def _send_inproc(self, client: Any, frames: list[bytes]) -> Any:
        if client is None or not frames:
            return client
        try:
            client.write(b"".join(frames))
        except TransportError:
            return self._drop_inproc(client)
        return client

    def _drop_inproc(self, client: Any) -> None:
        client.close()
        with self.lock:
            self.model.on_disconnect(self._now(), persistent_link=False)

    # pty ---------------------------------------------------------------

    def _run_pty(self) -> None:
        assert self._master is not None
        master = self._master
        while not self._exit_requested():
            wait = self._wait_s() if self._pty_listener else _IDLE_POLL_S
            readable, _, _ = select.select([master], [], [], wait)
            if readable or not self._pty_listener:
                self._read_pty(master)
            with self.lock:
                out = self.model.poll(self._now())
            self._write_pty(master, out)
            if self.model.drop_client:
                with self.lock:
                    self.model.on_disconnect(self._now(), persistent_link=True)

    def _read_pty(self, master: int) -> None:
        try:
            data = os.read(master, 4096)
        except BlockingIOError:
            self._set_listener(True)
            return
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            # EIO: nobody has the slave open. Lose output, as a cable with no listener would.
            if self._pty_listener:
                self._set_listener(False)
            time.sleep(_IDLE_POLL_S)
            return
        self._set_listener(True)
        if data:
            with self.lock:
                out = self.model.on_bytes(data, self._now())
            self._write_pty(master, out)

    def _set_listener(self, present: bool) -> None:
        if present == self._pty_listener:
            return
        self._pty_listener = present
        with self.lock:
            if present:
                self.clients_served += 1
                out = self.model.on_connect(self._now(), persistent_link=True)
            else:
                self.model.on_disconnect(self._now(), persistent_link=True)
                out = []
        if out and self._master is not None:
            self._write_pty(self._master, out)

    def _write_pty(self, master: int, frames: list[bytes]) -> None:
        if not frames or not self._pty_listener:
            return
        data = memoryview(b"".join(frames))
        while data:
            try:
                n = os.write(master, data)
            except BlockingIOError:
                return  # the client is not reading: drop, as a UART overrun would
            except OSError as exc:
                if exc.errno != errno.EIO:
                    raise
                self._set_listener(False)
                return
            data = data[n:]
