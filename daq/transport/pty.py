"""Pseudo-terminal pairs: the master end as a transport, the slave path for a serial client."""

from __future__ import annotations

import os
import tty

from daq.transport.base import FdTransport


class PtyMasterTransport(FdTransport):
    """The master side of a pty in raw mode. `slave_path` is what a serial client opens.

    With `keep_slave_open` the master holds a slave descriptor itself, so clients may open
    and close the slave repeatedly (as on a serial line) without the master seeing EOF.
    """

    def __init__(self, *, keep_slave_open: bool = True) -> None:
        master_fd, slave_fd = os.openpty()
        tty.setraw(master_fd)
        tty.setraw(slave_fd)
        self.slave_path = os.ttyname(slave_fd)
        self._slave_fd: int | None = slave_fd
        super().__init__(master_fd, f"pty:{self.slave_path}")
        if not keep_slave_open:
            os.close(slave_fd)
            self._slave_fd = None

    def close(self) -> None:
        if self._closed:
            return
        super().close()
        if self._slave_fd is not None:
            try:
                os.close(self._slave_fd)
            except OSError:
                pass
            self._slave_fd = None


def open_pty_pair(*, keep_slave_open: bool = True) -> tuple[PtyMasterTransport, str]:
    """A new pty: (transport on the master end, path of the slave device such as /dev/pts/7)."""
    master = PtyMasterTransport(keep_slave_open=keep_slave_open)
    return master, master.slave_path
