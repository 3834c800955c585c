"""The transport contract: a byte pipe that writes everything and reads whatever is available."""

from __future__ import annotations

import os
import select
import threading
from typing import Protocol, runtime_checkable

from daq.errors import DeviceError


class TransportError(DeviceError, OSError):
    """A byte pipe failed (could not open, write or read)."""


class TransportClosed(TransportError):
    """The peer closed the pipe (EOF), or the transport was closed locally."""


@runtime_checkable
class Transport(Protocol):
    """A byte pipe. Reads return what is available; callers assemble frames themselves."""

    url: str
    is_serial: bool

    def write(self, data: bytes) -> None:
        """Write all of `data` or raise `TransportError`."""
        ...

    def read(self, max_bytes: int = 4096, timeout_s: float | None = 0.1) -> bytes:
        """Up to `max_bytes` available bytes; b"" after `timeout_s` seconds (None: block).

        Seconds are real seconds (`Clock.real_s` converts clock seconds); an in-process pipe on
        a virtual clock counts them on that clock.

        Raises `TransportClosed` at EOF.
        """
        ...

    def close(self) -> None:
        """Release the pipe; idempotent."""
        ...

    def set_baud(self, baud: int) -> None:
        """Change the line rate (serial ports only; others raise `TransportError`)."""
        ...


class FdTransport:
    """A transport over a POSIX file descriptor (serial port, pty): select + os.read/os.write."""

    is_serial = False

    def __init__(self, fd: int, url: str) -> None:
        self.url = url
        self._fd = fd
        self._closed = False
        self._write_lock = threading.Lock()
        self._read_lock = threading.Lock()

    def fileno(self) -> int:
        return self._fd

    def _check_open(self) -> None:
        if self._closed:
            raise TransportClosed(f"{self.url}: transport is closed")

    def write(self, data: bytes) -> None:
        self._check_open()
        view = memoryview(bytes(data))
        with self._write_lock:
            while view:
                try:
                    n = os.write(self._fd, view)
                except BlockingIOError:
                    select.select([], [self._fd], [], 1.0)
                    continue
                except OSError as exc:
                    raise TransportError(f"{self.url}: write failed: {exc}") from exc
                view = view[n:]

    def read(self, max_bytes: int = 4096, timeout_s: float | None = 0.1) -> bytes:
        self._check_open()
        if max_bytes <= 0:
            raise TransportError(f"{self.url}: max_bytes must be > 0, got {max_bytes}")
        with self._read_lock:
            try:
                ready, _, _ = select.select([self._fd], [], [], timeout_s)
            except (OSError, ValueError) as exc:
                if self._closed:
                    raise TransportClosed(f"{self.url}: transport is closed") from exc
                raise TransportError(f"{self.url}: select failed: {exc}") from exc
            if not ready:
                return b""
            try:
                data = os.read(self._fd, max_bytes)
            except BlockingIOError:
                return b""
            except OSError as exc:
                # A pty master reads EIO once the last slave handle is closed: that is EOF.
                raise TransportClosed(f"{self.url}: peer closed ({exc})") from exc
            if not data:
                raise TransportClosed(f"{self.url}: end of file")
            return data

    def set_baud(self, baud: int) -> None:
        raise TransportError(f"{self.url}: cannot set a baud rate on this transport")

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            os.close(self._fd)
        except OSError:
            pass
