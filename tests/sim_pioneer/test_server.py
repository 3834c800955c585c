"""The generic byte-model server: TCP turnover and backpressure, pty listener detection."""

from __future__ import annotations

import os
import socket
import time

from daq.clock import RealClock
from daq.sim.server import ByteModelServer


class Chatty:
    """Echoes input upper-cased and emits ``burst`` bytes on every poll; records its events."""

    def __init__(self, burst: int = 0) -> None:
        self.burst = burst
        self.events: list[tuple[str, bool]] = []
        self.polls = 0
        self.exit_code: int | None = None
        self.drop_client = False

    def on_connect(self, now_s: float, *, persistent_link: bool) -> list[bytes]:
        self.events.append(("connect", persistent_link))
        return [b"hello\n"]

    def on_disconnect(self, now_s: float, *, persistent_link: bool) -> None:
        self.events.append(("disconnect", persistent_link))
        self.drop_client = False

    def on_bytes(self, data: bytes, now_s: float) -> list[bytes]:
        if data.strip() == b"quit":
            self.exit_code = 7
        if data.strip() == b"bye":
            self.drop_client = True
        return [data.upper()]

    def poll(self, now_s: float) -> list[bytes]:
        self.polls += 1
        return [b"x" * self.burst] if self.burst else []

    def next_due_s(self) -> float | None:
        return None


def recv_until(sock: socket.socket, marker: bytes, timeout_s: float = 2.0) -> bytes:
    sock.settimeout(timeout_s)
    got = b""
    while marker not in got:
        got += sock.recv(4096)
    return got


def test_tcp_echo_turnover_drop_and_exit() -> None:
    model = Chatty()
    with ByteModelServer(model, clock=RealClock()) as server:
        host, port = server.serve_tcp()
        with socket.create_connection((host, port)) as a:
            assert recv_until(a, b"hello\n") == b"hello\n"
            a.sendall(b"abc")
            assert recv_until(a, b"ABC") == b"ABC"
        with socket.create_connection((host, port)) as b:  # the next client
            recv_until(b, b"hello\n")
            b.sendall(b"bye")
            recv_until(b, b"BYE")
            b.settimeout(2.0)
            assert b.recv(10) == b""  # the model asked to drop this client
        with socket.create_connection((host, port)) as c:
            recv_until(c, b"hello\n")
            c.sendall(b"quit")
            assert server.wait(2.0)
    assert server.clients_served == 3
    assert model.events == [("connect", False), ("disconnect", False)] * 2 + [("connect", False)]
    assert model.exit_code == 7 and server.error is None


def test_tcp_client_that_never_reads_costs_bounded_memory() -> None:
    model = Chatty(burst=200_000)  # 10 MB/s: more than any socket buffer
    server = ByteModelServer(model, clock=RealClock())
    host, port = server.serve_tcp()
    client = socket.socket()
    client.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    client.connect((host, port))
    try:
        time.sleep(1.0)
        polls = model.polls
        time.sleep(0.5)
        assert model.polls > polls  # the loop never blocked on the full socket
        assert server.bytes_dropped > 0
        t0 = time.monotonic()
        server.stop()
        assert not server.running  # the loop ended within stop()'s join: not stuck on the socket
        assert time.monotonic() - t0 < 10.0  # generous: a loaded machine delays threads
    finally:
        client.close()
        server.stop()
    assert server.error is None


def test_pty_listener_comes_and_goes() -> None:
    model = Chatty()
    with ByteModelServer(model, clock=RealClock()) as server:
        path = server.serve_pty()
        time.sleep(0.1)
        assert model.events == []  # nobody has the port open yet
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(fd, b"ping")
            got = b""
            end = time.monotonic() + 2.0
            while b"PING" not in got and time.monotonic() < end:
                try:
                    got += os.read(fd, 100)
                except BlockingIOError:
                    time.sleep(0.01)
            assert b"PING" in got
        finally:
            os.close(fd)
        end = time.monotonic() + 2.0
        while len(model.events) < 2 and time.monotonic() < end:
            time.sleep(0.02)
    assert model.events == [("connect", True), ("disconnect", True)]
    assert server.error is None


def test_an_idle_tcp_client_gives_way_to_a_waiting_one() -> None:
    model = Chatty()
    with ByteModelServer(model, clock=RealClock()) as server:
        host, port = server.serve_tcp()
        with socket.create_connection((host, port)) as idle:
            assert recv_until(idle, b"hello\n") == b"hello\n"
            # the idle client never sends again; a second one connects and is served
            with socket.create_connection((host, port)) as second:
                assert recv_until(second, b"hello\n", timeout_s=30.0) == b"hello\n"
                second.sendall(b"abc")
                assert recv_until(second, b"ABC") == b"ABC"
            idle.settimeout(5.0)
            assert idle.recv(4096) == b""  # its link was handed over
    assert server.takeovers == 1 and server.clients_served == 2
