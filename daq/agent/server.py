"""The robot-side agent: serves one robot's devices over signed MAVLink 2.

Telemetry (HEARTBEAT as a ground rover, LOCAL_POSITION_NED, ATTITUDE, SYS_STATUS) goes to every
peer heard from, so a ground station sees the robot. Commands (COMMAND_LONG) are obeyed only when
signed with the shared key and fresh; anything else is rejected, counted, logged and, for a
command, answered with COMMAND_ACK DENIED. The robot stops when no authentic message arrived
for `watchdog_s` (2 s) while it was moving or busy.

Frames: the map frame is x east, y north, heading CCW from +x (degrees). MAVLink's local frame is
NED, so north = y_m, east = x_m, and yaw (rad, clockwise from north) = radians(90 - heading_deg).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, Callable

from daq.agent.backend import AgentSample, RobotBackend
from daq.agent.link import LinkError, MavLink, Peer
from daq.agent.signing import SignatureVerifier, Verdict, signing_timestamp
from daq.clock import Clock, RealClock

log = logging.getLogger(__name__)

MAX_COORD_M = 10_000.0
MAX_SPEED_M_S = 1.5
MAX_PACKETS = 1_000_000
MAX_DWELL_S = 3600.0
PEER_TIMEOUT_S = 10.0
RETRANSMIT_WINDOW_S = 3.0
INT16_NONE = 32767
UINT32_NONE = 0xFFFFFFFF


class Signer:
    """Packs and signs outgoing frames with a timestamp that never lags the clock."""

    def __init__(self, dialect: ModuleType, key: bytes, *, system_id: int, component_id: int,
                 clock: Clock, link_id: int = 0) -> None:
        self.mav = dialect.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.signing.secret_key = key
        self.mav.signing.sign_outgoing = True
        self.mav.signing.link_id = link_id
        self.clock = clock
        self._lock = threading.Lock()

    def pack(self, message: Any) -> bytes:
        with self._lock:
            now_ticks = signing_timestamp(self.clock.wall_time())
            self.mav.signing.timestamp = max(self.mav.signing.timestamp + 1, now_ticks)
            return bytes(message.pack(self.mav))


@dataclass
class _Job:
    key: tuple[Any, ...]
    command: int
    peer: Peer
    cancel: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None


class Agent:
    """Serve `backend` on `link`; call `serve()` (blocking) and `shutdown()` from another thread."""

    def __init__(
        self,
        backend: RobotBackend,
        link: MavLink,
        key: bytes,
        *,
        system_id: int = 1,
        clock: Clock | None = None,
        watchdog_s: float = 2.0,
        telemetry_hz: float = 5.0,
        default_speed_m_s: float = 0.3,
    ) -> None:
        self.backend = backend
        self.link = link
        self.dialect = link.dialect
        self.clock = clock or RealClock()
        self.system_id = system_id
        self.watchdog_s = watchdog_s
        self.telemetry_period_s = 1.0 / telemetry_hz
        self.default_speed_m_s = default_speed_m_s
        self.verifier = SignatureVerifier(key)
        self.signer = Signer(self.dialect, key, system_id=system_id,
                             component_id=self.dialect.MAV_COMP_ID_ONBOARD_COMPUTER, clock=self.clock)
        self.counts: Counter[str] = Counter()
        self._peers_heard: dict[Peer, float] = {}
        self._supervisor: Peer | None = None
        self._last_authentic_s: float | None = None
        self._watchdog_tripped = False
        self._job: _Job | None = None
        self._done: dict[tuple[Any, ...], tuple[int, int, float]] = {}
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._boot_s = self.clock.now()

    # ---- main loop -------------------------------------------------------------------------
    def serve(self) -> None:
        """Receive, authenticate and dispatch until `shutdown()`; always stops the robot on exit."""
        telemetry = threading.Thread(target=self._telemetry_loop, name="agent-telemetry", daemon=True)
        telemetry.start()
        try:
            while not self._stop.is_set():
                try:
                    received = self.link.receive(timeout_s=0.05)
                except LinkError:
                    break
                for message, peer in received:
                    self._handle(message, peer)
                self._check_watchdog()
        finally:
            self._stop.set()
            self._cancel_job()
            self.backend.stop()
            telemetry.join(timeout=2.0)

    def shutdown(self) -> None:
        self._stop.set()

    # ---- receiving -------------------------------------------------------------------------
    def _handle(self, message: Any, peer: Peer) -> None:
        now = self.clock.now()
        with self._lock:
            self._peers_heard[peer] = now
        verdict = self.verifier.check(message.get_msgbuf(), now_unix_s=self.clock.wall_time())
        kind = message.get_type()
        if verdict is not Verdict.OK:
            self.counts[f"rejected_{verdict.value}"] += 1
            if kind != "HEARTBEAT":
                log.warning("rejected %s from %s: %s", kind, peer, verdict.value)
            if kind == "COMMAND_LONG":
                self._ack(peer, message.command, self.dialect.MAV_RESULT_DENIED)
            return
        self.counts["authentic"] += 1
        with self._lock:
            self._supervisor = peer
            self._last_authentic_s = now
            if self._watchdog_tripped:
                log.info("supervisor link restored")
                self._watchdog_tripped = False
        if kind == "COMMAND_LONG":
            target = message.target_system
            if target not in (0, self.system_id):
                return
            self._command(message, peer)

    def _check_watchdog(self) -> None:
        with self._lock:
            last = self._last_authentic_s
            busy = self._job is not None
            if last is None or self._watchdog_tripped:
                return
            silent_s = self.clock.now() - last
            if silent_s <= self.watchdog_s:
                return
            moving = busy or self.backend.motors_enabled()
            self._watchdog_tripped = True
        if moving:
            log.warning("no signed message from the supervisor for %.1f s: stopping the robot", silent_s)
            self.counts["watchdog_stops"] += 1
            self._cancel_job()
            self.backend.stop()

    # ---- commands --------------------------------------------------------------------------
    def _command(self, msg: Any, peer: Peer) -> None:
        d = self.dialect
        cmd = msg.command
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        if cmd == d.MAV_CMD_DO_PAUSE_CONTINUE:
            if params[0] == 0:
                self._cancel_job()
                self.backend.stop()
                self._ack(peer, cmd, d.MAV_RESULT_ACCEPTED)
            else:
                self._ack(peer, cmd, d.MAV_RESULT_DENIED)
            return
        handlers: dict[int, Callable[[tuple[float, ...]], Callable[[_Job], int] | None]] = {
            d.MAV_CMD_DAQ_GOTO: self._prepare_goto,
            d.MAV_CMD_DAQ_ANTENNA: self._prepare_antenna,
            d.MAV_CMD_DAQ_MEASURE: self._prepare_measure,
        }
        if cmd not in handlers:
            self.counts["unsupported"] += 1
            log.info("unsupported command %d", cmd)
            self._ack(peer, cmd, d.MAV_RESULT_UNSUPPORTED)
            return
        key = (cmd,) + tuple(round(p, 6) if math.isfinite(p) else str(p) for p in params)
        with self._lock:
            done = self._done.get(key)
            if done is not None and self.clock.now() - done[2] < RETRANSMIT_WINDOW_S:
                # a retransmission of a command that just finished: answer, do not redo it
                self._ack(peer, cmd, done[0], done[1])
                return
            if self._job is not None:
                if self._job.key == key:
                    self._ack(peer, cmd, d.MAV_RESULT_IN_PROGRESS)
                    return
                self._ack(peer, cmd, d.MAV_RESULT_TEMPORARILY_REJECTED)
                return
        work = handlers[cmd](params)
        if work is None:
            self.counts["out_of_range"] += 1
            self._ack(peer, cmd, d.MAV_RESULT_DENIED)
            return
        job = _Job(key=key, command=cmd, peer=peer)
        with self._lock:
            self._job = job
        self._ack(peer, cmd, d.MAV_RESULT_IN_PROGRESS)
        job.thread = threading.Thread(target=self._run_job, args=(job, work), name="agent-job", daemon=True)
        job.thread.start()

    def _run_job(self, job: _Job, work: Callable[[_Job], int]) -> None:
        d = self.dialect
        try:
            value = work(job)
            result = d.MAV_RESULT_CANCELLED if job.cancel.is_set() else d.MAV_RESULT_ACCEPTED
        except Exception as exc:  # a device error must reach the supervisor, not kill the agent
            log.error("command %d failed: %s", job.command, exc)
            self.backend.stop()
            result, value = d.MAV_RESULT_FAILED, 0
        with self._lock:
            if self._job is job:
                self._job = None
            if result == d.MAV_RESULT_ACCEPTED:
                self._done[job.key] = (result, value, self.clock.now())
                if len(self._done) > 256:
                    self._done.pop(next(iter(self._done)))
        self._ack(job.peer, job.command, result, value)

    def _cancel_job(self) -> None:
        with self._lock:
            job = self._job
        if job is not None:
            job.cancel.set()
            if job.thread is not None and job.thread is not threading.current_thread():
                job.thread.join(timeout=5.0)

    def _prepare_goto(self, p: tuple[float, ...]) -> Callable[[_Job], int] | None:
        x_m, y_m, heading_deg, speed_m_s = p[0], p[1], p[2], p[3]
        if not (math.isfinite(x_m) and math.isfinite(y_m)) or max(abs(x_m), abs(y_m)) > MAX_COORD_M:
            return None
        if math.isinf(heading_deg) or not (0.0 <= speed_m_s <= MAX_SPEED_M_S):
            return None
        heading = None if math.isnan(heading_deg) else heading_deg
        speed = speed_m_s or self.default_speed_m_s

        def work(job: _Job) -> int:
            self.backend.go_to(x_m, y_m, heading, speed, job.cancel)
            return 0

        return work

    def _prepare_antenna(self, p: tuple[float, ...]) -> Callable[[_Job], int] | None:
        azimuth = p[0]
        low, high = self.backend.antenna_limits_deg()
        if not math.isfinite(azimuth) or not (low <= azimuth <= high):
            return None

        def work(job: _Job) -> int:
            settled = self.backend.set_antenna_deg(azimuth)
            return int(round(settled * 100))

        return work

    def _prepare_measure(self, p: tuple[float, ...]) -> Callable[[_Job], int] | None:
        step, packets, dwell_s = p[0], p[1], p[2]
        if not all(math.isfinite(v) for v in (step, packets, dwell_s)):
            return None
        if step < 0 or step != int(step) or not (0 <= packets <= MAX_PACKETS) or not (0 < dwell_s <= MAX_DWELL_S):
            return None

        def work(job: _Job) -> int:
            sent = 0

            def on_sample(sample: AgentSample) -> None:
                nonlocal sent
                sent += 1
                self._send_to(job.peer, self._sample_message(sample))

            self._send_to(job.peer, self.dialect.MAVLink_daq_step_status_message(
                int(step), self.dialect.DAQ_STEP_STATE_STARTED, 0))
            count = self.backend.measure(int(step), int(packets), float(dwell_s), on_sample, job.cancel)
            state = self.dialect.DAQ_STEP_STATE_DONE if not job.cancel.is_set() else self.dialect.DAQ_STEP_STATE_FAILED
            self._send_to(job.peer, self.dialect.MAVLink_daq_step_status_message(int(step), state, sent))
            return count

        return work

    def _sample_message(self, s: AgentSample) -> Any:
        def centi(value: float | None) -> int:
            if value is None or not math.isfinite(value):
                return INT16_NONE
            return max(-32768, min(32766, int(round(value * 100))))

        heading = (s.heading_deg + 180.0) % 360.0 - 180.0
        return self.dialect.MAVLink_daq_rssi_sample_message(
            int(s.t_unix_s * 1e6), s.step, UINT32_NONE if s.seq is None else s.seq & 0xFFFFFFFF,
            int(round(s.x_m * 1000)), int(round(s.y_m * 1000)), centi(heading),
            centi(s.rssi_dbm), centi(s.noise_dbm), s.tx_id & 0xFFFF, s.channel_mhz or 0, centi(s.antenna_deg),
        )

    # ---- sending ---------------------------------------------------------------------------
    def _ack(self, peer: Peer, command: int, result: int, value: int = 0) -> None:
        self._send_to(peer, self.dialect.MAVLink_command_ack_message(command, result, 0, value, 0, 0))

    def _send_to(self, peer: Peer, message: Any) -> None:
        try:
            self.link.send(self.signer.pack(message), peer)
        except LinkError as exc:
            self.counts["send_failed"] += 1
            log.info("send to %s failed: %s", peer, exc)

    def _telemetry_loop(self) -> None:
        d = self.dialect
        next_heartbeat = 0.0
        while not self._stop.is_set():
            now = self.clock.now()
            with self._lock:
                peers = [p for p, t in self._peers_heard.items() if now - t < PEER_TIMEOUT_S]
                busy = self._job is not None
            if peers:
                messages = self._pose_messages(now)
                if now >= next_heartbeat:
                    next_heartbeat = now + 1.0
                    messages.extend(self._status_messages(busy))
                for peer in peers:
                    for message in messages:
                        self._send_to(peer, message)
            self.clock.sleep(self.telemetry_period_s)
        del d

    def _pose_messages(self, now_s: float) -> list[Any]:
        x_m, y_m, heading_deg = self.backend.pose()
        boot_ms = int((now_s - self._boot_s) * 1000) & 0xFFFFFFFF
        yaw = math.radians(90.0 - heading_deg)
        yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
        return [
            self.dialect.MAVLink_local_position_ned_message(boot_ms, y_m, x_m, 0.0, 0.0, 0.0, 0.0),
            self.dialect.MAVLink_attitude_message(boot_ms, 0.0, 0.0, yaw, 0.0, 0.0, 0.0),
        ]

    def _status_messages(self, busy: bool) -> list[Any]:
        d = self.dialect
        armed = self.backend.motors_enabled()
        base_mode = d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | d.MAV_MODE_FLAG_GUIDED_ENABLED
        if armed:
            base_mode |= d.MAV_MODE_FLAG_SAFETY_ARMED
        status = d.MAV_STATE_ACTIVE if busy else d.MAV_STATE_STANDBY
        battery = self.backend.battery_v()
        voltage_mv = 0xFFFF if battery is None else int(round(battery * 1000))
        return [
            d.MAVLink_heartbeat_message(d.MAV_TYPE_GROUND_ROVER, d.MAV_AUTOPILOT_GENERIC, base_mode, 0, status, 3),
            d.MAVLink_sys_status_message(0, 0, 0, 0, voltage_mv, -1, -1, 0, 0, 0, 0, 0, 0),
        ]


def run_agent(agent: Agent, *, install_signal_handlers: bool = True) -> None:
    """Serve until SIGINT/SIGTERM; the robot is stopped however the agent ends."""
    import signal

    if install_signal_handlers:
        def handler(signum: int, frame: object) -> None:
            agent.shutdown()

        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)
    try:
        agent.serve()
    finally:
        agent.backend.stop()
        agent.link.close()
        time.sleep(0)
