"""MAVLink 2 byte links for the agent and the supervisor: UDP and TCP, server and client side.

A link moves whole frames: `receive()` returns parsed messages with the peer they came from,
`send(frame, peer)` writes one packed frame. Malformed input (garbage, bad CRC, truncated
frames) is counted and skipped; a parser per peer keeps one peer's garbage from another's frames.

Resources are bounded: a TCP server holds at most `max_tcp_peers` connections (when full, a new
one replaces the connection silent the longest if that one is idle for `evict_idle_s`, else it
is accepted and closed at once, logged once per burst), drops a connection silent for
`idle_timeout_s`, and a UDP server forgets a peer silent for `idle_timeout_s` and keeps at most
`max_udp_peers` parsers. Waiting uses `selectors` (epoll), so descriptors past 1024 are fine.
"""

from __future__ import annotations

import logging
import selectors
import socket
import threading
from collections import Counter
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any
from urllib.parse import urlsplit

from daq.clock import host_monotonic_s
from daq.errors import DeviceError

log = logging.getLogger(__name__)

Peer = tuple[str, int] | int  # UDP address, or a TCP connection id

MAX_TCP_PEERS = 8
MAX_UDP_PEERS = 64
IDLE_TIMEOUT_S = 30.0
EVICT_IDLE_S = 2.0  # a full TCP server replaces a connection silent this long with a new one


class LinkError(DeviceError, OSError):
    """A link could not be opened or has failed."""


@dataclass(frozen=True)
class LinkAddress:
    """Where a link listens or connects: `udp` or `tcp`, host and port."""

    scheme: str
    host: str
    port: int

    @classmethod
    def parse(cls, text: str) -> LinkAddress:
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
    last_heard_s: float = field(default_factory=host_monotonic_s)


@dataclass
class MavLink:
    """One MAVLink endpoint: a bound/listening server or a connected client, over UDP or TCP."""

    dialect: ModuleType
    address: LinkAddress
    server: bool
    counts: Counter[str] = field(default_factory=Counter)
    max_tcp_peers: int = MAX_TCP_PEERS
    max_udp_peers: int = MAX_UDP_PEERS
    idle_timeout_s: float = IDLE_TIMEOUT_S
    evict_idle_s: float = EVICT_IDLE_S

    def __post_init__(self) -> None:
        self._peers: dict[Peer, _PeerState] = {}
        self._lock = threading.Lock()
        self._selector = selectors.DefaultSelector()
        self._refusing = False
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
                self._listener.listen(16)
                self._listener.setblocking(False)
            else:
                conn = socket.create_connection((self.address.host, self.address.port), timeout=5.0)
                conn.settimeout(None)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._add_tcp_peer(conn)
        except OSError as exc:
            role = "listen on" if self.server else "connect to"
            raise LinkError(f"cannot {role} {self.address.scheme}:{self.address.host}:{self.address.port}: {exc.strerror or exc}") from exc
        for sock in (self._udp, self._listener):
            if sock is not None:
                self._selector.register(sock, selectors.EVENT_READ)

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
            self._selector.register(conn, selectors.EVENT_READ, peer)
        return peer

    def peers(self) -> list[Peer]:
        """Peers heard from (UDP) or connected (TCP)."""
        with self._lock:
            return list(self._peers)

    def forget(self, peer: Peer) -> None:
        with self._lock:
            state = self._peers.pop(peer, None)
            if state is not None and state.sock is not None:
                try:
                    self._selector.unregister(state.sock)
                except (KeyError, ValueError):
                    pass
        if state is not None and state.sock is not None:
            state.sock.close()

    def receive(self, timeout_s: float = 0.1) -> list[tuple[Any, Peer]]:
        """Messages that arrived within `timeout_s`, each with its peer; bad frames are counted."""
        if self._closed:
            raise LinkError("link is closed")
        try:
            ready = self._selector.select(timeout_s)
        except (OSError, ValueError) as exc:  # ValueError: closed by another thread meanwhile
            if self._closed:
                raise LinkError("link is closed") from exc
            raise LinkError(f"waiting on the link failed: {exc}") from exc
        out: list[tuple[Any, Peer]] = []
        for key, _ in ready:
            sock = key.fileobj
            if sock is self._listener:
                self._accept()
                continue
            if sock is self._udp:
                try:
                    data, addr = self._udp.recvfrom(65535)
                except OSError:  # ICMP port unreachable from an earlier send
                    self.counts["send_refused"] += 1
                    continue
                peer: Peer = (addr[0], addr[1])
                state = self._udp_peer(peer)
            else:
                peer = key.data
                try:
                    data = sock.recv(65535)  # type: ignore[union-attr]
                except OSError:
                    data = b""
                if not data:
                    self.forget(peer)
                    continue
                with self._lock:
                    state = self._peers.get(peer)  # type: ignore[assignment]
                if state is None:
                    continue
            state.last_heard_s = host_monotonic_s()
            out.extend((msg, peer) for msg in self._parse(state, data))
        self._prune()
        return out

    def _accept(self) -> None:
        assert self._listener is not None
        while True:
            try:
                conn, addr = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # EMFILE and friends: the backlog waits, the loop goes on
                self.counts["accept_failed"] += 1
                log.warning("cannot accept a TCP connection: %s", exc)
                return
            with self._lock:
                tcp = {p: s for p, s in self._peers.items() if s.sock is not None}
            if len(tcp) >= self.max_tcp_peers:
                # make room by dropping the connection silent the longest, if it is idle
                quiet = min(tcp, key=lambda p: tcp[p].last_heard_s)
                if host_monotonic_s() - tcp[quiet].last_heard_s >= self.evict_idle_s:
                    self.counts["idle_evicted"] += 1
                    log.info("closing TCP connection %s, silent for %.1f s, to admit %s",
                             quiet, host_monotonic_s() - tcp[quiet].last_heard_s, addr[0])
                    self.forget(quiet)
                    tcp.pop(quiet)
            if len(tcp) >= self.max_tcp_peers:
                conn.close()
                self.counts["refused_full"] += 1
                if not self._refusing:
                    log.warning("refusing TCP connections from %s and others: %d connections open "
                                "(the limit)", addr[0], self.max_tcp_peers)
                    self._refusing = True
                continue
            if self._refusing:
                log.warning("accepting TCP connections again (%d refused so far)",
                            self.counts["refused_full"])
                self._refusing = False
            conn.setblocking(True)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._add_tcp_peer(conn)
            self.counts["accepted"] += 1
            log.info("TCP connection from %s:%d", addr[0], addr[1])

    def _udp_peer(self, peer: Peer) -> _PeerState:
        with self._lock:
            state = self._peers.get(peer)
            if state is None:
                if len(self._peers) >= self.max_udp_peers:
                    oldest = min(self._peers, key=lambda p: self._peers[p].last_heard_s)
                    del self._peers[oldest]
                    self.counts["udp_peers_evicted"] += 1
                state = self._peers[peer] = _PeerState(self._new_parser())
            return state

    def _prune(self) -> None:
        """Forget peers (UDP parsers, idle TCP connections) silent for `idle_timeout_s`."""
        if not self.server:
            return
        cutoff = host_monotonic_s() - self.idle_timeout_s
        with self._lock:
            idle = [p for p, s in self._peers.items() if s.last_heard_s < cutoff]
        for peer in idle:
            self.counts["idle_dropped"] += 1
            log.info("dropping peer %s: silent for %.0f s", peer, self.idle_timeout_s)
            self.forget(peer)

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
                try:
                    self._selector.unregister(sock)
                except (KeyError, ValueError):
                    pass
                sock.close()
        self._selector.close()
