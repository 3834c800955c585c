"""Shared loop of the poll backends (procfs, iw, nl80211): poll at `hz`, stop on close."""

from __future__ import annotations

import abc
import threading
from collections.abc import Iterator
from typing import Any

from daq.clock import Clock
from daq.devices.rssi import RssiReading, interface_info


class PollReader(abc.ABC):
    """Subclasses implement `_check()` (raise RssiSourceError) and `_poll() -> list[RssiReading]`."""

    source = "poll"

    def __init__(self, spec: str, iface: str, *, hz: float, clock: Clock) -> None:
        self.spec = spec
        self.iface = iface
        self.hz = hz
        self.clock = clock
        self._stop = threading.Event()
        self.polls = 0
        self.duplicates = 0

    def open(self) -> None:
        self._stop.clear()
        self._check()

    def close(self) -> None:
        self._stop.set()

    def samples(self) -> Iterator[RssiReading]:
        period = 1.0 / self.hz
        next_t = self.clock.now()
        while not self._stop.is_set():
            self.polls += 1
            yield from self._poll()
            next_t += period
            self.clock.sleep(max(0.0, next_t - self.clock.now()))

    def describe(self) -> dict[str, Any]:
        return {"backend": self.source, "hz": self.hz, "polls": self.polls, "duplicates": self.duplicates,
                **interface_info(self.iface)}

    @abc.abstractmethod
    def _check(self) -> None:
        """Raise RssiSourceError when the interface cannot be read."""

    @abc.abstractmethod
    def _poll(self) -> list[RssiReading]:
        """One poll of the source: the new samples (none when nothing changed)."""
