"""`iw` text backend: `iw dev IFACE station dump` (per peer) or `iw dev IFACE link` (the AP)."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Callable

from daq.clock import Clock
from daq.devices.rssi import RssiReading, RssiSourceError, host_times, hz_option, peer_option
from daq.devices.rssi_poll import PollReader
from daq.protocols.iw_text import (
    PLAUSIBLE_DBM,
    IwTextError,
    StationInfo,
    parse_iw_link,
    parse_station_dump,
)

Runner = Callable[[list[str]], tuple[int, str, str]]


def run_command(argv: list[str]) -> tuple[int, str, str]:
    """Run a command, returning (exit code, stdout, stderr)."""
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=5.0, check=False)
    return proc.returncode, proc.stdout, proc.stderr


def station_sample(st: StationInfo, t: tuple[float, int, int], source: str = "iw_text") -> RssiReading:
    """Map one parsed station entry to a sample (an implausible signal is kept and flagged)."""
    sig = st.signal_dbm
    implausible = sig is not None and not (PLAUSIBLE_DBM[0] <= sig < PLAUSIBLE_DBM[1])
    return RssiReading(
        t_s=t[0], rssi_dbm=st.signal_dbm, source=source, t_host_ns=t[1], t_mono_ns=t[2],
        chain_rssi_dbm=st.chains_dbm, rssi_avg_dbm=st.signal_avg_dbm, rate_mbps=st.rx_bitrate_mbps,
        iface=st.iface, tx_mac=st.mac, rx_packets=st.rx_packets, inactive_ms=st.inactive_ms,
        flags=("implausible",) if implausible else (), raw=st.text,
    )


class IwTextReader(PollReader):
    """Polls `iw`; station mode emits a sample only when the peer's `rx packets` advanced."""

    source = "iw_text"

    def __init__(self, spec: str, iface: str, *, mode: str = "station", peer: str | None = None,
                 hz: float = 20.0, clock: Clock, runner: Runner = run_command) -> None:
        super().__init__(spec, iface, hz=hz, clock=clock)
        if mode not in ("station", "link"):
            raise RssiSourceError(f"{spec}: mode must be station or link, got {mode!r}")
        self.mode = mode
        self.peer = peer
        self.runner = runner
        self._last_rx: dict[str, int] = {}

    def _run(self) -> str:
        argv = ["iw", "dev", self.iface] + (["station", "dump"] if self.mode == "station" else ["link"])
        if self.runner is run_command and shutil.which("iw") is None:
            raise RssiSourceError(f"{self.spec}: the `iw` program is not installed (apt install iw)")
        try:
            code, out, err = self.runner(argv)
        except (OSError, subprocess.SubprocessError) as exc:
            raise RssiSourceError(f"{self.spec}: cannot run iw: {exc}") from None
        if code != 0:
            reason = (err or out).strip().splitlines()[-1] if (err or out).strip() else f"exit code {code}"
            if "No such device" in reason:
                reason = f"no interface {self.iface} ({reason})"
            raise RssiSourceError(f"{self.spec}: iw failed: {reason}")
        return out

    def _check(self) -> None:
        self._run()

    def _poll(self) -> list[RssiReading]:
        text = self._run()
        t = host_times(self.clock)
        try:
            if self.mode == "link":
                link = parse_iw_link(text)
                if link is None:
                    return []
                if link.rx_packets is not None and link.bssid is not None:
                    if self._last_rx.get(link.bssid) == link.rx_packets:
                        self.duplicates += 1
                        return []
                    self._last_rx[link.bssid] = link.rx_packets
                return [RssiReading(
                    t_s=t[0], rssi_dbm=link.signal_dbm, source=self.source, t_host_ns=t[1], t_mono_ns=t[2],
                    channel_mhz=link.freq_mhz, rate_mbps=link.rx_bitrate_mbps, iface=link.iface or self.iface,
                    tx_mac=link.bssid, rx_packets=link.rx_packets,
                    flags=("implausible",) if link.implausible else (), raw=text)]
            stations = parse_station_dump(text)
        except IwTextError as exc:
            raise RssiSourceError(f"{self.spec}: {exc}") from None
        out = []
        for st in stations:
            if self.peer and st.mac != self.peer:
                continue
            if st.rx_packets is not None:
                if self._last_rx.get(st.mac) == st.rx_packets:
                    self.duplicates += 1
                    continue
                self._last_rx[st.mac] = st.rx_packets
            out.append(station_sample(st, t, self.source))
        return out


def open_spec(spec: str, target: str, options: dict[str, str], clock: Clock) -> IwTextReader:
    """`iw:IFACE[?peer=&hz=&mode=]` (registered in `daq.devices.rssi.READERS`)."""
    return IwTextReader(spec, target, mode=options.get("mode", "station"),
                        peer=peer_option(options), hz=hz_option(spec, options), clock=clock)
