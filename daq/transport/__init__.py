"""Byte pipes opened by URL: serial ports, sockets, ptys, loopback and replayed wire logs.

`open_transport(url)` is the only place that knows what a URL means:

- `/dev/ttyUSB0?baud=9600` or `serial:/dev/ttyUSB0?baud=9600`: a serial port, raw 8N1
  (default 9600 baud, the Pioneer's power-on rate)
- `socket://host:port`: a TCP client (MobileSim/AMRISim and our simulator use port 8101)
- `loop://`: an in-process loop that echoes writes back
- `inproc://NAME`: a device simulated in this process (`daq.transport.inproc`), on its clock
- `replay:FILE[?speed=1&strict=0]`: the R2C side of a wire log, played back
- pty pairs for tests and simulators: `daq.transport.pty.open_pty_pair()`

`record=PATH` wraps any of them in a `RecordingTransport` writing the wire-log format.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from urllib.parse import parse_qs

from daq.transport.base import Transport, TransportClosed, TransportError
from daq.transport.loop import LoopTransport
from daq.transport.pty import open_pty_pair
from daq.transport.recording import RecordingTransport
from daq.transport.wirelog import WireChunk, WireLogError, read_wire_log

__all__ = [
    "TRANSPORTS",
    "LoopTransport",
    "RecordingTransport",
    "Transport",
    "TransportClosed",
    "TransportError",
    "WireChunk",
    "WireLogError",
    "open_pty_pair",
    "open_transport",
    "parse_url",
    "read_wire_log",
]

_URL_HELP = ("expected a device path (/dev/ttyUSB0?baud=9600), serial:PATH, socket://host:port, "
             "loop://, inproc://NAME or replay:FILE")


def _split_query(rest: str, url: str, allowed: set[str]) -> tuple[str, dict[str, str]]:
    base, _, query = rest.partition("?")
    options: dict[str, str] = {}
    for key, values in parse_qs(query, keep_blank_values=True, strict_parsing=False).items():
        if key not in allowed:
            raise TransportError(f"{url}: unknown option {key!r} (allowed: {', '.join(sorted(allowed))})")
        options[key] = values[-1]
    return base, options


def parse_url(url: str) -> tuple[str, str, dict[str, str]]:
    """Split a transport URL into (kind, target, options); kind is serial/socket/loop/replay."""
    text = url.strip()
    if not text:
        raise TransportError(f"empty transport URL: {_URL_HELP}")
    if text.startswith("socket://"):
        target, options = _split_query(text[len("socket://"):], url, set())
        return "socket", target, options
    if text.startswith("loop://"):
        return "loop", "", {}
    if text.startswith("inproc://"):
        target = text[len("inproc://"):]
        if not target:
            raise TransportError(f"{url}: expected inproc://NAME")
        return "inproc", target, {}
    if text.startswith("replay:"):
        target, options = _split_query(text[len("replay:"):], url, {"speed", "strict"})
        if not target:
            raise TransportError(f"{url}: replay needs a file, e.g. replay:session.txt")
        return "replay", target, options
    if text.startswith("serial:"):
        text = text[len("serial:"):]
        text = text.removeprefix("//")
    if text.startswith("/") or text.upper().startswith("COM"):
        target, options = _split_query(text, url, {"baud"})
        return "serial", target, options
    raise TransportError(f"unknown transport URL {url!r}: {_URL_HELP}")


# URL kind -> "module:function" opening it, (url, target, options) -> Transport; modules are
# imported by name when a URL of their kind is opened (a serial port needs no socket code).
TRANSPORTS: dict[str, str] = {
    "serial": "daq.transport.serial:open_url",
    "socket": "daq.transport.socket:open_url",
    "loop": "daq.transport.loop:open_url",
    "inproc": "daq.transport.inproc:open_url",
    "replay": "daq.transport.replay:open_url",
}


def open_transport(url: str, *, record: str | Path | None = None) -> Transport:
    """Open the byte pipe a URL names; with `record`, log every chunk to that wire-log file."""
    kind, target, options = parse_url(url)
    module_name, _, function = TRANSPORTS[kind].partition(":")
    opener: Callable[[str, str, dict[str, str]], Transport] = getattr(
        importlib.import_module(module_name), function)
    transport = opener(url, target, options)
    if record is not None:
        transport = RecordingTransport(transport, record)
    return transport
