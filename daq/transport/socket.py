"""TCP client sockets (`socket://host:port`): MobileSim/AMRISim, our simulator, Ethernet bridges."""

from __future__ import annotations

import select
import socket as _socket
import threading

from daq.transport.base import TransportClosed, TransportError

CONNECT_TIMEOUT_S = 5.0


class SocketTransport:
    """A connected TCP socket with Nagle off (commands are small and latency matters)."""

    is_serial = False

    def __init__(self, host: str, port: int, *, connect_timeout_s: float = CONNECT_TIMEOUT_S,
                 url: str | None = None) -> None:
        self.url = url or f"socket://{host}:{port}"
        try:
            sock = _socket.create_connection((host, port), timeout=connect_timeout_s)
        except OSError as exc:
            raise TransportError(f"cannot connect to {self.url}: {exc}") from exc
        self._init_socket(sock)

    @classmethod
    def from_socket(cls, sock: _socket.socket, url: str) -> SocketTransport:
        """Wrap an already connected socket (e.g. one accepted by a server)."""
        self = cls.__new__(cls)
        self.url = url
        self._init_socket(sock)
        return self

    def _init_socket(self, sock: _socket.socket) -> None:
        sock.setblocking(True)
        sock.settimeout(None)
        try:
            sock.setsockopt(_socket.IPPROTO_TCP, _socket.TCP_NODELAY, 1)
        except OSError:
            pass
        self._sock = sock
        self._closed = False
        self._write_lock = threading.Lock()
        self._read_lock = threading.Lock()

    def fileno(self) -> int:
        return self._sock.fileno()

    def write(self, data: bytes) -> None:
        if self._closed:
            raise TransportClosed(f"{self.url}: transport is closed")
        with self._write_lock:
            try:
                self._sock.sendall(bytes(data))
            except (BrokenPipeError, ConnectionResetError) as exc:
                raise TransportClosed(f"{self.url}: peer closed ({exc})") from exc
            except OSError as exc:
                raise TransportError(f"{self.url}: write failed: {exc}") from exc

    def read(self, max_bytes: int = 4096, timeout_s: float | None = 0.1) -> bytes:
        if self._closed:
            raise TransportClosed(f"{self.url}: transport is closed")
        if max_bytes <= 0:
            raise TransportError(f"{self.url}: max_bytes must be > 0, got {max_bytes}")
        with self._read_lock:
            try:
                ready, _, _ = select.select([self._sock], [], [], timeout_s)
            except (OSError, ValueError) as exc:
                if self._closed:
                    raise TransportClosed(f"{self.url}: transport is closed") from exc
                raise TransportError(f"{self.url}: select failed: {exc}") from exc
            if not ready:
                return b""
            try:
                data = self._sock.recv(max_bytes)
            except BlockingIOError:
                return b""
            except ConnectionResetError as exc:
                raise TransportClosed(f"{self.url}: peer reset the connection") from exc
            except OSError as exc:
                if self._closed:
                    raise TransportClosed(f"{self.url}: transport is closed") from exc
                raise TransportError(f"{self.url}: read failed: {exc}") from exc
            if not data:
                raise TransportClosed(f"{self.url}: peer closed the connection")
            return data

    def set_baud(self, baud: int) -> None:
        raise TransportError(f"{self.url}: a TCP socket has no baud rate (asked for {baud})")

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._sock.shutdown(_socket.SHUT_RDWR)
        except OSError:
            pass
        self._sock.close()


def open_url(url: str, target: str, options: dict[str, str]) -> SocketTransport:
    """`socket://host:port` (registered in `daq.transport.TRANSPORTS`)."""
    host, sep, port_text = target.rpartition(":")
    if not sep or not host or not port_text.isdigit():
        raise TransportError(f"{url}: expected socket://host:port, e.g. socket://127.0.0.1:8101")
    return SocketTransport(host.strip("[]"), int(port_text), url=url)
