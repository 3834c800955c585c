"""Serial RSSI sensors: our CRC line protocol, multi-Spin binary frames, esp-csi CSV rows.

The sensor's clock (`dev_us`) is mapped to host time by fitting t_host ≈ a + b·t_dev on the
lower envelope of arrival delays (`DeviceClockFit`): the smallest delays are the ones least
inflated by buffering, so the fit follows them. The fit is applied once, when a line-protocol
record is read (`SerialReader._captured_s`): the reading carries the capture time on the
reader's clock in `t_clock_s`, its epoch equivalent in `t_s` and the arrival time in
`t_host_ns`. The other formats are stamped when read (esp-csi's `local_timestamp_us` is kept in
`t_dev_us`, unfitted).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from typing import Any

from daq.clock import Clock
from daq.devices.rssi import RssiReading, RssiSourceError, host_times, spec_option
from daq.protocols.rssi_serial import (
    MultiSpinDecoder,
    RssiLineDecoder,
    SerialFormatError,
    parse_esp_csi,
)
from daq.transport import Transport, TransportClosed, TransportError, open_transport

DEFAULT_BAUD = {"line": 115200, "multispin": 38400, "esp-csi": 921600}


class DeviceClockFit:
    """t_host ≈ a + b·t_dev from the lower envelope of (host − device) delays, in seconds."""

    def __init__(self, window: int = 512, refit_every: int = 16) -> None:
        self.window = window
        self.refit_every = refit_every
        self._pairs: deque[tuple[float, float]] = deque(maxlen=window)
        self._added = 0
        self.a = 0.0
        self.b = 1.0

    def add(self, t_dev_s: float, t_host_s: float) -> None:
        self._pairs.append((t_dev_s, t_host_s))
        self._added += 1
        if len(self._pairs) < 64:
            self.a, self.b = min(h - d for d, h in self._pairs), 1.0
            return
        if self._added % self.refit_every:
            return
        # lower envelope: the minimum delay in each of 8 slices of device time, then a line fit
        pts = sorted(self._pairs)
        k = len(pts) // 8
        env = [min(pts[i:i + k], key=lambda p: p[1] - p[0]) for i in range(0, 8 * k, k)]
        n = len(env)
        mx = sum(d for d, _ in env) / n
        my = sum(h for _, h in env) / n
        sxx = sum((d - mx) ** 2 for d, _ in env)
        if sxx <= 0:
            return
        self.b = sum((d - mx) * (h - my) for d, h in env) / sxx
        self.a = my - self.b * mx

    def host_time(self, t_dev_s: float) -> float:
        return self.a + self.b * t_dev_s


class SerialReader:
    """Reads a sensor over any transport URL (serial port, pty, socket)."""

    def __init__(self, spec: str, device: str, *, fmt: str = "line", baud: int | None = None,
                 n_nodes: int | None = None, with_corr: bool = True, header: str | None = None,
                 clock: Clock, transport: Transport | None = None, source: str | None = None) -> None:
        if fmt not in DEFAULT_BAUD:
            raise RssiSourceError(f"{spec}: fmt must be one of {sorted(DEFAULT_BAUD)}, got {fmt!r}")
        if fmt == "multispin" and not n_nodes:
            raise RssiSourceError(f"{spec}: multispin needs the node count, e.g. ?fmt=multispin&n=4")
        self.spec = spec
        self.device = device
        self.fmt = fmt
        self.baud = baud or DEFAULT_BAUD[fmt]
        self.clock = clock
        self.source = source or f"serial:{fmt}"
        self._transport = transport
        self._line = RssiLineDecoder()
        self._spin = (MultiSpinDecoder(n_nodes, with_corr=with_corr)
                      if fmt == "multispin" and n_nodes else None)
        self._header = header.split(",") if header else None
        self._esp_buf = bytearray()
        self.clock_fit = DeviceClockFit()
        self._stop = clock.event()
        self.bad_records = 0

    def open(self) -> None:
        if self._transport is not None:
            return
        url = self.device if "://" in self.device else f"serial:{self.device}?baud={self.baud}"
        try:
            self._transport = open_transport(url)
        except (TransportError, OSError) as exc:
            raise RssiSourceError(f"{self.spec}: cannot open {self.device}: {exc}") from None

    def close(self) -> None:
        self._stop.set()
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def describe(self) -> dict[str, Any]:
        return {"backend": self.source, "device": self.device, "baud": self.baud, "bad_records": self.bad_records
                + self._line.bad_lines + (self._spin.dropped_bytes if self._spin else 0)}

    def samples(self) -> Iterator[RssiReading]:
        if self._transport is None:
            self.open()
        while not self._stop.is_set():
            transport = self._transport
            if transport is None:
                return
            try:
                chunk = transport.read(4096, timeout_s=0.2)
            except TransportClosed:
                return
            except (TransportError, OSError) as exc:
                if self._stop.is_set():
                    return
                raise RssiSourceError(f"{self.spec}: read failed: {exc}") from None
            if chunk:
                yield from self.feed(chunk)

    def _captured_s(self, dev_us: int, now_s: float) -> float:
        """The one place the device-clock fit is applied: a record stamped `dev_us` by the
        sensor and read at `now_s` (s, this reader's clock) was captured at the fitted time,
        never after it was read."""
        self.clock_fit.add(dev_us * 1e-6, now_s)
        return min(now_s, self.clock_fit.host_time(dev_us * 1e-6))

    def feed(self, chunk: bytes) -> list[RssiReading]:
        """Decode a chunk of sensor bytes into samples stamped with the host clocks now."""
        t, host_ns, mono_ns = host_times(self.clock)
        now_s = self.clock.now()
        out: list[RssiReading] = []
        if self.fmt == "line":
            for r, raw in self._line.feed(chunk):
                t_clock_s = self._captured_s(r.dev_us, now_s)
                out.append(RssiReading(
                    t_s=t - (now_s - t_clock_s), rssi_dbm=r.rssi_dbm, source=self.source, t_host_ns=host_ns,
                    t_mono_ns=mono_ns, t_clock_s=t_clock_s, noise_dbm=r.noise_dbm,
                    channel_mhz=_channel_mhz(r.channel), tx_mac=r.src_mac, seq=r.seq,
                    t_dev_us=r.dev_us, raw=raw.decode("ascii", "replace").rstrip("\n")))
        elif self.fmt == "multispin":
            assert self._spin is not None
            for f in self._spin.feed(chunk):
                for node, v in enumerate(f.rss_dbm, start=1):
                    if node == f.tx_id:
                        continue  # a node does not hear itself
                    out.append(RssiReading(
                        t_s=t, rssi_dbm=v, source=self.source, t_host_ns=host_ns, t_mono_ns=mono_ns,
                        channel_mhz=2405 + 5 * (f.channel - 11), tx_id=f.tx_id, seq=f.counter,
                        antenna=node, flags=("rx_node",), raw=f.raw))
        else:
            self._esp_buf += chunk
            while b"\n" in self._esp_buf:
                line, _, rest = bytes(self._esp_buf).partition(b"\n")
                self._esp_buf = bytearray(rest)
                text = line.decode("utf-8", "replace").strip()
                if text.startswith("type,"):
                    self._header = text.split(",")
                    continue
                if not text.startswith("CSI_DATA") or self._header is None:
                    continue
                try:
                    row = parse_esp_csi(text, self._header)
                except SerialFormatError:
                    self.bad_records += 1
                    continue
                out.append(RssiReading(
                    t_s=t, rssi_dbm=row.rssi_dbm, source=self.source, t_host_ns=host_ns, t_mono_ns=mono_ns,
                    noise_dbm=row.noise_floor_dbm, channel_mhz=_channel_mhz(row.channel), tx_mac=row.mac,
                    seq=row.seq, t_dev_us=row.local_timestamp_us, raw=text))
        return out


def _channel_mhz(channel: int | None) -> int | None:
    """802.11 channel number -> centre frequency (MHz); 2.4 GHz 1-14, 5 GHz 32-177."""
    if channel is None:
        return None
    if channel == 14:
        return 2484
    if 1 <= channel <= 13:
        return 2407 + 5 * channel
    if 32 <= channel <= 177:
        return 5000 + 5 * channel
    return None


def open_spec(spec: str, target: str, options: dict[str, str], clock: Clock) -> SerialReader:
    """`serial:DEVICE[?baud=&fmt=&n=&corr=&header=]` (registered in `daq.devices.rssi.READERS`)."""
    return SerialReader(spec, target, fmt=options.get("fmt", "line"),
                        baud=spec_option(options, "baud", spec, int, None),
                        n_nodes=spec_option(options, "n", spec, int, None),
                        with_corr=options.get("corr", "1") != "0",
                        header=options.get("header"), clock=clock)
