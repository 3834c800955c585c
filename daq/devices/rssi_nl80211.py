"""nl80211 backend via pyroute2: GET_STATION dumps polled at `hz`, deduplicated on rx_packets."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from daq.clock import Clock
from daq.devices.rssi import RssiReading, RssiSourceError, host_times, hz_option, peer_option
from daq.devices.rssi_poll import PollReader

Dumper = Callable[[], list[Any]]


def _signed8(v: int | None) -> int | None:
    if v is None:
        return None
    return v - 256 if v > 127 else v


def sta_info_fields(msg: Any) -> dict[str, Any]:
    """The station attributes of one decoded `nl80211cmd` message (dBm signed, counters as ints)."""

    def nested(name: str) -> Any:
        return msg.get_nested("NL80211_ATTR_STA_INFO", name)

    chains = nested("NL80211_STA_INFO_CHAIN_SIGNAL")
    return {
        "mac": (msg.get_attr("NL80211_ATTR_MAC") or "").lower() or None,
        "signal_dbm": _signed8(nested("NL80211_STA_INFO_SIGNAL")),
        "signal_avg_dbm": _signed8(nested("NL80211_STA_INFO_SIGNAL_AVG")),
        "chains_dbm": tuple(_signed8(c) for c in chains) if chains else (),
        "rx_packets": nested("NL80211_STA_INFO_RX_PACKETS"),
        "inactive_ms": nested("NL80211_STA_INFO_INACTIVE_TIME"),
    }


class Nl80211Reader(PollReader):
    """Polls NL80211_CMD_GET_STATION; emits a sample only when the peer's rx_packets advanced."""

    source = "nl80211"

    def __init__(self, spec: str, iface: str, *, peer: str | None = None, hz: float = 20.0, clock: Clock,
                 dumper: Dumper | None = None) -> None:
        super().__init__(spec, iface, hz=hz, clock=clock)
        self.peer = peer
        self._dumper = dumper
        self._iw: Any = None
        self._ifindex: int | None = None
        self._last_rx: dict[str, int] = {}

    def _check(self) -> None:
        if self._dumper is not None:
            return
        if not Path("/sys/class/net", self.iface).exists():
            raise RssiSourceError(f"{self.spec}: no network interface {self.iface}")
        if not Path("/sys/class/net", self.iface, "phy80211").exists():
            raise RssiSourceError(f"{self.spec}: {self.iface} is not a wireless (nl80211) interface")
        try:
            from pyroute2 import IW, IPRoute

            with IPRoute() as ipr:
                found = ipr.link_lookup(ifname=self.iface)
            if not found:
                raise RssiSourceError(f"{self.spec}: no network interface {self.iface}")
            self._ifindex = found[0]
            self._iw = IW()
        except RssiSourceError:
            raise
        except PermissionError:
            raise RssiSourceError(f"{self.spec}: permission denied opening nl80211 (needs CAP_NET_ADMIN here?)") from None
        except Exception as exc:  # pyroute2 raises NetlinkError and plain errors when nl80211 is absent
            raise RssiSourceError(f"{self.spec}: nl80211 not available: {exc}") from None
        self._dumper = lambda: list(self._iw.get_stations(self._ifindex))

    def close(self) -> None:
        super().close()
        if self._iw is not None:
            try:
                self._iw.close()
            except Exception:  # closing a half-open netlink socket must not mask the real error
                pass
            self._iw = None

    def _poll(self) -> list[RssiReading]:
        assert self._dumper is not None
        try:
            msgs = self._dumper()
        except Exception as exc:  # netlink errors surface here while polling
            raise RssiSourceError(f"{self.spec}: station dump failed: {exc}") from None
        t = host_times(self.clock)
        out = []
        for msg in msgs:
            f = sta_info_fields(msg)
            if self.peer and f["mac"] != self.peer:
                continue
            rx = f["rx_packets"]
            if rx is not None and f["mac"] is not None:
                if self._last_rx.get(f["mac"]) == rx:
                    self.duplicates += 1
                    continue
                self._last_rx[f["mac"]] = rx
            out.append(RssiReading(
                t_s=t[0], rssi_dbm=f["signal_dbm"], source=self.source, t_host_ns=t[1], t_mono_ns=t[2],
                chain_rssi_dbm=f["chains_dbm"], rssi_avg_dbm=f["signal_avg_dbm"], iface=self.iface,
                tx_mac=f["mac"], rx_packets=rx, inactive_ms=f["inactive_ms"],
                raw=bytes(msg.data[: msg.length]) if hasattr(msg, "data") and msg.data else repr(f)))
        return out


def open_spec(spec: str, target: str, options: dict[str, str], clock: Clock) -> Nl80211Reader:
    """`nl80211:IFACE[?peer=&hz=]` (registered in `daq.devices.rssi.READERS`)."""
    return Nl80211Reader(spec, target, peer=peer_option(options), hz=hz_option(spec, options),
                         clock=clock)
