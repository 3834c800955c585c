"""MAVLink 2 byte links for the agent and the supervisor: UDP and TCP, server and client side.

A link moves whole frames: `receive()` returns parsed messages with the peer they came from,
`send(frame, peer)` writes one packed frame. Malformed input (garbage, bad CRC, truncated
frames) is counted and skipped; a parser per peer keeps one peer's garbage from another's frames.
"""

from __future__ import annotations

import logging
import select
import socket
import threading
from collections import Counter
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any
from urllib.parse import urlsplit

from daq.errors import DeviceError

log = logging.getLogger(__name__)

Peer = tuple[str, int] | int  # UDP address, or a TCP connection id


class LinkError(DeviceError, OSError):
    """A link could not be opened or has failed."""


@dataclass(frozen=True)
class LinkAddress:
    """Where a link listens or connects: `udp` or `tcp`, host and port."""

    scheme: str
    host: str
    port: int

    @classmethod
    def parse(cls, text: str) -> "LinkAddress":
        """Parse `udp:HOST:PORT`, `tcp:HOST:PORT`, `mavlink+udp://HOST:PORT` or `mavlink+tcp://HOST:PORT`."""
        value = text.strip()
        if "://" in value:
            parts = urlsplit(value)
            scheme = parts.scheme.removeprefix("mavlink+")
            host, port = parts.hostname, parts.port
        else:
            scheme, _, rest = value.partition(":")
            host, _, port_text = rest.rpartition(":")
            port = int(port_text) if port_text.isdigit() else None
        if scheme not in ("udp", "tcp") or not host or port is None:
            raise LinkError(
                f"bad MAVLink address {text!r}: expected udp:HOST:PORT, tcp:HOST:PORT "
                "or mavlink+udp://HOST:PORT / mavlink+tcp://HOST:PORT"
            )
        return cls(scheme, host, port)


@dataclass
class _PeerState:
    parser: Any
    sock: socket.socket | None = None


@dataclass
class MavLink:
    """One MAVLink endpoint: a bound/listening server or a connected client, over UDP or TCP."""

    dialect: ModuleType
    address: LinkAddress
    server: bool
    counts: Counter[str] = field(default_factory=Counter)

    def __post_init__(self) -> None:
        self._peers: dict[Peer, _PeerState] = {}
        self._lock = threading.Lock()
        self._next_conn = 0
        self._listener: socket.socket | None = None
        self._udp: socket.socket | None = None
        self._closed = False
        family = socket.AF_INET6 if ":" in self.address.host else socket.AF_INET
        try:
            if self.address.scheme == "udp":
                self._udp = socket.socket(family, socket.SOCK_DGRAM)
                if self.server:
                    self._udp.bind((self.address.host, self.address.port))
                else:
                    self._udp.connect((self.address.host, self.address.port))
            elif self.server:
                self._listener = socket.socket(family, socket.SOCK_STREAM)
                self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self._listener.bind((self.address.host, self.address.port))
                self._listener.listen(4)
            else:
                conn = socket.create_connection((self.address.host, self.address.port), timeout=5.0)
                conn.settimeout(None)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._add_tcp_peer(conn)
        except OSError as exc:
            role = "listen on" if self.server else "connect to"
            raise LinkError(f"cannot {role} {self.address.scheme}:{self.address.host}:{self.address.port}: {exc.strerror or exc}") from exc

    @property
    def bound_port(self) -> int:
        """The local port (useful after binding port 0)."""
        sock = self._udp or self._listener
        if sock is None:
            return self.address.port
        return int(sock.getsockname()[1])

    def _new_parser(self) -> Any:
        parser = self.dialect.MAVLink(None)
        parser.robust_parsing = True
        return parser

    def _add_tcp_peer(self, conn: socket.socket) -> int:
        with self._lock:
            self._next_conn += 1
            peer = self._next_conn
            self._peers[peer] = _PeerState(self._new_parser(), conn)
        return peer

    def peers(self) -> list[Peer]:
        """Peers heard from (UDP) or connected (TCP)."""
        with self._lock:
            return list(self._peers)

    def forget(self, peer: Peer) -> None:
        with self._lock:
            state = self._peers.pop(peer, None)
        if state is not None and state.sock is not None:
            state.sock.close()

    def receive(self, timeout_s: float = 0.1) -> list[tuple[Any, Peer]]:
        """Messages that arrived within `timeout_s`, each with its peer; bad frames are counted."""
        if self._closed:
            raise LinkError("link is closed")
        socks: list[socket.socket] = []
        if self._udp is not None:
            socks.append(self._udp)
        if self._listener is not None:
            socks.append(self._listener)
        with self._lock:
            tcp = {state.sock: peer for peer, state in self._peers.items() if state.sock is not None}
        socks.extend(tcp)
        try:
            readable, _, _ = select.select(socks, [], [], timeout_s)
        except (OSError, ValueError):
            return []
        out: list[tuple[Any, Peer]] = []
        for sock in readable:
            if sock is self._listener:
                conn, _ = sock.accept()
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._add_tcp_peer(conn)
                continue
            if sock is self._udp:
                try:
                    data, addr = sock.recvfrom(65535)
                except (ConnectionRefusedError, OSError):
                    self.counts["send_refused"] += 1
                    continue
                peer: Peer = (addr[0], addr[1])
                with self._lock:
                    state = self._peers.setdefault(peer, _PeerState(self._new_parser()))
            else:
                peer = tcp[sock]
                try:
                    data = sock.recv(65535)
                except OSError:
                    data = b""
                if not data:
                    self.forget(peer)
                    continue
                with self._lock:
                    state = self._peers[peer]
            out.extend((msg, peer) for msg in self._parse(state, data))
        return out

    def _parse(self, state: _PeerState, data: bytes) -> list[Any]:
        good = []
        try:
            messages = state.parser.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises on some malformed input even when robust
            self.counts["malformed"] += 1
            log.info("malformed MAVLink input dropped: %s", exc)
            state.parser = self._new_parser()
            return []
        for msg in messages:
            if msg.get_type() == "BAD_DATA":
                self.counts["malformed"] += 1
                continue
            good.append(msg)
        return good

    def send(self, frame: bytes, peer: Peer | None = None) -> None:
        """Write one packed frame to `peer` (a client's only peer when None)."""
        try:
            if self._udp is not None:
                if self.server:
                    if peer is None or isinstance(peer, int):
                        raise LinkError("a UDP server needs a peer address to send to")
                    self._udp.sendto(frame, peer)
                else:
                    self._udp.send(frame)
                return
            with self._lock:
                if peer is None:
                    peer = next(iter(self._peers), None)
                state = self._peers.get(peer) if peer is not None else None
            if state is None or state.sock is None:
                raise LinkError("no connected peer to send to")
            state.sock.sendall(frame)
        except LinkError:
            raise
        except OSError as exc:  # refused, reset, or a socket another thread just closed
            self.counts["send_failed"] += 1
            if peer is not None and not isinstance(peer, tuple):
                self.forget(peer)
            raise LinkError(f"send failed: {exc}") from exc

    def close(self) -> None:
        self._closed = True
        for peer in self.peers():
            self.forget(peer)
        for sock in (self._udp, self._listener):
            if sock is not None:
                sock.close()
