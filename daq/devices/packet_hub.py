"""The reader side of a driver: the latest item of each kind, waiting for the next one, and
subscriber callbacks, all on the driver's clock. Items are wire packets or typed events
(`daq.devices.events`), keyed by their class."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from daq.clock import Clock
from daq.errors import DeviceError

log = logging.getLogger(__name__)

Callback = Callable[[Any, float], None]


class HubTimeout(DeviceError, TimeoutError):
    """No item of the asked kind arrived in time."""


class PacketHub:
    """Latest items by kind, blocking waits for the next one, and subscriptions."""

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.cond = clock.condition()
        self._seq: dict[type, int] = {}
        self._latest: dict[type, tuple[Any, float]] = {}
        self._subscribers: dict[type, list[Callback]] = {}
        self._sub_lock = threading.Lock()

    def record(self, item: Any, t_s: float) -> None:
        """Keep `item` as the latest of its kind, wake waiters, call its subscribers."""
        kind = type(item)
        with self.cond:
            self._seq[kind] = self._seq.get(kind, 0) + 1
            self._latest[kind] = (item, t_s)
            self.cond.notify_all()
        self.publish(kind, item, t_s)

    def publish(self, kind: type, item: Any, t_s: float) -> None:
        """Call the subscribers of `kind` (a subscriber's exception is logged, not raised)."""
        with self._sub_lock:
            callbacks = list(self._subscribers.get(kind, ()))
        for callback in callbacks:
            try:
                callback(item, t_s)
            except Exception:  # a subscriber's bug must not stop the reader
                log.exception("subscriber %r for %s failed", callback, kind.__name__)

    def wake(self) -> None:
        """Wake every waiter (to notice a lost link)."""
        with self.cond:
            self.cond.notify_all()

    def subscribe(self, kind: type, callback: Callback) -> Callable[[], None]:
        """Call `callback(item, t_s)` for each item of `kind`; returns an unsubscribe function."""
        with self._sub_lock:
            self._subscribers.setdefault(kind, []).append(callback)

        def unsubscribe() -> None:
            with self._sub_lock:
                callbacks = self._subscribers.get(kind, [])
                if callback in callbacks:
                    callbacks.remove(callback)

        return unsubscribe

    def latest(self, kind: type) -> tuple[Any, float] | None:
        """The most recent item of `kind` and its time, or None."""
        with self.cond:
            return self._latest.get(kind)

    def wait_for(self, kind: type, timeout_s: float, *, after_s: float | None = None,
                 broken: Callable[[], BaseException | None] = lambda: None) -> Any:
        """The next item of `kind` recorded after this call (or, with `after_s`, the latest at
        or after that time); raises what `broken()` returns when it returns an exception, and
        `HubTimeout` after `timeout_s` clock seconds."""
        deadline = self.clock.now() + timeout_s
        with self.cond:
            got = self._latest.get(kind)
            if after_s is not None and got is not None and got[1] >= after_s:
                return got[0]
            start = self._seq.get(kind, 0)
            while self._seq.get(kind, 0) == start:
                error = broken()
                if error is not None:
                    raise error
                remaining = deadline - self.clock.now()
                if remaining <= 0:
                    raise HubTimeout(f"no {kind.__name__} within {timeout_s:.2f} s")
                self.cond.wait(self.clock.poll_s(remaining, max_real_s=0.05))
            return self._latest[kind][0]
