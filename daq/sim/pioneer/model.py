"""A simulated Pioneer 3-AT speaking P2OS/ARCOS: skid-steer model, odometry, gyro, watchdog.

``PioneerModel`` is pure (no I/O): ``handle(cmd, now_s)`` applies one client command and
``step(now_s)`` advances the physics, both returning the frames to send. True pose and the
controller's odometry are kept apart; systematic and random errors (``PioneerErrors``) act
between them. ``PioneerSimServer`` serves a model on TCP or a pty (``daq.sim.server``).

Units: mm, mm/s, degrees (°/s) at the interface; radians inside. Time: model seconds from the
injected clock. Controller behaviour follows the ARCOS manual and AMRISim's ``EmulatePioneer.cc``
([M-ARCOS], [SIM] in ``docs/references.md``; listed in ``docs/guide/simulated-pioneer.md``).
"""

from __future__ import annotations

import math
import random
from collections import Counter

from daq.protocols.p2os import (
    DIFF_CONV_FACTOR,
    DIST_CONV_FACTOR_MM,
    VEL2_DIVISOR_MM_S,
    Cmd,
    CommandPacket,
    ConfigPacket,
    SimStatPacket,
    Sip,
    deg_to_th_raw,
    encode_config,
    encode_encoder,
    encode_gyro,
    encode_simstat,
    encode_sip,
    encode_sync_reply,
)
from daq.sim.pioneer.errors import PioneerErrors

__all__ = ["GYRO_LSB_DEG_S", "NOMINAL_TRACK_MM", "PioneerModel"]

NOMINAL_TRACK_MM = 2.0 / DIFF_CONV_FACTOR  # ARIA's effective skid-steer track, ≈ 588 mm
REV_COUNT_REF = 32550  # RevCount meaning NOMINAL_TRACK_MM (its unit is unconfirmed: ratio only)
GYRO_SCALER_NOMINAL = 1.626  # ARIA params/p3at*.p GyroScaler
GYRO_LSB_DEG_S = (5.0 / 1023.0) * (300.0 / 2.5) * GYRO_SCALER_NOMINAL  # ≈ 0.954 °/s per count
GYRO_CENTRE = 512
GYRO_SAMPLE_S = 0.025  # 40 Hz, 4 readings per SIP
SIP_CYCLE_S = 0.1
WATCHDOG_S = 2.0
HANDSHAKE_LIMIT_S = 10.0
HANDSHAKE_MAX_ATTEMPTS = 10
SONAR_COUNT = 16
SONAR_MAX_RANGE_MM = 5000  # empty world: every transducer reads its maximum range
TICKS_MM_DEFAULT = {"p3at": 138, "p3at-sh": 164}  # manual Table 20 P3-AT; one factory P3-AT-SH
TRANS_VEL_TOP_MM_S = 1500
ROT_VEL_TOP_DEG_S = 360
TRANS_ACC_TOP_MM_S2 = 2000
ROT_ACC_TOP_DEG_S2 = 300
DEFAULT_BATTERY_V = 13.0
BATTEST = 250  # AMRISim: set the reported battery voltage in 0.1 V (0 restores the default)
MOVE_TOLERANCE_MM = 1.0
HEAD_TOLERANCE_DEG = 0.5


def _wrap_rad(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _clamp(v: float, bound: int) -> int:
    """Round and clamp to ±bound (a wire field's range)."""
    return max(-bound, min(bound, round(v)))


def _sign8(b: int) -> int:
    b &= 0xFF
    return b - 0x100 if b & 0x80 else b


def _approach(current: float, target: float, accel: float, decel: float, dt: float) -> float:
    """Move ``current`` toward ``target`` limited by accel (speeding up) or decel (slowing)."""
    if current == target:
        return current
    speeding_up = abs(target) > abs(current) and (current == 0 or (target > 0) == (current > 0))
    rate = accel if speeding_up else decel
    step = rate * dt
    if abs(target - current) <= step:
        return target
    return current + step if target > current else current - step


class PioneerModel:
    """A P3-AT with an ARCOS-like controller; pure model advanced by ``handle`` and ``step``.

    ``true_pose`` is where the robot really is; ``odometry_pose`` is what the controller
    believes and reports in SIPs; commands (MOVE, HEAD, DHEAD) are executed on odometry.
    """

    _watchdog: bool
    _trans_mode: str  # "vel" | "move"
    _rot_mode: str  # "vel" | "head"
    _gyro_readings: list[tuple[int, int]]

    def __init__(
        self,
        *,
        subclass: str = "p3at",
        name: str = "daqsim",
        errors: PioneerErrors | None = None,
        seed: int = 0,
        start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        gyro: bool = True,
        signed_positions: bool = False,
        physics_dt_s: float = 0.0125,
    ) -> None:
        if subclass not in DIST_CONV_FACTOR_MM:
            raise ValueError(
                f"unknown Pioneer subclass {subclass!r}; the simulator models "
                f"{', '.join(DIST_CONV_FACTOR_MM)}"
            )
        if not 0 < physics_dt_s <= GYRO_SAMPLE_S:
            raise ValueError(f"physics_dt_s must be in (0, {GYRO_SAMPLE_S}], got {physics_dt_s}")
        self.subclass = subclass
        self.name = name
        self.errors = errors if errors is not None else PioneerErrors()
        self.seed = seed
        self.start_pose = (float(start_pose[0]), float(start_pose[1]), float(start_pose[2]))
        self.has_gyro = gyro
        self.signed_positions = signed_positions
        self.dt = physics_dt_s
        self.dist_conv = DIST_CONV_FACTOR_MM[subclass]
        self._rng = random.Random(seed)
        self._gyro_steps = max(1, round(GYRO_SAMPLE_S / self.dt))
        self.exit_code: int | None = None
        self.drop_client = False
        self.ignored_commands: Counter[int] = Counter()
        self.commands_received = 0
        self.sips_sent = 0
        self.battery_v = DEFAULT_BATTERY_V
        self.stop_button = False
        self.left_stall = False
        self.right_stall = False
        self.front_bumpers = 0
        self.rear_bumpers = 0
        self._t: float | None = None
        # FLASH-like values and their working copies (#88, #89, #93 change the working ones).
        self.ticks_mm = TICKS_MM_DEFAULT[subclass]
        self.rev_count = REV_COUNT_REF
        self.drift_factor = 0
        self._physical_ticks_mm = self.ticks_mm * self.errors.ticks_mm_scale
        flash = ConfigPacket()
        self.gyro_cw = flash.gyro_cw  # firmware-gyro factors (#38/#39), FLASH defaults
        self.gyro_ccw = flash.gyro_ccw
        self._reset_pose_state()
        self._reset_controller()
        self._conn = "idle"
        self._hs_attempts = 0
        self._hs_start_s = 0.0

    # ------------------------------------------------------------------ public state

    @property
    def true_pose(self) -> tuple[float, float, float]:
        """True pose (x_mm, y_mm, th_deg in (−180, 180])."""
        return (self._x, self._y, math.degrees(_wrap_rad(self._th)))

    @property
    def odometry_pose(self) -> tuple[float, float, float]:
        """The controller's odometry (x_mm, y_mm, th_deg in (−180, 180]), as sent in SIPs."""
        return (self._ox, self._oy, math.degrees(_wrap_rad(self._oth)))

    @property
    def encoder_ticks(self) -> tuple[int, int]:
        """Accumulated (left, right) encoder ticks."""
        return (self._il, self._ir)

    @property
    def connected(self) -> bool:
        """True while a client has the connection open (SIPs streaming)."""
        return self._conn == "open"

    @property
    def motors_enabled(self) -> bool:
        return self._motors

    @property
    def watchdog_tripped(self) -> bool:
        return self._watchdog

    @property
    def wheel_velocities_mm_s(self) -> tuple[float, float]:
        """Commanded (controller) left/right wheel velocities in mm/s."""
        return self._wheel_cmd()

    @property
    def temperature_c(self) -> float:
        t = self._t or 0.0
        return self.errors.temperature_c + self.errors.temperature_ramp_c_per_h * t / 3600.0

    @property
    def time_s(self) -> float | None:
        return self._t

    def set_true_pose(self, x_mm: float, y_mm: float, th_deg: float) -> None:
        """Move the simulated robot (odometry unchanged), as SIM_SET_POSE does."""
        self._x, self._y, self._th = float(x_mm), float(y_mm), math.radians(th_deg)

    def config(self) -> ConfigPacket:
        """The CONFIGpac this robot sends (working values included)."""
        return ConfigPacket(
            robot_type="Pioneer",
            subtype=self.subclass,
            serial_num="SIM",
            rot_vel_top=ROT_VEL_TOP_DEG_S,
            trans_vel_top=TRANS_VEL_TOP_MM_S,
            rot_acc_top=ROT_ACC_TOP_DEG_S2,
            trans_acc_top=TRANS_ACC_TOP_MM_S2,
            name=self.name,
            sip_cycle_ms=round(SIP_CYCLE_S * 1000),
            front_sonar=1,
            rear_sonar=1,
            rev_count=self.rev_count,
            watchdog_ms=round(WATCHDOG_S * 1000),
            rot_vel_max=round(self._rot_vel_max),
            trans_vel_max=round(self._trans_vel_max),
            rot_accel=round(self._rot_accel),
            rot_decel=round(self._rot_decel),
            trans_accel=round(self._trans_accel),
            trans_decel=round(self._trans_decel),
            sonar_cycle_ms=40,
            auto_baud=0,
            gyro_type=1 if self.has_gyro else 0,
            drift_factor=self.drift_factor,
            ticks_mm=self.ticks_mm,
            firmware_version="daqsim-1",
            gyro_cw=self.gyro_cw,
            gyro_ccw=self.gyro_ccw,
        )

    # ------------------------------------------------------------------ commands

    def handle(self, cmd: CommandPacket, now_s: float) -> list[bytes]:
        """Apply one client command at ``now_s``; returns the frames to send (replies and any
        periodic frames that fell due while the model caught up to ``now_s``)."""
        out = self.step(now_s)
        self.commands_received += 1
        self._last_cmd_s = now_s
        if self._watchdog:
            self._watchdog = False  # communication restored: resume toward the old setpoints
        c = cmd.command
        if c in (Cmd.SIM_SET_POSE, Cmd.SIM_RESET, Cmd.SIM_STAT, Cmd.SIM_EXIT, Cmd.CONFIG):
            out += self._sim_or_config(cmd, now_s)
        elif self._conn != "open":
            out += self._handshake(cmd, now_s)
        else:
            out += self._open_command(cmd, now_s)
        return out

    def _handshake(self, cmd: CommandPacket, now_s: float) -> list[bytes]:
        c = cmd.command
        if c == Cmd.OPEN and self._conn == "synced":
            self._open(now_s)
            return []
        if c not in (0, 1, 2):
            self.ignored_commands[c] += 1
            return []
        if self._conn == "idle":
            self._hs_start_s = now_s
            self._hs_attempts = 0
        if c == 0:
            self._hs_attempts += 1
        if self._hs_attempts > HANDSHAKE_MAX_ATTEMPTS:
            self._drop(now_s)
            return []
        # Out-of-order SYNCs: adopt the client's number, as AMRISim does.
        if c == 2:
            self._conn = "synced"
            return [encode_sync_reply(2, self.name, "Pioneer", self.subclass)]
        self._conn = "sync"
        return [encode_sync_reply(c)]

    def _drop(self, now_s: float) -> None:
        self._conn = "idle"
        self.drop_client = True

    def _open(self, now_s: float) -> None:
        self._conn = "open"
        self._motors = False  # motors are disabled at every OPEN
        self._sonar_on = True
        self._encoder_mode = 0
        self._gyro_stream = False
        self._gyro_readings = []
        self._simstat_mode = 0
        self._next_sip_s = now_s + SIP_CYCLE_S
        self._last_sip_s = now_s
        self._sip_dl = self._sip_dr = 0.0
        self._last_cmd_s = now_s
        self._watchdog = False

    def close_connection(self) -> None:
        """End the session (CLOSE or a TCP client leaving): stop, disable motors, no SIPs."""
        self._conn = "idle"
        self._motors = False
        self._stop_setpoints()
        self._encoder_mode = 0
        self._gyro_stream = False
        self._simstat_mode = 0
        self._watchdog = False

    def _open_command(self, cmd: CommandPacket, now_s: float) -> list[bytes]:
        c, v = cmd.command, cmd.value
        if c in (Cmd.PULSE, Cmd.OPEN, Cmd.POLLING, Cmd.BATTERYINFO):
            return []
        if c == Cmd.CLOSE:
            self.close_connection()
            return []
        if c == Cmd.ENABLE:
            if v is not None:
                self._motors = v != 0
            return []
        if c == Cmd.SETA and v:
            if v > 0:
                self._trans_accel = min(float(v), TRANS_ACC_TOP_MM_S2)
            else:
                self._trans_decel = min(float(-v), TRANS_ACC_TOP_MM_S2)
            return []
        if c == Cmd.SETRA and v:
            if v > 0:
                self._rot_accel = min(float(v), ROT_ACC_TOP_DEG_S2)
            else:
                self._rot_decel = min(float(-v), ROT_ACC_TOP_DEG_S2)
            return []
        if c == Cmd.SETV and v is not None:
            self._trans_vel_max = float(min(abs(v), TRANS_VEL_TOP_MM_S))
            return []
        if c == Cmd.SETRV and v is not None:
            self._rot_vel_max = float(min(abs(v), ROT_VEL_TOP_DEG_S))
            return []
        if c == Cmd.SETO:
            self._ox = self._oy = self._oth = 0.0
            if self._trans_mode == "move":
                self._trans_mode, self._v_set = "vel", 0.0
            if self._rot_mode == "head":
                self._rot_mode, self._w_set = "vel", 0.0
            return []
        if c == Cmd.MOVE and v is not None:
            self._wheel_mode = False
            self._trans_mode = "move"
            self._move_target = self._odo_path + v
            return []
        if c in (Cmd.VEL,) and v is not None:
            self._leave_wheel_mode()
            self._trans_mode = "vel"
            self._v_set = float(v)
            return []
        if c in (Cmd.RVEL, Cmd.ROTATE) and v is not None:
            self._leave_wheel_mode()
            self._rot_mode = "vel"
            self._w_set = float(v)
            return []
        if c == Cmd.HEAD and v is not None:
            self._leave_wheel_mode()
            self._rot_mode = "head"
            self._head_target = _wrap_rad(math.radians(v))
            return []
        if c == Cmd.DHEAD and v is not None:
            self._leave_wheel_mode()
            self._rot_mode = "head"
            self._head_target = _wrap_rad(self._oth + math.radians(v))
            return []
        if c == Cmd.STOP:
            self._stop_setpoints()
            return []
        if c == Cmd.E_STOP:
            self._stop_setpoints()
            self._v_cmd = self._w_cmd = self._vl_cmd = self._vr_cmd = 0.0
            return []
        if c == Cmd.VEL2 and v is not None:
            u = cmd.u16()
            right = _sign8(u & 0xFF)
            left = _sign8(((u - right) & 0xFFFF) >> 8)
            if not self._wheel_mode:
                self._vl_cmd, self._vr_cmd = self._wheel_cmd()
            self._wheel_mode = True
            self._vl_set = float(left * VEL2_DIVISOR_MM_S)
            self._vr_set = float(right * VEL2_DIVISOR_MM_S)
            return []
        if c == Cmd.ENCODER and v is not None:
            self._encoder_mode = max(0, v)
            return []
        if c == Cmd.GYRO and v is not None:
            if v in (0, 1) and self.has_gyro:
                self._gyro_stream = v == 1
                self._gyro_readings = []
            else:
                self.ignored_commands[c] += 1
            return []
        if c == Cmd.SONAR and v is not None:
            self._sonar_on = v != 0
            return []
        if c == BATTEST and v is not None:
            self.battery_v = DEFAULT_BATTERY_V if v == 0 else min(max(v, 0), 255) / 10.0
            return []
        if c in (Cmd.TICKSMM, Cmd.REVCOUNT) and v is not None:
            # u16 FLASH words: a value above 32767 can only travel as its two's complement
            # (0x1B + |v - 65536|); rebuild it as for the two-byte arguments.
            word = cmd.u16()
            if word > 0:
                if c == Cmd.TICKSMM:
                    self.ticks_mm = word
                else:
                    self.rev_count = word
            return []
        if c == Cmd.DRIFTFACTOR and v is not None:
            self.drift_factor = v
            return []
        if c == Cmd.GYROCALCW and v is not None:
            self.gyro_cw = abs(v)
            return []
        if c == Cmd.GYROCALCCW and v is not None:
            self.gyro_ccw = abs(v)
            return []
        self.ignored_commands[c] += 1
        return []

    def _sim_or_config(self, cmd: CommandPacket, now_s: float) -> list[bytes]:
        c = cmd.command
        if c == Cmd.CONFIG:
            return [encode_config(self.config())]
        if c == Cmd.SIM_SET_POSE:
            if len(cmd.data) >= 12 and cmd.arg_type not in (None,):
                x, y, th = (int.from_bytes(cmd.data[i : i + 4], "little", signed=True)
                            for i in (0, 4, 8))
                self.set_true_pose(x, y, th)
            else:
                self.ignored_commands[c] += 1
            return []
        if c == Cmd.SIM_RESET:
            self._reset_pose_state()
            self._stop_setpoints()
            self._v_cmd = self._w_cmd = self._vl_cmd = self._vr_cmd = 0.0
            return []
        if c == Cmd.SIM_STAT:
            mode = cmd.int_or(1)
            if mode == 1:
                return [self._simstat_frame(now_s)]
            if mode in (0, 2):
                self._simstat_mode = mode
            return []
        if c == Cmd.SIM_EXIT:
            self.exit_code = cmd.int_or(0)
            return []
        return []  # pragma: no cover

    # ------------------------------------------------------------------ time

    def next_due_s(self) -> float | None:
        """Model time of the next periodic frame (None when no session is open)."""
        if self._conn == "open":
            # frames go out on the physics grid: the first step at or after the SIP time
            if self._t is None:
                return self._next_sip_s
            k = max(0, math.ceil((self._next_sip_s - self._t - 1e-9) / self.dt))
            return max(self._t + k * self.dt, self._next_sip_s - 1e-9)
        if self._conn in ("sync", "synced"):
            return self._hs_start_s + HANDSHAKE_LIMIT_S
        return None

    def step(self, now_s: float) -> list[bytes]:
        """Advance the physics to ``now_s``; returns the frames that fell due (GYROpac, SIP,
        ENCODERpac, SIMSTAT every 100 ms while open)."""
        if self._t is None:
            self._t = now_s
            self._bias_walk_t = now_s
            self._next_gyro_s = now_s + GYRO_SAMPLE_S
            return []
        out: list[bytes] = []
        if self._conn in ("sync", "synced") and now_s - self._hs_start_s > HANDSHAKE_LIMIT_S:
            self._drop(now_s)
        dt = self.dt
        if now_s - self._t > dt and self._at_rest() and self._conn != "open" \
                and not self._gyro_stream:
            # Nothing moves and nobody listens: jump ahead on the physics grid.
            n = int((now_s - self._t) / dt)
            self._t += n * dt
            self._next_gyro_s = self._t + GYRO_SAMPLE_S
        while self._t + dt <= now_s + 1e-12:
            if self._coasting():
                # Nothing can change until the next frame is due: skip the idle steps.
                until = min(now_s, self._next_sip_s) if self._conn == "open" else now_s
                n = int((until - self._t) / dt + 1e-9) - 1
                if n > 0:
                    self._t += n * dt
                    if self._next_gyro_s <= self._t:
                        k = math.floor((self._t - self._next_gyro_s) / GYRO_SAMPLE_S) + 1
                        self._next_gyro_s += k * GYRO_SAMPLE_S
            self._t += dt
            self._physics(dt)
            if self._t + 1e-9 >= self._next_gyro_s:
                self._gyro_sample()
                self._next_gyro_s += GYRO_SAMPLE_S
            if self._conn == "open":
                if self._t - self._last_cmd_s > WATCHDOG_S and not self._watchdog:
                    self._watchdog = True
                if self._t + 1e-9 >= self._next_sip_s:
                    out += self._cycle_frames(self._t)
                    self._next_sip_s += SIP_CYCLE_S
                    if self._next_sip_s <= self._t:  # far behind (time jump): do not burst
                        self._next_sip_s = self._t + SIP_CYCLE_S
        return out

    # ------------------------------------------------------------------ physics

    def _reset_pose_state(self) -> None:
        self._x, self._y = self.start_pose[0], self.start_pose[1]
        self._th = math.radians(self.start_pose[2])
        self._ox = self._oy = self._oth = 0.0
        self._odo_path = 0.0
        self._tl = self._tr = 0.0
        self._il = self._ir = 0
        self._gyro_dth = 0.0
        self._bias_walk = 0.0
        t = getattr(self, "_t", None)
        self._bias_walk_t = t if t is not None else 0.0

    def _reset_controller(self) -> None:
        self._motors = False
        self._watchdog = False
        self._trans_vel_max = 750.0
        self._rot_vel_max = 100.0
        self._trans_accel = self._trans_decel = 300.0
        self._rot_accel = self._rot_decel = 100.0
        self._stop_setpoints()
        self._v_cmd = self._w_cmd = self._vl_cmd = self._vr_cmd = 0.0
        self._sonar_on = False
        self._encoder_mode = 0
        self._gyro_stream = False
        self._gyro_readings = []
        self._simstat_mode = 0
        self._next_sip_s = 0.0
        self._last_sip_s = 0.0
        self._last_cmd_s = 0.0
        self._next_gyro_s = 0.0
        self._sip_dl = self._sip_dr = 0.0

    def _stop_setpoints(self) -> None:
        self._trans_mode = "vel"
        self._rot_mode = "vel"
        self._wheel_mode = False
        self._v_set = self._w_set = 0.0
        self._vl_set = self._vr_set = 0.0
        self._move_target = 0.0
        self._head_target = 0.0

    def _leave_wheel_mode(self) -> None:
        if self._wheel_mode:
            vl, vr = self._vl_cmd, self._vr_cmd
            self._v_cmd = (vl + vr) / 2
            self._w_cmd = math.degrees((vr - vl) / self._odo_track())
            self._wheel_mode = False
            self._v_set = self._w_set = 0.0

    def _odo_track(self) -> float:
        return NOMINAL_TRACK_MM * self.rev_count / REV_COUNT_REF

    def _drift_mult(self) -> float:
        return 1.0 + self.drift_factor / 8192.0

    def _at_rest(self) -> bool:
        return (self._v_cmd == 0.0 and self._w_cmd == 0.0 and self._vl_cmd == 0.0
                and self._vr_cmd == 0.0)

    def _coasting(self) -> bool:
        """At rest with nothing that could start it moving or that samples noise."""
        if not self._at_rest() or self._gyro_stream:
            return False
        if not self._motors or self._watchdog or self.stop_button:
            return True
        if self._wheel_mode:
            return self._vl_set == 0.0 and self._vr_set == 0.0
        return (self._trans_mode == "vel" and self._v_set == 0.0
                and self._rot_mode == "vel" and self._w_set == 0.0)

    def _wheel_cmd(self) -> tuple[float, float]:
        if self._wheel_mode:
            return (self._vl_cmd, self._vr_cmd)
        half = math.radians(self._w_cmd) * self._odo_track() / 2
        return (self._v_cmd - half, self._v_cmd + half)

    def _control(self, dt: float) -> None:
        driving = self._motors and not self._watchdog and not self.stop_button
        if self._wheel_mode:
            top = self._trans_vel_max
            tl = max(-top, min(top, self._vl_set))
            tr = max(-top, min(top, self._vr_set))
            if not driving:
                tl = tr = 0.0
            self._vl_cmd = _approach(self._vl_cmd, tl, self._trans_accel, self._trans_decel, dt)
            self._vr_cmd = _approach(self._vr_cmd, tr, self._trans_accel, self._trans_decel, dt)
            return
        # translation
        if self._trans_mode == "move":
            to_go = self._move_target - self._odo_path
            # position control that plans to stop short of the target
            remaining = math.copysign(max(0.0, abs(to_go) - self.errors.move_stop_short_mm), to_go)
            if abs(remaining) <= MOVE_TOLERANCE_MM and abs(self._v_cmd) < 20.0:
                self._trans_mode, self._v_set = "vel", 0.0
                target = 0.0
            else:
                speed = min(self._trans_vel_max, math.sqrt(2 * self._trans_decel * abs(remaining)))
                target = math.copysign(speed, remaining)
        else:
            top = self._trans_vel_max  # VEL runs up to the SETV limit
            target = max(-top, min(top, self._v_set))
        if not driving:
            target = 0.0
        self._v_cmd = _approach(self._v_cmd, target, self._trans_accel, self._trans_decel, dt)
        # rotation (°/s)
        if self._rot_mode == "head":
            off = math.degrees(_wrap_rad(self._head_target - self._oth))
            err = math.copysign(max(0.0, abs(off) - self.errors.head_stop_short_deg), off)
            if abs(err) <= HEAD_TOLERANCE_DEG and abs(self._w_cmd) < 5.0:
                self._rot_mode, self._w_set = "vel", 0.0
                wt = 0.0
            else:
                speed = min(self._rot_vel_max, math.sqrt(2 * self._rot_decel * abs(err)))
                wt = math.copysign(speed, err)
        else:
            wt = max(-self._rot_vel_max, min(self._rot_vel_max, self._w_set))  # SETRV limit
        if not driving:
            wt = 0.0
        self._w_cmd = _approach(self._w_cmd, wt, self._rot_accel, self._rot_decel, dt)

    def _physics(self, dt: float) -> None:
        self._control(dt)
        vl, vr = self._wheel_cmd()  # what the controller makes the encoders read, mm/s
        if vl == 0.0 and vr == 0.0:
            return
        e = self.errors
        ticks_working = float(self.ticks_mm)
        phys = self._physical_ticks_mm
        drift = self._drift_mult()
        # The controller servoes the encoder-derived speeds: wheel surface speed follows.
        kl = phys / (ticks_working * e.left_wheel_scale) * drift
        kr = phys / (ticks_working * e.right_wheel_scale)
        sl = vl / kl * dt  # wheel surface travel, mm
        sr = vr / kr * dt
        # encoders
        dtl = sl / e.left_wheel_scale * phys
        dtr = sr / e.right_wheel_scale * phys
        if e.encoder_noise_ticks:
            g = self._rng.gauss
            dtl += g(0.0, e.encoder_noise_ticks * math.sqrt(abs(sl) / 100.0))
            dtr += g(0.0, e.encoder_noise_ticks * math.sqrt(abs(sr) / 100.0))
        self._tl += dtl
        self._tr += dtr
        il, ir = math.floor(self._tl), math.floor(self._tr)
        dl = (il - self._il) / ticks_working * drift
        dr = (ir - self._ir) / ticks_working
        self._il, self._ir = il, ir
        self._sip_dl += dl
        self._sip_dr += dr
        # odometry (the controller's dead reckoning)
        dth = (dr - dl) / self._odo_track()
        d = (dl + dr) / 2
        mid = self._oth + dth / 2
        self._ox += d * math.cos(mid)
        self._oy += d * math.sin(mid)
        self._oth = _wrap_rad(self._oth + dth)
        self._odo_path += d
        # true motion (skid-steer as differential drive on the effective track)
        gl, gr = sl, sr
        if e.slip_fraction:
            gl *= 1.0 + self._rng.gauss(0.0, e.slip_fraction)
            gr *= 1.0 + self._rng.gauss(0.0, e.slip_fraction)
        tdth = (gr - gl) / (NOMINAL_TRACK_MM * e.wheelbase_scale)
        if e.turn_skid_fraction and tdth:
            tdth *= 1.0 + self._rng.gauss(0.0, e.turn_skid_fraction)
        td = (gl + gr) / 2
        tmid = self._th + tdth / 2
        self._x += td * math.cos(tmid)
        self._y += td * math.sin(tmid)
        self._th = _wrap_rad(self._th + tdth)
        self._gyro_dth += tdth

    def _gyro_sample(self) -> None:
        dth, self._gyro_dth = self._gyro_dth, 0.0
        if not (self.has_gyro and self._gyro_stream and self._conn == "open"):
            return
        e = self.errors
        rate = math.degrees(dth) / GYRO_SAMPLE_S  # true mean rate over the reading, °/s CCW+
        scale = e.gyro_scale_ccw if rate > 0 else e.gyro_scale_cw
        temp = self.temperature_c
        if e.gyro_bias_walk_deg_s_per_sqrt_s:
            # Wiener process: one draw covers all the time since the last reading.
            now = self._t or 0.0
            elapsed = max(0.0, now - self._bias_walk_t)
            self._bias_walk_t = now
            self._bias_walk += self._rng.gauss(
                0.0, e.gyro_bias_walk_deg_s_per_sqrt_s * math.sqrt(elapsed))
        offset = e.gyro_bias_deg_s + self._bias_walk + e.gyro_temp_coeff_deg_s_per_c * (temp - 25.0)
        if e.gyro_noise_deg_s:
            offset += self._rng.gauss(0.0, e.gyro_noise_deg_s)
        # ARIA: rate = −(c − centre)·LSB·scaler, so counts above the centre are CW.
        counts = GYRO_CENTRE - rate / (GYRO_LSB_DEG_S * scale) - offset / GYRO_LSB_DEG_S
        c = max(0, min(1023, round(counts)))
        t_raw = max(0, min(255, round(temp)))
        if len(self._gyro_readings) < 80:
            self._gyro_readings.append((c, t_raw))

    # ------------------------------------------------------------------ frames

    def _cycle_frames(self, now_s: float) -> list[bytes]:
        out: list[bytes] = []
        if self._gyro_stream and self._gyro_readings:
            out.append(encode_gyro(self._gyro_readings))
            self._gyro_readings = []
        out.append(encode_sip(self._sip(now_s)))
        self.sips_sent += 1
        if self._encoder_mode:
            out.append(encode_encoder(self._il, self._ir))
            if self._encoder_mode == 1:
                self._encoder_mode = 0
        if self._simstat_mode == 2:
            out.append(self._simstat_frame(now_s))
        return out

    def _sip(self, now_s: float) -> Sip:
        elapsed = max(now_s - self._last_sip_s, 1e-9)
        lv = self._sip_dl / elapsed
        rv = self._sip_dr / elapsed
        self._sip_dl = self._sip_dr = 0.0
        self._interval_ms = round(elapsed * 1000)
        self._last_sip_s = now_s
        mask = 0xFFFF if self.signed_positions else 0x7FFF
        moving = not self._at_rest() or round(lv) != 0 or round(rv) != 0
        flags = (0x01 if self._motors else 0) | (0x1E if self._sonar_on else 0)
        if self.stop_button:
            flags |= 0x20
        stall = ((0x0001 if self.left_stall else 0) | (0x0100 if self.right_stall else 0)
                 | (self.rear_bumpers & 0x7F) << 1 | (self.front_bumpers & 0x7F) << 9)
        rotvel = math.degrees((rv - lv) / self._odo_track())
        sonar = tuple((i, SONAR_MAX_RANGE_MM) for i in range(SONAR_COUNT)) if self._sonar_on \
            else ()
        battery_v = round(min(max(self.battery_v, 0.0), 25.5), 1)  # one byte of 0.1 V
        return Sip(
            packet_type=0x33 if moving else 0x32,
            x_raw=round(self._ox / self.dist_conv) & mask,
            y_raw=round(self._oy / self.dist_conv) & mask,
            th_raw=deg_to_th_raw(math.degrees(self._oth)),
            left_vel_mm_s=_clamp(lv, 32767),
            right_vel_mm_s=_clamp(rv, 32767),
            battery_v=battery_v,
            stall_bumpers=stall,
            control=0,
            flags=flags,
            compass_deg=0,
            sonar=sonar,
            grip_state=0,
            anport=0,
            analog=0,
            digin=0xFF,
            digout=0xFF,
            battery_x10_v=battery_v,
            charge_state=0,
            rotvel_deg_s=_clamp(rotvel * 10, 32767) / 10,
            fault_flags=0,
            latvel_mm_s=0,
            temperature_c=-127,
            state_of_charge_pct=0,
        )

    def _simstat_frame(self, now_s: float) -> bytes:
        x, y, th = self.true_pose
        interval = getattr(self, "_interval_ms", round(SIP_CYCLE_S * 1000))
        return encode_simstat(SimStatPacket(
            flags=0x04 if self.errors.any_systematic() else 0,
            sim_interval_ms=round(self.dt * 1000),
            real_interval_ms=interval,
            last_interval_ms=interval,
            true_x_mm=_clamp(x, 2**31 - 1),
            true_y_mm=_clamp(y, 2**31 - 1),
            true_z_mm=0,
            true_th_deg=round(th),
        ))
