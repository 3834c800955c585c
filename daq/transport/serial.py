"""Serial ports (raw 8N1) through pyserial; reads go through select on the descriptor."""

from __future__ import annotations

import serial as pyserial

from daq.transport.base import FdTransport, TransportError

DEFAULT_BAUD = 9600
SUPPORTED_BAUDS = (9600, 19200, 38400, 57600, 115200)


class SerialTransport(FdTransport):
    """A serial port (or pty slave) in raw 8N1 mode at `baud`."""

    is_serial = True

    def __init__(self, device: str, baud: int = DEFAULT_BAUD, *, url: str | None = None) -> None:
        try:
            port = pyserial.Serial(
                device,
                baudrate=baud,
                bytesize=pyserial.EIGHTBITS,
                parity=pyserial.PARITY_NONE,
                stopbits=pyserial.STOPBITS_ONE,
                xonxoff=False,
                rtscts=False,
                dsrdtr=False,
                timeout=0,
                write_timeout=None,
            )
        except (pyserial.SerialException, ValueError, OSError) as exc:
            raise TransportError(f"cannot open serial port {device} at {baud} baud: {exc}") from exc
        self._port = port
        self.device = device
        self.baud = int(baud)
        super().__init__(port.fileno(), url or f"{device}?baud={baud}")

    def set_baud(self, baud: int) -> None:
        """Switch the local line rate (after the peer was told, e.g. by HOSTBAUD). Bytes still
        in the output queue go out at the old rate first (tcdrain)."""
        self._check_open()
        try:
            self._port.flush()
            self._port.baudrate = baud
        except (pyserial.SerialException, ValueError) as exc:
            raise TransportError(f"{self.url}: cannot set {baud} baud: {exc}") from exc
        self.baud = int(baud)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._port.close()
        except (pyserial.SerialException, OSError):
            pass


def open_url(url: str, target: str, options: dict[str, str]) -> SerialTransport:
    """A serial device path with `?baud=N` (registered in `daq.transport.TRANSPORTS`)."""
    baud_text = options.get("baud", str(DEFAULT_BAUD))
    if not baud_text.isdigit() or int(baud_text) <= 0:
        raise TransportError(f"{url}: baud must be a positive integer, got {baud_text!r}")
    return SerialTransport(target, int(baud_text), url=url)
