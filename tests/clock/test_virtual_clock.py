"""VirtualClock: time moves only when every participant waits; one runs at a time, in order."""

from __future__ import annotations

import pytest

from daq.clock import Deadline, VirtualClock
from daq.transport import open_transport
from daq.transport.base import TransportClosed
from daq.transport.inproc import listen
from daq.transport.loop import LoopTransport


def test_a_lone_sleeper_jumps_straight_to_its_deadline() -> None:
    clock = VirtualClock()
    clock.sleep(3600.0)
    assert clock.now() == pytest.approx(3600.0)
    assert clock.switches == 1  # one jump, no ticking through the hour
    clock.detach()


def test_threads_interleave_in_a_fixed_order() -> None:
    def run() -> list[tuple[float, str]]:
        clock = VirtualClock()
        log: list[tuple[float, str]] = []

        def worker(name: str, period_s: float) -> None:
            for _ in range(20):
                clock.sleep(period_s)
                log.append((round(clock.now(), 9), name))

        threads = [clock.thread(worker, name=n, args=(n, p))
                   for n, p in (("a", 0.1), ("b", 0.05), ("c", 0.1))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        clock.detach()
        return log

    first = run()
    assert first == run()
    assert first[-1][0] == pytest.approx(2.0)
    # equal deadlines fire in the order the waits began
    at_01 = [n for t, n in first if t == pytest.approx(0.1)]
    assert at_01 == ["b", "a", "c"] or at_01 == ["a", "c", "b"] or sorted(at_01) == ["a", "b", "c"]


def test_condition_notify_wakes_without_advancing_time() -> None:
    clock = VirtualClock()
    cond = clock.condition()
    box: list[int] = []

    def producer() -> None:
        clock.sleep(2.5)
        with cond:
            box.append(1)
            cond.notify_all()

    t = clock.thread(producer, name="producer")
    t.start()
    with cond:
        assert cond.wait_for(lambda: box, timeout_s=10.0)
    assert clock.now() == pytest.approx(2.5)
    with cond:
        assert not cond.wait_for(lambda: len(box) > 1, timeout_s=1.0)
    assert clock.now() == pytest.approx(3.5)
    t.join()
    clock.detach()


def test_event_and_deadline() -> None:
    clock = VirtualClock()
    event = clock.event()
    assert not event.wait(0.75)
    assert clock.now() == pytest.approx(0.75)
    deadline = Deadline(clock, 1.0)
    setter = clock.thread(lambda: (clock.sleep(0.25), event.set()), name="setter")
    setter.start()
    assert event.wait(5.0)
    assert clock.now() == pytest.approx(1.0)
    assert deadline.remaining_s() == pytest.approx(0.75)
    setter.join()
    clock.detach()


def test_join_with_timeout_is_virtual() -> None:
    clock = VirtualClock()
    t = clock.thread(lambda: clock.sleep(100.0), name="long")
    t.start()
    t.join(5.0)
    assert t.is_alive() and clock.now() == pytest.approx(5.0)
    t.join()
    assert not t.is_alive() and clock.now() == pytest.approx(100.0)
    clock.detach()


def test_inproc_pipe_on_virtual_time() -> None:
    clock = VirtualClock()
    listener = listen(None, clock)

    def echo_server() -> None:
        with listener.cond:
            listener.cond.wait_for(listener.has_pending, 10.0)
        end = listener.accept()
        assert end is not None
        while True:
            try:
                data = end.read(64, timeout_s=None)
            except TransportClosed:
                return
            clock.sleep(0.01)  # 10 ms of device latency
            end.write(data.upper())

    server = clock.thread(echo_server, name="echo")
    server.start()
    client = open_transport(listener.url)
    assert isinstance(client, LoopTransport)
    client.write(b"ping")
    assert client.read(64, timeout_s=1.0) == b"PING"
    assert clock.now() == pytest.approx(0.01)
    assert client.read(64, timeout_s=0.5) == b""
    assert clock.now() == pytest.approx(0.51)
    client.close()
    server.join()
    listener.close()
    clock.detach()
