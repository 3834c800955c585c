"""daq.devices.servo against a scripted node: the exact frames it sends and when.

The scripted node and the driver share a `VirtualClock` and talk over an in-process byte pipe
on it, so every time below is clock time: exact, whatever the machine's speed or load.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common  # noqa: E402

from daq.clock import VirtualClock  # noqa: E402
from daq.devices.servo import ServoController, ServoError, ServoTimeout  # noqa: E402
from daq.transport import Transport  # noqa: E402
from daq.transport.loop import LoopTransport  # noqa: E402

Reply = Callable[[object, common.MAVLink], list[bytes]]

HEARTBEAT_S = 0.2  # the scripted node's HEARTBEAT period
OUTPUT_S = 0.05  # its SERVO_OUTPUT_RAW period while the output is on


class ScriptedNode:
    """Heartbeats as the node does; answers each COMMAND_LONG with `reply(msg, mav)`."""

    def __init__(self, clock: VirtualClock, link: Transport, reply: Reply,
                 time_offset_us: int = 0) -> None:
        self.clock, self.link, self.reply = clock, link, reply
        self.time_offset_us = time_offset_us
        self.started = clock.now()
        self.mav = common.MAVLink(None, srcSystem=1, srcComponent=140)
        self.commands: list[object] = []
        self.received_s: list[float] = []  # clock time each COMMAND_LONG arrived
        self.stop = clock.event()
        self.output_us = 0
        self.thread = clock.thread(self.run, name="scripted-node")

    def heartbeat(self) -> bytes:
        return self.mav.heartbeat_encode(0, 0, 0, 1 if self.output_us else 0,
                                         4 if self.output_us else 3).pack(self.mav)

    def run(self) -> None:
        parser = common.MAVLink(None)
        next_hb = self.clock.now()
        next_sor = self.clock.now()
        while not self.stop.is_set():
            now = self.clock.now()
            if now >= next_hb:
                self.link.write(self.heartbeat())
                next_hb = now + HEARTBEAT_S
            if self.output_us and now >= next_sor:
                time_usec = (self.time_offset_us + int((now - self.started) * 1e6)) & 0xFFFFFFFF
                self.link.write(self.mav.servo_output_raw_encode(
                    time_usec, 0, self.output_us, 0, 0, 0, 0, 0, 0, 0).pack(self.mav))
                next_sor = now + OUTPUT_S
            due = min(next_hb, next_sor if self.output_us else math.inf)
            try:
                data = self.link.read(4096, timeout_s=max(due - self.clock.now(), 0.0))
            except OSError:
                return
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "COMMAND_LONG":
                    self.commands.append(msg)
                    self.received_s.append(self.clock.now())
                    for frame in self.reply(msg, self.mav):
                        self.link.write(frame)


@pytest.fixture
def scripted() -> Iterator[Callable[..., tuple[ScriptedNode, ServoController]]]:
    clock = VirtualClock()
    made: list[tuple[ScriptedNode, ServoController, Transport]] = []

    def make(reply: Reply, time_offset_us: int = 0) -> tuple[ScriptedNode, ServoController]:
        node_end, driver_end = LoopTransport.pair("loop://scripted-node", clock=clock)
        controller = ServoController(driver_end, clock=clock, settle_s=0.0)
        node = ScriptedNode(clock, node_end, reply, time_offset_us)
        made.append((node, controller, node_end))
        node.thread.start()
        controller.connect(timeout_s=2, resume=False)
        return node, controller

    try:
        yield make
    finally:
        for node, controller, node_end in made:
            controller.close()
            node.stop.set()
            node.thread.join()
            node_end.close()
        clock.detach()


def ack(msg: object, mav: common.MAVLink, result: int) -> bytes:
    return mav.command_ack_encode(msg.command, result, 0, 0, 255, 190).pack(mav)  # type: ignore[attr-defined]


def test_lost_ack_is_retried_with_a_higher_confirmation(scripted) -> None:  # type: ignore[no-untyped-def]
    def reply(msg: object, mav: common.MAVLink) -> list[bytes]:
        if msg.confirmation == 0:  # type: ignore[attr-defined]
            return []  # as if the ACK was lost on the wire
        node.output_us = int(msg.param2)  # type: ignore[attr-defined]
        return [ack(msg, mav, common.MAV_RESULT_ACCEPTED)]

    node, controller = scripted(reply)
    assert controller.set_pulse_us(1650) == 1650
    sent = [(m.target_system, m.target_component, m.command, m.confirmation, m.param1, m.param2)
            for m in node.commands]
    assert sent == [(1, 140, 183, 0, 1.0, 1650.0), (1, 140, 183, 1, 1.0, 1650.0)]
    # the retry goes out when the ACK timeout runs out, not earlier or later
    assert node.received_s[1] - node.received_s[0] == pytest.approx(controller.ack_timeout_s,
                                                                    abs=1e-9)


def test_no_ack_at_all_times_out_after_the_retries(scripted) -> None:  # type: ignore[no-untyped-def]
    node, controller = scripted(lambda msg, mav: [])
    started = controller.clock.now()
    with pytest.raises(ServoTimeout, match="no COMMAND_ACK .* after 4 tries"):
        controller.set_pulse_us(1500)
    assert [m.confirmation for m in node.commands] == [0, 1, 2, 3]
    timeout_s = controller.ack_timeout_s
    assert [t - started for t in node.received_s] == pytest.approx(
        [0.0, timeout_s, 2 * timeout_s, 3 * timeout_s], abs=1e-9)
    assert controller.clock.now() - started == pytest.approx(4 * timeout_s, abs=1e-9)


def test_unsupported_is_reported_by_name(scripted) -> None:  # type: ignore[no-untyped-def]
    _, controller = scripted(lambda msg, mav: [ack(msg, mav, common.MAV_RESULT_UNSUPPORTED)])
    with pytest.raises(ServoError, match="UNSUPPORTED"):
        controller.set_pulse_us(1500)


def test_output_that_never_arrives_times_out(scripted) -> None:  # type: ignore[no-untyped-def]
    def reply(msg: object, mav: common.MAVLink) -> list[bytes]:
        node.output_us = 1000  # stuck somewhere else
        return [ack(msg, mav, common.MAV_RESULT_ACCEPTED)]

    node, controller = scripted(reply)
    controller.slew_us_per_frame = 1000  # shortest timeout: 1.5·Δ/(50·slew) + 1 s
    clock = controller.clock
    started = clock.now()
    with pytest.raises(ServoTimeout, match="did not reach 1500"):
        controller.set_pulse_us(1500)
    # The ACK comes at once with the first report of 1000 µs, so Δ = 500 µs: it waits
    # 1.5·500/(50·1000) + 1 = 1.015 s, to the microsecond.
    assert controller.status.output_us == 1000
    assert clock.now() - started == pytest.approx(1.5 * 500 / (50 * 1000) + 1.0, abs=1e-6)


def test_node_time_wrap_is_unwrapped_not_a_reset(scripted) -> None:  # type: ignore[no-untyped-def]
    def reply(msg: object, mav: common.MAVLink) -> list[bytes]:
        node.output_us = int(msg.param2)  # type: ignore[attr-defined]
        return [ack(msg, mav, common.MAV_RESULT_ACCEPTED)]

    node, controller = scripted(reply, time_offset_us=2**32 - 1_000_000)  # wraps after 1 s
    controller.set_pulse_us(1500)
    first = controller.status.node_time_s
    assert first < 2**32 / 1e6
    controller.clock.sleep(1.3)
    assert controller.resets == []
    assert controller.status.node_time_s > 2**32 / 1e6 > first
