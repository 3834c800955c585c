"""A minimal scripted P2OS client over a real TCP socket or pty, and a served simulator fixture."""

from __future__ import annotations

import os
import select
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from daq.clock import RealClock
from daq.protocols.p2os import FrameDecoder, ServerPacket, encode_command, parse_server_packet
from daq.sim.pioneer import PioneerModel, PioneerSimServer

TRACE = Path(__file__).parent.parent / "data" / "p2os" / "aria-amrisim-session.txt"


@dataclass
class Received:
    t_s: float  # real seconds since the client was created
    length: int  # whole frame length in bytes
    packet: ServerPacket


class RawClient:
    """Talks raw bytes to the simulator; decodes what comes back with the codec."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.t0 = time.monotonic()
        self.decoder = FrameDecoder()
        self.received: list[Received] = []
        self.closed = False
        if url.startswith("socket://"):
            host, port = url[len("socket://"):].rsplit(":", 1)
            self.sock: socket.socket | None = socket.create_connection((host, int(port)), 5)
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.fd = self.sock.fileno()
        else:
            self.sock = None
            self.fd = os.open(url, os.O_RDWR | os.O_NOCTTY)
        os.set_blocking(self.fd, False)

    def now(self) -> float:
        return time.monotonic() - self.t0

    def send(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                n = os.write(self.fd, view)
            except BlockingIOError:
                select.select([], [self.fd], [], 0.1)
                continue
            view = view[n:]

    def command(self, cmd: int, arg: int | str | None = None) -> None:
        self.send(encode_command(cmd, arg))

    def pump(self, duration_s: float) -> list[Received]:
        """Read for ``duration_s`` real seconds; returns (and keeps) what arrived."""
        got: list[Received] = []
        end = time.monotonic() + duration_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            readable, _, _ = select.select([self.fd], [], [], left)
            if not readable:
                continue
            try:
                data = os.read(self.fd, 65536)
            except BlockingIOError:
                continue
            except OSError:
                break
            if not data:
                break
            t = self.now()
            for body in self.decoder.feed(data):
                got.append(Received(t, len(body) + 5, parse_server_packet(body)))
        self.received += got
        return got

    def wait_for(self, kind: type, timeout_s: float = 10.0) -> Received:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for r in self.pump(0.02):
                if isinstance(r.packet, kind):
                    return r
        raise AssertionError(f"no {kind.__name__} within {timeout_s} s")

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.sock is not None:
            self.sock.close()
        else:
            os.close(self.fd)


def load_trace() -> list[tuple[float, str, bytes]]:
    rows = []
    for line in TRACE.read_text().splitlines():
        t, direction, hexbytes = line.split(" ", 2)
        rows.append((float(t), direction, bytes.fromhex(hexbytes)))
    return rows


@dataclass
class Served:
    server: PioneerSimServer
    model: PioneerModel
    url: str
    transport: str
    clients: list[RawClient]

    def client(self) -> RawClient:
        c = RawClient(self.url)
        self.clients.append(c)
        return c


@pytest.fixture(params=["tcp", "pty"])
def serve(request: pytest.FixtureRequest) -> Iterator[object]:
    """Factory: serve(model=None, time_scale=1.0) -> Served, on TCP and on a pty (real time;
    a time scale only where the client's timing does not matter)."""
    servers: list[PioneerSimServer] = []
    served: list[Served] = []

    def make(model: PioneerModel | None = None, time_scale: float = 1.0) -> Served:
        m = model if model is not None else PioneerModel(seed=1)
        srv = PioneerSimServer(m, clock=RealClock(time_scale))
        servers.append(srv)
        if request.param == "tcp":
            host, port = srv.serve_tcp("127.0.0.1", 0)
            url = f"socket://{host}:{port}"
        else:
            url = srv.serve_pty()
        s = Served(srv, m, url, request.param, [])
        served.append(s)
        return s

    yield make
    for s in served:
        for c in s.clients:
            c.close()
    for srv in servers:
        srv.stop()
        assert srv.error is None, srv.error
