"""`/proc/net/wireless` backend (managed-mode fallback): the current BSS's last-frame level."""

from __future__ import annotations

from pathlib import Path

from daq.clock import Clock
from daq.devices.rssi import RssiReading, RssiSourceError, host_times, hz_option
from daq.devices.rssi_poll import PollReader
from daq.protocols.procfs_wireless import ProcWirelessError, parse_proc_net_wireless


class ProcWirelessReader(PollReader):
    """Polls the file; a sample per poll (the file has no frame counter: values may repeat)."""

    source = "procfs"

    def __init__(self, spec: str, iface: str, *, hz: float, path: str, clock: Clock) -> None:
        super().__init__(spec, iface, hz=hz, clock=clock)
        self.path = Path(path)

    def _read(self) -> str:
        try:
            return self.path.read_text()
        except FileNotFoundError:
            raise RssiSourceError(f"{self.spec}: {self.path} does not exist "
                                  "(no wireless extensions in this kernel or no wireless device)") from None
        except OSError as exc:
            raise RssiSourceError(f"{self.spec}: cannot read {self.path}: {exc.strerror or exc}") from None

    def _rows(self) -> dict:
        try:
            return {r.iface: r for r in parse_proc_net_wireless(self._read())}
        except ProcWirelessError as exc:
            raise RssiSourceError(f"{self.spec}: {exc}") from None

    def _check(self) -> None:
        rows = self._rows()
        if self.iface not in rows:
            names = ", ".join(rows) or "none"
            raise RssiSourceError(f"{self.spec}: interface {self.iface} not in {self.path} "
                                  f"(wireless interfaces: {names})")

    def _poll(self) -> list[RssiReading]:
        row = self._rows().get(self.iface)
        if row is None:
            raise RssiSourceError(f"{self.spec}: interface {self.iface} disappeared from {self.path}")
        t, host_ns, mono_ns = host_times(self.clock)
        return [RssiReading(
            t_s=t, rssi_dbm=None if row.no_bss else row.level_dbm, source=self.source,
            t_host_ns=host_ns, t_mono_ns=mono_ns, noise_dbm=row.noise_dbm, iface=self.iface,
            flags=row.warnings, raw=row.raw,
        )]


def open_spec(spec: str, target: str, options: dict[str, str], clock: Clock) -> ProcWirelessReader:
    """`procfs:IFACE[?hz=&path=]` (registered in `daq.devices.rssi.READERS`)."""
    return ProcWirelessReader(spec, target, hz=hz_option(spec, options),
                              path=options.get("path", "/proc/net/wireless"), clock=clock)
