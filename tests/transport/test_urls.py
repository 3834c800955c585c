"""URL parsing: every kind, and clear errors for bad URLs."""

from __future__ import annotations

import socket

import pytest

from daq.transport import TransportError, open_pty_pair, open_transport, parse_url


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        ("/dev/ttyUSB0?baud=9600", ("serial", "/dev/ttyUSB0", {"baud": "9600"})),
        ("/dev/ttyS0", ("serial", "/dev/ttyS0", {})),
        ("serial:/dev/ttyUSB1?baud=115200", ("serial", "/dev/ttyUSB1", {"baud": "115200"})),
        ("serial:///dev/ttyUSB1", ("serial", "/dev/ttyUSB1", {})),
        ("socket://127.0.0.1:8101", ("socket", "127.0.0.1:8101", {})),
        ("loop://", ("loop", "", {})),
        ("replay:run/wire.txt?speed=0", ("replay", "run/wire.txt", {"speed": "0"})),
    ],
)
def test_parse_url(url: str, expected: tuple[str, str, dict[str, str]]) -> None:
    assert parse_url(url) == expected


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("", "empty transport URL"),
        ("ftp://host", "unknown transport URL"),
        ("socket://localhost", "expected socket://host:port"),
        ("/dev/ttyUSB0?baud=fast", "baud must be a positive integer"),
        ("/dev/ttyUSB0?parity=E", "unknown option 'parity'"),
        ("replay:", "replay needs a file"),
        ("replay:x.txt?speed=quick", "speed must be a number"),
        ("replay:does-not-exist.txt", "does not exist"),
    ],
)
def test_bad_urls_say_what_is_wrong(url: str, message: str) -> None:
    with pytest.raises(TransportError, match=message):
        open_transport(url)


def test_missing_serial_port_names_port_and_baud() -> None:
    with pytest.raises(TransportError, match=r"/dev/ttyDOESNOTEXIST at 19200 baud"):
        open_transport("/dev/ttyDOESNOTEXIST?baud=19200")


def test_refused_socket_names_the_url() -> None:
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    with pytest.raises(TransportError, match=f"socket://127.0.0.1:{port}"):
        open_transport(f"socket://127.0.0.1:{port}")


def test_serial_url_opens_a_pty_slave_at_the_given_baud() -> None:
    master, slave_path = open_pty_pair()
    port = open_transport(f"serial:{slave_path}?baud=57600")
    assert port.is_serial and port.baud == 57600
    assert port.url == f"serial:{slave_path}?baud=57600"
    port.close()
    master.close()
