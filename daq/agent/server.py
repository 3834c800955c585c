"""The robot-side agent: serves one robot's devices over signed MAVLink 2.

Telemetry (HEARTBEAT as a ground rover, LOCAL_POSITION_NED, ATTITUDE, SYS_STATUS) goes at the
full rate to peers that sent an authentic frame within `PEER_TIMEOUT_S`. A peer that only sends
unsigned (or wrongly signed) frames, such as a plain ground station, still sees the robot, but
rate-limited so that the agent cannot be used as a reflector: each frame received earns one
telemetry datagram (at most `UNAUTH_BURST` banked), sent at most `UNAUTH_RATE_HZ` per peer, to at
most `UNAUTH_PEERS` peers. Commands (COMMAND_LONG) are obeyed only when
signed with the shared key, fresh and on this robot's stream (link id = system id); anything
else is rejected, counted, logged and, for a command, answered with COMMAND_ACK DENIED. The
robot stops when no authentic message arrived for `watchdog_s` (2 s) while it was moving or busy.

Replay protection survives a crash: the timestamp of an authentic command is written (fsynced)
to the replay state before the command is acted on, so after kill -9 and a restart the
recorded frame is a replay.

RSSI samples the robot reads are streamed to the supervisor as DAQ_RSSI_SAMPLE, tagged with the
current step (param 5 of the last MAV_CMD_DAQ_GOTO, or param 1 of MAV_CMD_DAQ_MEASURE), stamped in
UNIX time. The robot's health shows in HEARTBEAT.system_status: CRITICAL while a device link is
lost (STATUSTEXT says which), EMERGENCY while the stop button is pressed.

Frames: the map frame is x east, y north, heading CCW from +x (degrees). MAVLink's local frame is
NED, so north = y_m, east = x_m, and yaw (rad, clockwise from north) = radians(90 - heading_deg).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

from daq.agent.link import LinkError, MavLink, Peer
from daq.agent.signing import (
    SignatureVerifier,
    Verdict,
    load_stream_timestamps,
    robot_link_id,
    save_stream_timestamps,
    signing_timestamp,
)
from daq.campaign.robot import Robot
from daq.clock import Clock, RealClock, host_monotonic_s
from daq.geometry import wrap_deg
from daq.store.sample import RssiSample

log = logging.getLogger(__name__)

MAX_COORD_M = 10_000.0
MAX_SPEED_M_S = 1.5
MAX_PACKETS = 1_000_000
MAX_DWELL_S = 3600.0
PEER_TIMEOUT_S = 10.0
RETRANSMIT_WINDOW_S = 3.0
SAMPLE_POLL_S = 0.05
NO_VALUE = 0x7FFFFFFF  # COMMAND_ACK.result_param2 when there is nothing to report
INT16_NONE = 32767
INT32_NONE = 0x7FFFFFFF
UINT32_NONE = 0xFFFFFFFF
UNAUTH_RATE_HZ = 2.0
UNAUTH_BURST = 4
UNAUTH_PEERS = 16


class Signer:
    """Packs and signs outgoing frames with a timestamp that never lags real time."""

    def __init__(self, dialect: ModuleType, key: bytes, *, system_id: int, component_id: int,
                 link_id: int = 0, time_source: Callable[[], float] = time.time) -> None:
        self.mav = dialect.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.signing.secret_key = key
        self.mav.signing.sign_outgoing = True
        self.mav.signing.link_id = link_id
        self.time_source = time_source
        self._lock = threading.Lock()

    def pack(self, message: Any) -> bytes:
        with self._lock:
            now_ticks = signing_timestamp(self.time_source())
            self.mav.signing.timestamp = max(self.mav.signing.timestamp + 1, now_ticks)
            return bytes(message.pack(self.mav))


@dataclass
class _Job:
    key: tuple[Any, ...]
    command: int
    peer: Peer
    moves: bool
    cancel: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None


def _unix_now() -> float:
    """Real UNIX time: signing and sample stamps use it whatever the run's time scale."""
    return time.time()


class Agent:
    """Serve `robot` on `link`; call `serve()` (blocking) and `shutdown()` from another thread.

    Link timing (watchdog, telemetry, retransmissions) is in real seconds: the network does not
    run faster when the robot is simulated faster than real time. Motion and dwell times are on
    `clock`.
    """

    def __init__(
        self,
        robot: Robot,
        link: MavLink,
        key: bytes,
        *,
        system_id: int = 1,
        clock: Clock | None = None,
        watchdog_s: float = 2.0,
        telemetry_hz: float = 10.0,
        default_speed_m_s: float = 0.3,
        antenna_limits_deg: tuple[float, float] | None = None,
        replay_state: str | Path | None = None,
    ) -> None:
        self.robot = robot
        self.link = link
        self.dialect = link.dialect
        self.clock = clock or RealClock()
        self.system_id = system_id
        self.watchdog_s = watchdog_s
        self.telemetry_period_s = 1.0 / telemetry_hz
        self.default_speed_m_s = default_speed_m_s
        if antenna_limits_deg is None:
            servo = getattr(getattr(robot, "spec", None), "servo", None)
            antenna_limits_deg = (servo.min_deg, servo.max_deg) if servo is not None else (-180.0, 180.0)
        self.antenna_limits_deg = antenna_limits_deg
        self.link_id = robot_link_id(system_id)
        # uplink frames: on this robot's link id, from anyone but this robot (its own echo)
        self.verifier = SignatureVerifier(
            key, accept=lambda link, source: link == self.link_id and source != system_id)
        self.replay_state = Path(replay_state) if replay_state is not None else None
        if self.replay_state is not None:
            load_stream_timestamps(self.verifier, self.replay_state)
        self._saved_streams: dict[tuple[int, int, int], int] = dict(self.verifier.stream_timestamps)
        self.signer = Signer(self.dialect, key, system_id=system_id,
                             component_id=self.dialect.MAV_COMP_ID_ONBOARD_COMPUTER,
                             link_id=self.link_id)
        self.counts: Counter[str] = Counter()
        self._peers_heard: dict[Peer, float] = {}
        self._unauth: dict[Peer, list[float]] = {}  # peer -> [credit, last sent s, rotation]
        self._last_status: list[Any] = []
        self._supervisor: Peer | None = None
        self._last_authentic_s: float | None = None
        self._watchdog_tripped = False
        self._job: _Job | None = None
        self._done: dict[tuple[Any, ...], tuple[int, int, float]] = {}
        self._step = 0
        self._streamed = 0
        self._antenna_deg = 0.0
        self._health_detail = ""
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._boot_s = host_monotonic_s()

    # ---- main loop -------------------------------------------------------------------------
    def serve(self) -> None:
        """Receive, authenticate and dispatch until `shutdown()`; always stops the robot on exit."""
        loops = [threading.Thread(target=self._telemetry_loop, name="agent-telemetry", daemon=True),
                 threading.Thread(target=self._sampler_loop, name="agent-sampler", daemon=True)]
        for thread in loops:
            thread.start()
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
            self.robot.stop()
            for thread in loops:
                thread.join(timeout=2.0)
            self._save_replay_state()

    def _save_replay_state(self) -> bool:
        """Persist stream timestamps when they changed; False when they could not be written."""
        with self._lock:
            if self.replay_state is None or self.verifier.stream_timestamps == self._saved_streams:
                return True
            try:
                save_stream_timestamps(self.verifier, self.replay_state)
                self._saved_streams = dict(self.verifier.stream_timestamps)
            except OSError as exc:
                self.counts["replay_state_unsaved"] += 1
                log.warning("cannot save replay-protection state %s: %s", self.replay_state, exc)
                return False
            return True

    def shutdown(self) -> None:
        self._stop.set()

    # ---- receiving -------------------------------------------------------------------------
    def _handle(self, message: Any, peer: Peer) -> None:
        now = host_monotonic_s()
        verdict = self.verifier.check(message.get_msgbuf(), now_unix_s=_unix_now())
        kind = message.get_type()
        if verdict is not Verdict.OK:
            self.counts[f"rejected_{verdict.value}"] += 1
            self._credit_unauthenticated(peer)
            if kind != "HEARTBEAT":
                log.warning("rejected %s from %s: %s", kind, peer, verdict.value)
            if kind == "COMMAND_LONG":
                self._ack(peer, message.command, self.dialect.MAV_RESULT_DENIED)
            return
        self.counts["authentic"] += 1
        with self._lock:
            self._peers_heard[peer] = now
            self._unauth.pop(peer, None)
            self._supervisor = peer
            self._last_authentic_s = now
            if self._watchdog_tripped:
                log.info("supervisor link restored")
                self._watchdog_tripped = False
        if kind == "COMMAND_LONG" and message.target_system in (0, self.system_id):
            # persist before acting: a frame obeyed now stays a replay after kill -9 and restart
            if not self._save_replay_state():
                self.counts["denied_unsaved"] += 1
                self._ack(peer, message.command, self.dialect.MAV_RESULT_DENIED)
                return
            self._command(message, peer)

    def _credit_unauthenticated(self, peer: Peer) -> None:
        """One more telemetry datagram owed to a peer that is not (yet) authenticated."""
        with self._lock:
            state = self._unauth.get(peer)
            if state is None:
                if len(self._unauth) >= UNAUTH_PEERS:
                    oldest = min(self._unauth, key=lambda p: self._unauth[p][1])
                    del self._unauth[oldest]
                state = self._unauth[peer] = [0.0, 0.0, 0.0]
            state[0] = min(state[0] + 1.0, float(UNAUTH_BURST))

    def _check_watchdog(self) -> None:
        with self._lock:
            last = self._last_authentic_s
            if last is None or self._watchdog_tripped:
                return
            silent_s = host_monotonic_s() - last
            if silent_s <= self.watchdog_s:
                return
            self._watchdog_tripped = True
            busy = self._job is not None
        log.warning("no signed message from the supervisor for %.1f s: stopping the robot", silent_s)
        if busy:
            self.counts["watchdog_stops"] += 1
        self._cancel_job()
        self.robot.stop()

    # ---- commands --------------------------------------------------------------------------
    def _command(self, msg: Any, peer: Peer) -> None:
        d = self.dialect
        cmd = msg.command
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        if cmd == d.MAV_CMD_DO_PAUSE_CONTINUE:
            if params[0] == 0:
                self._cancel_job()
                self.robot.stop()
                self._ack(peer, cmd, d.MAV_RESULT_ACCEPTED)
            else:
                self._ack(peer, cmd, d.MAV_RESULT_DENIED)
            return
        prepare: dict[int, Callable[[tuple[float, ...]], Callable[[_Job], int] | None]] = {
            d.MAV_CMD_DAQ_GOTO: self._prepare_goto,
            d.MAV_CMD_DAQ_ANTENNA: self._prepare_antenna,
            d.MAV_CMD_DAQ_MEASURE: self._prepare_measure,
        }
        if cmd not in prepare:
            self.counts["unsupported"] += 1
            log.info("unsupported command %d", cmd)
            self._ack(peer, cmd, d.MAV_RESULT_UNSUPPORTED)
            return
        key = (cmd,) + tuple(round(p, 6) if math.isfinite(p) else str(p) for p in params)
        with self._lock:
            done = self._done.get(key)
            if done is not None and host_monotonic_s() - done[2] < RETRANSMIT_WINDOW_S:
                # a retransmission of a command that just finished: answer, do not redo it
                self._ack(peer, cmd, done[0], done[1])
                return
            if self._job is not None:
                same = self._job.key == key
                self._ack(peer, cmd, d.MAV_RESULT_IN_PROGRESS if same else d.MAV_RESULT_TEMPORARILY_REJECTED)
                return
        work = prepare[cmd](params)
        if work is None:
            self.counts["out_of_range"] += 1
            log.warning("command %d out of range: %s", cmd, params)
            self._ack(peer, cmd, d.MAV_RESULT_DENIED)
            return
        job = _Job(key=key, command=cmd, peer=peer, moves=cmd == d.MAV_CMD_DAQ_GOTO)
        with self._lock:
            self._job = job
        self._ack(peer, cmd, d.MAV_RESULT_IN_PROGRESS)
        job.thread = threading.Thread(target=self._run_job, args=(job, work), name="agent-job", daemon=True)
        job.thread.start()

    def _run_job(self, job: _Job, work: Callable[[_Job], int]) -> None:
        d = self.dialect
        try:
            # a cancelled job still ends ACCEPTED: its value says what was done (a GOTO's 0 = not reached)
            value = work(job)
            result = d.MAV_RESULT_ACCEPTED
        except Exception as exc:  # a device error must reach the supervisor, not kill the agent
            log.error("command %d failed: %s", job.command, exc)
            self.robot.stop()
            self._status_text(d.MAV_SEVERITY_ERROR, f"command {job.command} failed: {exc}")
            result, value = d.MAV_RESULT_FAILED, 0
        with self._lock:
            if self._job is job:
                self._job = None
            if result == d.MAV_RESULT_ACCEPTED and not job.cancel.is_set():
                self._done[job.key] = (result, value, host_monotonic_s())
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
        x_m, y_m, heading_deg, speed_m_s, step = p[0], p[1], p[2], p[3], p[4]
        turn_only = math.isnan(x_m) and math.isnan(y_m)
        if not turn_only and (not (math.isfinite(x_m) and math.isfinite(y_m))
                              or max(abs(x_m), abs(y_m)) > MAX_COORD_M):
            return None
        if math.isinf(heading_deg) or (turn_only and math.isnan(heading_deg)):
            return None
        if not (0.0 <= speed_m_s <= MAX_SPEED_M_S) or not _is_step(step):
            return None
        heading = None if math.isnan(heading_deg) else heading_deg
        speed = speed_m_s or self.default_speed_m_s

        def work(job: _Job) -> int:
            with self._lock:
                self._step = int(step)
            reached = True
            if not turn_only:
                reached = self.robot.move_to((x_m, y_m), speed, interrupt=job.cancel.is_set)
            if reached and heading is not None:
                reached = self.robot.turn_to(heading, interrupt=job.cancel.is_set)
            return int(reached)

        return work

    def _prepare_antenna(self, p: tuple[float, ...]) -> Callable[[_Job], int] | None:
        azimuth = p[0]
        low, high = self.antenna_limits_deg
        if not math.isfinite(azimuth) or not (low <= azimuth <= high):
            return None

        def work(job: _Job) -> int:
            reported = self.robot.point_antenna(azimuth)
            with self._lock:
                self._antenna_deg = azimuth if reported is None else reported
            return NO_VALUE if reported is None else int(round(reported * 100))

        return work

    def _prepare_measure(self, p: tuple[float, ...]) -> Callable[[_Job], int] | None:
        step, packets, dwell_s = p[0], p[1], p[2]
        if not all(math.isfinite(v) for v in (step, packets, dwell_s)):
            return None
        if not _is_step(step) or not (0 <= packets <= MAX_PACKETS) or not (0 < dwell_s <= MAX_DWELL_S):
            return None

        def work(job: _Job) -> int:
            d = self.dialect
            with self._lock:
                self._step = int(step)
                first = self._streamed
            self._send_to(job.peer, d.MAVLink_daq_step_status_message(int(step), d.DAQ_STEP_STATE_STARTED, 0))
            deadline = self.clock.now() + dwell_s
            while not job.cancel.is_set() and self.clock.now() < deadline:
                with self._lock:
                    count = self._streamed - first
                if packets and count >= packets:
                    break
                self.clock.sleep(0.02)
            with self._lock:
                count = self._streamed - first
            state = d.DAQ_STEP_STATE_FAILED if job.cancel.is_set() else d.DAQ_STEP_STATE_DONE
            self._send_to(job.peer, d.MAVLink_daq_step_status_message(int(step), state, count))
            return count

        return work

    # ---- streams ---------------------------------------------------------------------------
    def _sampler_loop(self) -> None:
        """Stream every RSSI sample the robot reads to the supervisor; no error ends it."""
        last_error = ""
        while not self._stop.is_set():
            try:
                self._sample_once()
                last_error = ""
            except Exception as exc:  # the stream must outlive any one bad sample or device
                self.counts["sampler_errors"] += 1
                text = f"RSSI stream: {type(exc).__name__}: {exc}"
                if text != last_error:
                    log.error("%s (the sampler goes on)", text)
                    self._status_text(self.dialect.MAV_SEVERITY_ERROR, text)
                    last_error = text
            time.sleep(SAMPLE_POLL_S)

    def _sample_once(self) -> None:
        try:
            samples = self.robot.read_rssi()
        except Exception as exc:  # a failing reader shows in health; keep serving
            log.info("RSSI read failed: %s", exc)
            samples = []
        with self._lock:
            peer = self._supervisor
        if samples and peer is not None:
            x_m, y_m, heading_deg = self._pose()
            for sample in samples:
                try:
                    message = self._sample_message(sample, x_m, y_m, heading_deg)
                except (TypeError, ValueError, OverflowError, ArithmeticError, AttributeError) as exc:
                    self.counts["samples_unsendable"] += 1
                    log.warning("RSSI sample %r cannot be sent: %s", sample, exc)
                    continue
                self._send_to(peer, message)
                with self._lock:
                    self._streamed += 1
        elif samples:
            self.counts["samples_without_supervisor"] += len(samples)

    def _sample_message(self, s: RssiSample, x_m: float, y_m: float, heading_deg: float) -> Any:
        """One DAQ_RSSI_SAMPLE; unknown or out-of-range fields get the dialect's 'unknown' values."""
        def centi(value: float | None) -> int:
            if value is None or not math.isfinite(value):
                return INT16_NONE
            return max(-32768, min(32766, int(round(value * 100))))

        def milli(value: float) -> int:
            if not math.isfinite(value):
                return INT32_NONE
            return max(-(2**31), min(INT32_NONE - 1, int(round(value * 1000))))

        age_s = self.clock.real_s(self.clock.now() - s.t_s)
        if not math.isfinite(age_s):
            age_s = 0.0
        with self._lock:
            step, antenna = self._step, self._antenna_deg
        heading = wrap_deg(heading_deg) if math.isfinite(heading_deg) else math.nan
        channel = s.channel_mhz if s.channel_mhz is not None and 0 < s.channel_mhz <= 0xFFFF else 0
        return self.dialect.MAVLink_daq_rssi_sample_message(
            max(0, int((_unix_now() - age_s) * 1e6)), step & 0xFFFFFFFF,
            UINT32_NONE if s.seq is None else int(s.seq) & 0xFFFFFFFF,
            milli(x_m), milli(y_m), centi(heading),
            centi(s.rssi_dbm), centi(s.noise_dbm), 0, int(channel), centi(antenna),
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

    def _status_text(self, severity: int, text: str) -> None:
        message = self.dialect.MAVLink_statustext_message(severity, text[:50].encode())
        for peer in self._live_peers():
            self._send_to(peer, message)

    def _live_peers(self) -> list[Peer]:
        """Peers authenticated within `PEER_TIMEOUT_S` (the others are forgotten)."""
        now = host_monotonic_s()
        with self._lock:
            for peer in [p for p, t in self._peers_heard.items() if now - t >= PEER_TIMEOUT_S]:
                del self._peers_heard[peer]
            return list(self._peers_heard)

    def _unauthenticated_telemetry(self, now_s: float, pose: list[Any]) -> None:
        """Rate-limited telemetry for peers that sent frames but none authentic."""
        rotation = [m for m in self._last_status if m.get_type() in ("HEARTBEAT", "SYS_STATUS")] + pose
        if not rotation:
            return
        due: list[tuple[Peer, Any]] = []
        with self._lock:
            for peer, state in self._unauth.items():
                if state[0] >= 1.0 and now_s - state[1] >= 1.0 / UNAUTH_RATE_HZ:
                    state[0] -= 1.0
                    state[1] = now_s
                    due.append((peer, rotation[int(state[2]) % len(rotation)]))
                    state[2] += 1
            for peer in [p for p, st in self._unauth.items() if now_s - st[1] > PEER_TIMEOUT_S
                         and st[0] < 1.0]:
                del self._unauth[peer]
        for peer, message in due:
            self.counts["unauthenticated_telemetry"] += 1
            self._send_to(peer, message)

    def _pose(self) -> tuple[float, float, float]:
        try:
            pose = self.robot.pose()
        except Exception:  # a lost base shows in health; telemetry goes on
            return (math.nan, math.nan, math.nan)
        return (pose.x_m, pose.y_m, pose.heading_deg)

    def _telemetry_loop(self) -> None:
        next_status = 0.0
        while not self._stop.is_set():
            try:
                next_status = self._telemetry_once(next_status)
            except Exception as exc:  # telemetry must outlive any one failure
                self.counts["telemetry_errors"] += 1
                log.error("telemetry: %s: %s (telemetry goes on)", type(exc).__name__, exc)
                next_status = host_monotonic_s() + 1.0
            time.sleep(self.telemetry_period_s)

    def _telemetry_once(self, next_status: float) -> float:
        """One round of telemetry; returns when the next status round is due (monotonic s)."""
        now = host_monotonic_s()
        peers = self._live_peers()
        with self._lock:
            unauth = bool(self._unauth)
        if not peers and not unauth:
            return next_status
        pose = self._pose_messages(now)
        messages = list(pose)
        if now >= next_status:
            next_status = now + 1.0
            self._last_status = self._status_messages()
            messages.extend(self._last_status)
            self._save_replay_state()
        for peer in peers:
            for message in messages:
                self._send_to(peer, message)
        if unauth:
            self._unauthenticated_telemetry(now, pose)
        return next_status

    def _pose_messages(self, now_s: float) -> list[Any]:
        x_m, y_m, heading_deg = self._pose()
        if math.isnan(x_m):
            return []
        boot_ms = int((now_s - self._boot_s) * 1000) & 0xFFFFFFFF
        yaw = math.radians(90.0 - heading_deg)
        yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
        return [
            self.dialect.MAVLink_local_position_ned_message(boot_ms, y_m, x_m, 0.0, 0.0, 0.0, 0.0),
            self.dialect.MAVLink_attitude_message(boot_ms, 0.0, 0.0, yaw, 0.0, 0.0, 0.0),
        ]

    def _status_messages(self) -> list[Any]:
        d = self.dialect
        health = self.robot.health()
        if not health.link_ok:
            try:
                self.robot.recover()
            except Exception as exc:  # recovery is best effort; the next status tries again
                log.info("recover failed: %s", exc)
        with self._lock:
            busy = self._job is not None
            moving = busy and self._job is not None and self._job.moves
        messages: list[Any] = []
        detail = health.detail if not health.link_ok else ""
        if detail != self._health_detail:
            self._health_detail = detail
            text = detail or "all devices answering"
            severity = d.MAV_SEVERITY_CRITICAL if detail else d.MAV_SEVERITY_INFO
            messages.append(d.MAVLink_statustext_message(severity, text[:50].encode()))
        base_mode = d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | d.MAV_MODE_FLAG_GUIDED_ENABLED
        if moving:
            base_mode |= d.MAV_MODE_FLAG_SAFETY_ARMED
        if health.stop_button:
            status = d.MAV_STATE_EMERGENCY
        elif not health.link_ok:
            status = d.MAV_STATE_CRITICAL
        else:
            status = d.MAV_STATE_ACTIVE if busy else d.MAV_STATE_STANDBY
        voltage_mv = 0xFFFF if health.battery_v is None else int(round(health.battery_v * 1000))
        messages += [
            d.MAVLink_heartbeat_message(d.MAV_TYPE_GROUND_ROVER, d.MAV_AUTOPILOT_GENERIC, base_mode, 0, status, 3),
            d.MAVLink_sys_status_message(0, 0, 0, 0, voltage_mv, -1, -1, 0, 0, 0, 0, 0, 0),
        ]
        return messages


def _is_step(value: float) -> bool:
    """A campaign step number: a whole number that fits DAQ messages' uint32 `step`."""
    return math.isfinite(value) and 0 <= value <= UINT32_NONE and value == int(value)


def run_agent(agent: Agent, *, install_signal_handlers: bool = True) -> None:
    """Serve until SIGINT/SIGTERM; the robot is stopped and closed however the agent ends."""
    import signal

    if install_signal_handlers:
        def handler(signum: int, frame: object) -> None:
            agent.shutdown()

        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)
    try:
        agent.serve()
    finally:
        agent.robot.stop()
        agent.robot.close()
        agent.link.close()
