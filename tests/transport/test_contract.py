"""One contract suite over every backend: pty pair (serial client), TCP socket, loop pair."""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator

import pytest

from daq.transport import (
    LoopTransport,
    Transport,
    TransportClosed,
    TransportError,
    open_pty_pair,
    open_transport,
)
from daq.transport.socket import SocketTransport


def _socket_pair() -> tuple[Transport, Transport]:
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    accepted: list[socket.socket] = []
    thread = threading.Thread(target=lambda: accepted.append(server.accept()[0]))
    thread.start()
    client = open_transport(f"socket://127.0.0.1:{port}")
    thread.join(5)
    server.close()
    return client, SocketTransport.from_socket(accepted[0], "socket://accepted")


def _pty_pair() -> tuple[Transport, Transport]:
    master, slave_path = open_pty_pair(keep_slave_open=False)
    client = open_transport(f"{slave_path}?baud=115200")
    return client, master


def _loop_pair() -> tuple[Transport, Transport]:
    return LoopTransport.pair()


BACKENDS = {"pty": _pty_pair, "socket": _socket_pair, "loop": _loop_pair}


@pytest.fixture(params=sorted(BACKENDS))
def pair(request: pytest.FixtureRequest) -> Iterator[tuple[Transport, Transport]]:
    a, b = BACKENDS[request.param]()
    yield a, b
    a.close()
    b.close()


def read_exactly(t: Transport, n: int, timeout_s: float = 5.0) -> bytes:
    """Assemble n bytes from however many partial reads it takes."""
    out = bytearray()
    for _ in range(int(timeout_s / 0.05) + 1):
        if len(out) >= n:
            break
        out += t.read(n - len(out), timeout_s=0.05)
    return bytes(out)


def test_bytes_cross_in_both_directions(pair: tuple[Transport, Transport]) -> None:
    a, b = pair
    a.write(b"\xfa\xfb\x03\x00\x00\x00")
    assert read_exactly(b, 6) == b"\xfa\xfb\x03\x00\x00\x00"
    b.write(b"\x01\x02\x03")
    assert read_exactly(a, 3) == b"\x01\x02\x03"


def test_large_payload_arrives_whole_and_in_order(pair: tuple[Transport, Transport]) -> None:
    a, b = pair
    payload = bytes(range(256)) * 256  # 64 KiB, more than a pty or socket buffer holds
    writer = threading.Thread(target=a.write, args=(payload,))
    writer.start()
    got = read_exactly(b, len(payload), timeout_s=10)
    writer.join(5)
    assert got == payload


def test_read_returns_at_most_max_bytes(pair: tuple[Transport, Transport]) -> None:
    a, b = pair
    a.write(b"0123456789")
    first = b""
    while not first:
        first = b.read(4, timeout_s=1.0)
    assert 1 <= len(first) <= 4
    assert first + read_exactly(b, 10 - len(first)) == b"0123456789"


def test_read_times_out_with_empty_bytes(pair: tuple[Transport, Transport]) -> None:
    _, b = pair
    assert b.read(100, timeout_s=0.02) == b""


def test_peer_close_reads_as_transport_closed(pair: tuple[Transport, Transport]) -> None:
    a, b = pair
    a.write(b"last")
    assert read_exactly(b, 4) == b"last"
    a.close()
    with pytest.raises(TransportClosed):
        for _ in range(100):
            b.read(10, timeout_s=0.05)


def test_local_close_then_use_raises(pair: tuple[Transport, Transport]) -> None:
    a, _ = pair
    a.close()
    a.close()  # idempotent
    with pytest.raises(TransportClosed):
        a.read(1, timeout_s=0.01)
    with pytest.raises(TransportError):
        a.write(b"x")


def test_blocked_reader_sees_data_written_later(pair: tuple[Transport, Transport]) -> None:
    a, b = pair
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(b.read(10, timeout_s=5.0)))
    reader.start()
    threading.Timer(0.05, a.write, args=(b"late",)).start()
    reader.join(6)
    assert got and got[0] and b"late".startswith(got[0])


def test_only_serial_ports_take_a_baud_rate(pair: tuple[Transport, Transport]) -> None:
    a, b = pair
    for t in (a, b):
        if t.is_serial:
            t.set_baud(38400)
            assert t.baud == 38400
        else:
            with pytest.raises(TransportError):
                t.set_baud(38400)


def test_loop_url_echoes_writes() -> None:
    t = open_transport("loop://")
    t.write(b"ping")
    assert read_exactly(t, 4) == b"ping"
    t.close()


def test_read_of_zero_bytes_is_refused(pair: tuple[Transport, Transport]) -> None:
    a, _ = pair
    with pytest.raises(TransportError, match="max_bytes must be > 0"):
        a.read(0)
