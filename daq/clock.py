"""The one clock abstraction: real time for hardware, virtual time for in-process simulation.

Every module that needs "now", "sleep", a timed wait or a thread takes a `Clock`; nothing else
reads the wall clock where a simulated run could need another, and nothing else converts
between clock seconds and real seconds. Times are seconds (float).

- `RealClock()`: real monotonic time, for hardware and the separate-process simulators.
  `RealClock(time_scale)` runs a model faster than real time (a simulator process on its own).
- `VirtualClock()`: time that advances only when every thread taking part in the simulation is
  blocked in one of the clock's waits; it then jumps to the earliest deadline (as trio's
  autojump clock does). One participant runs at a time and the next one is chosen in a fixed
  order, so a seeded simulated run gives the same result on any machine, as fast as the CPU
  allows.
- `ManualClock()`: moves only when told to; for unit tests of timing logic.

Waits go through `clock.condition()`, `clock.event()`, `clock.sleep()`; threads are made by
`clock.thread()`. On a `VirtualClock` those threads take part in the simulation; a thread that
first waits on the clock without having been made by it (the main thread) joins automatically.
"""

from __future__ import annotations

import _thread
import heapq
import itertools
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from types import TracebackType
from typing import Any, Protocol

__all__ = [
    "Clock",
    "ClockCondition",
    "ClockEvent",
    "Deadline",
    "ManualClock",
    "RealClock",
    "VirtualClock",
]


class ClockCondition(Protocol):
    """A condition variable whose timeouts are clock seconds."""

    def __enter__(self) -> Any: ...
    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None: ...
    def wait(self, timeout_s: float | None = None) -> bool: ...
    def wait_for(self, predicate: Callable[[], Any], timeout_s: float | None = None) -> Any: ...
    def notify(self, n: int = 1) -> None: ...
    def notify_all(self) -> None: ...


class ClockEvent(Protocol):
    """A flag threads wait for, with timeouts in clock seconds (as `threading.Event`)."""

    def set(self) -> None: ...
    def clear(self) -> None: ...
    def is_set(self) -> bool: ...
    def wait(self, timeout_s: float | None = None) -> bool: ...


class Clock(Protocol):
    """What modules need of time. `now()` and every timeout are clock seconds."""

    kind: str  # "real", "scaled", "virtual" or "manual"
    time_scale: float  # clock seconds per real second (1 for real time; recorded, not computed with)

    def now(self) -> float:
        """Monotonic time in clock seconds."""
        ...

    def sleep(self, duration_s: float) -> None:
        """Sleep for `duration_s` clock seconds."""
        ...

    def wall_time(self) -> float:
        """Real seconds since the Unix epoch, for run uids and document stamps."""
        ...

    def wire_time_s(self) -> float:
        """Seconds on the time base of the links (real for real links, virtual in simulation),
        for inter-byte timeouts of codecs."""
        ...

    def from_real_s(self, real_s: float) -> float:
        """Clock seconds that `real_s` real seconds span (the inverse of `real_s`)."""
        ...

    def poll_s(self, timeout_s: float | None, *, max_real_s: float) -> float | None:
        """`timeout_s`, cut to `max_real_s` of real time on real clocks, for waits that re-check
        state nobody notifies (virtual: unchanged, as every change there notifies)."""
        ...

    def real_s(self, duration_s: float) -> float:
        """Real seconds that `duration_s` clock seconds take, for select() on real links
        (virtual: unchanged, as no real link is waited on in virtual time)."""
        ...

    def condition(self, lock: Any = None) -> ClockCondition:
        """A condition variable (on `lock`, or a new re-entrant lock)."""
        ...

    def event(self) -> ClockEvent:
        """A new, cleared event."""
        ...

    def lock(self) -> Any:
        """A re-entrant lock that may be held across this clock's waits (a sleep while holding
        it does not stall a virtual world: the others wait for it on the clock)."""
        ...

    def thread(self, target: Callable[..., Any], *, name: str, args: tuple[Any, ...] = (),
               daemon: bool = True) -> threading.Thread:
        """A thread (not started) whose waits are this clock's."""
        ...

    def timeout_s(self, timeout_s: float, *, min_real_s: float) -> float:
        """`timeout_s` clock seconds, raised to at least `min_real_s` of real time so a stall of
        a loaded machine does not read as silence of a sped-up simulator (virtual: unchanged)."""
        ...


class Deadline:
    """A point in clock time `timeout_s` from now (None: never)."""

    def __init__(self, clock: Clock, timeout_s: float | None) -> None:
        self.clock = clock
        self.at_s = None if timeout_s is None else clock.now() + timeout_s

    def remaining_s(self) -> float | None:
        """Clock seconds left (>= 0), or None for no deadline."""
        if self.at_s is None:
            return None
        return max(self.at_s - self.clock.now(), 0.0)

    def expired(self) -> bool:
        return self.at_s is not None and self.clock.now() >= self.at_s


# ------------------------------------------------------------------------------ real time


class _RealCondition:
    """threading.Condition with timeouts in clock seconds of a (possibly scaled) real clock."""

    def __init__(self, scale: float, lock: Any = None) -> None:
        self._cond = threading.Condition(lock)
        self._scale = scale

    def __enter__(self) -> Any:
        return self._cond.__enter__()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._cond.__exit__(exc_type, exc, tb)

    def _real(self, timeout_s: float | None) -> float | None:
        return None if timeout_s is None else max(timeout_s, 0.0) / self._scale

    def wait(self, timeout_s: float | None = None) -> bool:
        return self._cond.wait(self._real(timeout_s))

    def wait_for(self, predicate: Callable[[], Any], timeout_s: float | None = None) -> Any:
        return self._cond.wait_for(predicate, self._real(timeout_s))

    def notify(self, n: int = 1) -> None:
        self._cond.notify(n)

    def notify_all(self) -> None:
        self._cond.notify_all()


class _RealEvent:
    def __init__(self, scale: float) -> None:
        self._event = threading.Event()
        self._scale = scale

    def set(self) -> None:
        self._event.set()

    def clear(self) -> None:
        self._event.clear()

    def is_set(self) -> bool:
        return self._event.is_set()

    def wait(self, timeout_s: float | None = None) -> bool:
        return self._event.wait(None if timeout_s is None else max(timeout_s, 0.0) / self._scale)


def host_monotonic_s() -> float:
    """Seconds on the host's monotonic clock, for what runs in real time whatever a run's clock
    is: network peers' idle, eviction and retransmit timeouts."""
    return time.monotonic()


class RealClock:
    """Real time, optionally sped up for a simulator process: clock s = real s × `time_scale`."""

    def __init__(self, time_scale: float = 1.0) -> None:
        if time_scale <= 0:
            raise ValueError(f"time_scale must be > 0, got {time_scale}")
        self.time_scale = float(time_scale)
        self.kind = "real" if self.time_scale == 1.0 else "scaled"
        self._mono0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._mono0) * self.time_scale

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            time.sleep(duration_s / self.time_scale)

    def wall_time(self) -> float:
        return time.time()

    def wire_time_s(self) -> float:
        return time.monotonic() - self._mono0

    def real_s(self, duration_s: float) -> float:
        return max(duration_s, 0.0) / self.time_scale

    def from_real_s(self, real_s: float) -> float:
        return real_s * self.time_scale

    def poll_s(self, timeout_s: float | None, *, max_real_s: float) -> float | None:
        cap = max_real_s * self.time_scale
        return cap if timeout_s is None else min(timeout_s, cap)

    def condition(self, lock: Any = None) -> _RealCondition:
        return _RealCondition(self.time_scale, lock)

    def event(self) -> _RealEvent:
        return _RealEvent(self.time_scale)

    def lock(self) -> Any:
        return threading.RLock()

    def thread(self, target: Callable[..., Any], *, name: str, args: tuple[Any, ...] = (),
               daemon: bool = True) -> threading.Thread:
        return threading.Thread(target=target, args=args, name=name, daemon=daemon)

    def timeout_s(self, timeout_s: float, *, min_real_s: float) -> float:
        return max(timeout_s, min_real_s * self.time_scale)


class ManualClock(RealClock):
    """A clock that only moves when told to (`advance`); `sleep` advances it. For tests.

    Its conditions and events wait in real time (seconds), as nothing else moves it.
    """

    def __init__(self, start_s: float = 0.0) -> None:
        super().__init__(1.0)
        self.kind = "manual"
        self._now = float(start_s)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._now

    def advance(self, duration_s: float) -> None:
        with self._lock:
            self._now += duration_s

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            self.advance(duration_s)

    def wall_time(self) -> float:
        return 1.7e9 + self.now()

    def wire_time_s(self) -> float:
        return self.now()

    def timeout_s(self, timeout_s: float, *, min_real_s: float) -> float:
        return timeout_s


# ------------------------------------------------------------------------------ virtual time


class _Task:
    """One thread taking part in a virtual-time simulation."""

    __slots__ = ("name", "wake", "token", "woke", "waiting_on", "done")

    def __init__(self, name: str) -> None:
        self.name = name
        # released once each time this task is given the turn; the task acquires it to wait
        self.wake = _thread.allocate_lock()
        self.wake.acquire()
        self.token = 0  # bumped on every wait, so a stale timer entry is recognised
        self.woke = ""  # "notify" or "timeout": how the last wait ended
        self.waiting_on: _VirtualCondition | None = None
        self.done = False


class VirtualClock:
    """Virtual time owned by the threads of one in-process simulation (see the module doc).

    Exactly one participating thread runs at a time; when it waits, the next runnable one (in
    the order they became runnable) gets the turn, and when none is runnable, time jumps to the
    earliest deadline. A simulated second costs only the CPU its participants use.
    """

    kind = "virtual"
    time_scale = 1.0

    def __init__(self, start_s: float = 0.0) -> None:
        self._lock = threading.Lock()
        self._now = float(start_s)
        self._seq = itertools.count()
        self._tasks: dict[int, _Task] = {}
        self._ready: deque[_Task] = deque()
        self._timers: list[tuple[float, int, int, _Task]] = []
        self._running: _Task | None = None
        self._wire0 = start_s
        self.switches = 0  # turns handed over so far (a measure of scheduling work)

    # ---- the Clock protocol ------------------------------------------------------------------
    def now(self) -> float:
        return self._now

    def wall_time(self) -> float:
        return time.time()

    def wire_time_s(self) -> float:
        return self._now

    def timeout_s(self, timeout_s: float, *, min_real_s: float) -> float:
        return timeout_s

    def real_s(self, duration_s: float) -> float:
        return max(duration_s, 0.0)

    def from_real_s(self, real_s: float) -> float:
        return real_s

    def poll_s(self, timeout_s: float | None, *, max_real_s: float) -> float | None:
        return timeout_s

    def sleep(self, duration_s: float) -> None:
        """Wait `duration_s` virtual seconds (<= 0: let every runnable participant go first)."""
        with self._lock:
            task = self._enter()
            task.token += 1
            task.woke = ""
            heapq.heappush(self._timers, (self._deadline(duration_s), next(self._seq),
                                          task.token, task))
            self._park(task)

    def condition(self, lock: Any = None) -> _VirtualCondition:
        return _VirtualCondition(self, lock)

    def event(self) -> _VirtualEvent:
        return _VirtualEvent(self)

    def lock(self) -> _VirtualLock:
        return _VirtualLock(self)

    def thread(self, target: Callable[..., Any], *, name: str, args: tuple[Any, ...] = (),
               daemon: bool = True) -> threading.Thread:
        return _VirtualThread(self, target, args, name, daemon)

    # ---- participants ------------------------------------------------------------------------
    def detach(self) -> None:
        """The calling thread stops taking part (its turn passes on); it may join again later."""
        with self._lock:
            task = self._tasks.pop(threading.get_ident(), None)
            if task is not None and self._running is task:
                self._switch()

    @property
    def participants(self) -> int:
        """Threads taking part right now."""
        with self._lock:
            return len(self._tasks)

    # ---- the scheduler (all under self._lock) ------------------------------------------------
    def _deadline(self, timeout_s: float) -> float:
        """now + timeout_s; a positive timeout always moves time on (by at least one ulp), so a
        wait for "due − now" cannot stay at now when the sum rounds back to it."""
        if timeout_s <= 0:
            return self._now
        return max(self._now + timeout_s, math.nextafter(self._now, math.inf))

    def _enter(self) -> _Task:
        """The calling thread's task; a thread new to the clock joins (and takes the turn when
        nobody has it)."""
        ident = threading.get_ident()
        task = self._tasks.get(ident)
        if task is None:
            task = _Task(threading.current_thread().name)
            self._tasks[ident] = task
            if self._running is None:
                self._running = task
        return task

    def _switch(self) -> None:
        """Give the turn to the next runnable task, advancing time if none is runnable."""
        nxt: _Task | None = None
        if self._ready:
            nxt = self._ready.popleft()
        else:
            while self._timers:
                due_s, _, token, task = heapq.heappop(self._timers)
                if token != task.token or task.done:
                    continue  # woken otherwise since, or gone
                if due_s > self._now:
                    self._now = due_s
                task.woke = "timeout"
                if task.waiting_on is not None:
                    task.waiting_on._forget(task)
                    task.waiting_on = None
                task.token += 1
                nxt = task
                break
        self._running = nxt
        self.switches += 1
        if nxt is not None:
            nxt.wake.release()

    def _make_ready(self, task: _Task) -> None:
        task.token += 1  # its timer, if any, is void
        self._ready.append(task)
        if self._running is None:
            self._switch()

    def _park(self, task: _Task) -> None:
        """Block the calling task until it has the turn again (it has registered its wait).

        Called with `self._lock` held; returns with it held."""
        if self._running is task:
            self._switch()
        self._lock.release()
        try:
            interrupted: BaseException | None = None
            while True:
                try:
                    task.wake.acquire()
                    break
                except BaseException as exc:  # noqa: BLE001 (KeyboardInterrupt: wait for the turn)
                    interrupted = interrupted or exc
                    with self._lock:
                        if self._running is not task and task not in self._ready:
                            if task.waiting_on is not None:
                                task.waiting_on._forget(task)
                                task.waiting_on = None
                            task.woke = "interrupt"
                            self._make_ready(task)
        finally:
            self._lock.acquire()
        if interrupted is not None:
            raise interrupted


class _VirtualCondition:
    """A condition variable on a VirtualClock: waits are virtual-time waits."""

    def __init__(self, clock: VirtualClock, lock: Any = None) -> None:
        self._clock = clock
        self._lock = lock if lock is not None else threading.RLock()
        self._waiters: list[_Task] = []

    def __enter__(self) -> Any:
        return self._lock.__enter__()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._lock.__exit__(exc_type, exc, tb)

    def _forget(self, task: _Task) -> None:
        try:
            self._waiters.remove(task)
        except ValueError:
            pass

    def wait(self, timeout_s: float | None = None) -> bool:
        """Release the lock, wait for a notify or `timeout_s` virtual seconds, re-acquire it;
        True when notified."""
        clock = self._clock
        release_save = getattr(self._lock, "_release_save", None)
        saved = release_save() if release_save is not None else self._lock.release()
        try:
            with clock._lock:
                task = clock._enter()
                task.token += 1
                task.woke = ""
                task.waiting_on = self
                self._waiters.append(task)
                if timeout_s is not None:
                    heapq.heappush(clock._timers, (clock._deadline(timeout_s),
                                                   next(clock._seq), task.token, task))
                clock._park(task)
                return task.woke == "notify"
        finally:
            acquire_restore = getattr(self._lock, "_acquire_restore", None)
            if acquire_restore is not None:
                acquire_restore(saved)
            else:
                self._lock.acquire()

    def wait_for(self, predicate: Callable[[], Any], timeout_s: float | None = None) -> Any:
        deadline = None if timeout_s is None else self._clock.now() + timeout_s
        result = predicate()
        while not result:
            if deadline is not None:
                remaining = deadline - self._clock.now()
                if remaining <= 0:
                    break
                self.wait(remaining)
            else:
                self.wait()
            result = predicate()
        return result

    def notify(self, n: int = 1) -> None:
        clock = self._clock
        with clock._lock:
            for task in self._waiters[:n]:
                task.waiting_on = None
                task.woke = "notify"
                clock._make_ready(task)
            del self._waiters[:n]

    def notify_all(self) -> None:
        self.notify(len(self._waiters))


class _VirtualEvent:
    def __init__(self, clock: VirtualClock) -> None:
        self._cond = _VirtualCondition(clock, threading.Lock())
        self._flag = False

    def set(self) -> None:
        with self._cond:
            self._flag = True
            self._cond.notify_all()

    def clear(self) -> None:
        with self._cond:
            self._flag = False

    def is_set(self) -> bool:
        return self._flag

    def wait(self, timeout_s: float | None = None) -> bool:
        with self._cond:
            return bool(self._cond.wait_for(lambda: self._flag, timeout_s))


class _VirtualLock:
    """A re-entrant lock on a VirtualClock: waiting for it is a clock wait."""

    def __init__(self, clock: VirtualClock) -> None:
        self._cond = _VirtualCondition(clock, threading.Lock())
        self._owner: int | None = None
        self._count = 0

    def acquire(self, blocking: bool = True, timeout: float = -1) -> bool:
        me = threading.get_ident()
        with self._cond:
            if self._owner == me:
                self._count += 1
                return True
            def free() -> bool:
                return self._owner is None

            if not blocking:
                ok = free()
            else:
                ok = bool(self._cond.wait_for(free, None if timeout < 0 else timeout))
            if ok:
                self._owner, self._count = me, 1
            return ok

    def release(self) -> None:
        with self._cond:
            if self._owner != threading.get_ident():
                raise RuntimeError("cannot release a lock this thread does not hold")
            self._count -= 1
            if self._count == 0:
                self._owner = None
                self._cond.notify()

    def __enter__(self) -> bool:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


class _VirtualThread(threading.Thread):
    """A thread taking part in a VirtualClock's simulation: it runs only when given the turn."""

    def __init__(self, clock: VirtualClock, target: Callable[..., Any], args: tuple[Any, ...],
                 name: str, daemon: bool) -> None:
        super().__init__(name=name, daemon=daemon)
        self._clock = clock
        self._work = (target, args)
        self._task = _Task(name)
        self._finished = _VirtualCondition(clock, threading.Lock())

    def start(self) -> None:
        clock = self._clock
        with clock._lock:
            clock._enter()
            clock._ready.append(self._task)  # runnable from now, in this order
        super().start()

    def run(self) -> None:
        clock, task = self._clock, self._task
        with clock._lock:
            clock._tasks[threading.get_ident()] = task
        task.wake.acquire()  # the turn
        try:
            target, args = self._work
            target(*args)
        finally:
            with self._finished:
                task.done = True
                self._finished.notify_all()
            with clock._lock:
                clock._tasks.pop(threading.get_ident(), None)
                if clock._running is task:
                    clock._switch()

    def join(self, timeout: float | None = None) -> None:
        """Wait up to `timeout` virtual seconds for the thread to end."""
        if threading.current_thread() is self:
            raise RuntimeError("cannot join current thread")
        with self._finished:
            self._finished.wait_for(lambda: self._task.done, timeout)
        if self._task.done:
            super().join(1.0)  # the OS thread is past its last clock call

    def is_alive(self) -> bool:
        return super().is_alive() and not self._task.done
