"""P2OS/AROS/ARCOS codec for the Pioneer 3-AT: framing, commands, server packets (pure, no I/O).

Frame: ``FA FB N body ck_hi ck_lo`` with N = len(body) + 2 and body = command/type byte + data.
Every multi-byte field is little-endian except the checksum (big-endian). Positions are in robot
units (mm × 1/DistConvFactor), headings in 2π/4096 rad, velocities in mm/s, battery in 0.1 V.
Layouts follow the Pioneer 3 manual's ARCOS chapter, ARIA and AMRISim ([M-ARCOS], [AC], [SIM] in
``docs/references.md``); the wire-log format is in ``docs/formats.md``.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any, TypeVar

from daq.errors import DataError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = [
    "ANGLE_CONV_RAD",
    "ARGINT",
    "ARGNINT",
    "ARGSTR",
    "DIFF_CONV_FACTOR",
    "DIST_CONV_FACTOR_MM",
    "MAX_SEND_COUNT",
    "VEL2_DIVISOR_MM_S",
    "Cmd",
    "CommandDecoder",
    "CommandPacket",
    "ConfigPacket",
    "EncoderPacket",
    "FrameDecoder",
    "FrameStats",
    "GyroPacket",
    "P2osError",
    "ServerPacket",
    "ServerPacketDecoder",
    "SimStatPacket",
    "Sip",
    "SyncReply",
    "UnknownPacket",
    "checksum",
    "deg_to_th_raw",
    "encode_command",
    "encode_config",
    "encode_encoder",
    "encode_gyro",
    "encode_sim_set_pose",
    "encode_simstat",
    "encode_sip",
    "encode_sync_reply",
    "encode_vel2",
    "frame",
    "parse_command",
    "parse_server_packet",
    "th_raw_to_deg",
    "unwrap_delta_15bit",
]


class Cmd(enum.IntEnum):
    """Client command numbers (ARIA ``ArCommands.h``); aliases share a number."""

    PULSE = 0
    SYNC0 = 0
    OPEN = 1
    SYNC1 = 1
    CLOSE = 2
    SYNC2 = 2
    POLLING = 3
    ENABLE = 4
    SETA = 5
    SETV = 6
    SETO = 7
    MOVE = 8
    ROTATE = 9
    SETRV = 10
    VEL = 11
    HEAD = 12
    DHEAD = 13
    SAY = 15
    CONFIG = 18
    ENCODER = 19
    RVEL = 21
    DCHEAD = 22
    SETRA = 23
    SONAR = 28
    STOP = 29
    DIGOUT = 30
    VEL2 = 32
    GYROCALCW = 38
    GYROCALCCW = 39
    BUMPSTALL = 44
    HOSTBAUD = 50
    E_STOP = 55
    GYRO = 58
    BATTERYINFO = 62
    REVCOUNT = 88
    DRIFTFACTOR = 89
    TICKSMM = 93
    SIM_SET_POSE = 224
    SIM_RESET = 225
    SIM_STAT = 237
    SIM_EXIT = 239


ARGINT, ARGNINT, ARGSTR = 0x3B, 0x1B, 0x2B
MAX_SEND_COUNT = 200  # ARIA's sender caps N at 200; firmware limits disagree (204/249)
MAX_INT_ARG = 32767

DIST_CONV_FACTOR_MM: dict[str, float] = {"p3at": 0.465, "p3at-sh": 1.0}
ANGLE_CONV_RAD = 2 * math.pi / 4096
DIFF_CONV_FACTOR = 0.0034
VEL2_DIVISOR_MM_S = 20

SIP_TYPES = (0x32, 0x33)
CONFIG_TYPE = 0x20
ENCODER_TYPE = 0x90
GYRO_TYPE = 0x98
SIMSTAT_TYPE = 0x62


class P2osError(DataError, ValueError):
    """Input that cannot be encoded (argument out of range, frame too long, ...)."""


# ----------------------------------------------------------------------------- checksum, frame

_WORDS: dict[int, struct.Struct] = {}


def _words(n_pairs: int) -> struct.Struct:
    s = _WORDS.get(n_pairs)
    if s is None:
        s = _WORDS[n_pairs] = struct.Struct(f">{n_pairs}H")
    return s


def checksum(body: bytes) -> int:
    """P2OS checksum of ``body`` (type/command byte + data): sum of big-endian words mod 2^16,
    an odd last byte XORed into the low byte."""
    n = len(body)
    c: int = sum(_words(n >> 1).unpack_from(body)) & 0xFFFF
    if n & 1:
        c ^= body[n - 1]
    return c


def frame(body: bytes, *, max_count: int = 255) -> bytes:
    """Wrap ``body`` as ``FA FB N body ck_hi ck_lo``; P2osError if N would exceed max_count."""
    if not body:
        raise P2osError("a P2OS frame needs at least the command/type byte")
    count = len(body) + 2
    if count > max_count:
        raise P2osError(
            f"P2OS frame too long: count byte N = {count} > {max_count} "
            f"(body of {len(body)} bytes)"
        )
    c = checksum(body)
    return b"\xfa\xfb" + bytes((count,)) + bytes(body) + bytes((c >> 8, c & 0xFF))


# ----------------------------------------------------------------------------- commands


def _cmd_byte(cmd: int) -> int:
    if not 0 <= int(cmd) <= 255:
        raise P2osError(f"P2OS command number must be 0..255, got {cmd}")
    return int(cmd)


def encode_command(
    cmd: int, arg: int | str | bytes | None = None, *, string_nul: bool = True
) -> bytes:
    """Encode a client command: int >= 0 -> 0x3B + u16 LE, int < 0 -> 0x1B + |v| LE,
    str/bytes -> 0x2B, L, chars (+ NUL not counted in L when ``string_nul``), None -> bare."""
    body = bytearray((_cmd_byte(cmd),))
    if arg is None:
        pass
    elif isinstance(arg, int):
        v = int(arg)
        if not -MAX_INT_ARG <= v <= MAX_INT_ARG:
            raise P2osError(
                f"integer argument {v} of command {int(cmd)} is outside ±{MAX_INT_ARG}"
            )
        body.append(ARGINT if v >= 0 else ARGNINT)
        body += struct.pack("<H", abs(v))
    elif isinstance(arg, (str, bytes, bytearray)):
        raw = arg.encode("latin-1") if isinstance(arg, str) else bytes(arg)
        if len(raw) > 255:
            raise P2osError(
                f"string argument of command {int(cmd)} is {len(raw)} bytes; the length byte "
                "holds at most 255"
            )
        body.append(ARGSTR)
        body.append(len(raw))
        body += raw
        if string_nul:
            body.append(0)
    else:
        raise P2osError(
            f"argument of command {int(cmd)} must be int, str, bytes or None, "
            f"got {type(arg).__name__}"
        )
    return frame(bytes(body), max_count=MAX_SEND_COUNT)


def encode_vel2(left: int, right: int) -> bytes:
    """VEL2 with wheel velocities in units of Vel2Divisor (20 mm/s): high byte left, low byte
    right, packed as ARIA does ((left << 8) + right as one signed integer). Each wheel is clamped
    to ±127: the signed byte pair cannot carry ±128 within the ±32767 argument range."""
    lv = max(-127, min(127, int(left)))
    rv = max(-127, min(127, int(right)))
    return encode_command(Cmd.VEL2, (lv << 8) + rv)


def encode_sim_set_pose(x_mm: int, y_mm: int, th_deg: int) -> bytes:
    """SIM_SET_POSE (#224) as MobileSim/AMRISim read it: one ignored argument-type byte (ARIA
    sends 0), then x, y (mm) and heading (degrees) as int32 LE."""
    for name, v in (("x_mm", x_mm), ("y_mm", y_mm), ("th_deg", th_deg)):
        if not -(2**31) <= int(v) < 2**31:
            raise P2osError(f"SIM_SET_POSE {name} = {v} does not fit int32")
    body = bytes((Cmd.SIM_SET_POSE, 0)) + struct.pack("<iii", int(x_mm), int(y_mm), int(th_deg))
    return frame(body, max_count=MAX_SEND_COUNT)


@dataclass(frozen=True, slots=True)
class CommandPacket:
    """One decoded client command. ``value`` is the signed integer for 0x3B/0x1B arguments,
    else None; ``data`` holds the raw argument bytes (for 0x2B the string without L and NUL)."""

    command: int
    arg_type: int | None
    value: int | None
    data: bytes

    def u16(self) -> int:
        """The two-byte argument as sent by ARIA for VEL2/DIGOUT/PTUPOS: (±value) & 0xFFFF."""
        if self.value is None:
            raise P2osError(f"command {self.command} carries no integer argument")
        return self.value & 0xFFFF

    def int_or(self, default: int) -> int:
        """The integer argument, or ``default`` when the command came without one."""
        return default if self.value is None else self.value


def parse_command(body: bytes) -> CommandPacket:
    """Decode a client command body (command byte + argument), server side."""
    if not body:
        raise P2osError("empty P2OS command body")
    cmd = body[0]
    rest = bytes(body[1:])
    if not rest:
        return CommandPacket(cmd, None, None, b"")
    arg_type = rest[0]
    if arg_type in (ARGINT, ARGNINT) and len(rest) >= 3:
        mag = rest[1] | (rest[2] << 8)
        return CommandPacket(cmd, arg_type, mag if arg_type == ARGINT else -mag, rest[1:3])
    if arg_type == ARGSTR and len(rest) >= 2:
        length = rest[1]
        return CommandPacket(cmd, arg_type, None, rest[2 : 2 + length])
    return CommandPacket(cmd, arg_type, None, rest[1:])


# ----------------------------------------------------------------------------- server packets


@dataclass(frozen=True, slots=True)
class SyncReply:
    """Answer to SYNC0/1/2; SYNC2 carries robot name, class and subclass."""

    sync: int
    name: str | None = None
    robot_class: str | None = None
    subclass: str | None = None


# SIP fixed part after the type byte: XPOS u16, YPOS u16, THPOS i16, L VEL i16, R VEL i16,
# BATTERY u8 (0.1 V), STALL&BUMPERS u16, CONTROL i16, FLAGS u16, COMPASS u8 (2°), SONAR COUNT u8.
_SIP_FIXED = struct.Struct("<HHhhhBHhHBB")
_SONAR = struct.Struct("<BH")
# Optional trailing SIP fields: (name, struct code, scale to units). Present only if all bytes are.
_SIP_OPTIONAL: tuple[tuple[str, str, float | None], ...] = (
    ("grip_state", "B", None),
    ("anport", "B", None),
    ("analog", "B", None),
    ("digin", "B", None),
    ("digout", "B", None),
    ("battery_x10_v", "H", 0.1),
    ("charge_state", "b", None),
    ("rotvel_deg_s", "h", 0.1),
    ("fault_flags", "H", None),
    ("latvel_mm_s", "h", None),
    ("temperature_c", "b", None),
    ("state_of_charge_pct", "b", None),
    ("uc_time_us", "I", None),
    ("flags3", "I", None),
)
_SIP_OPT_STRUCTS = tuple(struct.Struct("<" + code) for _, code, _ in _SIP_OPTIONAL)


@dataclass(frozen=True, slots=True)
class Sip:
    """Standard server information packet (type 0x32 stopped, 0x33 moving).

    x_raw/y_raw are the raw u16 words (callers mask to 15 bits); th_raw is i16 in 2π/4096 rad;
    wheel velocities mm/s; battery_v volts; compass_deg degrees; sonar (number, range_mm).
    Optional trailing fields are None when the packet ends before them.
    """

    packet_type: int
    x_raw: int
    y_raw: int
    th_raw: int
    left_vel_mm_s: int
    right_vel_mm_s: int
    battery_v: float
    stall_bumpers: int
    control: int
    flags: int
    compass_deg: int
    sonar: tuple[tuple[int, int], ...] = ()
    grip_state: int | None = None
    anport: int | None = None
    analog: int | None = None
    digin: int | None = None
    digout: int | None = None
    battery_x10_v: float | None = None
    charge_state: int | None = None
    rotvel_deg_s: float | None = None
    fault_flags: int | None = None
    latvel_mm_s: int | None = None
    temperature_c: int | None = None
    state_of_charge_pct: int | None = None
    uc_time_us: int | None = None
    flags3: int | None = None

    @property
    def motors_enabled(self) -> bool:
        return bool(self.flags & 0x0001)

    @property
    def stop_button(self) -> bool:
        return bool(self.flags & 0x0020)

    @property
    def left_stall(self) -> bool:
        return bool(self.stall_bumpers & 0x0001)

    @property
    def right_stall(self) -> bool:
        return bool(self.stall_bumpers & 0x0100)

    @property
    def front_bumpers(self) -> int:
        """Front bumper bits (STALL&BUMPERS bits 9–15, shifted down)."""
        return (self.stall_bumpers >> 9) & 0x7F

    @property
    def rear_bumpers(self) -> int:
        """Rear bumper bits (STALL&BUMPERS bits 1–7, shifted down)."""
        return (self.stall_bumpers >> 1) & 0x7F

    @property
    def moving(self) -> bool:
        return self.packet_type == 0x33


# Struct for the first k optional fields, k = 0 .. len(_SIP_OPTIONAL), and a table from the
# number of bytes left after the sonar block to the k that fits.
_SIP_TAILS = tuple(
    struct.Struct("<" + "".join(code for _, code, _ in _SIP_OPTIONAL[:k]))
    for k in range(len(_SIP_OPTIONAL) + 1)
)
_SIP_TAIL_K = tuple(
    max(k for k, t in enumerate(_SIP_TAILS) if t.size <= avail)
    for avail in range(_SIP_TAILS[-1].size + 1)
)
_SIP_PAD = (None,) * len(_SIP_OPTIONAL)
_BATTERY_X10, _ROTVEL = 5, 7  # tail indices of the fields sent in tenths


_T = TypeVar("_T", bound="DataclassInstance")


def _fast_constructor(cls: type[_T]) -> Callable[[tuple[Any, ...]], _T]:
    """Build instances of a frozen slotted dataclass from values in field order, fast.

    A frozen dataclass __init__ sets every field through object.__setattr__, several times
    slower than a plain slot store; the decoder creates thousands of SIPs a second. So values
    go through the __init__ of a mutable twin with the identical slot layout, and the instance
    then becomes a ``cls`` (``__class__`` assignment between layout-compatible slotted classes):
    a genuine, frozen ``cls`` instance.
    """
    annotations = {f.name: f.type for f in fields(cls)}
    twin: Callable[..., _T] = dataclass(slots=True)(
        type(f"_{cls.__name__}Builder", (), {"__annotations__": annotations})
    )
    if vars(twin).get("__slots__") != vars(cls).get("__slots__"):
        raise TypeError(f"{cls.__name__}: builder slots differ")

    def make(values: tuple[Any, ...]) -> _T:
        obj = twin(*values)
        obj.__class__ = cls
        return obj

    return make


_new_sip = _fast_constructor(Sip)


def _parse_sip(ptype: int, data: bytes) -> Sip:
    x, y, th, lv, rv, bat, sb, ctl, flg, comp, n = _SIP_FIXED.unpack_from(data, 0)
    end_sonar = 19 + 3 * n
    size = len(data)
    if end_sonar > size:
        raise P2osError(f"SIP announces {n} sonar readings but has {size - 19} bytes")
    sonar = tuple(_SONAR.iter_unpack(data[19:end_sonar])) if n else ()
    avail = size - end_sonar
    k = _SIP_TAIL_K[avail] if avail < len(_SIP_TAIL_K) else len(_SIP_OPTIONAL)
    tail: list[Any] | tuple[None, ...]
    if k > _BATTERY_X10:
        tail = list(_SIP_TAILS[k].unpack_from(data, end_sonar))
        tail[_BATTERY_X10] /= 10
        if k > _ROTVEL:
            tail[_ROTVEL] /= 10
        tail += _SIP_PAD[k:]
    elif k:
        tail = list(_SIP_TAILS[k].unpack_from(data, end_sonar)) + list(_SIP_PAD[k:])
    else:
        tail = _SIP_PAD
    return _new_sip(
        (ptype, x, y, th, lv, rv, bat / 10, sb, ctl, flg, comp * 2, sonar, *tail)
    )


def encode_sip(sip: Sip) -> bytes:
    """Frame a SIP; optional trailing fields are emitted up to the last one that is not None
    (earlier absent ones as 0)."""
    if sip.packet_type not in SIP_TYPES:
        raise P2osError(f"SIP packet type must be 0x32 or 0x33, got {sip.packet_type:#x}")
    try:
        out = bytearray((sip.packet_type,))
        out += _SIP_FIXED.pack(
            sip.x_raw & 0xFFFF,
            sip.y_raw & 0xFFFF,
            _to_i16(sip.th_raw),
            sip.left_vel_mm_s,
            sip.right_vel_mm_s,
            round(sip.battery_v * 10),
            sip.stall_bumpers,
            sip.control,
            sip.flags,
            round(sip.compass_deg / 2) & 0xFF,
            len(sip.sonar),
        )
        for number, range_mm in sip.sonar:
            out += _SONAR.pack(number, range_mm)
        values = [getattr(sip, name) for name, _, _ in _SIP_OPTIONAL]
        last = max((i for i, v in enumerate(values) if v is not None), default=-1)
        for i in range(last + 1):
            _name, _code, scale = _SIP_OPTIONAL[i]
            v = values[i] if values[i] is not None else 0
            out += _SIP_OPT_STRUCTS[i].pack(round(v / scale) if scale is not None else int(v))
    except struct.error as exc:
        raise P2osError(f"SIP field out of range: {exc}") from exc
    return frame(bytes(out))


def _to_i16(v: int) -> int:
    v = int(v) & 0xFFFF
    return v - 0x10000 if v & 0x8000 else v


# CONFIGpac 0x20 layout in ARIA's read order (ArRobotConfigPacketReader.cpp, [AC] in
# docs/references.md): (field name, kind).
_CONFIG_LAYOUT: tuple[tuple[str, str], ...] = (
    ("robot_type", "str"), ("subtype", "str"), ("serial_num", "str"), ("four_mots", "B"),
    ("rot_vel_top", "H"), ("trans_vel_top", "H"), ("rot_acc_top", "H"), ("trans_acc_top", "H"),
    ("pwm_max", "H"),
    ("name", "str"), ("sip_cycle_ms", "B"), ("host_baud", "B"), ("aux1_baud", "B"),
    ("has_gripper", "H"), ("front_sonar", "H"), ("rear_sonar", "B"), ("low_battery", "H"),
    ("rev_count", "H"), ("watchdog_ms", "H"), ("p2mpacs", "B"), ("stall_val", "H"),
    ("stall_count", "H"),
    ("joy_vel", "H"), ("joy_rot_vel", "H"), ("rot_vel_max", "H"), ("trans_vel_max", "H"),
    ("rot_accel", "H"), ("rot_decel", "H"), ("rot_kp", "H"), ("rot_kv", "H"), ("rot_ki", "H"),
    ("trans_accel", "H"), ("trans_decel", "H"), ("trans_kp", "H"), ("trans_kv", "H"),
    ("trans_ki", "H"),
    ("front_bumps", "B"), ("rear_bumps", "B"), ("charger", "B"), ("sonar_cycle_ms", "B"),
    ("auto_baud", "B"), ("gyro_type", "B"), ("drift_factor", "h"), ("aux2_baud", "B"),
    ("aux3_baud", "B"), ("ticks_mm", "H"), ("shutdown_volts", "H"), ("firmware_version", "str"),
    ("gyro_cw", "H"), ("gyro_ccw", "H"), ("kinematics_delay", "B"), ("lat_vel_top", "H"),
    ("lat_acc_top", "H"), ("lat_vel_max", "H"), ("lat_accel", "H"), ("lat_decel", "H"),
    ("powerbot_charge_threshold", "H"), ("pdb_port", "B"), ("gyro_rate_limit", "H"),
    ("high_temp_shutdown", "b"), ("power_bits", "H"), ("battery_type", "B"), ("soc_low", "H"),
    ("soc_shutdown", "H"), ("bootloader_version", "str"), ("config_flags", "I"),
    ("gyro_fw_version", "h"),
)
_CONFIG_STRUCTS = {k: struct.Struct("<" + k) for k in ("B", "b", "H", "h", "I")}


@dataclass(frozen=True, slots=True)
class ConfigPacket:
    """CONFIGpac 0x20: FLASH and working configuration (ARIA's read order). Velocities mm/s or °/s,
    accelerations mm/s² or °/s², low_battery/shutdown_volts in 0.1 V, drift_factor in 1/8192.

    Defaults are one factory P3-AT-SH's values. ``field_count`` is how many layout fields the
    packet carried (None = all); parsing fills absent fields with 0 / "".
    """

    robot_type: str = "Pioneer"
    subtype: str = "p3at-sh"
    serial_num: str = ""
    four_mots: int = 0
    rot_vel_top: int = 360
    trans_vel_top: int = 1500
    rot_acc_top: int = 300
    trans_acc_top: int = 2000
    pwm_max: int = 500
    name: str = ""
    sip_cycle_ms: int = 100
    host_baud: int = 0
    aux1_baud: int = 0
    has_gripper: int = 0
    front_sonar: int = 0
    rear_sonar: int = 0
    low_battery: int = 115
    rev_count: int = 32550
    watchdog_ms: int = 2000
    p2mpacs: int = 0
    stall_val: int = 300
    stall_count: int = 200
    joy_vel: int = 700
    joy_rot_vel: int = 100
    rot_vel_max: int = 100
    trans_vel_max: int = 750
    rot_accel: int = 100
    rot_decel: int = 100
    rot_kp: int = 40
    rot_kv: int = 20
    rot_ki: int = 0
    trans_accel: int = 300
    trans_decel: int = 300
    trans_kp: int = 40
    trans_kv: int = 30
    trans_ki: int = 0
    front_bumps: int = 0
    rear_bumps: int = 0
    charger: int = 0
    sonar_cycle_ms: int = 40
    auto_baud: int = 0
    gyro_type: int = 2
    drift_factor: int = 30
    aux2_baud: int = 0
    aux3_baud: int = 0
    ticks_mm: int = 164
    shutdown_volts: int = 105
    firmware_version: str = ""
    gyro_cw: int = 940
    gyro_ccw: int = 950
    kinematics_delay: int = 0
    lat_vel_top: int = 0
    lat_acc_top: int = 0
    lat_vel_max: int = 0
    lat_accel: int = 0
    lat_decel: int = 0
    powerbot_charge_threshold: int = 0
    pdb_port: int = 0
    gyro_rate_limit: int = 0
    high_temp_shutdown: int = 0
    power_bits: int = 0
    battery_type: int = 0
    soc_low: int = 0
    soc_shutdown: int = 0
    bootloader_version: str = ""
    config_flags: int = 0
    gyro_fw_version: int = 0
    field_count: int | None = field(default=None, compare=False)


if [f.name for f in fields(ConfigPacket)][:-1] != [n for n, _ in _CONFIG_LAYOUT]:
    raise TypeError("ConfigPacket fields and the CONFIGpac layout table disagree")


def _parse_config(data: bytes) -> ConfigPacket:
    values: dict[str, Any] = {}
    off, size, count = 0, len(data), 0
    for name, kind in _CONFIG_LAYOUT:
        if off >= size:
            values[name] = "" if kind == "str" else 0
            continue
        if kind == "str":
            nul = data.find(b"\x00", off)
            end = size if nul < 0 else nul
            values[name] = data[off:end].decode("latin-1")
            off = end + 1
            count += 1 if nul >= 0 else 0
        else:
            st = _CONFIG_STRUCTS[kind]
            if off + st.size > size:
                values[name] = 0
                off = size
                continue
            (values[name],) = st.unpack_from(data, off)
            off += st.size
            count += 1
    return ConfigPacket(**values, field_count=count)


def encode_config(cfg: ConfigPacket) -> bytes:
    """Frame a CONFIGpac with the first ``cfg.field_count`` layout fields (all when None)."""
    n = len(_CONFIG_LAYOUT) if cfg.field_count is None else cfg.field_count
    out = bytearray((CONFIG_TYPE,))
    try:
        for name, kind in _CONFIG_LAYOUT[:n]:
            v = getattr(cfg, name)
            if kind == "str":
                raw = str(v).encode("latin-1")
                if b"\x00" in raw:
                    raise P2osError(f"CONFIGpac string {name} contains a NUL byte")
                out += raw + b"\x00"
            else:
                out += _CONFIG_STRUCTS[kind].pack(int(v))
    except struct.error as exc:
        raise P2osError(f"CONFIGpac field out of range: {exc}") from exc
    return frame(bytes(out))


@dataclass(frozen=True, slots=True)
class EncoderPacket:
    """ENCODERpac 0x90: accumulated raw encoder ticks (int32) of the left and right wheels."""

    left_ticks: int
    right_ticks: int


_ENCODER = struct.Struct("<ii")


def encode_encoder(left_ticks: int, right_ticks: int) -> bytes:
    """Frame an ENCODERpac; tick counts wrap as int32 like the controller's counters."""
    return frame(bytes((ENCODER_TYPE,)) + _ENCODER.pack(_to_i32(left_ticks), _to_i32(right_ticks)))


def _to_i32(v: int) -> int:
    v = int(v) & 0xFFFFFFFF
    return v - 0x100000000 if v & 0x80000000 else v


@dataclass(frozen=True, slots=True)
class GyroPacket:
    """GYROpac 0x98: (rate_raw 10-bit ADC, ≈512 at rest, above = CW; temperature_raw) readings."""

    readings: tuple[tuple[int, int], ...]


_GYRO_READING = struct.Struct("<HB")


def encode_gyro(readings: Sequence[tuple[int, int]]) -> bytes:
    """Frame a GYROpac: count u8, then count × (rate u16 LE, temperature u8)."""
    if len(readings) > 80:
        raise P2osError(f"GYROpac holds at most 80 readings, got {len(readings)}")
    out = bytearray((GYRO_TYPE, len(readings)))
    try:
        for rate, temp in readings:
            out += _GYRO_READING.pack(int(rate), int(temp))
    except struct.error as exc:
        raise P2osError(f"GYROpac reading out of range (rate u16, temperature u8): {exc}") from exc
    return frame(bytes(out))


def _parse_gyro(data: bytes) -> GyroPacket:
    n = data[0]
    if 1 + 3 * n > len(data):
        raise P2osError(f"GYROpac announces {n} readings but has {len(data) - 1} bytes")
    return GyroPacket(tuple(_GYRO_READING.iter_unpack(data[1 : 1 + 3 * n])))


@dataclass(frozen=True, slots=True)
class SimStatPacket:
    """SIMSTAT 0x62 (MobileSim/AMRISim): status flags, intervals (ms) and the simulator's true
    pose (mm, mm, mm, degrees); optional GPS (deg, m, DOP) and odometry error fields."""

    flags: int
    sim_interval_ms: int
    real_interval_ms: int
    last_interval_ms: int
    true_x_mm: int
    true_y_mm: int
    true_z_mm: int
    true_th_deg: int
    latitude_deg: float | None = None
    longitude_deg: float | None = None
    altitude_m: float | None = None
    gps_dop: float | None = None
    odom_error_x: float | None = None
    odom_error_y: float | None = None
    odom_error_th: float | None = None


_SIMSTAT_FIXED = struct.Struct("<IHHHiiii")
# Optional SIMSTAT fields after the true pose: (name, scale: wire int = value × scale).
_SIMSTAT_OPTIONAL: tuple[tuple[str, float], ...] = (
    ("latitude_deg", 1e7),
    ("longitude_deg", 1e7),
    ("altitude_m", 100.0),
    ("gps_dop", 100.0),
    ("odom_error_x", 1e7),
    ("odom_error_y", 1e7),
    ("odom_error_th", 1e7),
)
_I32 = struct.Struct("<i")


def _parse_simstat(data: bytes) -> SimStatPacket:
    off = 0
    for _ in range(2):  # two legacy NUL-terminated strings
        nul = data.find(b"\x00", off)
        if nul < 0:
            raise P2osError("SIMSTAT lacks its two leading strings")
        off = nul + 1
    fixed = _SIMSTAT_FIXED.unpack_from(data, off)
    off += _SIMSTAT_FIXED.size
    opt: dict[str, Any] = {}
    for name, scale in _SIMSTAT_OPTIONAL:
        if off + 4 > len(data):
            break
        (v,) = _I32.unpack_from(data, off)
        off += 4
        opt[name] = v / scale
    return SimStatPacket(*fixed, **opt)


def encode_simstat(p: SimStatPacket) -> bytes:
    """Frame a SIMSTAT; optional fields emitted up to the last one that is not None."""
    out = bytearray((SIMSTAT_TYPE, 0, 0))
    try:
        out += _SIMSTAT_FIXED.pack(
            p.flags, p.sim_interval_ms, p.real_interval_ms, p.last_interval_ms,
            p.true_x_mm, p.true_y_mm, p.true_z_mm, p.true_th_deg,
        )
        values = [getattr(p, name) for name, _ in _SIMSTAT_OPTIONAL]
        last = max((i for i, v in enumerate(values) if v is not None), default=-1)
        for i in range(last + 1):
            v = values[i] if values[i] is not None else 0.0
            out += _I32.pack(round(v * _SIMSTAT_OPTIONAL[i][1]))
    except struct.error as exc:
        raise P2osError(f"SIMSTAT field out of range: {exc}") from exc
    return frame(bytes(out))


@dataclass(frozen=True, slots=True)
class UnknownPacket:
    """A server packet of a type this codec does not interpret (or malformed), kept raw."""

    packet_type: int
    data: bytes


ServerPacket = (
    SyncReply | Sip | ConfigPacket | EncoderPacket | GyroPacket | SimStatPacket | UnknownPacket
)


def encode_sync_reply(
    sync: int, name: str = "", robot_class: str = "Pioneer", subclass: str = "p3at"
) -> bytes:
    """SYNC0/SYNC1 -> the echo frame; SYNC2 -> type 2 with name, class, subclass (NUL-ended)."""
    if sync in (0, 1):
        return frame(bytes((sync,)))
    if sync != 2:
        raise P2osError(f"sync number must be 0, 1 or 2, got {sync}")
    parts = [s.encode("latin-1") for s in (name, robot_class, subclass)]
    if any(b"\x00" in p for p in parts):
        raise P2osError("SYNC2 reply strings must not contain NUL")
    return frame(b"\x02" + b"".join(p + b"\x00" for p in parts))


def _parse_sync(ptype: int, data: bytes) -> SyncReply:
    if ptype != 2 or not data:
        return SyncReply(ptype)
    parts = data.split(b"\x00")
    strs: list[str | None] = [p.decode("latin-1") for p in parts[:3]]
    strs += [None] * (3 - len(strs))
    return SyncReply(2, strs[0], strs[1], strs[2])


def parse_server_packet(body: bytes) -> ServerPacket:
    """Decode a server packet body (type byte + data). Malformed known types -> UnknownPacket."""
    if not body:
        raise P2osError("empty P2OS packet body")
    ptype = body[0]
    data = bytes(body[1:])
    try:
        if ptype in SIP_TYPES:
            return _parse_sip(ptype, data)
        if ptype in (0, 1, 2):
            return _parse_sync(ptype, data)
        if ptype == CONFIG_TYPE:
            return _parse_config(data)
        if ptype == ENCODER_TYPE:
            return EncoderPacket(*_ENCODER.unpack_from(data))
        if ptype == GYRO_TYPE:
            return _parse_gyro(data)
        if ptype == SIMSTAT_TYPE:
            return _parse_simstat(data)
    except (struct.error, P2osError, IndexError):
        pass
    return UnknownPacket(ptype, data)


# ----------------------------------------------------------------------------- framing decoder


@dataclass
class FrameStats:
    """Counters of a FrameDecoder: frames delivered and what was dropped."""

    frames: int = 0
    bad_checksum: int = 0
    bad_count: int = 0
    garbage_bytes: int = 0
    timeouts: int = 0
    malformed: int = 0


_HEADER = b"\xfa\xfb"


class FrameDecoder:
    """Incremental P2OS framing with resync (docs/guide/real-pioneer.md, USB-serial adapters): feed
    any chunking, get checksum-verified bodies. A bad checksum or count resumes the search at the
    byte after the failed 0xFA; a partial frame stalled longer than ``inter_byte_timeout_s`` (when
    feed gets ``now_s``) is discarded."""

    def __init__(self, *, inter_byte_timeout_s: float = 0.1, max_count: int = 255) -> None:
        if not 3 <= max_count <= 255:
            raise P2osError(f"max_count must be 3..255, got {max_count}")
        self.inter_byte_timeout_s = inter_byte_timeout_s
        self.max_count = max_count
        self.stats = FrameStats()
        self._buf = b""
        self._last_rx_s: float | None = None

    @property
    def pending_bytes(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buf)

    def feed(self, data: bytes, now_s: float | None = None) -> list[bytes]:
        """Add received bytes (``now_s``: receive time in seconds, for the inter-byte timeout)
        and return the complete, checksum-verified bodies (type/command byte + data)."""
        buf = self._buf
        stats = self.stats
        if now_s is not None:
            if (
                buf
                and self._last_rx_s is not None
                and now_s - self._last_rx_s > self.inter_byte_timeout_s
            ):
                stats.timeouts += 1
                stats.garbage_bytes += 1
                buf = buf[1:]  # drop the stale 0xFA; the rest is rescanned
            if data:
                self._last_rx_s = now_s
        work = buf + bytes(data) if buf else bytes(data)
        n = len(work)
        if n == 0:
            self._buf = b""
            return []
        out: list[bytes] = []
        pos = 0
        max_count = self.max_count
        find = work.find
        while True:
            i = find(_HEADER, pos)
            if i < 0:
                keep = n - 1 if work[n - 1] == 0xFA else n
                if keep > pos:
                    stats.garbage_bytes += keep - pos
                    pos = keep
                break
            if i > pos:
                stats.garbage_bytes += i - pos
            if i + 3 > n:
                pos = i
                break
            count = work[i + 2]
            if count < 3 or count > max_count:
                stats.bad_count += 1
                stats.garbage_bytes += 1
                pos = i + 1
                continue
            end = i + 3 + count
            if end > n:
                pos = i
                break
            body = work[i + 3 : end - 2]
            if checksum(body) != (work[end - 2] << 8 | work[end - 1]):
                stats.bad_checksum += 1
                stats.garbage_bytes += 1
                pos = i + 1
                continue
            out.append(body)
            pos = end
        self._buf = work[pos:] if pos < n else b""
        if out:
            stats.frames += len(out)
        return out

    def reset(self) -> None:
        """Forget any partial frame (counters are kept)."""
        self._buf = b""
        self._last_rx_s = None


class ServerPacketDecoder:
    """Client side: FrameDecoder + parse_server_packet."""

    def __init__(self, *, inter_byte_timeout_s: float = 0.1, max_count: int = 255) -> None:
        self.frames = FrameDecoder(inter_byte_timeout_s=inter_byte_timeout_s, max_count=max_count)

    @property
    def stats(self) -> FrameStats:
        return self.frames.stats

    def feed(self, data: bytes, now_s: float | None = None) -> list[ServerPacket]:
        out: list[ServerPacket] = []
        for body in self.frames.feed(data, now_s):
            pkt = parse_server_packet(body)
            if isinstance(pkt, UnknownPacket) and body[0] in _KNOWN_TYPES:
                self.frames.stats.malformed += 1
            out.append(pkt)
        return out


_KNOWN_TYPES = frozenset((0, 1, 2, *SIP_TYPES, CONFIG_TYPE, ENCODER_TYPE, GYRO_TYPE, SIMSTAT_TYPE))


class CommandDecoder:
    """Simulator side: FrameDecoder(max_count=249) + parse_command."""

    def __init__(self, *, inter_byte_timeout_s: float = 0.1, max_count: int = 249) -> None:
        self.frames = FrameDecoder(inter_byte_timeout_s=inter_byte_timeout_s, max_count=max_count)

    @property
    def stats(self) -> FrameStats:
        return self.frames.stats

    def feed(self, data: bytes, now_s: float | None = None) -> list[CommandPacket]:
        return [parse_command(body) for body in self.frames.feed(data, now_s)]


# ----------------------------------------------------------------------------- units


def unwrap_delta_15bit(prev_raw: int, raw: int) -> int:
    """ARIA's per-SIP position step in robot units: both words masked to 15 bits, the difference
    folded by ±0x8000 when beyond ±0x1000. A result with |d| >= 0x1000 is a discontinuity."""
    d = (raw & 0x7FFF) - (prev_raw & 0x7FFF)
    if d > 0x1000:
        d -= 0x8000
    elif d < -0x1000:
        d += 0x8000
    return d


def th_raw_to_deg(th_raw: int) -> float:
    """THPOS (2π/4096 rad units, any int) to degrees in (−180, 180]."""
    t = int(th_raw) % 4096
    if t > 2048:
        t -= 4096
    return t * 360.0 / 4096


def deg_to_th_raw(heading_deg: float) -> int:
    """Degrees to THPOS units (2π/4096 rad), normalised to (−2048, 2048]."""
    t = round(heading_deg * 4096 / 360.0) % 4096
    return t - 4096 if t > 2048 else t


def with_field_count(cfg: ConfigPacket, field_count: int | None) -> ConfigPacket:
    """A copy of ``cfg`` that encodes only its first ``field_count`` fields."""
    return replace(cfg, field_count=field_count)
