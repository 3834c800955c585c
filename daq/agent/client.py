"""The supervisor side of an agent link: a signed MAVLink 2 client that drives one robot.

Link timing (heartbeats, retransmissions, the link timeout) is in real seconds; command
deadlines and sample stamps are on the run's clock. It sends a signed HEARTBEAT at 2 Hz (the agent's watchdog stops the robot when they stop),
retransmits a COMMAND_LONG until it is acknowledged, follows IN_PROGRESS acknowledgements to the
final result, and accepts telemetry only when the agent signed it with the shared key on its
own stream: link id = the robot's system id, source system = the robot. The robot's system id is
given (`system_id=`, or `?system_id=N` in the URL) or pinned from the first authentic heartbeat;
a frame relayed from another robot's agent is then rejected (`wrong_stream`), and the client signs
its own frames on that robot's link id, which the agent checks in turn.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from daq.agent.dialect import load_dialect
from daq.agent.link import LinkAddress, LinkError, MavLink
from daq.agent.server import INT16_NONE, NO_VALUE, UINT32_NONE, Signer
from daq.agent.signing import SignatureVerifier, Verdict, frame_stream, robot_link_id
from daq.clock import Clock, RealClock
from daq.errors import DeviceError
from daq.geometry import wrap_deg
from daq.store.sample import RssiSample

log = logging.getLogger(__name__)

HEARTBEAT_PERIOD_S = 0.5
RETRANSMIT_S = 0.5


class AgentError(DeviceError, RuntimeError):
    """An agent refused a command, failed it, or stopped answering."""


@dataclass
class _Pending:
    command: int
    event: threading.Event
    result: int | None = None
    value: int = 0
    last_progress_s: float = 0.0


class AgentClient:
    """Drive the robot behind an agent at `url` (`mavlink+udp://host:port` or `mavlink+tcp://host:port`)."""

    def __init__(self, url: str, key: bytes, *, system_id: int = 255, clock: Clock | None = None,
                 link_timeout_s: float = 3.0, robot_system_id: int | None = None) -> None:
        self.url = url
        self.dialect = load_dialect()
        self.clock = clock or RealClock()
        self.link_timeout_s = link_timeout_s
        if robot_system_id is None:
            robot_system_id = _url_system_id(url)
        self.link = MavLink(self.dialect, LinkAddress.parse(url.partition("?")[0]), server=False)
        self.signer = Signer(self.dialect, key, system_id=system_id,
                             component_id=self.dialect.MAV_COMP_ID_MISSIONPLANNER)
        self.expected_system = robot_system_id
        self.verifier = SignatureVerifier(key, accept=self._on_robot_stream)
        self.counts: Counter[str] = Counter()
        self.target_system: int | None = None
        if robot_system_id is not None:
            self._pin(robot_system_id)
        self._pose: tuple[float, float, float] | None = None
        self._pose_t_s = 0.0
        self._battery_v: float | None = None
        self._armed = False
        self._system_status: int | None = None
        self._status_text = ""
        self._last_heard_s: float | None = None
        self._pending: dict[int, _Pending] = {}
        self._samples: list[tuple[int, RssiSample]] = []
        self._step_done: dict[int, int] = {}
        self._lock = threading.Lock()
        self._heard = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._rx_loop, name="agent-client-rx", daemon=True),
            threading.Thread(target=self._heartbeat_loop, name="agent-client-hb", daemon=True),
        ]
        for thread in self._threads:
            thread.start()

    # ---- stream identity -------------------------------------------------------------------
    def _on_robot_stream(self, link_id: int, source_system: int) -> bool:
        expected = self.expected_system
        if expected is None:  # not pinned yet: any robot, but on its own link
            return 1 <= source_system <= 254 and link_id == robot_link_id(source_system)
        return source_system == expected and link_id == robot_link_id(expected)

    def _pin(self, system_id: int) -> None:
        self.expected_system = system_id
        self.signer.mav.signing.link_id = robot_link_id(system_id)

    # ---- state -----------------------------------------------------------------------------
    def wait_connected(self, timeout_s: float = 5.0) -> None:
        """Wait for the agent's first authentic heartbeat."""
        deadline = time.monotonic() + timeout_s
        with self._heard:
            while self.target_system is None or self._pose is None:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise AgentError(f"no signed heartbeat from the agent at {self.url} within {timeout_s:.1f} s "
                                     "(is it running, and do both sides use the same key?)")
                self._heard.wait(timeout=min(remaining, 0.1))

    @property
    def pose(self) -> tuple[float, float, float]:
        """Last reported pose: x_m, y_m, heading_deg (map frame)."""
        with self._lock:
            if self._pose is None:
                raise AgentError(f"no pose received from {self.url} yet")
            return self._pose

    @property
    def pose_time_s(self) -> float:
        """When the last pose arrived, on this client's clock."""
        with self._lock:
            return self._pose_t_s

    @property
    def battery_v(self) -> float | None:
        with self._lock:
            return self._battery_v

    @property
    def link_ok(self) -> bool:
        with self._lock:
            return self._last_heard_s is not None and time.monotonic() - self._last_heard_s < self.link_timeout_s

    # ---- commands --------------------------------------------------------------------------
    def go_to(self, x_m: float, y_m: float, heading_deg: float | None = None, speed_m_s: float = 0.0,
              *, step: int = 0, timeout_s: float = 300.0, interrupt: Callable[[], bool] | None = None) -> bool:
        """Drive to (x_m, y_m) [then turn to heading_deg]; False when interrupted (then stopped).

        x_m = y_m = NaN turns in place.
        """
        heading = math.nan if heading_deg is None else heading_deg
        value = self.command(self.dialect.MAV_CMD_DAQ_GOTO, (x_m, y_m, heading, speed_m_s, step, 0, 0),
                             timeout_s=timeout_s, interrupt=interrupt)
        return value == 1

    def stop(self) -> None:
        self.command(self.dialect.MAV_CMD_DO_PAUSE_CONTINUE, (0, 0, 0, 0, 0, 0, 0), timeout_s=3.0)

    def set_antenna_deg(self, azimuth_deg: float, *, timeout_s: float = 10.0) -> float | None:
        """Turn the antenna; the settled azimuth, or None when the robot reports no servo."""
        value = self.command(self.dialect.MAV_CMD_DAQ_ANTENNA, (azimuth_deg, 0, 0, 0, 0, 0, 0), timeout_s=timeout_s)
        return None if value == NO_VALUE else value / 100.0

    def measure(self, step: int, packets: int, dwell_s: float, *, timeout_s: float | None = None) -> int:
        """Run one measurement step on the robot; returns the sample count the agent reported.

        The samples themselves arrive on the stream (`take_samples()`).
        """
        with self._lock:
            self._step_done.pop(step, None)
        return self.command(self.dialect.MAV_CMD_DAQ_MEASURE, (step, packets, dwell_s, 0, 0, 0, 0),
                            timeout_s=timeout_s or dwell_s + 10.0)

    def take_samples(self) -> list[tuple[int, RssiSample]]:
        """(step, sample) pairs streamed since the last call, sample times on this client's clock."""
        with self._lock:
            out, self._samples = self._samples, []
        return out

    @property
    def robot_status(self) -> tuple[int | None, str]:
        """The agent's HEARTBEAT system_status and its last STATUSTEXT."""
        with self._lock:
            return self._system_status, self._status_text

    def command(self, command: int, params: tuple[float, ...], *, timeout_s: float = 30.0,
                interrupt: Callable[[], bool] | None = None) -> int:
        """Send a COMMAND_LONG until acknowledged; wait for the final result; return result_param2.

        When `interrupt()` turns true the robot is told to stop and 0 is returned.
        """
        d = self.dialect
        if self.target_system is None:
            self.wait_connected()
        pending = _Pending(command, threading.Event(), last_progress_s=time.monotonic())
        with self._lock:
            if command in self._pending:
                raise AgentError(f"command {command} to {self.url} is already waiting for an answer")
            self._pending[command] = pending
        deadline = self.clock.now() + timeout_s
        real_floor = time.monotonic() + min(timeout_s, 5.0)  # replies take real time on a sped-up clock
        confirmation = 0
        try:
            while True:
                if pending.result is None or pending.result == d.MAV_RESULT_IN_PROGRESS and \
                        time.monotonic() - pending.last_progress_s > 2 * RETRANSMIT_S:
                    message = d.MAVLink_command_long_message(self.target_system, 0, command, confirmation, *params)
                    self._send(message)
                    confirmation = min(confirmation + 1, 255)
                pending.event.wait(timeout=RETRANSMIT_S)
                pending.event.clear()
                if pending.result is not None and pending.result != d.MAV_RESULT_IN_PROGRESS:
                    break
                if interrupt is not None and interrupt():
                    with self._lock:
                        self._pending.pop(command, None)
                    self.stop()
                    return 0
                if self.clock.now() > deadline and time.monotonic() > real_floor:
                    raise AgentError(f"command {command} to {self.url} timed out after {timeout_s:.0f} s")
        finally:
            with self._lock:
                if self._pending.get(command) is pending:
                    del self._pending[command]
        if pending.result != d.MAV_RESULT_ACCEPTED:
            name = d.enums["MAV_RESULT"][pending.result].name if pending.result in d.enums["MAV_RESULT"] else pending.result
            raise AgentError(f"agent at {self.url} answered command {command} with {name}")
        return pending.value

    # ---- loops -----------------------------------------------------------------------------
    def _send(self, message: Any) -> None:
        try:
            self.link.send(self.signer.pack(message))
        except LinkError as exc:
            self.counts["send_failed"] += 1
            log.debug("send failed: %s", exc)

    def _heartbeat_loop(self) -> None:
        d = self.dialect
        while not self._stop.is_set():
            self._send(d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3))
            time.sleep(HEARTBEAT_PERIOD_S)

    def _rx_loop(self) -> None:
        while not self._stop.is_set():
            try:
                received = self.link.receive(timeout_s=0.05)
            except LinkError:
                return
            for message, _peer in received:
                verdict = self.verifier.check(message.get_msgbuf(), now_unix_s=time.time())
                if verdict is not Verdict.OK:
                    self.counts[f"rejected_{verdict.value}"] += 1
                    continue
                if self.expected_system is None:
                    self._pin(frame_stream(message.get_msgbuf())[1])
                self._on_message(message)

    def _on_message(self, m: Any) -> None:
        kind = m.get_type()
        with self._heard:
            self._last_heard_s = time.monotonic()
            if kind == "HEARTBEAT":
                self.target_system = m.get_srcSystem()
                self._armed = bool(m.base_mode & self.dialect.MAV_MODE_FLAG_SAFETY_ARMED)
                self._system_status = m.system_status
            elif kind == "STATUSTEXT":
                self._status_text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
            elif kind == "LOCAL_POSITION_NED":
                heading = self._pose[2] if self._pose else 0.0
                self._pose = (m.y, m.x, heading)
                self._pose_t_s = self.clock.now()
            elif kind == "ATTITUDE":
                if self._pose is not None:
                    heading = wrap_deg(90.0 - math.degrees(m.yaw))
                    self._pose = (self._pose[0], self._pose[1], heading)
            elif kind == "SYS_STATUS":
                self._battery_v = None if m.voltage_battery == 0xFFFF else m.voltage_battery / 1000.0
            elif kind == "COMMAND_ACK":
                pending = self._pending.get(m.command)
                if pending is not None:
                    pending.result = m.result
                    pending.value = m.result_param2
                    pending.last_progress_s = time.monotonic()
                    pending.event.set()
            elif kind == "DAQ_RSSI_SAMPLE":
                self._samples.append((m.step, self._sample_from(m)))
            elif kind == "DAQ_STEP_STATUS" and m.state == self.dialect.DAQ_STEP_STATE_DONE:
                self._step_done[m.step] = m.samples
            self._heard.notify_all()

    def _sample_from(self, m: Any) -> RssiSample:
        """A streamed sample, stamped on this client's clock from its UNIX time."""
        def centi(v: int) -> float | None:
            return None if v == INT16_NONE else v / 100.0

        age_s = max(0.0, time.time() - m.time_usec / 1e6)
        rssi = centi(m.rssi_cdbm)
        return RssiSample(
            t_s=self.clock.now() - self.clock.from_real_s(age_s),
            rssi_dbm=math.nan if rssi is None else rssi,
            seq=None if m.seq == UINT32_NONE else m.seq,
            channel_mhz=float(m.channel_mhz) if m.channel_mhz else None,
            noise_dbm=centi(m.noise_cdbm),
            source=f"agent:{self.url}",
        )

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self.link.close()

    def __enter__(self) -> AgentClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()




def _url_system_id(url: str) -> int | None:
    """The robot's system id from a `...?system_id=N` agent URL, if it names one."""
    from urllib.parse import parse_qs, urlsplit

    values = parse_qs(urlsplit(url).query).get("system_id")
    if not values:
        return None
    try:
        return robot_link_id(int(values[-1]))
    except ValueError:
        raise AgentError(f"{url}: system_id must be a MAVLink system id 1-254") from None
