"""RSSI readers: one sample record for every source, and `open_reader(spec)` to pick a backend.

Sources (SPEC): `iw:IFACE`, `nl80211:IFACE`, `procfs:IFACE`, `radiotap:IFACE`, `pcap:FILE`,
`serial:DEVICE[?baud=&fmt=line|multispin|esp-csi&n=]`. Options follow `?` as in URLs, e.g.
`nl80211:wlan0?peer=02:00:00:00:00:02&hz=20`, `radiotap:mon0?ta=02:00:00:00:00:02`. The
simulated source (`sim:CONFIG.yaml`) is a simulated serial sensor on a pty
(`daq.sim.rssi_sensor`) read by the serial backend; the command line wires the two.

Every backend yields `RssiReading` records with both host clocks and the raw line/frame; the
campaign turns each into the run's one sample record (`RssiReading.to_sample`,
`daq.store.sample.RssiSample`) where it takes it from the reader. A
live source that cannot open (no interface, no privileges, no tool) raises `RssiSourceError`
with a one-line message naming the source and the reason.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol
from urllib.parse import parse_qs

from daq.clock import Clock, RealClock
from daq.errors import DeviceError
from daq.store.sample import RssiSample


class RssiSourceError(DeviceError, OSError):
    """An RSSI source that cannot be opened or read; the message names the source and why."""


@dataclass(frozen=True)
class RssiReading:
    """One received-signal reading as a backend parsed it (dBm, MHz, ns/µs/ms as named; None
    where the source lacks it)."""

    t_s: float  # seconds since the epoch: capture time (pcap/radiotap) or host read time
    rssi_dbm: int | None  # combined signal; None for a frame without a signal field
    source: str  # "nl80211" | "iw_text" | "procfs" | "radiotap" | "pcap" | "serial:<fmt>" | "sim"
    t_host_ns: int = 0  # CLOCK_REALTIME on the receiver at read/capture
    t_mono_ns: int = 0  # CLOCK_MONOTONIC on the receiver at read (pcap: when the file was read)
    chain_rssi_dbm: tuple[int, ...] = ()
    antenna: int | None = None
    noise_dbm: int | None = None
    rssi_avg_dbm: int | None = None
    channel_mhz: int | None = None
    rate_mbps: float | None = None
    iface: str | None = None
    tx_mac: str | None = None
    tx_id: int | None = None
    seq: int | None = None
    wlan_seq: int | None = None
    rx_packets: int | None = None
    inactive_ms: int | None = None
    t_dev_us: int | None = None
    # capture time on the reader's clock (s) when it is not the read time: a sensor's own clock
    # (`t_dev_us`) fitted onto it, by the reader that owns the fit
    t_clock_s: float | None = None
    flags: tuple[str, ...] = ()
    raw: bytes | str = field(default=b"", repr=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping (raw bytes as hex, tuples as lists)."""
        d = asdict(self)
        d["chain_rssi_dbm"] = list(self.chain_rssi_dbm)
        d["flags"] = list(self.flags)
        d["raw"] = self.raw.hex() if isinstance(self.raw, bytes) else self.raw
        return d

    def to_sample(self, now_s: float) -> RssiSample:
        """The run's sample of this reading, on the reader's clock (the run clock): captured at
        `t_clock_s` (a device clock the reader fitted), else when read (`t_mono_ns`), else
        `now_s`; a reading without a signal value is a lost packet (NaN)."""
        if self.t_clock_s is not None:
            t_s = self.t_clock_s
        else:
            t_s = self.t_mono_ns / 1e9 if self.t_mono_ns else now_s
        return RssiSample(
            t_s=t_s, rssi_dbm=math.nan if self.rssi_dbm is None else float(self.rssi_dbm),
            seq=self.seq, channel_mhz=None if self.channel_mhz is None else float(self.channel_mhz),
            noise_dbm=None if self.noise_dbm is None else float(self.noise_dbm), source=self.source)


CSV_COLUMNS = ("t_s", "rssi_dbm", "source", "iface", "tx_mac", "tx_id", "seq", "wlan_seq", "channel_mhz",
               "noise_dbm", "antenna", "chain_rssi_dbm", "rssi_avg_dbm", "rx_packets", "t_dev_us", "flags")


class RssiReader(Protocol):
    """What every backend offers."""

    spec: str

    def open(self) -> None: ...

    def close(self) -> None: ...

    def samples(self) -> Iterator[RssiReading]: ...

    def describe(self) -> dict[str, Any]: ...


def host_times(clock: Clock) -> tuple[float, int, int]:
    """(t_s, t_host_ns, t_mono_ns) from the injected clock."""
    wall = clock.wall_time()
    return wall, int(wall * 1e9), int(clock.now() * 1e9)


def interface_info(iface: str) -> dict[str, Any]:
    """What sysfs says about a network interface: driver, phy, link type, state (for start documents)."""
    import os
    from pathlib import Path

    base = Path("/sys/class/net", iface)
    info: dict[str, Any] = {"iface": iface, "exists": base.exists()}
    if not base.exists():
        return info
    for key, rel in (("type", "type"), ("operstate", "operstate"), ("phy", "phy80211/name"), ("mac", "address")):
        try:
            info[key] = (base / rel).read_text().strip()
        except OSError:
            pass
    try:
        info["driver"] = os.path.basename(os.readlink(base / "device" / "driver"))
    except OSError:
        pass
    return info


def parse_spec(spec: str) -> tuple[str, str, dict[str, str]]:
    """`kind:target?k=v&...` -> (kind, target, options)."""
    kind, sep, rest = spec.partition(":")
    if not sep or not rest:
        raise RssiSourceError(
            f"bad RSSI source {spec!r}: expected KIND:TARGET with KIND one of "
            "iw, nl80211, procfs, radiotap, pcap, serial, sim")
    target, _, query = rest.partition("?")
    options = {k: v[-1] for k, v in parse_qs(query, keep_blank_values=True).items()}
    return kind, target, options


def spec_option(options: dict[str, str], key: str, spec: str, cast: type, default: Any) -> Any:
    """Option `key` of a SPEC cast to `cast` (`default` when absent); a clear error if it is not."""
    if key not in options:
        return default
    try:
        return cast(options[key])
    except ValueError:
        raise RssiSourceError(f"{spec}: option {key}={options[key]!r} is not a {cast.__name__}") from None


def hz_option(spec: str, options: dict[str, str]) -> float:
    """The polling rate `hz` (Hz, default 20), which must be positive."""
    hz = float(spec_option(options, "hz", spec, float, 20.0))
    if hz <= 0:
        raise RssiSourceError(f"{spec}: hz must be > 0")
    return hz


def peer_option(options: dict[str, str]) -> str | None:
    """The peer's MAC address (`peer`, or `ta` for the capture sources), lower-cased."""
    peer = options.get("peer", options.get("ta"))
    return peer.lower() if peer else None


# SPEC kind -> ("module:function" opening it, its options); (spec, target, options, clock) ->
# reader. Backends are imported by name when a SPEC of their kind is opened.
READERS: dict[str, tuple[str, frozenset[str]]] = {
    "iw": ("daq.devices.rssi_iw:open_spec", frozenset({"peer", "hz", "mode"})),
    "nl80211": ("daq.devices.rssi_nl80211:open_spec", frozenset({"peer", "hz"})),
    "procfs": ("daq.devices.rssi_procfs:open_spec", frozenset({"hz", "path"})),
    "radiotap": ("daq.devices.rssi_radiotap:open_live_spec", frozenset({"ta", "port", "save"})),
    "pcap": ("daq.devices.rssi_radiotap:open_pcap_spec", frozenset({"ta", "port"})),
    "serial": ("daq.devices.rssi_serial:open_spec",
               frozenset({"baud", "fmt", "n", "corr", "header"})),
}


def open_reader(spec: str, *, clock: Clock | None = None) -> RssiReader:
    """Create (not yet opened) the reader a SPEC names (`READERS`)."""
    clock = clock or RealClock()
    kind, target, opt = parse_spec(spec)
    if kind not in READERS:
        if kind == "sim":
            raise RssiSourceError(f"{spec}: the simulated source is served by `daq rssi read` "
                                  "(daq.sim.rssi_sensor); open its pty with serial:")
        raise RssiSourceError(f"{spec}: unknown RSSI source kind {kind!r} "
                              f"({', '.join(READERS)}, sim)")
    target_fn, allowed = READERS[kind]
    unknown = set(opt) - allowed
    if unknown:
        raise RssiSourceError(f"{spec}: unknown option(s) {sorted(unknown)} for {kind} "
                              f"(allowed: {sorted(allowed)})")
    module_name, _, function = target_fn.partition(":")
    opener = getattr(importlib.import_module(module_name), function)
    reader: RssiReader = opener(spec, target, opt, clock)
    return reader


# ---- aggregates ------------------------------------------------------------------------------
@dataclass(frozen=True)
class StopStats:
    """Per-stop aggregates: count, loss, dB mean, mW mean (as dBm), median, sd (dB)."""

    count: int
    expected: int
    loss_ratio: float
    mean_db: float
    mean_mw_dbm: float
    median_db: float
    sd_db: float


def stop_stats(rssi_dbm: Iterable[float | int | None], expected: int | None = None) -> StopStats:
    """Aggregate the samples of one stop; `expected` = packets sent (default: samples given)."""
    vals = [float(v) for v in rssi_dbm if v is not None and not math.isnan(float(v))]
    exp = len(vals) if expected is None else expected
    if not vals:
        nan = float("nan")
        return StopStats(0, exp, 1.0 if exp else nan, nan, nan, nan, nan)
    n = len(vals)
    mean = sum(vals) / n
    mw = 10 * math.log10(sum(10 ** (v / 10) for v in vals) / n)
    srt = sorted(vals)
    med = srt[n // 2] if n % 2 else 0.5 * (srt[n // 2 - 1] + srt[n // 2])
    sd = math.sqrt(sum((v - mean) ** 2 for v in vals) / (n - 1)) if n > 1 else 0.0
    return StopStats(n, exp, 1 - n / exp if exp else float("nan"), mean, mw, med, sd)
