"""ARIA's connection handshake for the Pioneer driver: SYNC0/1/2 with the CLOSE-at-every-baud
recovery, the robot's identity and CONFIGpac, the HOSTBAUD switch and the configured limits.
A mixin of `daq.devices.pioneer.Pioneer` (it works on the driver's own state)."""

from __future__ import annotations

import logging
from collections import deque
from typing import TYPE_CHECKING, Any

from daq.clock import Clock
from daq.devices.pioneer_errors import (
    NoRobotResponding,
    PioneerError,
    PioneerTimeout,
    RobotIdentity,
    WrongRobot,
)
from daq.devices.pioneer_odometry import PoseTracker
from daq.protocols.p2os import (
    DIST_CONV_FACTOR_MM,
    Cmd,
    ConfigPacket,
    ServerPacket,
    ServerPacketDecoder,
    Sip,
    SyncReply,
    encode_command,
)
from daq.transport import Transport, TransportClosed, TransportError

log = logging.getLogger("daq.devices.pioneer")

SIP_CYCLE_S = 0.1
# ARIA sends CLOSE at each of these rates after two unanswered SYNC0s on a serial port.
CLOSE_BAUDS = (9600, 38400, 115200, 19200, 57600)
HOSTBAUD_CODES = {9600: 0, 19200: 1, 38400: 2, 57600: 3, 115200: 4}
BAUD_SWITCH_WAIT_S = 0.9  # ARIA waits this long for a SIP at the new rate before reverting


class PioneerHandshake:
    """The handshake steps of the driver."""

    # the driver's state and methods these steps use (set and defined by `Pioneer`)
    transport: Transport
    clock: Clock
    arg_form: bool
    robot_class: str
    subclasses: tuple[str, ...]
    sync_attempts: int
    reply_timeout_s: float
    config_timeout_s: float
    switch_to_baud: int | None
    config: ConfigPacket | None
    dist_conv_factor: float
    _dcf_override: float | None
    _decoder: ServerPacketDecoder
    _pending: deque[tuple[ServerPacket, float]]
    _tracker: PoseTracker

    if TYPE_CHECKING:
        def _send(self, packet: bytes, *, internal: bool = False) -> None: ...
        def _command(self, cmd: int, arg: int | None = None) -> None: ...
        def _check_usable(self) -> None: ...
        def _handle_packet(self, pkt: ServerPacket, now: float) -> None: ...
        def wait_for(self, packet_type: type, timeout_s: float = 1.0,
                     after_s: float | None = None) -> Any: ...
        def set_limits(self, *, max_velocity_mm_s: float | None = None,
                       accel_mm_s2: float | None = None, decel_mm_s2: float | None = None,
                       max_rot_velocity_deg_s: float | None = None,
                       rot_accel_deg_s2: float | None = None,
                       rot_decel_deg_s2: float | None = None) -> None: ...

    def _describe_link(self) -> str:
        baud = getattr(self.transport, "baud", None)
        if baud is not None:
            return f"{self.transport.url} at {baud} baud"
        return f"{self.transport.url} (TCP, no baud)" if self.transport.url.startswith("socket://") \
            else self.transport.url

    def _close_packet(self) -> bytes:
        return encode_command(Cmd.CLOSE, 1 if self.arg_form else None)

    def _sync(self) -> RobotIdentity:
        step = 0
        misses = 0
        restarts = 0
        if self.transport.is_serial:  # ARIA flushes the input before syncing
            while self.transport.read(4096, timeout_s=0):
                pass
        self._send(encode_command(Cmd.SYNC0), internal=True)
        while True:
            got = self._next_packet(self.reply_timeout_s)
            if got is None:
                misses += 1
                log.info("Syncing %d: no packet from %s", step, self._describe_link())
                if misses >= self.sync_attempts:
                    raise NoRobotResponding(
                        f"no robot responding on {self._describe_link()}: is it powered, is the "
                        f"cable on the HOST port and is the port/baud right? "
                        f"({misses} SYNC0s unanswered)")
                if self.transport.is_serial and misses >= 2:
                    self._close_at_all_bauds()
                if misses > 3:
                    self._send(encode_command(Cmd.OPEN), internal=True)  # ARIA: "to dislodge"
                step = 0
                self._send(encode_command(Cmd.SYNC0), internal=True)
                continue
            pkt, _ = got
            if isinstance(pkt, Sip):
                restarts += 1
                if restarts > self.sync_attempts + 4:
                    raise PioneerError(f"robot on {self._describe_link()} keeps streaming SIPs "
                                       "although CLOSE was sent; power-cycle it")
                log.warning("robot on %s is still open from an earlier client: "
                            "closing the previous connection", self.transport.url)
                self._send(self._close_packet(), internal=True)
                self._drain(2 * SIP_CYCLE_S)
                step = 0
                self._send(encode_command(Cmd.SYNC0), internal=True)
                continue
            if not isinstance(pkt, SyncReply) or pkt.sync != step:
                got_what = (f"reply {pkt.sync}" if isinstance(pkt, SyncReply)
                            else f"a {type(pkt).__name__}")
                log.info("Syncing %d: got %s, restarting", step, got_what)
                restarts += 1
                if restarts > self.sync_attempts + 4:
                    raise PioneerError(f"robot on {self._describe_link()} does not follow the SYNC "
                                       f"handshake (last answer: {got_what})")
                step = 0
                self._send(encode_command(Cmd.SYNC0), internal=True)
                continue
            if step == 2:
                return RobotIdentity(pkt.name or "", pkt.robot_class or "", pkt.subclass or "")
            step += 1
            self._send(encode_command(step), internal=True)

    def _close_at_all_bauds(self) -> None:
        original = getattr(self.transport, "baud", None)
        for baud in CLOSE_BAUDS:
            try:
                self.transport.set_baud(baud)
                self._send(encode_command(Cmd.CLOSE), internal=True)
            except TransportError:
                return
        if original is not None:
            self.transport.set_baud(original)

    def _drain(self, quiet_s: float) -> None:
        """Discard packets until none arrived for `quiet_s` (at most 1 s)."""
        deadline = self.clock.now() + 1.0
        while self.clock.now() < deadline:
            if self._next_packet(quiet_s) is None:
                break
        self._pending.clear()

    def _check_identity(self, ident: RobotIdentity) -> None:
        cls_ok = ident.robot_class.lower() == self.robot_class.lower()
        sub_ok = ident.subclass.lower() in self.subclasses
        if not (cls_ok and sub_ok):
            try:
                self._send(self._close_packet(), internal=True)
            except TransportError:
                pass
            want = f"{self.robot_class}/" + " or ".join(self.subclasses)
            raise WrongRobot(f"robot answered as {ident.robot_class}/{ident.subclass} "
                             f"(name {ident.name!r}) on {self.transport.url}, expected {want}; "
                             "pass subclasses=... to accept it")
        sub = ident.subclass.lower()
        if self._dcf_override is not None:
            self.dist_conv_factor = self._dcf_override
        elif sub in DIST_CONV_FACTOR_MM:
            self.dist_conv_factor = DIST_CONV_FACTOR_MM[sub]
        else:
            log.warning("no DistConvFactor known for subclass %r: assuming 1.0 mm per unit", sub)
            self.dist_conv_factor = 1.0
        self._tracker.dist_conv_factor = self.dist_conv_factor

    def _setup_after_sync(self) -> None:
        self.clock.sleep(SIP_CYCLE_S)  # ARIA sleeps one cycle after SYNC2
        arg = 1 if self.arg_form else None
        self._send(encode_command(Cmd.OPEN, arg), internal=True)
        self._send(encode_command(Cmd.CONFIG, arg), internal=True)
        deadline = self.clock.now() + self.config_timeout_s
        self.config = None
        while self.config is None:
            remaining = deadline - self.clock.now()
            if remaining <= 0:
                log.warning("no CONFIGpac from %s within %.1f s: continuing with defaults",
                            self.transport.url, self.config_timeout_s)
                break
            got = self._next_packet(remaining)
            if got is not None:
                self._handle_packet(*got)
        if self.config is not None:
            c = self.config
            log.info("CONFIGpac: serial %s, firmware %s, TicksMM %d, RevCount %d, DriftFactor %d, "
                     "GyroType %d, Watchdog %d ms", c.serial_num, c.firmware_version, c.ticks_mm,
                     c.rev_count, c.drift_factor, c.gyro_type, c.watchdog_ms)
        self._send(encode_command(Cmd.BATTERYINFO, 1), internal=True)
        # SIPs that arrived during setup were handled; keep no stale queue for the reader.
        while self._pending:
            self._handle_packet(*self._pending.popleft())

    def _maybe_switch_baud(self) -> None:
        """ARIA's step: on a serial port whose CONFIGpac says AutoBaud 2, go up to switch_to_baud."""
        current = getattr(self.transport, "baud", None)
        if (self.transport.is_serial and self.switch_to_baud is not None and self.config is not None
                and self.config.auto_baud == 2 and current is not None and self.switch_to_baud > current):
            self.switch_baud(self.switch_to_baud)

    def switch_baud(self, baud: int) -> bool:
        """HOSTBAUD to `baud`, switch the port, PULSE, and wait ≤ 0.9 s for a SIP at the new
        rate; without one, switch back (the robot reverts on its own). True if it worked."""
        if baud not in HOSTBAUD_CODES:
            raise ValueError(f"baud must be one of {sorted(HOSTBAUD_CODES)}, got {baud}")
        if not self.transport.is_serial:
            raise PioneerError(f"{self.transport.url} is not a serial port: HOSTBAUD does not apply")
        self._check_usable()
        old = getattr(self.transport, "baud", None)
        self._command(Cmd.HOSTBAUD, HOSTBAUD_CODES[baud])
        self.clock.sleep(0.05)  # let the command leave the UART at the old rate
        self.transport.set_baud(baud)
        switched_s = self.clock.now()
        self._command(Cmd.PULSE)
        try:
            self.wait_for(Sip, timeout_s=BAUD_SWITCH_WAIT_S, after_s=switched_s)
        except PioneerTimeout:
            log.warning("no SIP at %d baud on %s: staying at %s baud", baud, self.transport.url, old)
            if old is not None:
                self.transport.set_baud(old)
            return False
        log.info("switched %s to %d baud", self.transport.url, baud)
        return True

    def _apply_config_limits(self) -> None:
        c = self.config
        if c is None:
            return
        self.set_limits(
            max_velocity_mm_s=c.trans_vel_max or None,
            accel_mm_s2=c.trans_accel or None,
            decel_mm_s2=c.trans_decel or None,
            max_rot_velocity_deg_s=c.rot_vel_max or None,
            rot_accel_deg_s2=c.rot_accel or None,
            rot_decel_deg_s2=c.rot_decel or None,
        )

    def _next_packet(self, timeout_s: float) -> tuple[ServerPacket, float] | None:
        """Synchronous read used before the reader thread runs; None after `timeout_s`."""
        deadline = self.clock.now() + timeout_s
        last_look = False
        while not self._pending:
            if last_look:
                return None
            remaining = deadline - self.clock.now()
            if remaining <= 0:
                last_look = True  # bytes that arrived while this thread was not scheduled count
            try:
                wait_s = self.clock.poll_s(max(remaining, 0.0005), max_real_s=0.05)
                data = self.transport.read(4096, timeout_s=self.clock.real_s(wait_s or 0.0))
            except TransportClosed as exc:
                raise NoRobotResponding(f"no robot responding on {self._describe_link()}: "
                                        f"the link closed ({exc})") from exc
            if data:
                now = self.clock.now()
                for pkt in self._decoder.feed(data, self.clock.wire_time_s()):
                    self._pending.append((pkt, now))
        return self._pending.popleft()
