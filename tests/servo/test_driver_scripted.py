"""daq.devices.servo against a scripted node on a pty pair: the exact frames it sends and when."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common  # noqa: E402

from daq.devices.servo import ServoController, ServoError, ServoTimeout  # noqa: E402
from daq.transport import Transport, open_pty_pair, open_transport  # noqa: E402

Reply = Callable[[object, common.MAVLink], list[bytes]]


class ScriptedNode:
    """Heartbeats as the node does; answers each COMMAND_LONG with `reply(msg, mav)`."""

    def __init__(self, master: Transport, reply: Reply, time_offset_us: int = 0) -> None:
        self.master, self.reply = master, reply
        self.time_offset_us = time_offset_us
        self.started = time.monotonic()
        self.mav = common.MAVLink(None, srcSystem=1, srcComponent=140)
        self.commands: list[object] = []
        self.stop = threading.Event()
        self.output_us = 0
        self.thread = threading.Thread(target=self.run, daemon=True)

    def heartbeat(self) -> bytes:
        return self.mav.heartbeat_encode(0, 0, 0, 1 if self.output_us else 0,
                                         4 if self.output_us else 3).pack(self.mav)

    def run(self) -> None:
        parser = common.MAVLink(None)
        next_hb = 0.0
        next_sor = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                self.master.write(self.heartbeat())
                next_hb = now + 0.2
            if now >= next_sor and self.output_us:
                time_usec = (self.time_offset_us + int((now - self.started) * 1e6)) & 0xFFFFFFFF
                self.master.write(self.mav.servo_output_raw_encode(
                    time_usec, 0, self.output_us, 0, 0, 0, 0, 0, 0, 0).pack(self.mav))
                next_sor = now + 0.05
            try:
                data = self.master.read(4096, timeout_s=0.01)
            except OSError:
                return
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "COMMAND_LONG":
                    self.commands.append(msg)
                    for frame in self.reply(msg, self.mav):
                        self.master.write(frame)


@pytest.fixture
def scripted() -> Iterator[Callable[..., tuple[ScriptedNode, ServoController]]]:
    made: list[tuple[ScriptedNode, ServoController, Transport]] = []

    def make(reply: Reply, time_offset_us: int = 0) -> tuple[ScriptedNode, ServoController]:
        master, slave = open_pty_pair()
        controller = ServoController(open_transport(slave), settle_s=0.0)
        node = ScriptedNode(master, reply, time_offset_us)
        node.thread.start()
        controller.connect(timeout_s=2, resume=False)
        made.append((node, controller, master))
        return node, controller

    yield make
    for node, controller, master in made:
        controller.close()
        node.stop.set()
        node.thread.join()
        master.close()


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


def test_no_ack_at_all_times_out_after_the_retries(scripted) -> None:  # type: ignore[no-untyped-def]
    node, controller = scripted(lambda msg, mav: [])
    with pytest.raises(ServoTimeout, match="no COMMAND_ACK .* after 4 tries"):
        controller.set_pulse_us(1500)
    assert [m.confirmation for m in node.commands] == [0, 1, 2, 3]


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
    started = time.monotonic()
    with pytest.raises(ServoTimeout, match="did not reach 1500"):
        controller.set_pulse_us(1500)
    assert 0.9 < time.monotonic() - started < 3


def test_node_time_wrap_is_unwrapped_not_a_reset(scripted) -> None:  # type: ignore[no-untyped-def]
    def reply(msg: object, mav: common.MAVLink) -> list[bytes]:
        node.output_us = int(msg.param2)  # type: ignore[attr-defined]
        return [ack(msg, mav, common.MAV_RESULT_ACCEPTED)]

    node, controller = scripted(reply, time_offset_us=2**32 - 1_000_000)  # wraps after 1 s
    controller.set_pulse_us(1500)
    first = controller.status.node_time_s
    time.sleep(1.3)
    assert controller.resets == []
    assert controller.status.node_time_s > 2**32 / 1e6 > first
