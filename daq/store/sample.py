"""The one RSSI sample record of a run, from the reader boundary to the journal.

A reader's own record (`daq.devices.rssi.RssiReading`: int dBm or None, epoch times, device
fields) becomes an `RssiSample` once, where the campaign takes it from the reader
(`RssiReading.to_sample`); the run engine, the robot agents and the journal rows all use this one.
`t_s` is the capture time on the run's clock (a device clock already fitted onto it); a lost
packet is `rssi_dbm` NaN, never None or a missing value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["RssiSample"]


@dataclass(frozen=True)
class RssiSample:
    """One received-signal sample: `t_s` (s, run clock), `rssi_dbm` (dBm; NaN: packet lost),
    the beacon `seq`, `channel_mhz` (MHz) and `noise_dbm` (dBm) when known, and its `source`."""

    t_s: float
    rssi_dbm: float
    seq: int | None = None
    channel_mhz: float | None = None
    noise_dbm: float | None = None
    source: str = ""

    @property
    def lost(self) -> bool:
        """True for a packet that was sent but not heard."""
        return math.isnan(self.rssi_dbm)

    @classmethod
    def lost_packet(cls, t_s: float, seq: int | None = None, source: str = "lost") -> RssiSample:
        """The sample of a packet not heard, at `t_s` (s, run clock)."""
        return cls(t_s=t_s, rssi_dbm=math.nan, seq=seq, source=source)
