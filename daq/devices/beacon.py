"""The TX beacon (UDP packets with tx id, sequence number, send time, pose) and RX-side pairing.

Pairing joins received signal samples to beacons by (tx_id, seq), never by time, so clock
offsets between robots do not matter. Sequence numbers are u32 and unwrapped across the wrap.
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

from daq.clock import Clock, RealClock
from daq.errors import DeviceError
from daq.protocols.beacon import DEFAULT_LENGTH, Beacon, encode_beacon

SEQ_MOD = 1 << 32


class BeaconError(DeviceError, OSError):
    """The beacon cannot send; the message names the address and the reason."""


PoseFn = Callable[[], tuple[float, float, float] | None]  # x_m, y_m, heading_deg or None


class BeaconSender:
    """Sends beacons to `host:port` at `rate_hz` (broadcast allowed), seq from `start_seq`."""

    def __init__(self, host: str, port: int, *, tx_id: int = 0, rate_hz: float = 50.0, length: int = DEFAULT_LENGTH,
                 clock: Clock | None = None, pose: PoseFn | None = None, start_seq: int = 0) -> None:
        if not 0 < port < 65536:
            raise BeaconError(f"beacon port must be 1..65535, got {port}")
        if rate_hz <= 0:
            raise BeaconError(f"beacon rate must be > 0 Hz, got {rate_hz}")
        self.host, self.port = host, port
        self.tx_id, self.rate_hz, self.length = tx_id, rate_hz, length
        self.clock = clock or RealClock()
        self.pose = pose
        self.seq = start_seq & 0xFFFFFFFF
        self.sent = 0
        try:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        except OSError as exc:
            raise BeaconError(f"cannot open a UDP socket: {exc.strerror or exc}") from None

    def send_one(self) -> Beacon:
        p = self.pose() if self.pose else None
        b = Beacon(self.tx_id, self.seq, int(self.clock.wall_time() * 1e9),
                   *((round(p[0] * 1000), round(p[1] * 1000), round(p[2] * 100) % 36000, True) if p else ()))
        try:
            self._sock.sendto(encode_beacon(b, self.length), (self.host, self.port))
        except OSError as exc:
            raise BeaconError(f"cannot send to {self.host}:{self.port}: {exc.strerror or exc}") from None
        self.seq = (self.seq + 1) & 0xFFFFFFFF
        self.sent += 1
        return b

    def run(self, count: int | None = None, on_send: Callable[[Beacon], None] | None = None) -> int:
        """Send `count` beacons (forever if None) on a fixed schedule; returns how many were sent."""
        period = 1.0 / self.rate_hz
        next_t = self.clock.now()
        n = 0
        while count is None or n < count:
            b = self.send_one()
            n += 1
            if on_send:
                on_send(b)
            next_t += period
            self.clock.sleep(max(0.0, next_t - self.clock.now()))
        return n

    def close(self) -> None:
        self._sock.close()


def unwrap_seq(seqs: Sequence[int]) -> list[int]:
    """Unwrap u32 sequence numbers in arrival order (steps taken modulo 2^32 as signed)."""
    out: list[int] = []
    for s in seqs:
        if not out:
            out.append(int(s))
            continue
        step = (int(s) - out[-1]) % SEQ_MOD
        if step >= SEQ_MOD // 2:
            step -= SEQ_MOD
        out.append(out[-1] + step)
    return out


@dataclass(frozen=True)
class LossReport:
    """Loss, duplicates and reordering of one transmitter's sequence numbers at the receiver."""

    expected: int
    received: int
    lost: int
    loss_ratio: float
    duplicates: int
    reordered: int
    missing: tuple[int, ...] = field(default=(), repr=False)  # wrapped u32 seqs never received


def seq_loss(seqs: Sequence[int], *, first: int | None = None, last: int | None = None) -> LossReport:
    """Loss statistics of received u32 seqs (arrival order); the range defaults to min..max seen."""
    if not seqs:
        return LossReport(0, 0, 0, float("nan"), 0, 0)
    un = unwrap_seq(list(seqs))
    lo = min(un) if first is None else un[0] - ((un[0] - first) % SEQ_MOD)
    hi = max(un) if last is None else lo + ((last - lo) % SEQ_MOD)
    unique = set(un)
    reordered = 0
    running = un[0]
    seen = {un[0]}
    for s in un[1:]:
        if s < running and s not in seen:
            reordered += 1
        seen.add(s)
        running = max(running, s)
    dups = len(un) - len(unique)
    expected = hi - lo + 1
    received = len([s for s in unique if lo <= s <= hi])
    missing = tuple(s % SEQ_MOD for s in range(lo, hi + 1) if s not in unique) if expected <= 1_000_000 else ()
    return LossReport(expected, received, expected - received, (expected - received) / expected, dups,
                      reordered, missing)


@dataclass(frozen=True)
class Pairing:
    """RX samples joined to TX beacons by (tx_id, seq)."""

    pairs: list[tuple[object, object]]  # (tx record, rx sample)
    unmatched_rx: list[object]
    lost: list[object]  # tx records never received
    duplicates: int
    per_tx: dict[int, LossReport]


def pair_by_seq(tx_records: Iterable[object], rx_samples: Iterable[object]) -> Pairing:
    """Join on (tx_id, seq); the first RX sample of a key is paired, later ones count as duplicates.

    Records need `tx_id` and `seq` attributes (e.g. `Beacon` and `RssiReading`); times are ignored.
    """
    tx_by_key: dict[tuple[int, int], object] = {}
    for t in tx_records:
        tx_by_key.setdefault((int(t.tx_id), int(t.seq) % SEQ_MOD), t)  # type: ignore[attr-defined]
    pairs, unmatched = [], []
    seen: set[tuple[int, int]] = set()
    dups = 0
    rx_seqs: dict[int, list[int]] = {}
    for s in rx_samples:
        tx_id, seq = getattr(s, "tx_id", None), getattr(s, "seq", None)
        if tx_id is None or seq is None:
            unmatched.append(s)
            continue
        key = (int(tx_id), int(seq) % SEQ_MOD)
        rx_seqs.setdefault(key[0], []).append(key[1])
        if key in seen:
            dups += 1
            continue
        seen.add(key)
        if key in tx_by_key:
            pairs.append((tx_by_key[key], s))
        else:
            unmatched.append(s)
    lost = [t for k, t in tx_by_key.items() if k not in seen]
    per_tx = {}
    tx_ids = {k[0] for k in tx_by_key} | set(rx_seqs)
    for tid in tx_ids:
        sent = [k[1] for k in tx_by_key if k[0] == tid]
        got = rx_seqs.get(tid, [])
        if sent:
            un_sent = unwrap_seq(sent)
            first, last = sent[un_sent.index(min(un_sent))], sent[un_sent.index(max(un_sent))]
            per_tx[tid] = seq_loss(got, first=first, last=last) if got else LossReport(
                len(set(sent)), 0, len(set(sent)), 1.0, 0, 0)
        else:
            per_tx[tid] = seq_loss(got)
    return Pairing(pairs, unmatched, lost, dups, per_tx)
