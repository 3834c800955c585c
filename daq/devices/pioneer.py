"""Pioneer 3-AT driver over P2OS/ARCOS, speaking the protocol as ARIA does.

Units: positions mm, headings degrees (positive CCW, 0 = +X at start-up), velocities mm/s
and deg/s, accelerations mm/s^2 and deg/s^2, times seconds of the injected clock.

A reader thread owns all reads (framing, SIP bookkeeping, subscriber callbacks); a ticker
thread sends the keep-alive PULSE, re-sends VEL/RVEL every 0.5 s while a velocity is set and
watches for missing SIPs; a writer lock serialises writes and keeps >= 4 ms (real time) between
commands.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from daq.clock import Clock, RealClock
from daq.devices.events import EncoderTicks, GyroReadings, LinkState, Odometry, TruePose
from daq.devices.packet_hub import Callback, HubTimeout, PacketHub
from daq.devices.pioneer_errors import (
    LinkLost,
    NoRobotResponding,
    PioneerError,
    PioneerTimeout,
    RobotIdentity,
    WrongRobot,
)
from daq.devices.pioneer_handshake import HOSTBAUD_CODES, SIP_CYCLE_S, PioneerHandshake
from daq.devices.pioneer_motions import HEADING_DONE_DEG, MOVE_DONE_MM, PioneerMotions
from daq.devices.pioneer_odometry import Pose, PoseTracker
from daq.protocols.p2os import (
    VEL2_DIVISOR_MM_S,
    Cmd,
    ConfigPacket,
    EncoderPacket,
    GyroPacket,
    ServerPacket,
    ServerPacketDecoder,
    SimStatPacket,
    Sip,
    encode_command,
    encode_sim_set_pose,
    encode_vel2,
)
from daq.transport import Transport, TransportClosed, TransportError, open_transport

__all__ = [
    "HEADING_DONE_DEG",
    "MOVE_DONE_MM",
    "LinkLost",
    "NoRobotResponding",
    "Pioneer",
    "PioneerError",
    "PioneerTimeout",
    "Pose",
    "RobotIdentity",
    "WrongRobot",
]

log = logging.getLogger(__name__)

KEEPALIVE_S = 0.5
COMMAND_GAP_S = 0.004  # ARCOS may lose commands closer than 3-5 ms [M-AROS]
REPLY_TIMEOUT_S = 1.0
CONFIG_TIMEOUT_S = 1.0
DEFAULT_WATCHDOG_S = 2.0
TICK_S = 0.02


def _battery_v(sip: Sip) -> float:
    """Battery voltage (V) of a SIP: BATTERYX10 when present, else the 0.1 V byte."""
    return sip.battery_x10_v if sip.battery_x10_v is not None else sip.battery_v


class Pioneer(PioneerHandshake, PioneerMotions):
    """A Pioneer 3-AT base on a transport: handshake, motion, odometry and packet streams.

    `subclasses` are the accepted SYNC2 subclasses (ARIA lower-cases them); `arg_form`
    sends OPEN/CONFIG/CLOSE with int 1 as ARIA does (False: bare commands). The link is
    declared lost after `link_timeout_s` without a SIP (a warning is logged after two
    missed SIP cycles). `move_done_mm` and `heading_done_deg` are the tolerances within which
    a blocking motion is done once the wheels are at rest (ARIA's defaults: 40 mm, 3°);
    the residual of the last one is kept in `last_residual_mm` / `last_residual_deg`.
    """

    def __init__(
        self,
        transport: Transport,
        *,
        clock: Clock | None = None,
        subclasses: tuple[str, ...] = ("p3at", "p3at-sh"),
        arg_form: bool = True,
        link_timeout_s: float = 8.0,
        sync_attempts: int = 6,
        robot_class: str = "Pioneer",
        enable_on_connect: bool = True,
        dist_conv_factor: float | None = None,
        reply_timeout_s: float = REPLY_TIMEOUT_S,
        config_timeout_s: float = CONFIG_TIMEOUT_S,
        command_gap_s: float = COMMAND_GAP_S,
        keepalive_s: float = KEEPALIVE_S,
        switch_to_baud: int | None = 38400,
        move_done_mm: float = MOVE_DONE_MM,
        heading_done_deg: float = HEADING_DONE_DEG,
    ) -> None:
        if sync_attempts < 1:
            raise ValueError(f"sync_attempts must be >= 1, got {sync_attempts}")
        if link_timeout_s <= 0:
            raise ValueError(f"link_timeout_s must be > 0, got {link_timeout_s}")
        if not (move_done_mm > 0 and heading_done_deg > 0):
            raise ValueError(f"move_done_mm and heading_done_deg must be > 0, got "
                             f"{move_done_mm}, {heading_done_deg}")
        self.move_done_mm = float(move_done_mm)
        self.heading_done_deg = float(heading_done_deg)
        self.last_residual_mm: float | None = None  # target minus travel of the last drive
        self.last_residual_deg: float | None = None  # target minus turn of the last rotate
        self.transport = transport
        self.clock: Clock = clock or RealClock()
        self.subclasses = tuple(s.lower() for s in subclasses)
        self.robot_class = robot_class
        self.arg_form = arg_form
        self.link_timeout_s = float(link_timeout_s)
        self.sync_attempts = int(sync_attempts)
        self.enable_on_connect = enable_on_connect
        self.reply_timeout_s = reply_timeout_s
        self.config_timeout_s = config_timeout_s
        self.command_gap_s = command_gap_s
        self.keepalive_s = keepalive_s
        if switch_to_baud is not None and switch_to_baud not in HOSTBAUD_CODES:
            raise ValueError(f"switch_to_baud must be one of {sorted(HOSTBAUD_CODES)}, got {switch_to_baud}")
        self.switch_to_baud = switch_to_baud
        self._dcf_override = dist_conv_factor
        self._url: str | None = None
        self._record: str | Path | None = None

        self.identity: RobotIdentity | None = None
        self.config: ConfigPacket | None = None
        self.dist_conv_factor: float = dist_conv_factor or 1.0
        self.connected = False
        self.link_lost = False
        self.link_warnings = 0
        self._session_ready = False  # connect() finished: the watchdog-gap rule applies

        self._decoder = ServerPacketDecoder()
        self._pending: deque[tuple[ServerPacket, float]] = deque()
        self._tracker = PoseTracker(self.dist_conv_factor)
        self._write_lock = self.clock.lock()  # held across the command-gap sleep
        self._hub = PacketHub(self.clock)
        self._threads: list[threading.Thread] = []
        self._running = self.clock.event()
        self._stopping = self.clock.event()
        self._state_lock = threading.Lock()
        self._last_sent_s = -math.inf
        self._last_setpoint_sent_s = -math.inf
        self._setpoint: list[bytes] | None = None  # packets re-sent every keepalive_s
        self._max_velocity_mm_s: float | None = None  # last SETV / SETRV sent
        self._max_rot_velocity_deg_s: float | None = None
        self._last_sip_s: float | None = None
        self._sip_warned = False
        self.sent: deque[tuple[float, bytes]] = deque(maxlen=256)

    # ------------------------------------------------------------------ lifecycle

    @classmethod
    def open(cls, url: str, *, record: str | Path | None = None, **kwargs: Any) -> Self:
        """Open `url` (see `daq.transport.open_transport`) and connect; closes it on failure."""
        transport = open_transport(url, record=record)
        robot = cls(transport, **kwargs)
        robot._url, robot._record = url, record
        try:
            robot.connect()
        except BaseException:
            transport.close()
            raise
        return robot

    def connect(self) -> None:
        """ARIA's handshake: SYNC0/1/2, OPEN, CONFIG (≤ 1 s for CONFIGpac), #62, limits, ENABLE."""
        if self.connected:
            return
        self.link_lost = False
        self._pending.clear()
        self._decoder.frames.reset()
        self.identity = self._sync()
        self._check_identity(self.identity)
        # where ARIA logs "Connected to robot.": SYNC2 answered, OPEN and CONFIG still to come
        log.info("synced with %s: %s %s %s", self._describe_link(), self.identity.robot_class,
                 self.identity.subclass, self.identity.name)
        self._setup_after_sync()
        self._last_sip_s = self.clock.now()
        self._sip_warned = False
        self.connected = True
        self._start_threads()
        try:
            self._maybe_switch_baud()
            self._apply_config_limits()
            if self.enable_on_connect:
                self.enable_motors(True)
        except BaseException:
            self._stop_threads()
            self.connected = False
            raise
        self._session_ready = True
        now = self.clock.now()
        ident = self.identity
        log.info("connected to %s (handshake done): %s %s %s", self._describe_link(),
                 *(ident.robot_class, ident.subclass, ident.name) if ident else ("?", "?", "?"))
        self._hub.publish(LinkState, LinkState(now, True), now)

    def reconnect(self) -> None:
        """After a lost link: reopen the transport if it closed, handshake again, keep the pose."""
        self._stop_threads()
        self.connected = False
        self._session_ready = False
        self._setpoint = None  # a fresh OPEN starts at rest: the caller sets motion again
        if self._url is not None:
            try:
                self.transport.close()
            except TransportError:
                pass
            self.transport = open_transport(self._url, record=self._record)
        self._tracker.continue_from_here()
        self.connect()

    def close(self, *, close_transport: bool = True) -> None:
        """Stop, ENABLE 0, CLOSE (int 1), stop the threads and close the transport."""
        self._stop_threads()  # no keep-alive or SIP-gap warnings while closing
        if self.connected:
            # Also after a lost link: SIPs may have stopped while commands still get through.
            try:
                self._stop_motion()
                self._send(encode_command(Cmd.ENABLE, 0), internal=True)
                self._send(self._close_packet(), internal=True)
            except TransportClosed:
                log.info("closing %s: the link is already closed", self.transport.url)
            except (TransportError, PioneerError) as exc:
                log.warning("closing %s: %s", self.transport.url, exc)
        self.connected = False
        self._session_ready = False
        if close_transport:
            try:
                self.transport.close()
            except TransportError:
                pass

    def __enter__(self) -> Self:
        if not self.connected:
            self.connect()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        # Runs on normal exit, exceptions and KeyboardInterrupt alike: the robot stops.
        self.close()

    # ------------------------------------------------------------------ threads

    def _start_threads(self) -> None:
        self._stopping.clear()
        self._running.set()
        self._threads = [
            self.clock.thread(self._reader_loop, name="pioneer-reader"),
            self.clock.thread(self._ticker_loop, name="pioneer-ticker"),
        ]
        for t in self._threads:
            t.start()

    def _stop_threads(self) -> None:
        self._running.clear()
        self._stopping.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(2.0)
        self._threads = []

    def _reader_loop(self) -> None:
        while self._running.is_set():
            try:
                # wake now and then to notice a stop (real links: every 50 ms)
                wait_s = self.clock.poll_s(1.0, max_real_s=0.05) or 0.0
                data = self.transport.read(4096, timeout_s=self.clock.real_s(wait_s))
            except TransportError as exc:
                if self._running.is_set():
                    self._declare_link_lost(f"transport failed: {exc}")
                return
            if not data:
                continue
            now = self.clock.now()
            for pkt in self._decoder.feed(data, self.clock.wire_time_s()):
                self._handle_packet(pkt, now)

    def _ticker_loop(self) -> None:
        while self._running.is_set():
            try:
                self._tick()
            except TransportError as exc:
                if self._running.is_set():
                    self._declare_link_lost(f"write failed: {exc}")
                return
            except LinkLost:
                return
            self._stopping.wait(self.clock.poll_s(self._until_next_tick_s(),
                                                  max_real_s=TICK_S))

    def _until_next_tick_s(self) -> float:
        """Clock seconds until the ticker has something to do: a keep-alive or setpoint due,
        a SIP overdue (warning) or the link timeout (never less than 1 ms)."""
        now = self.clock.now()
        last_sip = self._last_sip_s if self._last_sip_s is not None else now
        due = [last_sip + self.link_timeout_s, self._last_sent_s + self.keepalive_s]
        if self._setpoint is not None:
            due.append(self._last_setpoint_sent_s + self.keepalive_s)
        if not self._sip_warned:
            due.append(last_sip + 2.5 * self.sip_cycle_s)
        future = [d - now for d in due if d > now]
        return max(min(future), 0.001) if future else TICK_S

    def _tick(self) -> None:
        now = self.clock.now()
        last_sip = self._last_sip_s if self._last_sip_s is not None else now
        silent_s = now - last_sip
        if silent_s > self.link_timeout_s:
            self._declare_link_lost(
                f"no SIP from {self.transport.url} for {silent_s:.1f} s "
                f"(link timeout {self.link_timeout_s:.1f} s)")
            return
        if silent_s > 2.5 * self.sip_cycle_s and not self._sip_warned:
            self._sip_warned = True
            self.link_warnings += 1
            log.warning("no SIP from %s for %.2f s (2 cycles missed)", self.transport.url, silent_s)
        setpoint = self._setpoint
        if setpoint is not None and now - self._last_setpoint_sent_s >= self.keepalive_s:
            self._send_setpoints()
        elif now - self._last_sent_s >= self.keepalive_s:
            self._send(encode_command(Cmd.PULSE))

    def _declare_link_lost(self, reason: str) -> None:
        if self.link_lost:
            return
        self.link_lost = True
        self._running.clear()
        self._stopping.set()
        log.error("link lost: %s", reason)
        error = LinkLost(f"link to the robot lost: {reason}; call reconnect()")
        self._hub.wake()
        now = self.clock.now()
        self._hub.publish(LinkLost, error, now)
        self._hub.publish(LinkState, LinkState(now, False, reason), now)

    # ------------------------------------------------------------------ packets

    def _handle_packet(self, pkt: ServerPacket, now: float) -> None:
        event: Any = None
        if isinstance(pkt, Sip):
            with self._state_lock:
                self._tracker.update(pkt.x_raw, pkt.y_raw, pkt.th_raw)
                pose, heading = self._tracker.pose, self._tracker.heading_continuous_deg
            self._last_sip_s = now
            if self._sip_warned:
                log.info("SIPs from %s resumed", self.transport.url)
                self._sip_warned = False
            event = Odometry(now, pose.x_mm, pose.y_mm, heading, pkt.left_vel_mm_s,
                             pkt.right_vel_mm_s, _battery_v(pkt), pkt.motors_enabled,
                             pkt.left_stall or pkt.right_stall)
        elif isinstance(pkt, ConfigPacket):
            self.config = pkt
        elif isinstance(pkt, EncoderPacket):
            event = EncoderTicks(now, pkt.left_ticks, pkt.right_ticks)
        elif isinstance(pkt, GyroPacket):
            event = GyroReadings(now, tuple(pkt.readings))
        elif isinstance(pkt, SimStatPacket):
            event = TruePose(now, float(pkt.true_x_mm), float(pkt.true_y_mm),
                             float(pkt.true_th_deg))
        self._hub.record(pkt, now)
        if event is not None:
            self._hub.record(event, now)

    def subscribe(self, kind: type, callback: Callback) -> Callable[[], None]:
        """Call `callback(item, receive_time_s)` from the reader thread for each item of `kind`:
        a typed event of `daq.devices.events` (`Odometry`, `EncoderTicks`, `GyroReadings`,
        `TruePose`, `LinkState`), a wire packet class, or `LinkLost`; returns an unsubscribe
        function. Callbacks must return quickly and must not wait for packets themselves."""
        return self._hub.subscribe(kind, callback)

    def wait_for(self, packet_type: type, timeout_s: float = 1.0,
                 after_s: float | None = None) -> Any:
        """The next packet (or event) of `packet_type` received after this call (or, with
        `after_s`, the latest one received at or after that clock time, so a reply to a request
        sent at `after_s` is not missed); waits up to `timeout_s` clock seconds."""
        if self._threads and threading.current_thread() is self._threads[0]:
            raise PioneerError("wait_for() called from a subscriber callback: the reader thread "
                               "cannot wait for the packets it delivers")

        def broken() -> BaseException | None:
            if self.link_lost:
                return LinkLost(f"link to the robot on {self.transport.url} lost; call reconnect()")
            return None

        try:
            return self._hub.wait_for(packet_type, timeout_s, after_s=after_s, broken=broken)
        except HubTimeout:
            raise PioneerTimeout(f"no {packet_type.__name__} packet from "
                                 f"{self.transport.url} within {timeout_s:.2f} s") from None

    def latest(self, packet_type: type) -> tuple[Any, float] | None:
        """The most recent packet (or event) of `packet_type` and its receive time, or None."""
        return self._hub.latest(packet_type)

    # ------------------------------------------------------------------ state

    @property
    def pose(self) -> Pose:
        """Unwrapped odometry: x, y in mm, heading in degrees in (-180, 180]."""
        with self._state_lock:
            return self._tracker.pose

    @property
    def heading_continuous_deg(self) -> float:
        """Heading accumulated across turns (not wrapped), degrees."""
        with self._state_lock:
            return self._tracker.heading_continuous_deg

    @property
    def latest_sip(self) -> Sip | None:
        got = self.latest(Sip)
        return got[0] if got else None

    @property
    def battery_v(self) -> float | None:
        """Battery voltage (V), from BATTERYX10 when present."""
        sip = self.latest_sip
        return None if sip is None else _battery_v(sip)

    @property
    def motors_enabled(self) -> bool:
        sip = self.latest_sip
        return bool(sip and sip.motors_enabled)

    @property
    def stalled(self) -> bool:
        sip = self.latest_sip
        return bool(sip and (sip.left_stall or sip.right_stall))

    @property
    def bumpers(self) -> int:
        """STALL&BUMPERS with the stall bits cleared: bits 1-7 rear, 9-15 front bumpers."""
        sip = self.latest_sip
        return (sip.stall_bumpers & 0xFEFE) if sip else 0

    @property
    def sip_cycle_s(self) -> float:
        """Seconds between SIPs: CONFIGpac SipCycle (ms), else 100 ms."""
        if self.config is not None and self.config.sip_cycle_ms > 0:
            return self.config.sip_cycle_ms / 1000.0
        return SIP_CYCLE_S

    @property
    def watchdog_s(self) -> float:
        """The robot's watchdog (s): CONFIGpac Watchdog (ms), else the 2 s default."""
        if self.config is not None and self.config.watchdog_ms > 0:
            return self.config.watchdog_ms / 1000.0
        return DEFAULT_WATCHDOG_S

    @property
    def decoder_stats(self) -> Any:
        """Framing counters (frames, bad checksums, garbage bytes, timeouts)."""
        return self._decoder.stats

    # ------------------------------------------------------------------ sending

    def _send(self, packet: bytes, *, internal: bool = False) -> None:
        """Write one packet, keeping COMMAND_GAP_S between commands. After a gap longer than the
        robot's watchdog, explicit setpoints go out first: ARCOS resumes its old ones."""
        if not internal:
            if self.link_lost:
                raise LinkLost(f"link to the robot on {self.transport.url} lost; call reconnect()")
            if not self.connected:
                raise PioneerError(f"not connected to {self.transport.url}: call connect() first")
        with self._write_lock:
            now = self.clock.now()
            stale = self._session_ready and now - self._last_sent_s > self.watchdog_s
            if stale:
                log.warning("%.1f s since the last command (watchdog %.1f s): re-sending setpoints",
                            now - self._last_sent_s, self.watchdog_s)
                for p in self._setpoint_packets():
                    if p != packet:
                        self._write_spaced(p)
            self._write_spaced(packet)

    def _write_spaced(self, packet: bytes) -> None:
        # The gap protects the controller's serial input: at least real time, also when the
        # clock runs a scaled simulation.
        needed = self.clock.timeout_s(self.command_gap_s, min_real_s=self.command_gap_s)
        gap = self.clock.now() - self._last_sent_s
        if gap < needed:
            self.clock.sleep(needed - gap)
        self.transport.write(packet)
        self._last_sent_s = self.clock.now()
        self.sent.append((self._last_sent_s, packet))

    def _setpoint_packets(self) -> list[bytes]:
        sp = self._setpoint
        if sp is not None:
            return list(sp)
        return [encode_command(Cmd.VEL, 0), encode_command(Cmd.RVEL, 0)]

    def _send_setpoints(self) -> None:
        with self._write_lock:
            now = self.clock.now()
            if self._session_ready and now - self._last_sent_s > self.watchdog_s:
                log.warning("%.1f s since the last command: re-sending setpoints", now - self._last_sent_s)
            for p in self._setpoint_packets():
                self._write_spaced(p)
            self._last_setpoint_sent_s = self._last_sent_s

    def _command(self, cmd: int, arg: int | None = None) -> None:
        self._send(encode_command(cmd, arg))

    def _stop_motion(self) -> None:
        self._setpoint = None
        self._send(encode_command(Cmd.VEL, 0), internal=True)
        self._send(encode_command(Cmd.RVEL, 0), internal=True)

    # ------------------------------------------------------------------ commands

    def enable_motors(self, enabled: bool = True) -> None:
        """ENABLE 1 / 0. Motors are disabled after every OPEN."""
        self._command(Cmd.ENABLE, 1 if enabled else 0)

    def set_velocity(self, velocity_mm_s: float, rot_velocity_deg_s: float = 0.0) -> None:
        """VEL (mm/s, + forward) and RVEL (deg/s, + CCW); re-sent every 0.5 s until changed."""
        packets = [encode_command(Cmd.VEL, round(velocity_mm_s)),
                   encode_command(Cmd.RVEL, round(rot_velocity_deg_s))]
        self._set_setpoint(packets)

    def set_wheel_velocities(self, left_mm_s: float, right_mm_s: float) -> None:
        """VEL2: wheel velocities (mm/s, quantised to 20 mm/s, ±2540); re-sent every 0.5 s."""
        packets = [encode_vel2(round(left_mm_s / VEL2_DIVISOR_MM_S),
                               round(right_mm_s / VEL2_DIVISOR_MM_S))]
        self._set_setpoint(packets)

    def _set_setpoint(self, packets: list[bytes]) -> None:
        if self.link_lost:
            raise LinkLost(f"link to the robot on {self.transport.url} lost; call reconnect()")
        if not self.connected:
            raise PioneerError(f"not connected to {self.transport.url}: call connect() first")
        previous, self._setpoint = self._setpoint, packets
        fresh = self.clock.now() - self._last_setpoint_sent_s < self.keepalive_s
        if previous is not None and len(previous) == len(packets) and fresh:
            # As ARIA does: a setpoint the robot already has is not sent again before the
            # keep-alive; a changed one goes out at once.
            changed = [p for p, q in zip(packets, previous, strict=False) if p != q]
            if changed:
                with self._write_lock:
                    for packet in changed:
                        self._write_spaced(packet)
            return
        self._send_setpoints()

    def move(self, distance_mm: float) -> None:
        """MOVE: translate ± mm at the SETV speed (robot-side position control)."""
        self._setpoint = None
        self._command(Cmd.MOVE, round(distance_mm))

    def set_heading(self, heading_deg: float) -> None:
        """HEAD: turn to an absolute heading (degrees, 0-359)."""
        self._setpoint = None
        self._command(Cmd.HEAD, round(heading_deg) % 360)

    def turn(self, delta_deg: float) -> None:
        """DHEAD: turn by ± degrees relative to the current heading."""
        self._setpoint = None
        self._command(Cmd.DHEAD, round(delta_deg))

    def stop(self) -> None:
        """Stop as ARIA does (VEL 0 + RVEL 0); motors stay enabled."""
        self._check_usable()
        self._stop_motion()

    def e_stop(self) -> None:
        """E_STOP: emergency stop, overriding the deceleration limits."""
        self._setpoint = None
        self._command(Cmd.E_STOP, 1)

    def reset_odometry(self, timeout_s: float = 1.0) -> None:
        """SETO: the robot's odometry to (0, 0, 0); re-baselines on the first SIP showing it."""
        self._check_usable()
        self._tracker.expect_reset()
        self._command(Cmd.SETO)
        deadline = self.clock.now() + timeout_s
        while self._tracker.reset_pending and self.clock.now() < deadline:
            try:
                self.wait_for(Sip, timeout_s=max(deadline - self.clock.now(), 0.001))
            except PioneerTimeout:
                break

    def set_limits(self, *, max_velocity_mm_s: float | None = None, accel_mm_s2: float | None = None,
                   decel_mm_s2: float | None = None, max_rot_velocity_deg_s: float | None = None,
                   rot_accel_deg_s2: float | None = None, rot_decel_deg_s2: float | None = None) -> None:
        """SETV, SETA (+accel / -decel), SETRV, SETRA (+/-): working limits, all positive values."""
        for name, value in (("max_velocity_mm_s", max_velocity_mm_s), ("accel_mm_s2", accel_mm_s2),
                            ("decel_mm_s2", decel_mm_s2), ("max_rot_velocity_deg_s", max_rot_velocity_deg_s),
                            ("rot_accel_deg_s2", rot_accel_deg_s2), ("rot_decel_deg_s2", rot_decel_deg_s2)):
            if value is not None and value <= 0:
                raise ValueError(f"{name} must be > 0, got {value}")
        if max_velocity_mm_s is not None:
            self._command(Cmd.SETV, round(max_velocity_mm_s))
            self._max_velocity_mm_s = float(max_velocity_mm_s)
        if accel_mm_s2 is not None:
            self._command(Cmd.SETA, round(accel_mm_s2))
        if decel_mm_s2 is not None:
            self._command(Cmd.SETA, -round(decel_mm_s2))
        if max_rot_velocity_deg_s is not None:
            self._command(Cmd.SETRV, round(max_rot_velocity_deg_s))
            self._max_rot_velocity_deg_s = float(max_rot_velocity_deg_s)
        if rot_accel_deg_s2 is not None:
            self._command(Cmd.SETRA, round(rot_accel_deg_s2))
        if rot_decel_deg_s2 is not None:
            self._command(Cmd.SETRA, -round(rot_decel_deg_s2))

    def request_encoder_packets(self, on: bool = True) -> None:
        """ENCODER 2 (an ENCODERpac after every SIP) or 0 (stop)."""
        self._command(Cmd.ENCODER, 2 if on else 0)

    def request_gyro_packets(self, on: bool = True) -> None:
        """GYRO 1 (GYROpac before every SIP) or 0 (stop)."""
        self._command(Cmd.GYRO, 1 if on else 0)

    def request_sim_stat(self, mode: int = 1) -> None:
        """SIM_STAT (simulators only): 0 stop, 1 one SIMSTAT packet, 2 one every cycle."""
        if mode not in (0, 1, 2):
            raise ValueError(f"SIM_STAT mode must be 0, 1 or 2, got {mode}")
        self._command(Cmd.SIM_STAT, mode)

    def sim_set_pose(self, x_mm: float, y_mm: float, th_deg: float) -> None:
        """SIM_SET_POSE (simulators only): move the true pose; odometry is unchanged."""
        self._send(encode_sim_set_pose(round(x_mm), round(y_mm), round(th_deg)))

    def sim_exit(self, code: int = 0) -> None:
        """SIM_EXIT (simulators only): the simulator exits with `code`; the link then closes."""
        self._command(Cmd.SIM_EXIT, int(code))

    def set_ticks_mm(self, v: int) -> None:
        """TICKSMM: working encoder ticks per mm (until controller reset; FLASH is untouched)."""
        self._positive_working_value("ticks_mm", v)
        self._command(Cmd.TICKSMM, int(v))

    def set_rev_count(self, v: int) -> None:
        """REVCOUNT: working differential count per 180° turn."""
        self._positive_working_value("rev_count", v)
        self._command(Cmd.REVCOUNT, int(v))

    def set_drift_factor(self, v: int) -> None:
        """DRIFTFACTOR: working drift factor in 1/8192 of the left wheel count (signed)."""
        if not -32767 <= int(v) <= 32767:
            raise ValueError(f"drift factor must be within ±32767, got {v}")
        self._command(Cmd.DRIFTFACTOR, int(v))

    @staticmethod
    def _positive_working_value(name: str, v: int) -> None:
        if not 0 < int(v) <= 32767:
            raise ValueError(f"{name} must be within 1..32767, got {v}")

    def _check_usable(self) -> None:
        if self.link_lost:
            raise LinkLost(f"link to the robot on {self.transport.url} lost; call reconnect()")
        if not self.connected:
            raise PioneerError(f"not connected to {self.transport.url}: call connect() first")
