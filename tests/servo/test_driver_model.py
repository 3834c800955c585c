"""daq.devices.servo against the Python node model, in-process on virtual time; and against
scripted peers on an in-process byte pipe, also on virtual time (no test here depends on the
machine's speed or load)."""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common  # noqa: E402

from daq.clock import VirtualClock  # noqa: E402
from daq.devices.servo import (  # noqa: E402
    LinkLost,
    NoHeartbeat,
    ServoCalibration,
    ServoController,
    ServoDenied,
    WrongDevice,
)
from daq.transport import open_transport  # noqa: E402
from daq.transport.loop import LoopTransport  # noqa: E402


def _controller(served, **kwargs) -> ServoController:  # type: ignore[no-untyped-def]
    return ServoController(open_transport(served.url), clock=served.clock, **kwargs)


def test_nothing_sent_before_the_first_heartbeat_then_set_1800(recording_model) -> None:  # type: ignore[no-untyped-def]
    with _controller(recording_model) as node:
        status = node.connect()
        assert status.system_status == common.MAV_STATE_STANDBY
        assert node.set_pulse_us(1800) == 1800
        assert node.status.output_us == 1800
    model = recording_model.model
    assert model.first_heartbeat_s is not None and model.received
    assert model.received[0][0] >= model.first_heartbeat_s


def test_resume_commands_the_last_recorded_pulse_first(served_model) -> None:  # type: ignore[no-untyped-def]
    with _controller(served_model, last_pulse_us=1234) as node:
        node.connect()
        node.wait_settled(1234)
        assert served_model.model.logic.current_us == 1234
        node.set_pulse_us(1300)
        assert node.status.output_us == 1300


def test_denied_pulse_raises_and_nothing_moves(served_model) -> None:  # type: ignore[no-untyped-def]
    with _controller(served_model) as node:
        node.connect(resume=False)
        with pytest.raises(ServoDenied, match="3000"):
            node.set_pulse_us(3000)
        assert not served_model.model.logic.enabled


def test_clamped_pulse_settles_at_the_limit(served_model) -> None:  # type: ignore[no-untyped-def]
    with _controller(served_model) as node:
        node.connect()
        assert node.set_pulse_us(2400) == 2250


def test_angle_through_the_calibration(served_model) -> None:  # type: ignore[no-untyped-def]
    cal = ServoCalibration(((900.0, -50.0), (1500.0, 0.0), (2100.0, 45.0)))
    with _controller(served_model, calibration=cal) as node:
        node.connect()
        assert node.set_angle_deg(22.5) == 1800
        assert node.output_angle_deg() == pytest.approx(22.5)
        assert node.set_angle_deg(-25) == 1200


def test_stopped_heartbeat_makes_the_node_critical_then_recover(served_model) -> None:  # type: ignore[no-untyped-def]
    with _controller(served_model) as node:
        node.connect()
        node.set_pulse_us(1600)
        node.pause_heartbeat()
        assert node.wait_until(lambda: node.status.system_status == common.MAV_STATE_CRITICAL, 6.0)
        assert node.status.failsafe and served_model.model.logic.current_us == 1600
        node.resume_heartbeat()
        assert node.wait_until(lambda: node.status.system_status == common.MAV_STATE_ACTIVE, 3.0)


def test_node_reset_is_detected_and_the_last_position_resent(served_model) -> None:  # type: ignore[no-untyped-def]
    events = []
    with _controller(served_model) as node:
        node.on_reset = events.append
        node.connect()
        node.set_pulse_us(1700)
        with served_model.server.lock:
            served_model.model.reset(served_model.clock.now(), reset_cause=0x08)
        assert node.wait_until(lambda: bool(node.resets), 3.0)
        assert events and "back" in events[0].reason or "STANDBY" in events[0].reason
        model = served_model.model
        served_model.wait_until(lambda: model.logic.current_us == 1700, 3.0)
        assert model.logic.current_us == 1700  # re-sent, soft start from there


def test_link_lost_when_node_heartbeats_stop(served_model) -> None:  # type: ignore[no-untyped-def]
    with _controller(served_model) as node:
        node.connect()
        served_model.server.stop()
        served_model.clock.sleep(5.0)
        with pytest.raises(LinkLost):
            node.set_pulse_us(1500)


@dataclass
class Pipe:
    """A byte pipe on a `VirtualClock`: `peer` is the device end a test scripts, `port` the end
    a `ServoController` made by `controller()` uses."""

    clock: VirtualClock
    peer: LoopTransport
    port: LoopTransport
    threads: list[threading.Thread] = field(default_factory=list)

    def controller(self) -> ServoController:
        return ServoController(self.port, clock=self.clock)

    def run(self, target: Callable[[], None], name: str) -> None:
        """Start `target` as a thread on the clock (it should end once the pipe is closed)."""
        thread = self.clock.thread(target, name=name)
        self.threads.append(thread)
        thread.start()


@pytest.fixture
def pipe() -> Iterator[Pipe]:
    clock = VirtualClock()
    peer, port = LoopTransport.pair("loop://servo-port", clock=clock)
    pipe = Pipe(clock, peer, port)
    try:
        yield pipe
    finally:
        port.close()
        peer.close()
        for thread in pipe.threads:
            thread.join(1.0)
        clock.detach()
    assert not [t.name for t in pipe.threads if t.is_alive()], "a scripted peer did not end"


def test_no_heartbeat_on_a_silent_port(pipe: Pipe) -> None:
    with pytest.raises(NoHeartbeat, match="no HEARTBEAT"):
        pipe.controller().connect(timeout_s=0.3)


def test_no_heartbeat_on_a_port_full_of_other_bytes(pipe: Pipe) -> None:
    def chatter() -> None:
        try:
            while True:
                pipe.peer.write(b"\xfa\xfb\x06\x00\x01\x02\x03\x04" * 4)  # P2OS-like, not MAVLink
                pipe.clock.sleep(0.02)
        except OSError:
            return

    pipe.run(chatter, "chatter")
    with pytest.raises(NoHeartbeat, match="wrong device or baud"):
        pipe.controller().connect(timeout_s=0.3)


def test_wrong_device_is_named(pipe: Pipe) -> None:
    autopilot = common.MAVLink(None, srcSystem=1, srcComponent=1)

    def heartbeats() -> None:
        try:
            while True:
                pipe.peer.write(autopilot.heartbeat_encode(common.MAV_TYPE_QUADROTOR,
                                                           common.MAV_AUTOPILOT_ARDUPILOTMEGA, 0,
                                                           0, 4).pack(autopilot))
                pipe.clock.sleep(0.05)
        except OSError:
            return

    pipe.run(heartbeats, "autopilot")
    with pytest.raises(WrongDevice, match="sys 1 comp 1 type 2"):
        pipe.controller().connect(timeout_s=0.4)


def test_node_address_with_the_wrong_identity_is_refused(pipe: Pipe) -> None:
    imposter = common.MAVLink(None, srcSystem=1, srcComponent=140)
    stale = imposter.heartbeat_encode(0, 0, 0, 0, 4).pack(imposter)
    node = pipe.controller()
    pipe.peer.write(stale)  # queued before connect(): discarded, as bytes from before a reset

    def later() -> None:
        pipe.clock.sleep(0.1)
        pipe.peer.write(imposter.heartbeat_encode(common.MAV_TYPE_GCS,
                                                  common.MAV_AUTOPILOT_INVALID, 0, 0,
                                                  4).pack(imposter))

    pipe.run(later, "imposter")
    with pytest.raises(WrongDevice, match="not an antenna servo node"):
        node.connect(timeout_s=1.0)
    assert pipe.clock.now() == pytest.approx(0.1, abs=1e-9)  # refused on the first HEARTBEAT


def test_stale_heartbeat_queued_before_connect_is_ignored(pipe: Pipe) -> None:
    node_mav = common.MAVLink(None, srcSystem=1, srcComponent=140)
    node = pipe.controller()
    pipe.peer.write(node_mav.heartbeat_encode(0, 0, 0, 1, 4).pack(node_mav))
    with pytest.raises(NoHeartbeat):
        node.connect(timeout_s=0.3)
