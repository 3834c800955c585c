"""Parsers for `iw dev X station dump` / `station get` and `iw dev X link` text (sans-IO).

Formats are iw's own printf strings (`station.c`, `link.c`): each field is `"\\n\\t<key>:\\t<value>"`,
chains as `"[c0, c1] "` before `dBm`. Keys are parsed by name, never by order (iw 6.17 moved the
flag lines); values may follow tabs, spaces or nothing. iw >= 6.17 adds `Link <id>:` sub-blocks
indented once more, which attach to their station. `link` prints `freq: 2447` up to iw 6.6 and
`freq: 2447.0` (MHz plus an S1G kHz offset) since 6.7. Signals are dBm, times ms, rates Mbit/s.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from daq.errors import DataError

_SIGNAL = re.compile(r"^(-?\d+)\s*(?:\[\s*(-?\d+(?:\s*,\s*-?\d+)*)\s*\])?\s*dBm")
_STATION = re.compile(r"^Station\s+([0-9a-fA-F:]{17})\s*(?:\(on\s+(\S+)\))?")
_LINK_BLOCK = re.compile(r"^Link\s+(\d+)\s*:\s*$")
_FIRST_LINE = re.compile(
    r"^(Connected to|Joined IBSS|Authenticated with|Joined mesh)\s+([0-9a-fA-F:]{17})?\s*(?:\(on\s+(\S+)\))?"
)
_RATE = re.compile(r"^(\d+(?:\.\d+)?)\s*MBit/s")

PLAUSIBLE_DBM = (-120, 0)


class IwTextError(DataError, ValueError):
    """Text that is not `iw` output of the expected kind (the only error these parsers raise)."""


def _int(text: str) -> int:
    """A decimal integer of iw's output; `IwTextError` for one Python refuses (over 4300 digits)."""
    try:
        return int(text)
    except ValueError:
        raise IwTextError(f"iw: integer {text[:20]}... ({len(text)} digits) is not a plausible value") from None


def parse_signal(value: str) -> tuple[int, tuple[int, ...]] | None:
    """`-14 [-17, -18] dBm` -> (-14, (-17, -18)); None when the value is not a signal."""
    m = _SIGNAL.match(value.strip())
    if not m:
        return None
    chains = tuple(_int(c) for c in m.group(2).split(",")) if m.group(2) else ()
    return _int(m.group(1)), chains


def _rate(value: str | None) -> float | None:
    m = _RATE.match(value.strip()) if value else None
    return float(m.group(1)) if m else None


def _int_prefix(value: str | None) -> int | None:
    m = re.match(r"^\s*(-?\d+)", value) if value else None
    return _int(m.group(1)) if m else None


@dataclass
class StationInfo:
    """One station entry of `iw station dump`: raw key/values plus the decoded numbers."""

    mac: str
    iface: str | None
    fields: dict[str, str] = field(default_factory=dict)
    links: dict[int, dict[str, str]] = field(default_factory=dict)
    text: str = ""

    def _signal(self, key: str) -> tuple[int, tuple[int, ...]] | None:
        v = self.fields.get(key)
        return parse_signal(v) if v is not None else None

    @property
    def signal_dbm(self) -> int | None:
        s = self._signal("signal")
        return s[0] if s else None

    @property
    def chains_dbm(self) -> tuple[int, ...]:
        s = self._signal("signal")
        return s[1] if s else ()

    @property
    def signal_avg_dbm(self) -> int | None:
        s = self._signal("signal avg")
        return s[0] if s else None

    @property
    def avg_chains_dbm(self) -> tuple[int, ...]:
        s = self._signal("signal avg")
        return s[1] if s else ()

    @property
    def beacon_signal_avg_dbm(self) -> int | None:
        s = self._signal("beacon signal avg")
        return s[0] if s else None

    @property
    def last_ack_signal_dbm(self) -> int | None:
        s = self._signal("last ack signal")
        return s[0] if s else None

    @property
    def rx_packets(self) -> int | None:
        return _int_prefix(self.fields.get("rx packets"))

    @property
    def inactive_ms(self) -> int | None:
        return _int_prefix(self.fields.get("inactive time"))

    @property
    def rx_bitrate_mbps(self) -> float | None:
        return _rate(self.fields.get("rx bitrate"))

    @property
    def tx_bitrate_mbps(self) -> float | None:
        return _rate(self.fields.get("tx bitrate"))


def _indent(line: str) -> int:
    return len(line.expandtabs(8)) - len(line.expandtabs(8).lstrip())


def parse_station_dump(text: str) -> list[StationInfo]:
    """All station blocks of `iw dev X station dump` (or one of `station get`)."""
    stations: list[StationInfo] = []
    current: StationInfo | None = None
    block_indent: int | None = None  # indentation of an open `Link n:` or table key
    link_id: int | None = None
    lines: list[str] = []
    for raw in text.splitlines():
        line = raw.rstrip("\r\n")
        if not line.strip():
            continue
        m = _STATION.match(line.strip()) if _indent(line) == 0 else None
        if m:
            if current is not None:
                current.text = "\n".join(lines)
            current = StationInfo(m.group(1).lower(), m.group(2))
            stations.append(current)
            block_indent, link_id, lines = None, None, [line]
            continue
        if current is None:
            if stations or line.strip():
                raise IwTextError(f"iw station dump: text before the first `Station` line: {line!r}")
            continue
        lines.append(line)
        ind = _indent(line)
        if block_indent is not None and ind <= block_indent:
            block_indent, link_id = None, None
        body = line.strip()
        lm = _LINK_BLOCK.match(body)
        if lm:
            block_indent, link_id = ind, _int(lm.group(1))
            current.links[link_id] = {}
            continue
        if ":" not in body:
            continue  # MSDU/TXQ table rows and other colon-less lines
        key, value = body.split(":", 1)
        key, value = key.strip(), value.strip()
        if block_indent is not None:
            if link_id is not None:
                current.links[link_id][key] = value
            continue
        if not value:
            block_indent, link_id = ind, None  # a table header such as `TXQs:`; skip its rows
            continue
        current.fields[key] = value
    if current is not None:
        current.text = "\n".join(lines)
    return stations


@dataclass(frozen=True)
class LinkInfo:
    """`iw dev X link`: the current association and the last signal from the AP."""

    state: str  # "connected" | "ibss" | "authenticated" | "mesh"
    bssid: str | None
    iface: str | None
    ssid: str | None
    freq_mhz: int | None
    freq_offset_khz: int
    signal_dbm: int | None
    rx_bitrate_mbps: float | None
    tx_bitrate_mbps: float | None
    rx_packets: int | None
    implausible: bool  # signal outside -120..0 dBm: kept, flagged
    text: str


_STATES = {"Connected to": "connected", "Joined IBSS": "ibss", "Authenticated with": "authenticated",
           "Joined mesh": "mesh"}


def parse_iw_link(text: str) -> LinkInfo | None:
    """Parse `iw dev X link`; None for `Not connected.`."""
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise IwTextError("iw link: empty output")
    first = lines[0].strip()
    if first.startswith("Not connected"):
        return None
    m = _FIRST_LINE.match(first)
    if not m:
        raise IwTextError(f"iw link: unexpected first line {first!r}")
    fields: dict[str, str] = {}
    for ln in lines[1:]:
        if ":" in ln:
            k, v = ln.strip().split(":", 1)
            fields.setdefault(k.strip(), v.strip())
    freq = fields.get("freq")
    freq_mhz, offset = None, 0
    if freq:
        fm = re.match(r"^(\d+)(?:\.(\d+))?", freq)
        if not fm:
            raise IwTextError(f"iw link: bad freq {freq!r}")
        freq_mhz, offset = _int(fm.group(1)), _int(fm.group(2) or "0")
    sig = parse_signal(fields["signal"]) if "signal" in fields else None
    rx = re.search(r"\((\d+) packets\)", fields.get("RX", ""))
    signal = sig[0] if sig else None
    implausible = signal is not None and not (PLAUSIBLE_DBM[0] <= signal <= PLAUSIBLE_DBM[1] - 1)
    return LinkInfo(
        state=_STATES[m.group(1)],
        bssid=m.group(2).lower() if m.group(2) else None,
        iface=m.group(3),
        ssid=fields.get("SSID"),
        freq_mhz=freq_mhz,
        freq_offset_khz=offset,
        signal_dbm=signal,
        rx_bitrate_mbps=_rate(fields.get("rx bitrate")),
        tx_bitrate_mbps=_rate(fields.get("tx bitrate")),
        rx_packets=_int(rx.group(1)) if rx else None,
        implausible=implausible,
        text=text,
    )
