"""Serial RSSI sensors (sans-IO): our line protocol with CRC-8, multi-Spin binary frames, esp-csi CSV.

Our sensor writes one line per received packet:
`RSSI,<dev_us>,<src_mac>,<seq>,<rssi_dbm>,<noise_dbm>,<chan>*<crc8>\\n`, CRC-8 (polynomial 0x07,
init 0, no reflection, no final xor) over the bytes before `*`, as two hex digits. An empty
`rssi_dbm` means a packet heard without a signal value, an empty `noise_dbm` no noise value.

multi-Spin (Univ. of Utah SPAN lab) listen nodes write, at 38 400 baud, `u16 packet_counter`
(LE), `i8 tx_id`, `i8 rss[N]`, `u8 corr[N]`, `i8 channel`, then `EF BE` (0xBEEF LE): 2N + 6
bytes (N + 6 in the older layout without `corr`). RSS 127 means missing. `EF BE` can occur in
the payload, so frames are found by length and suffix, resyncing by one byte.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass

from daq.errors import DataError

MAX_LINE_BYTES = 256
SPIN_HOLE = 127
SPIN_SUFFIX = b"\xef\xbe"


class SerialFormatError(DataError, ValueError):
    """A sensor line or record that does not decode; the message says what is wrong."""


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _crc8_table()


def crc8(data: bytes) -> int:
    """CRC-8, polynomial 0x07, init 0 (CRC-8/SMBUS), table-driven."""
    crc = 0
    table = _CRC8_TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc


@dataclass(frozen=True)
class SensorReading:
    """One packet heard by our sensor: device clock µs, transmitter, sequence, dBm, channel."""

    dev_us: int
    src_mac: str
    seq: int
    rssi_dbm: int | None
    noise_dbm: int | None
    channel: int


_MAC = re.compile(r"^[0-9a-f]{2}(:[0-9a-f]{2}){5}$")


def encode_rssi_line(r: SensorReading) -> bytes:
    """The line (with CRC and newline) our sensor writes for `r`."""
    body = "RSSI,{},{},{},{},{},{}".format(
        r.dev_us, r.src_mac.lower(), r.seq,
        "" if r.rssi_dbm is None else r.rssi_dbm, "" if r.noise_dbm is None else r.noise_dbm, r.channel,
    ).encode("ascii")
    return body + b"*%02X\n" % crc8(body)


def parse_rssi_line(line: bytes | str) -> SensorReading:
    """Decode one line of our sensor protocol (trailing CR/LF allowed)."""
    raw = line.encode("latin-1") if isinstance(line, str) else bytes(line)
    raw = raw.rstrip(b"\r\n")
    star = raw.rfind(b"*")
    if not raw.startswith(b"RSSI,") or star < 0:
        raise SerialFormatError(f"not an RSSI line: {raw[:60]!r}")
    body, crc_text = raw[:star], raw[star + 1 :]
    try:
        crc = int(crc_text, 16)
    except ValueError:
        raise SerialFormatError(f"RSSI line: bad CRC field {crc_text!r}") from None
    if len(crc_text) != 2 or crc != crc8(body):
        raise SerialFormatError(f"RSSI line: CRC mismatch (line says {crc_text!r}, computed {crc8(body):02X})")
    parts = body.decode("ascii", "replace").split(",")
    if len(parts) != 7:
        raise SerialFormatError(f"RSSI line: expected 7 fields, got {len(parts)}: {body!r}")
    _, dev_us, mac, seq, rssi, noise, chan = parts
    mac = mac.lower()
    if not _MAC.match(mac):
        raise SerialFormatError(f"RSSI line: bad source MAC {mac!r}")
    try:
        return SensorReading(int(dev_us), mac, int(seq), int(rssi) if rssi else None,
                             int(noise) if noise else None, int(chan))
    except ValueError:
        raise SerialFormatError(f"RSSI line: non-integer field in {body!r}") from None


class RssiLineDecoder:
    """Feed any chunking of the sensor's byte stream; yields readings, counts bad lines."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.bad_lines = 0
        self.errors: list[str] = []

    def feed(self, data: bytes) -> list[tuple[SensorReading, bytes]]:
        """New (reading, raw line) pairs; garbage and bad-CRC lines are dropped and counted."""
        self._buf += data
        out = []
        while True:
            nl = self._buf.find(b"\n")
            if nl < 0:
                if len(self._buf) > MAX_LINE_BYTES:
                    self._drop(f"{len(self._buf)} bytes without a newline")
                    del self._buf[:]
                break
            line = bytes(self._buf[: nl + 1])
            del self._buf[: nl + 1]
            start = line.find(b"RSSI,")
            if start > 0:
                line = line[start:]
            if not line.strip():
                continue
            try:
                out.append((parse_rssi_line(line), line))
            except SerialFormatError as exc:
                self._drop(str(exc))
        return out

    def _drop(self, why: str) -> None:
        self.bad_lines += 1
        self.errors = (self.errors + [why])[-20:]


@dataclass(frozen=True)
class SpinFrame:
    """One multi-Spin record: RSS (dBm, None = missing) of each node as heard from `tx_id`."""

    counter: int
    tx_id: int
    rss_dbm: tuple[int | None, ...]
    corr: tuple[int, ...]
    channel: int
    raw: bytes


def encode_spin_frame(counter: int, tx_id: int, rss: list[int | None], corr: list[int] | None,
                      channel: int) -> bytes:
    """The bytes a listen node writes for one packet (for simulators and tests)."""
    out = bytearray(counter.to_bytes(2, "little"))
    out += tx_id.to_bytes(1, "little", signed=True)
    out += bytes((SPIN_HOLE if v is None else v) & 0xFF for v in rss)
    if corr is not None:
        out += bytes(corr)
    out += channel.to_bytes(1, "little", signed=True)
    return bytes(out + SPIN_SUFFIX)


class MultiSpinDecoder:
    """Frame multi-Spin records by their known length and suffix, resyncing one byte at a time."""

    def __init__(self, n_nodes: int, *, with_corr: bool = True) -> None:
        if n_nodes < 1:
            raise ValueError(f"multi-Spin node count must be >= 1, got {n_nodes}")
        self.n = n_nodes
        self.with_corr = with_corr
        self.frame_len = (2 * n_nodes if with_corr else n_nodes) + 6
        self._buf = bytearray()
        self.dropped_bytes = 0

    def _valid(self, f: bytes) -> bool:
        if f[-2:] != SPIN_SUFFIX:
            return False
        tx = int.from_bytes(f[2:3], "little", signed=True)
        chan = int.from_bytes(f[-3:-2], "little", signed=True)
        return 0 <= tx <= self.n and 11 <= chan <= 26

    def feed(self, data: bytes) -> list[SpinFrame]:
        self._buf += data
        out = []
        while len(self._buf) >= self.frame_len:
            f = bytes(self._buf[: self.frame_len])
            if not self._valid(f):
                del self._buf[0]
                self.dropped_bytes += 1
                continue
            del self._buf[: self.frame_len]
            n = self.n
            rss = tuple(None if v == SPIN_HOLE else v for v in
                        (int.from_bytes(f[3 + i : 4 + i], "little", signed=True) for i in range(n)))
            corr = tuple(f[3 + n : 3 + 2 * n]) if self.with_corr else ()
            out.append(SpinFrame(int.from_bytes(f[:2], "little"), f[2] if f[2] < 128 else f[2] - 256,
                                 rss, corr, int.from_bytes(f[-3:-2], "little", signed=True), f))
        return out


@dataclass(frozen=True)
class EspCsiRow:
    """The RSSI-relevant columns of one esp-csi `CSI_DATA` row."""

    seq: int | None
    mac: str
    rssi_dbm: int
    noise_floor_dbm: int | None
    channel: int | None
    local_timestamp_us: int | None


def parse_esp_csi(line: str, header: list[str] | str) -> EspCsiRow:
    """Parse a `CSI_DATA,...` CSV row by the column names of `header` (never by position)."""
    if isinstance(header, str):
        try:
            header = next(csv.reader([header]), [])
        except csv.Error as exc:
            raise SerialFormatError(f"esp-csi: malformed CSV header: {exc}") from None
    cols = [h.strip() for h in header]
    try:
        values = next(csv.reader([line.strip()]))
    except StopIteration:
        raise SerialFormatError("esp-csi: empty line") from None
    except csv.Error as exc:
        raise SerialFormatError(f"esp-csi: malformed CSV: {exc}") from None
    if not values or values[0] != "CSI_DATA":
        raise SerialFormatError(f"esp-csi: not a CSI_DATA row: {line[:60]!r}")
    if len(values) != len(cols):
        raise SerialFormatError(f"esp-csi: {len(values)} values for {len(cols)} header columns")
    row = dict(zip(cols, values, strict=False))

    def opt(name: str) -> int | None:
        v = row.get(name)
        return int(v) if v not in (None, "") else None

    try:
        seq = opt("seq") if "seq" in row else opt("id")
        if "rssi" not in row or "mac" not in row:
            raise SerialFormatError("esp-csi: header lacks `mac` or `rssi`")
        return EspCsiRow(seq, row["mac"].lower(), int(row["rssi"]), opt("noise_floor"), opt("channel"),
                         opt("local_timestamp"))
    except ValueError as exc:
        raise SerialFormatError(f"esp-csi: non-integer value ({exc})") from None
