"""Ground truth for the calibration procedures: the operator with a tape, or the simulator's SIMSTAT.

A truth source answers four questions about the robot relative to a floor mark: mark the current
pose, put the robot back on a mark, where the robot now is in the mark's frame (x forward, y left,
mm), and how far it turned since the mark (degrees, CCW positive). Against a simulator (ours,
MobileSim or AMRISim) the answers come from the true pose in SIMSTAT packets (SIM_STAT #237);
"back on the mark" is SIM_SET_POSE (#224).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any, Protocol

from daq.clock import Clock
from daq.devices.events import TruePose
from daq.errors import DeviceError
from daq.geometry import wrap_deg
from daq.localization.odometry import Pose2D


class TruthError(DeviceError, RuntimeError):
    """Ground truth that could not be obtained or failed validation."""


class TruthSource(Protocol):
    """Where the robot really is, relative to marks on the floor."""

    name: str

    def mark(self, label: str) -> None:
        """Remember the robot's present pose as mark `label`."""
        ...

    def return_to_mark(self, label: str) -> None:
        """Put the robot back on mark `label` (same position and heading)."""
        ...

    def displacement(self, label: str, expected: Pose2D) -> Pose2D:
        """True pose in the frame of mark `label`; th_deg is NaN when not measured."""
        ...

    def rotation_deg(self, label: str, expected_deg: float) -> float:
        """Total true rotation since mark `label` (full turns included), CCW positive."""
        ...

    def world_pose(self) -> Pose2D | None:
        """The absolute true pose, where the source knows it (a simulator); else None."""
        ...

    def surveyed_pose(self) -> Pose2D | None:
        """The exact pose of a surveyed point the robot now stands on (for resets); else None."""
        ...


# --- simulator ------------------------------------------------------------------------------


class SimTruth:
    """True pose from SIMSTAT packets (every SIP cycle), heading unwrapped into full turns.

    `robot` is a connected Pioneer driver (anything with request_sim_stat, subscribe, sim_set_pose).
    SIMSTAT carries whole millimetres and whole degrees; a mark snaps the true pose onto those
    whole values with SIM_SET_POSE, so every mark frame is exact.
    """

    name = "sim"

    def __init__(self, robot: Any, clock: Clock, *, timeout_s: float = 3.0) -> None:
        self.robot = robot
        self.clock = clock
        self.timeout_s = timeout_s
        self._cond = clock.condition()
        self._seq = 0
        self._last: TruePose | None = None
        self._th_unwrapped = 0.0
        self._marks: dict[str, tuple[Pose2D, float]] = {}
        self._unsubscribe = robot.subscribe(TruePose, self._on_simstat)
        robot.request_sim_stat(2)
        self._fresh()

    def close(self) -> None:
        self._unsubscribe()
        try:
            self.robot.request_sim_stat(0)
        except (OSError, RuntimeError):  # the link may already be gone; nothing to stop then
            return

    def _on_simstat(self, packet: TruePose, _t_s: float) -> None:
        with self._cond:
            if self._last is None:
                self._th_unwrapped = packet.heading_deg
            else:
                self._th_unwrapped += wrap_deg(packet.heading_deg - self._last.heading_deg)
            self._last = packet
            self._seq += 1
            self._cond.notify_all()

    def _fresh(self, n: int = 2) -> tuple[TruePose, float]:
        """Wait for `n` SIMSTAT packets newer than now; returns the last and the unwrapped heading."""
        deadline = self.clock.now() + self.clock.timeout_s(self.timeout_s, min_real_s=2.0)
        with self._cond:
            target = self._seq + n
            while self._seq < target:
                remaining = deadline - self.clock.now()
                if remaining <= 0:
                    raise TruthError(
                        "no SIMSTAT packets from the robot: --truth sim needs a simulator "
                        "(daq sim pioneer, MobileSim or AMRISim) that answers SIM_STAT #237"
                    )
                self._cond.wait(self.clock.poll_s(remaining, max_real_s=0.05))
            assert self._last is not None
            return self._last, self._th_unwrapped

    def _pose(self) -> tuple[Pose2D, float]:
        pkt, th = self._fresh()
        return Pose2D(pkt.x_mm, pkt.y_mm, pkt.heading_deg), th

    def world_pose(self) -> Pose2D:
        pose, th = self._pose()
        return Pose2D(pose.x_mm, pose.y_mm, th)

    def surveyed_pose(self) -> Pose2D:
        """Snap the robot onto the whole-unit pose SIMSTAT reports and return it (exact from then on)."""
        pose, _ = self._pose()
        self.robot.sim_set_pose(pose.x_mm, pose.y_mm, pose.th_deg)
        _, th = self._fresh(3)
        return Pose2D(pose.x_mm, pose.y_mm, th)

    def mark(self, label: str) -> None:
        pose, _ = self._pose()
        self.robot.sim_set_pose(pose.x_mm, pose.y_mm, pose.th_deg)
        _, th = self._fresh(3)
        self._marks[label] = (pose, th)

    def return_to_mark(self, label: str) -> None:
        pose, _ = self._get(label)
        self.robot.sim_set_pose(pose.x_mm, pose.y_mm, pose.th_deg)
        _, th_now = self._fresh(3)
        self._marks[label] = (pose, th_now)

    def _get(self, label: str) -> tuple[Pose2D, float]:
        if label not in self._marks:
            raise TruthError(f"no mark named {label!r} (marks: {', '.join(self._marks) or 'none'})")
        return self._marks[label]

    def displacement(self, label: str, expected: Pose2D) -> Pose2D:
        origin, th0 = self._get(label)
        pose, th = self._pose()
        rel = Pose2D(pose.x_mm, pose.y_mm, pose.th_deg).relative_to(origin)
        return Pose2D(rel.x_mm, rel.y_mm, th - th0)

    def rotation_deg(self, label: str, expected_deg: float) -> float:
        _, th0 = self._get(label)
        _, th = self._pose()
        return th - th0


# --- operator -------------------------------------------------------------------------------

_LENGTH_UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
_ANGLE_UNITS_DEG = {"deg": 1.0, "°": 1.0, "degree": 1.0, "degrees": 1.0}
_NUMBER_UNIT = re.compile(r"^\s*([-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?)\s*([^\s\d].*?)?\s*$")


def parse_length_mm(text: str) -> float:
    """'2.95 m', '295 cm', '2950 mm' → millimetres; anything else raises TruthError naming the problem."""
    value, unit = _split(text, "a length")
    if unit is None:
        raise TruthError(f"{text.strip()!r} has no unit: give mm, cm or m (e.g. '2950 mm')")
    unit_l = unit.lower()
    if unit_l not in _LENGTH_UNITS_MM:
        raise TruthError(f"unit {unit!r} is not a length unit this tool takes: use mm, cm or m")
    return value * _LENGTH_UNITS_MM[unit_l]


def parse_angle_deg(text: str) -> float:
    """'3.5 deg' or '-2°' → degrees; a bare number or another unit raises TruthError."""
    value, unit = _split(text, "an angle")
    if unit is None:
        raise TruthError(f"{text.strip()!r} has no unit: give degrees (e.g. '3.5 deg')")
    if unit.lower() not in _ANGLE_UNITS_DEG:
        if unit.lower() in ("rad", "radian", "radians"):
            raise TruthError("give the angle in degrees, not radians (e.g. '3.5 deg')")
        raise TruthError(f"unit {unit!r} is not an angle unit this tool takes: use deg")
    return value


def _split(text: str, what: str) -> tuple[float, str | None]:
    m = _NUMBER_UNIT.match(text or "")
    if not m:
        raise TruthError(f"{text.strip()!r} is not {what}: type a number and a unit")
    value = float(m.group(1))
    if not math.isfinite(value):
        raise TruthError(f"{text.strip()!r} is not a finite number")
    return value, m.group(2)


class OperatorTruth:
    """Truth typed by the operator: positions with a tape from floor marks, turns counted by eye.

    Every answer needs a unit and must be plausible against what odometry says (within
    `max_rel_error` of the expected value plus `max_abs_error_mm`); a bad answer is explained and
    asked again (until a valid one comes, or up to `attempts` times when given): a measurement
    on the floor is never thrown away for a typo.
    """

    name = "operator"

    def __init__(
        self,
        ask: Callable[[str], str] = input,
        say: Callable[[str], None] = print,
        *,
        attempts: int | None = None,
        max_rel_error: float = 0.25,
        max_abs_error_mm: float = 300.0,
    ) -> None:
        self.ask = ask
        self.say = say
        self.attempts = attempts
        self.max_rel_error = max_rel_error
        self.max_abs_error_mm = max_abs_error_mm
        self._marks: set[str] = set()

    def world_pose(self) -> None:
        return None

    def surveyed_pose(self) -> None:
        return None

    def mark(self, label: str) -> None:
        self.say(
            f"[{label}] Mark the floor now: tape a line under the wheel axle on both sides and a "
            "dot under the front centre (this is the start frame: x forward, y to the left)."
        )
        self.ask("Press Enter when the marks are on the floor. ")
        self._marks.add(label)

    def return_to_mark(self, label: str) -> None:
        self._need(label)
        self.say(f"[{label}] Put the robot back on its start marks (axle on the lines, front dot aligned).")
        self.ask("Press Enter when the robot sits on the marks. ")

    def _need(self, label: str) -> None:
        if label not in self._marks:
            raise TruthError(f"no mark named {label!r}: the procedure must mark the floor first")

    def _ask_value(self, prompt: str, parse: Callable[[str], float], check: Callable[[float], None]) -> float:
        last: Exception | None = None
        tries = 0
        while self.attempts is None or tries < self.attempts:
            tries += 1
            answer = self.ask(prompt)
            try:
                value = parse(answer)
                check(value)
                return value
            except TruthError as exc:
                last = exc
                self.say(f"  not accepted: {exc}")
        raise TruthError(f"no valid answer after {self.attempts} attempts ({last})")

    def _plausible_mm(self, what: str, expected_mm: float) -> Callable[[float], None]:
        limit = self.max_rel_error * abs(expected_mm) + self.max_abs_error_mm

        def check(value: float) -> None:
            if abs(value - expected_mm) > limit:
                raise TruthError(
                    f"{what} {value:.0f} mm is impossible: odometry says {expected_mm:.0f} mm "
                    f"(more than {limit:.0f} mm apart); re-measure from the mark, check the unit"
                )

        return check

    def displacement(self, label: str, expected: Pose2D) -> Pose2D:
        self._need(label)
        self.say(
            f"[{label}] Measure the robot's axle centre from the start marks: forward along the start "
            f"heading, and sideways (left positive). Odometry expects about {expected.x_mm:.0f} mm forward."
        )
        x = self._ask_value("  forward distance (e.g. '2.95 m' or '2950 mm'): ", parse_length_mm,
                            self._plausible_mm("forward distance", expected.x_mm))
        y = self._ask_value("  sideways offset, left positive (e.g. '-12 mm'): ", parse_length_mm,
                            self._plausible_mm("sideways offset", expected.y_mm))
        return Pose2D(x, y, math.nan)

    def rotation_deg(self, label: str, expected_deg: float) -> float:
        self._need(label)
        direction = "counter-clockwise" if expected_deg >= 0 else "clockwise"
        self.say(
            f"[{label}] The robot turned {direction}, about {abs(expected_deg):.0f}° by odometry. Count the full "
            "turns it made and read the residual angle of its heading against the start mark (laser pointer "
            "on a wall scale), CCW positive."
        )

        def parse_turns(text: str) -> float:
            t = text.strip()
            if not re.fullmatch(r"\d+", t):
                raise TruthError(f"{t!r} is not a whole number of turns (e.g. '5')")
            return float(int(t))

        def check_turns(m: float) -> None:
            if abs(m * 360.0 - abs(expected_deg)) > 0.25 * abs(expected_deg) + 180.0:
                raise TruthError(
                    f"{int(m)} full turns is impossible: odometry counted {abs(expected_deg) / 360.0:.1f} turns"
                )

        def check_residual(d: float) -> None:
            if not -180.0 < d <= 180.0:
                raise TruthError(f"residual angle {d:g}° must be within (−180, 180] deg")

        turns = self._ask_value("  full turns made (e.g. '5'): ", parse_turns, check_turns)
        residual = self._ask_value("  residual angle, CCW positive (e.g. '-3.5 deg'): ", parse_angle_deg, check_residual)
        return math.copysign(turns * 360.0, expected_deg) + residual
