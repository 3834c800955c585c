"""Python model of the antenna servo node firmware, speaking the same MAVLink 2 subset.

`ServoLogic` mirrors `firmware/src/servo_logic.c` step for step (a parity test compares pulse
sequences with the C library); `ServoNodeModel` mirrors `node.c` (HEARTBEAT every 50 frames,
SERVO_OUTPUT_RAW every 5 (10 Hz), COMMAND_LONG `MAV_CMD_DO_SET_SERVO` answered by COMMAND_ACK) and
runs one 20 ms frame per 0.02 s of the injected clock. Served over a pty, TCP or an in-process
`inproc://` pipe (virtual time) by `daq.sim.server.ByteModelServer`, so a machine without simavr
still runs the real driver.
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from daq.clock import Clock  # noqa: E402
from daq.sim.server import ByteModelServer  # noqa: E402

FRAME_S = 0.020
NODE_SYSID = 1
NODE_COMPID = 140  # MAV_COMP_ID_SERVO1
KNOWN_MSGIDS = frozenset({0, 36, 76, 77})  # the firmware's dialect: everything else is dropped
ACCEPTED, DENIED = 0, 1


@dataclass(frozen=True)
class ServoConfig:
    """Firmware build-time constants (firmware/src/config.h), µs and frames."""

    min_us: int = 750
    max_us: int = 2250
    accept_min_us: int = 500
    accept_max_us: int = 2500
    slew_us_per_frame: int = 20
    timeout_frames: int = 150
    hb_every: int = 50
    sor_every: int = 5


def _f32(value: float) -> float:
    """Round to IEEE single precision, as the MCU's float arithmetic does."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


class ServoLogic:
    """Clamp, slew limit, soft start and failsafe hold, exactly as servo_logic.c."""

    def __init__(self, config: ServoConfig | None = None) -> None:
        self.cfg = config or ServoConfig()
        self.target_us = 0
        self.current_us_raw = 0
        self.frames_since_host = 0
        self.enabled = False
        self.failsafe = False

    def command(self, us: float) -> int:
        """ACCEPTED (0) or DENIED (1); a pulse in µs, may be fractional or NaN."""
        if math.isnan(us) or math.isinf(us):
            return DENIED
        us32 = _f32(us)
        if not (self.cfg.accept_min_us <= us32 <= self.cfg.accept_max_us):
            return DENIED
        value = int(_f32(us32 + 0.5))
        value = min(max(value, self.cfg.min_us), self.cfg.max_us)
        if not self.enabled:
            self.current_us_raw = value
            self.enabled = True
        self.target_us = value
        self.host_seen()
        return ACCEPTED

    def host_seen(self) -> None:
        self.frames_since_host = 0
        self.failsafe = False

    def frame(self) -> int:
        """One 20 ms frame; returns the pulse to output in µs (0 = none)."""
        if not self.enabled:
            return 0
        if self.frames_since_host != 0xFFFF:
            self.frames_since_host += 1
        if self.frames_since_host >= self.cfg.timeout_frames:
            self.failsafe = True
        slew = self.cfg.slew_us_per_frame
        gap = self.target_us - self.current_us_raw
        if slew == 0 or abs(gap) <= slew:
            self.current_us_raw = self.target_us
        else:
            self.current_us_raw += slew if gap > 0 else -slew
        return self.current_us_raw

    @property
    def current_us(self) -> int:
        return self.current_us_raw if self.enabled else 0


class ServoNodeModel:
    """The node's MAVLink behaviour as a `ByteModel`; times are clock seconds."""

    def __init__(self, config: ServoConfig | None = None, *, reset_cause: int = 0x01,
                 boot_s: float = 0.0) -> None:
        self.config = config or ServoConfig()
        self._reset_cause = reset_cause
        self.reset(boot_s, reset_cause=reset_cause)
        self.exit_code: int | None = None
        self.drop_client = False

    def reset(self, now_s: float, *, reset_cause: int | None = None) -> None:
        """Power-on/watchdog/external reset: all state lost, frames restart from zero."""
        self.logic = ServoLogic(self.config)
        self.frames = 0
        self.boot_s = now_s
        if reset_cause is not None:
            self._reset_cause = reset_cause
        self._rx = mavlink.MAVLink(None)
        self._rx.robust_parsing = True
        self._tx = mavlink.MAVLink(None, srcSystem=NODE_SYSID, srcComponent=NODE_COMPID)
        self.last_pulse_us = 0
        self.acks_sent = 0

    # ByteModel -----------------------------------------------------------------------------

    def on_connect(self, now_s: float, *, persistent_link: bool) -> list[bytes]:
        return []

    def on_disconnect(self, now_s: float, *, persistent_link: bool) -> None:
        self.drop_client = False

    def on_bytes(self, data: bytes, now_s: float) -> list[bytes]:
        out = self.poll(now_s)  # frames that fell due first, as on the MCU
        for msg in self._rx.parse_buffer(data) or []:
            out += self._handle(msg)
        return out

    def poll(self, now_s: float) -> list[bytes]:
        out: list[bytes] = []
        while self.boot_s + (self.frames + 1) * FRAME_S <= now_s:
            out += self.frame()
        return out

    def next_due_s(self) -> float | None:
        return self.boot_s + (self.frames + 1) * FRAME_S

    # behaviour -----------------------------------------------------------------------------

    def frame(self) -> list[bytes]:
        """Advance one frame; returns the frames sent (SERVO_OUTPUT_RAW, then HEARTBEAT)."""
        pulse_us = self.logic.frame()
        self.last_pulse_us = pulse_us
        self.frames += 1
        out = []
        if self.frames % self.config.sor_every == 0:
            time_usec = (self.frames * 20_000) & 0xFFFFFFFF
            out.append(self._pack(self._tx.servo_output_raw_encode(time_usec, 0, pulse_us, 0, 0, 0,
                                                                   0, 0, 0, 0)))
        if self.frames % self.config.hb_every == 0:
            out.append(self._heartbeat())
        return out

    def _heartbeat(self) -> bytes:
        logic = self.logic
        if not logic.enabled:
            status = mavlink.MAV_STATE_STANDBY
        elif logic.failsafe:
            status = mavlink.MAV_STATE_CRITICAL
        else:
            status = mavlink.MAV_STATE_ACTIVE
        custom_mode = (int(logic.enabled) | int(logic.failsafe) << 1
                       | (self._reset_cause & 0xFF) << 8)
        return self._pack(self._tx.heartbeat_encode(mavlink.MAV_TYPE_GENERIC,
                                                    mavlink.MAV_AUTOPILOT_GENERIC, 0, custom_mode,
                                                    status))

    def _handle(self, msg: mavlink.MAVLink_message) -> list[bytes]:
        if msg.get_type() == "BAD_DATA" or msg.get_msgId() not in KNOWN_MSGIDS:
            return []
        if (msg.get_srcSystem(), msg.get_srcComponent()) == (NODE_SYSID, NODE_COMPID):
            return []
        self.logic.host_seen()
        if msg.get_type() != "COMMAND_LONG":
            return []
        if msg.target_system != NODE_SYSID or msg.target_component not in (NODE_COMPID, 0):
            return []
        if msg.command != mavlink.MAV_CMD_DO_SET_SERVO:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        elif msg.param1 != 1.0:
            result = mavlink.MAV_RESULT_DENIED
        elif self.logic.command(msg.param2) == ACCEPTED:
            result = mavlink.MAV_RESULT_ACCEPTED
        else:
            result = mavlink.MAV_RESULT_DENIED
        self.acks_sent += 1
        return [self._pack(self._tx.command_ack_encode(msg.command, result, 0, 0,
                                                       msg.get_srcSystem(), msg.get_srcComponent()))]

    def _pack(self, msg: mavlink.MAVLink_message) -> bytes:
        data = msg.pack(self._tx)
        self._tx.seq = (self._tx.seq + 1) % 256  # as the firmware: one sequence for all frames
        return data


def serve_servo_model(*, clock: Clock | None = None, config: ServoConfig | None = None,
                      tcp_port: int | None = None, tcp_host: str = "127.0.0.1",
                      inproc: bool = False) -> tuple[ByteModelServer, str]:
    """Start the model on a pty (TCP on `tcp_host` when `tcp_port` is given, `inproc://` in this
    process on the clock when `inproc`); returns (server, address)."""
    model = ServoNodeModel(config)
    server = ByteModelServer(model, clock=clock, name="servo-model")
    model.reset(server.clock.now())
    if inproc:
        return server, server.serve_inproc()
    if tcp_port is not None:
        host, port = server.serve_tcp(tcp_host, tcp_port)
        return server, f"socket://{host}:{port}"
    return server, server.serve_pty()
