"""Driver of the antenna servo node (our ATmega328P firmware) over MAVLink 2, and its calibration.

The node speaks a MAVLink 2 subset at 57 600 baud: HEARTBEAT (1 Hz), COMMAND_LONG
`MAV_CMD_DO_SET_SERVO` (instance 1, pulse µs) answered by COMMAND_ACK, and SERVO_OUTPUT_RAW
(10 Hz, the pulse actually output). Units on the wire are microseconds; degrees exist only here,
through a measured per-robot table (`ServoCalibration`, the `servo:` section of
`calibration/<robot>.yaml`). The codec is pymavlink's generated `MAVLink` object, over any
`daq.transport` byte pipe.
"""

from __future__ import annotations

import logging
import math
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from daq.clock import Clock, RealClock  # noqa: E402
from daq.errors import ConfigError, DeviceError
from daq.transport import Transport, TransportClosed, TransportError, open_transport  # noqa: E402
from daq.yamlsafe import YamlError, read_yaml_file  # noqa: E402

log = logging.getLogger(__name__)

NODE_BAUD = 57_600
PARK_US = 1500
SET_SERVO = mavlink.MAV_CMD_DO_SET_SERVO
_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
                 4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}


class ServoError(DeviceError, RuntimeError):
    """The servo node did not do what was asked; the message says what and where."""


class ServoDenied(ServoError):
    """The node refused a command (pulse outside its accepted range, or wrong instance)."""


class ServoTimeout(ServoError):
    """No answer (ACK or output) within the time the command needs."""


class NoHeartbeat(ServoError):
    """Nothing that looks like the node's HEARTBEAT arrived."""


class WrongDevice(ServoError):
    """A MAVLink system answered, but it is not an antenna servo node."""


class LinkLost(ServoError):
    """The node's HEARTBEATs stopped (3 s): cable, power or a hung node."""


class CalibrationError(ConfigError, ValueError):
    """A servo calibration table is malformed, or an angle lies outside it."""


class NoServoSection(CalibrationError):
    """A calibration file that has no `servo:` section at all (it may hold only odometry)."""


# ---------------------------------------------------------------------------- calibration


@dataclass(frozen=True)
class ServoCalibration:
    """Measured pulse (µs) ↔ antenna angle (deg) table, piecewise linear, never extrapolated.

    0° is boresight along the robot's +x (forward); angles grow counter-clockwise seen from above.
    """

    points: tuple[tuple[float, float], ...]  # (pulse_us, angle_deg), sorted by pulse
    min_us: int = 750
    max_us: int = 2250
    source: str = "<calibration>"
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        pts = sorted(self.points)
        if len(pts) < 2:
            raise CalibrationError(f"{self.source}: servo.points needs at least 2 [pulse_us, angle_deg] pairs")
        pulses = np.array([p for p, _ in pts], dtype=float)
        angles = np.array([a for _, a in pts], dtype=float)
        if not (np.all(np.isfinite(pulses)) and np.all(np.isfinite(angles))):
            raise CalibrationError(f"{self.source}: servo.points contains a non-finite value")
        if np.any(np.diff(pulses) <= 0):
            raise CalibrationError(f"{self.source}: servo.points has a repeated pulse_us")
        steps = np.diff(angles)
        if not (np.all(steps > 0) or np.all(steps < 0)):
            raise CalibrationError(
                f"{self.source}: servo.points angles must be strictly monotonic in pulse_us "
                f"(got {angles.tolist()})")
        if pulses[0] < self.min_us or pulses[-1] > self.max_us:
            raise CalibrationError(
                f"{self.source}: servo.points pulses {pulses[0]:g}..{pulses[-1]:g} µs lie outside "
                f"min_us..max_us {self.min_us}..{self.max_us}")
        object.__setattr__(self, "points", tuple((float(p), float(a)) for p, a in pts))

    @property
    def span_deg(self) -> tuple[float, float]:
        """Smallest and largest calibrated angle (deg)."""
        angles = [a for _, a in self.points]
        return min(angles), max(angles)

    def us_for_deg(self, angle_deg: float) -> float:
        """Pulse (µs) that points the antenna at `angle_deg`; refuses angles outside the table."""
        lo, hi = self.span_deg
        if not (lo <= angle_deg <= hi):
            raise CalibrationError(
                f"{self.source}: {angle_deg:g}° is outside the calibrated span {lo:g}..{hi:g}°")
        pts = sorted(self.points, key=lambda p: p[1])
        return float(np.interp(angle_deg, [a for _, a in pts], [p for p, _ in pts]))

    def deg_for_us(self, pulse_us: float) -> float:
        """Antenna angle (deg) at a pulse (µs) inside the table."""
        lo, hi = self.points[0][0], self.points[-1][0]
        if not (lo <= pulse_us <= hi):
            raise CalibrationError(
                f"{self.source}: {pulse_us:g} µs is outside the calibrated pulses {lo:g}..{hi:g} µs")
        return float(np.interp(pulse_us, [p for p, _ in self.points], [a for _, a in self.points]))

    @classmethod
    def from_mapping(cls, data: Any, *, source: str) -> ServoCalibration:
        """Build from the `servo:` mapping of a calibration file."""
        if not isinstance(data, dict):
            raise CalibrationError(f"{source}: servo section must be a mapping, got {type(data).__name__}")
        raw_points = data.get("points")
        if not isinstance(raw_points, list):
            raise CalibrationError(f"{source}: servo.points must be a list of [pulse_us, angle_deg]")
        points = []
        for i, item in enumerate(raw_points):
            if not (isinstance(item, (list, tuple)) and len(item) == 2
                    and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in item)):
                raise CalibrationError(f"{source}: servo.points[{i}] must be [pulse_us, angle_deg], got {item!r}")
            points.append((float(item[0]), float(item[1])))
        try:
            min_us, max_us = int(data.get("min_us", 750)), int(data.get("max_us", 2250))
        except (TypeError, ValueError):
            raise CalibrationError(f"{source}: servo.min_us/max_us must be integers") from None
        meta = {k: v for k, v in data.items() if k not in ("points", "min_us", "max_us")}
        return cls(tuple(points), min_us=min_us, max_us=max_us, source=source, meta=meta)

    @classmethod
    def load(cls, path: str | Path) -> ServoCalibration:
        """Read the `servo:` section of `calibration/<robot>.yaml`."""
        path = Path(path)
        try:
            doc = read_yaml_file(path, what="calibration file")
        except YamlError as exc:
            raise CalibrationError(f"cannot read calibration: {exc}") from exc
        if doc is not None and not isinstance(doc, dict):
            raise CalibrationError(f"{path}: a calibration file must be a mapping of sections, "
                                   f"got {type(doc).__name__}")
        if doc is None or "servo" not in doc:
            raise NoServoSection(f"{path}: no servo: section (see calibration/example-robot.yaml)")
        return cls.from_mapping(doc["servo"], source=f"{path}:servo")

    def to_mapping(self) -> dict[str, Any]:
        return {**self.meta, "points": [[p, a] for p, a in self.points], "min_us": self.min_us,
                "max_us": self.max_us}

    def save(self, path: str | Path) -> None:
        """Write the `servo:` section, keeping every other section of the file as it was."""
        path = Path(path)
        doc: dict[str, Any] = {}
        if path.exists():
            try:
                loaded = read_yaml_file(path, what="calibration file")
            except YamlError as exc:
                raise CalibrationError(f"{exc}; refusing to overwrite it") from None
            if loaded is not None and not isinstance(loaded, dict):
                raise CalibrationError(f"{path}: not a mapping; refusing to overwrite it")
            doc = loaded or {}
        doc["servo"] = self.to_mapping()
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(yaml.safe_dump(doc, sort_keys=False))
        tmp.replace(path)

    @classmethod
    def nominal(cls) -> ServoCalibration:
        """The stock HS-7955TG figure, 0.080 °/µs about 1500 µs. For simulation only."""
        return cls(((750.0, -60.0), (1500.0, 0.0), (2250.0, 60.0)), source="nominal 0.080 °/µs",
                   meta={"note": "nominal table for simulation only; measure the real servo"})


# ---------------------------------------------------------------------------- driver


@dataclass
class NodeStatus:
    """What the node last said about itself."""

    system_status: int = -1  # MAV_STATE_*: 3 STANDBY, 4 ACTIVE, 5 CRITICAL
    output_enabled: bool = False
    failsafe: bool = False
    reset_cause: int = 0  # the MCU's MCUSR at boot (1 power-on, 2 external, 8 watchdog)
    rx_overflows: int = 0
    output_us: int | None = None  # SERVO_OUTPUT_RAW servo1_raw
    node_time_s: float = 0.0  # unwrapped SERVO_OUTPUT_RAW time_usec
    heartbeats: int = 0
    last_heartbeat_s: float | None = None  # driver clock


@dataclass(frozen=True)
class ResetEvent:
    """A node reset the driver noticed; samples of the running step are suspect."""

    t_s: float
    reason: str


class ServoController:
    """The antenna servo node on a transport. Call `connect()` first; use as a context manager.

    Sends nothing until the node's first HEARTBEAT, then heartbeats at 1 Hz from a background
    thread and re-sends the last position after a node reset.
    """

    def __init__(
        self,
        transport: Transport,
        *,
        calibration: ServoCalibration | None = None,
        clock: Clock | None = None,
        node_sysid: int = 1,
        node_compid: int = 140,
        sysid: int = 255,
        compid: int = 190,
        limits_us: tuple[int, int] = (750, 2250),
        slew_us_per_frame: int = 20,
        ack_timeout_s: float = 0.2,
        retries: int = 3,
        settle_s: float = 0.2,
        move_margin_s: float = 1.0,
        heartbeat_period_s: float = 1.0,
        link_timeout_s: float = 3.0,
        last_pulse_us: int = PARK_US,
    ) -> None:
        self.transport = transport
        self.calibration = calibration
        self.clock: Clock = clock or RealClock()
        self.node_sysid, self.node_compid = node_sysid, node_compid
        self.limits_us = limits_us
        self.slew_us_per_frame = slew_us_per_frame
        self.ack_timeout_s, self.retries, self.settle_s = ack_timeout_s, retries, settle_s
        self.move_margin_s = move_margin_s
        self.heartbeat_period_s, self.link_timeout_s = heartbeat_period_s, link_timeout_s
        self.last_pulse_us = int(last_pulse_us)
        self.status = NodeStatus()
        self.resets: list[ResetEvent] = []
        self.on_reset: Callable[[ResetEvent], None] | None = None
        self._mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._mav.robust_parsing = True
        self._cond = self.clock.condition()
        self._acks: list[tuple[float, Any]] = []
        self._sor_seq = 0  # SERVO_OUTPUT_RAW messages seen
        self._last_time_usec: int | None = None
        self._time_wraps = 0
        self._was_enabled = False
        self._resend = False
        self._heartbeating = self.clock.event()
        self._stop = self.clock.event()
        self._reader: threading.Thread | None = None
        self._beater: threading.Thread | None = None
        self._write_lock = threading.Lock()
        self._reader_error: BaseException | None = None
        self._connected = False

    @classmethod
    def open(cls, url: str, **kwargs: Any) -> ServoController:
        """Open `url` (57 600 baud unless the URL says otherwise) and connect."""
        if url.startswith(("/", "serial:")) and "baud=" not in url:
            url += ("&" if "?" in url else "?") + f"baud={NODE_BAUD}"
        controller = cls(open_transport(url), **kwargs)
        try:
            controller.connect()
        except BaseException:
            controller.close()
            raise
        return controller

    def __enter__(self) -> ServoController:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # connecting ---------------------------------------------------------------------------

    def connect(self, timeout_s: float = 5.0, *, resume: bool = True) -> NodeStatus:
        """Wait for the node's HEARTBEAT (sending nothing before it), then start the link.

        An Uno/Nano resets when the port opens and sits ~1-2 s in its bootloader. With
        `resume`, the last recorded pulse is commanded first (soft start from there).
        """
        url = self.transport.url
        self._discard_input()
        deadline = self.clock.now() + timeout_s
        seen_bytes, others = 0, []
        while self.clock.now() < deadline:
            try:
                data = self.transport.read(4096, timeout_s=0.1)
            except TransportClosed as exc:
                raise NoHeartbeat(f"{url}: link closed while waiting for the servo node: {exc}") from exc
            seen_bytes += len(data)
            for msg in self._mav.parse_buffer(data) or []:
                if msg.get_type() != "HEARTBEAT":
                    continue
                src = (msg.get_srcSystem(), msg.get_srcComponent())
                if src == (self.node_sysid, self.node_compid):
                    self._check_identity(msg)
                    with self._cond:
                        self._on_heartbeat(msg)
                    self._start_threads()
                    if resume:
                        self.set_pulse_us(self.last_pulse_us, wait=False)
                    return self.status
                others.append(f"sys {src[0]} comp {src[1]} type {msg.type} autopilot {msg.autopilot}")
        if others:
            raise WrongDevice(
                f"{url}: no servo node (sys {self.node_sysid}, comp {self.node_compid}); heard "
                f"{'; '.join(sorted(set(others)))}: wrong port, or wrong node address?")
        if seen_bytes:
            raise NoHeartbeat(
                f"{url}: {seen_bytes} bytes in {timeout_s:g} s but no MAVLink HEARTBEAT: wrong device "
                f"or baud (the node runs at {NODE_BAUD})?")
        raise NoHeartbeat(
            f"{url}: no HEARTBEAT from the servo node in {timeout_s:g} s: is it powered, flashed and "
            f"on this port?")

    def _discard_input(self, max_bytes: int = 1 << 16) -> None:
        """Drop bytes queued before we opened (a stale HEARTBEAT would hide a reset)."""
        dropped = 0
        try:
            while dropped < max_bytes:
                data = self.transport.read(4096, timeout_s=0)
                if not data:
                    return
                dropped += len(data)
        except TransportClosed:
            return

    def _check_identity(self, msg: Any) -> None:
        if msg.type != mavlink.MAV_TYPE_GENERIC or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            raise WrongDevice(
                f"{self.transport.url}: sys {msg.get_srcSystem()} comp {msg.get_srcComponent()} is "
                f"MAVLink type {msg.type} autopilot {msg.autopilot}, not an antenna servo node")

    def _start_threads(self) -> None:
        self._connected = True
        self._heartbeating.set()
        self._reader = self.clock.thread(self._read_loop, name="servo-reader")
        self._beater = self.clock.thread(self._beat_loop, name="servo-heartbeat")
        self._reader.start()
        self._beater.start()

    def close(self, *, park: bool = False) -> None:
        """Stop the threads and close the transport; with `park`, command PARK_US first."""
        if park and self._connected:
            try:
                self.set_pulse_us(PARK_US)
            except ServoError as exc:
                log.warning("%s: could not park the antenna: %s", self.transport.url, exc)
        self._stop.set()
        for thread in (self._beater, self._reader):
            if thread is not None:
                thread.join(timeout=2)
        self.transport.close()
        self._connected = False

    # heartbeat ----------------------------------------------------------------------------

    def pause_heartbeat(self) -> None:
        """Stop sending heartbeats (the node then fails safe after 3 s; for tests/diagnosis)."""
        self._heartbeating.clear()

    def resume_heartbeat(self) -> None:
        self._heartbeating.set()

    def _send(self, msg: Any) -> None:
        with self._write_lock:
            data = msg.pack(self._mav)
            self._mav.seq = (self._mav.seq + 1) % 256  # pack() alone does not advance it
            self.transport.write(data)

    def _beat_loop(self) -> None:
        next_s = self.clock.now()
        while not self._stop.is_set():
            try:
                if self._resend:
                    self._resend = False
                    self._send_set_servo(self.last_pulse_us, 0)
                if self._heartbeating.is_set() and self.clock.now() >= next_s:
                    self._send(self._mav.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                                          mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                          mavlink.MAV_STATE_ACTIVE))
                    next_s = self.clock.now() + self.heartbeat_period_s
            except TransportError as exc:
                log.warning("%s: heartbeat not sent: %s", self.transport.url, exc)
            self._stop.wait(0.05)

    # receiving ----------------------------------------------------------------------------

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.transport.read(4096, timeout_s=0.1)
            except TransportError as exc:
                if not self._stop.is_set():
                    self._reader_error = exc
                    with self._cond:
                        self._cond.notify_all()
                return
            if not data:
                continue
            for msg in self._mav.parse_buffer(data) or []:
                if msg.get_type() == "BAD_DATA":
                    continue
                if (msg.get_srcSystem(), msg.get_srcComponent()) != (self.node_sysid, self.node_compid):
                    continue
                with self._cond:
                    self._dispatch(msg)
                    self._cond.notify_all()

    def _dispatch(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self._on_heartbeat(msg)
        elif kind == "SERVO_OUTPUT_RAW":
            self._on_output(msg)
        elif kind == "COMMAND_ACK":
            self._acks.append((self.clock.now(), msg))

    def _on_heartbeat(self, msg: Any) -> None:
        st = self.status
        previous_status = st.system_status
        st.system_status = msg.system_status
        st.output_enabled = bool(msg.custom_mode & 1)
        st.failsafe = bool(msg.custom_mode & 2)
        st.reset_cause = (msg.custom_mode >> 8) & 0xFF
        st.rx_overflows = (msg.custom_mode >> 16) & 0xFF
        st.heartbeats += 1
        st.last_heartbeat_s = self.clock.now()
        if self._was_enabled and not st.output_enabled:
            self._note_reset(f"node reports STANDBY (output off) after ACTIVE; reset cause "
                             f"MCUSR=0x{st.reset_cause:02x}")
        self._was_enabled = st.output_enabled
        if st.system_status == mavlink.MAV_STATE_CRITICAL and previous_status != st.system_status:
            log.warning("%s: servo node in failsafe (CRITICAL): no host traffic for 3 s",
                        self.transport.url)

    def _on_output(self, msg: Any) -> None:
        t = int(msg.time_usec)
        if self._last_time_usec is not None and t < self._last_time_usec:
            if self._last_time_usec - t > 2**31:
                self._time_wraps += 1  # 32-bit µs counter wrapped (every 71.6 min)
            else:
                self._note_reset(f"node time went back from {self._last_time_usec} to {t} µs")
                self._time_wraps = 0
        self._last_time_usec = t
        self.status.node_time_s = (t + self._time_wraps * 2**32) / 1e6
        self.status.output_us = int(msg.servo1_raw)
        self._sor_seq += 1

    def _note_reset(self, reason: str) -> None:
        event = ResetEvent(self.clock.now(), reason)
        self.resets.append(event)
        self._was_enabled = False
        self._resend = True  # the heartbeat thread re-sends the last position
        log.warning("%s: servo node reset: %s; re-sending %d µs", self.transport.url, reason,
                    self.last_pulse_us)
        if self.on_reset is not None:
            self.on_reset(event)

    # commanding ---------------------------------------------------------------------------

    def check_link(self) -> None:
        """Raise `LinkLost` if the node's HEARTBEATs stopped, or the reader failed."""
        if self._reader_error is not None:
            raise LinkLost(f"{self.transport.url}: link failed: {self._reader_error}")
        last = self.status.last_heartbeat_s
        limit_s = self.clock.timeout_s(self.link_timeout_s,
                                       min_real_s=min(self.link_timeout_s, 1.0))
        if last is None or self.clock.now() - last > limit_s:
            raise LinkLost(
                f"{self.transport.url}: no HEARTBEAT from the servo node for more than "
                f"{self.link_timeout_s:g} s: check cable and power")

    def expected_output_us(self, pulse_us: float) -> int:
        """The pulse the node will output for a command (rounded, clamped to its limits)."""
        return int(min(max(math.floor(pulse_us + 0.5), self.limits_us[0]), self.limits_us[1]))

    def _send_set_servo(self, pulse_us: float, confirmation: int) -> None:
        self._send(self._mav.command_long_encode(self.node_sysid, self.node_compid, SET_SERVO,
                                                 confirmation, 1, float(pulse_us), 0, 0, 0, 0, 0))

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float, *,
                   min_real_s: float = 0.0) -> bool:
        """Wait until `predicate()` holds on the received state; False on timeout.

        `timeout_s` is clock time; with a sped-up clock, `min_real_s` keeps a floor of real
        seconds, since bytes on a pipe take real time whatever the clock says.
        """
        deadline = self.clock.now() + self.clock.timeout_s(timeout_s, min_real_s=min_real_s)
        with self._cond:
            while not predicate():
                remaining = deadline - self.clock.now()
                if remaining <= 0 or self._reader_error is not None:
                    return predicate()
                self._cond.wait(self.clock.poll_s(remaining, max_real_s=0.05))
        return True

    def set_pulse_us(self, pulse_us: float, *, wait: bool = True) -> int:
        """Command a pulse (µs). Returns the output pulse, settled when `wait`.

        Raises `ServoDenied` when the node refuses it, `ServoTimeout` without ACK after the
        retries, `LinkLost` when the node stopped heartbeating.
        """
        self.check_link()
        ack = None
        for confirmation in range(self.retries + 1):
            with self._cond:
                self._acks.clear()
                sor_before = self._sor_seq
            self._send_set_servo(pulse_us, confirmation)
            if self.wait_until(lambda: any(a.command == SET_SERVO for _, a in self._acks),
                               self.ack_timeout_s, min_real_s=self.ack_timeout_s):
                with self._cond:
                    ack = next(a for _, a in self._acks if a.command == SET_SERVO)
                break
        if ack is None:
            raise ServoTimeout(
                f"{self.transport.url}: no COMMAND_ACK for DO_SET_SERVO {pulse_us:g} µs after "
                f"{self.retries + 1} tries")
        if ack.result == mavlink.MAV_RESULT_DENIED:
            raise ServoDenied(
                f"{self.transport.url}: node denied {pulse_us:g} µs (accepted range 500..2500 µs)")
        if ack.result != mavlink.MAV_RESULT_ACCEPTED:
            raise ServoError(
                f"{self.transport.url}: node answered {_RESULT_NAMES.get(ack.result, ack.result)} "
                f"to DO_SET_SERVO {pulse_us:g} µs")
        expected = self.expected_output_us(pulse_us)
        # Where the output starts from: the last report, or the last command if none yet.
        starts = [u for u in (self.status.output_us, self.last_pulse_us) if u]
        previous = max(starts, key=lambda u: abs(u - expected)) if starts else expected
        self.last_pulse_us = expected
        if not wait:
            return expected
        return self.wait_settled(expected, from_us=previous, after_output=sor_before)

    def wait_settled(self, target_us: int, *, from_us: int | None = None,
                     after_output: int | None = None) -> int:
        """Wait until SERVO_OUTPUT_RAW shows `target_us`, then the settle time; returns it."""
        start = self.status.output_us if from_us is None else from_us
        delta = abs(target_us - (start or target_us))
        slew = max(self.slew_us_per_frame, 1)
        timeout_s = 1.5 * delta / (50.0 * slew) + self.move_margin_s
        seen_from = self._sor_seq if after_output is None else after_output
        ok = self.wait_until(lambda: self._sor_seq > seen_from and self.status.output_us == target_us,
                             timeout_s, min_real_s=self.move_margin_s)
        if not ok:
            self.check_link()
            raise ServoTimeout(
                f"{self.transport.url}: output did not reach {target_us} µs within {timeout_s:.1f} s "
                f"(last reported {self.status.output_us} µs)")
        self.clock.sleep(self.settle_s)
        return target_us

    def set_angle_deg(self, angle_deg: float, *, wait: bool = True) -> int:
        """Point the antenna at `angle_deg` through the calibration table; returns the pulse (µs)."""
        if self.calibration is None:
            raise CalibrationError(
                "no servo calibration loaded: pass calibration=ServoCalibration.load("
                "'calibration/<robot>.yaml')")
        return self.set_pulse_us(round(self.calibration.us_for_deg(angle_deg)), wait=wait)

    def output_angle_deg(self) -> float | None:
        """Angle (deg) of the pulse the node reports outputting, via the calibration."""
        if self.calibration is None or not self.status.output_us:
            return None
        return self.calibration.deg_for_us(self.status.output_us)

    def info(self) -> dict[str, Any]:
        """A JSON-able summary of the node's state."""
        st = self.status
        return {
            "url": self.transport.url,
            "node": {"sysid": self.node_sysid, "compid": self.node_compid},
            "system_status": {3: "STANDBY", 4: "ACTIVE", 5: "CRITICAL"}.get(st.system_status,
                                                                             st.system_status),
            "output_enabled": st.output_enabled,
            "failsafe": st.failsafe,
            "output_us": st.output_us,
            "output_deg": self.output_angle_deg(),
            "reset_cause_mcusr": st.reset_cause,
            "rx_overflows": st.rx_overflows,
            "node_time_s": st.node_time_s,
            "resets_seen": len(self.resets),
        }
