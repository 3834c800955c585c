"""Campaign files: the YAML schema, its validation, and the parsed `CampaignSpec`.

Every key carries its unit in its name (`speed_m_s`, `height_m`, `angles_deg`); a key that is
unknown, or a value of the wrong type or out of range, raises `SpecError` whose message names
the file, the line and the field and says what was expected. Positions are metres in the floor
plan's frame, headings degrees counter-clockwise from +x.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from daq.errors import ConfigError
from daq.floorplan import FloorPlan, FloorPlanError
from daq.yamlsafe import YamlError, compose_yaml, read_yaml_text

SPEED_OF_LIGHT_M_S = 299_792_458.0
ROLES = ("rx", "tx")
ANTENNA_TYPES = ("omni", "grid", "patch", "dipole")
RSSI_SOURCES = ("serial", "iw", "procfs", "nl80211", "radiotap", "sim")
MEASUREMENT_MODES = ("continuous", "stop")
PLAN_KINDS = ("survey", "sweep", "random")
AGENT_URL_SCHEMES = ("mavlink+udp://", "mavlink+tcp://")
PERIMETER_SIDES = ("south", "east", "north", "west")


class SpecError(ConfigError, ValueError):
    """An invalid campaign file; the message is `file:line: field: what was expected`."""


# ---- locating fields: YAML node marks -------------------------------------------------------
Path_ = tuple[str | int, ...]


def _marks(node: yaml.Node, path: Path_ = ()) -> dict[Path_, int]:
    """1-based line of every mapping key / sequence item, by path."""
    out: dict[Path_, int] = {path: node.start_mark.line + 1}
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            key = key_node.value
            out[path + (key,)] = key_node.start_mark.line + 1
            for sub, line in _marks(value_node, path + (key,)).items():
                if sub != path + (key,):
                    out[sub] = line
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            out.update(_marks(item, path + (i,)))
    return out


def field_name(path: Path_) -> str:
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text or "(top level)"


@dataclass
class _Ctx:
    source: str
    marks: dict[Path_, int]

    def line(self, path: Path_) -> int:
        while path and path not in self.marks:
            path = path[:-1]
        return self.marks.get(path, 1)

    def error(self, path: Path_, message: str) -> SpecError:
        return SpecError(f"{self.source}:{self.line(path)}: {field_name(path)}: {message}")

    # typed getters ----------------------------------------------------------------------
    def mapping(self, value: Any, path: Path_, allowed: dict[str, bool]) -> dict[str, Any]:
        """A mapping whose keys are in `allowed` (name -> required)."""
        if not isinstance(value, dict):
            raise self.error(path, f"expected a mapping, got {_describe(value)}")
        for key in value:
            if key not in allowed:
                hint = difflib.get_close_matches(str(key), list(allowed), n=1, cutoff=0.5)
                unit = " (units are part of key names)" if hint else ""
                did = f"; did you mean {hint[0]!r}{unit}?" if hint else ""
                raise self.error(path + (str(key),),
                                 f"unknown key{did} expected one of {sorted(allowed)}")
        for key, required in allowed.items():
            if required and key not in value:
                raise self.error(path, f"missing required key {key!r}")
        return value

    def number(self, value: Any, path: Path_, *, unit: str, min_value: float | None = None,
               max_value: float | None = None, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(path, f"expected a number in {unit}, got {_describe(value)}"
                             + (" (write the number only; the unit is in the key name)"
                                if isinstance(value, str) else ""))
        number = float(value)
        if not math.isfinite(number):
            raise self.error(path, f"expected a finite number in {unit}, got {value!r}")
        if positive and number <= 0:
            raise self.error(path, f"must be > 0 {unit}, got {value!r}")
        if min_value is not None and number < min_value:
            raise self.error(path, f"must be >= {min_value:g} {unit}, got {value!r}")
        if max_value is not None and number > max_value:
            raise self.error(path, f"must be <= {max_value:g} {unit}, got {value!r}")
        return number

    def integer(self, value: Any, path: Path_, *, min_value: int = 0) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(path, f"expected an integer, got {_describe(value)}")
        if value < min_value:
            raise self.error(path, f"must be >= {min_value}, got {value}")
        return value

    def string(self, value: Any, path: Path_, *, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(value, str) or not value:
            raise self.error(path, f"expected a non-empty string, got {_describe(value)}")
        if choices is not None and value not in choices:
            raise self.error(path, f"expected one of {list(choices)}, got {value!r}")
        return value

    def point(self, value: Any, path: Path_) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            raise self.error(path, f"expected [x_m, y_m], got {_describe(value)}")
        return (self.number(value[0], path + (0,), unit="m"),
                self.number(value[1], path + (1,), unit="m"))

    def points(self, value: Any, path: Path_, *, min_points: int) -> list[tuple[float, float]]:
        if not isinstance(value, list) or len(value) < min_points:
            raise self.error(path, f"expected a list of at least {min_points} [x_m, y_m] points, "
                             f"got {_describe(value)}")
        return [self.point(v, path + (i,)) for i, v in enumerate(value)]

    def rect(self, value: Any, path: Path_) -> tuple[float, float, float, float]:
        if not isinstance(value, list) or len(value) != 4:
            raise self.error(path, f"expected [xmin_m, ymin_m, xmax_m, ymax_m], "
                             f"got {_describe(value)}")
        x0, y0, x1, y1 = (self.number(v, path + (i,), unit="m") for i, v in enumerate(value))
        if not (x1 > x0 and y1 > y0):
            raise self.error(path, f"expected xmax > xmin and ymax > ymin, got {value!r}")
        return x0, y0, x1, y1


def _describe(value: Any) -> str:
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if value is None:
        return "nothing (null)"
    return f"{type(value).__name__} {value!r}"


# ---- the parsed campaign ----------------------------------------------------------------
@dataclass(frozen=True)
class AntennaSpec:
    """An antenna: type, gain (dBi), horizontal half-power beam width (degrees), height (m)."""

    type: str = "omni"
    gain_dbi: float = 2.0
    beamwidth_deg: float = 360.0
    height_m: float = 0.27


@dataclass(frozen=True)
class ServoSpec:
    """The antenna servo: its URL, the angle range it reaches (degrees) and the mounting yaw
    (degrees CCW from the robot's forward axis to the antenna boresight at servo angle 0)."""

    url: str | None
    min_deg: float = -60.0
    max_deg: float = 60.0
    mount_yaw_deg: float = 0.0


@dataclass(frozen=True)
class RobotSpec:
    """One robot: role, device URLs, antenna, start pose (m, m, degrees), calibration file."""

    name: str
    role: str
    base_url: str | None
    rssi_url: str | None
    rssi_source: str
    antenna: AntennaSpec
    servo: ServoSpec | None
    start_xy_m: tuple[float, float]
    start_heading_deg: float
    calibration: str | None = None
    agent_key_file: str | None = None  # with a mavlink+udp:// or mavlink+tcp:// base URL


@dataclass(frozen=True)
class TransmitterSpec:
    """A fixed transmitter (access point) at `position_m`, antenna at `antenna.height_m`."""

    id: str
    position_m: tuple[float, float]
    antenna: AntennaSpec
    tx_power_dbm: float = 20.0


@dataclass(frozen=True)
class MeasurementSpec:
    """How to measure: `continuous` while moving at `spacing_wavelengths`, or `stop` and dwell."""

    mode: str = "continuous"
    spacing_wavelengths: float = 0.25
    sample_rate_hz: float = 20.0
    packets_per_stop: int = 10
    dwell_s: float = 1.0


@dataclass(frozen=True)
class SuspenderSpec:
    """When to pause on its own: battery below `low_battery_v` (resume above `resume_battery_v`),
    a device silent for `link_timeout_s`; abort if a suspension lasts `max_suspend_s`."""

    low_battery_v: float = 11.0
    resume_battery_v: float = 11.5
    link_timeout_s: float = 3.0
    max_suspend_s: float = 30.0


@dataclass(frozen=True)
class Route:
    name: str
    points_m: tuple[tuple[float, float], ...]

    @property
    def length_m(self) -> float:
        return sum(math.dist(a, b) for a, b in zip(self.points_m, self.points_m[1:], strict=False))


@dataclass(frozen=True)
class SurveyPlan:
    """The RX robot drives each named route at `speed_m_s`."""

    kind = "survey"
    routes: tuple[Route, ...]
    speed_m_s: float = 0.3


@dataclass(frozen=True)
class SweepPlan:
    """Both robots on parallel lines either side of `structure_m`, for each angle θ in
    `angles_deg` (direction of the TX→RX link), stepping `step_m`, `standoff_m` clear of it."""

    kind = "sweep"
    structure_m: tuple[float, float, float, float]
    angles_deg: tuple[float, ...]
    step_m: float
    standoff_m: float
    speed_m_s: float = 0.3


@dataclass(frozen=True)
class RandomPlan:
    """`pairs` TX/RX positions on the perimeter of `perimeter_m` (never on the same side),
    avoiding `forbidden_m` segments, drawn with `seed`; `margin_m` keeps clear of corners."""

    kind = "random"
    perimeter_m: tuple[float, float, float, float]
    pairs: int
    seed: int
    forbidden_m: tuple[tuple[tuple[float, float], tuple[float, float]], ...] = ()
    margin_m: float = 0.3
    speed_m_s: float = 0.3


Plan = SurveyPlan | SweepPlan | RandomPlan


@dataclass(frozen=True)
class SimSpec:
    """Simulation settings for `--sim`: seed and channel-model parameters."""

    seed: int = 0
    channel: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign file."""

    name: str
    source: str
    yaml_text: str
    description: str
    frequency_mhz: float
    floor_plan: FloorPlan | None
    transmitter: TransmitterSpec | None
    robots: dict[str, RobotSpec]
    measurement: MeasurementSpec
    suspenders: SuspenderSpec
    plan: Plan
    sim: SimSpec
    lines: dict[Path_, int] = field(default_factory=dict, repr=False)

    def error(self, path: Path_, message: str) -> SpecError:
        """A `SpecError` located at field `path` of this campaign file."""
        return _Ctx(self.source, self.lines).error(path, message)

    @property
    def wavelength_m(self) -> float:
        return SPEED_OF_LIGHT_M_S / (self.frequency_mhz * 1e6)

    @property
    def spacing_m(self) -> float:
        """Target sample spacing along a path (metres)."""
        return self.measurement.spacing_wavelengths * self.wavelength_m

    def robots_with_role(self, role: str) -> list[RobotSpec]:
        return [r for r in self.robots.values() if r.role == role]

    @property
    def rx_robot(self) -> RobotSpec:
        return self.robots_with_role("rx")[0]

    @property
    def tx_robot(self) -> RobotSpec | None:
        tx = self.robots_with_role("tx")
        return tx[0] if tx else None


# ---- parsing ------------------------------------------------------------------------------
_TOP = {"campaign": True, "description": False, "frequency_mhz": False, "floor_plan": False,
        "floor_plan_file": False, "transmitter": False, "robots": True, "measurement": False,
        "suspenders": False, "plan": True, "sim": False}


def load_campaign(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign file."""
    path = Path(path)
    try:
        text = read_yaml_text(path, what="the campaign file")
    except YamlError as exc:
        raise SpecError(str(exc)) from None
    return parse_campaign(text, source=str(path), base_dir=path.parent)


def parse_campaign(text: str, *, source: str = "<campaign>",
                   base_dir: str | Path | None = None) -> CampaignSpec:
    """Validate campaign YAML `text`; `base_dir` resolves relative file names in it."""
    try:
        data, node = compose_yaml(text, source=source)
    except YamlError as exc:
        raise SpecError(str(exc)) from None
    if node is None:
        raise SpecError(f"{source}:1: the campaign file is empty")
    ctx = _Ctx(source, _marks(node))
    top = ctx.mapping(data, (), _TOP)
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    name = ctx.string(top["campaign"], ("campaign",))
    frequency = ctx.number(top.get("frequency_mhz", 2437.0), ("frequency_mhz",), unit="MHz",
                           min_value=1.0, max_value=100_000.0)
    floor_plan = _floor_plan(ctx, top, base)
    transmitter = (_transmitter(ctx, top["transmitter"], ("transmitter",))
                   if "transmitter" in top else None)
    robots = _robots(ctx, top["robots"], ("robots",), base)
    measurement = _measurement(ctx, top.get("measurement", {}), ("measurement",))
    suspenders = _suspenders(ctx, top.get("suspenders", {}), ("suspenders",))
    plan = _plan(ctx, top["plan"], ("plan",))
    sim = _sim(ctx, top.get("sim", {}), ("sim",))
    spec = CampaignSpec(name=name, source=source, yaml_text=text,
                        description=str(top.get("description", "")), frequency_mhz=frequency,
                        floor_plan=floor_plan, transmitter=transmitter, robots=robots,
                        measurement=measurement, suspenders=suspenders, plan=plan, sim=sim,
                        lines=ctx.marks)
    _check_roles(ctx, spec)
    _check_geometry(ctx, spec)
    return spec


def _floor_plan(ctx: _Ctx, top: dict[str, Any], base: Path) -> FloorPlan | None:
    if "floor_plan" in top and "floor_plan_file" in top:
        raise ctx.error(("floor_plan_file",), "give either floor_plan or floor_plan_file, not both")
    try:
        if "floor_plan" in top:
            ctx.mapping(top["floor_plan"], ("floor_plan",), {
                "name": False, "bounds_m": True, "walls": False, "obstacles": False,
                "decay_grid": False})
            return FloorPlan.from_mapping(top["floor_plan"], source=f"{ctx.source}:"
                                          f"{ctx.line(('floor_plan',))}: floor_plan",
                                          base_dir=base)
        if "floor_plan_file" in top:
            file = base / ctx.string(top["floor_plan_file"], ("floor_plan_file",))
            return FloorPlan.from_yaml(file)
    except FloorPlanError as exc:
        raise SpecError(str(exc)) from exc
    return None


def _antenna(ctx: _Ctx, value: Any, path: Path_, default_height_m: float) -> AntennaSpec:
    m = ctx.mapping(value, path, {"type": False, "gain_dbi": False, "beamwidth_deg": False,
                                  "height_m": False})
    kind = ctx.string(m.get("type", "omni"), path + ("type",), choices=ANTENNA_TYPES)
    default_beam = 360.0 if kind in ("omni", "dipole") else 21.0
    return AntennaSpec(
        type=kind,
        gain_dbi=ctx.number(m.get("gain_dbi", 2.0 if kind == "omni" else 15.0),
                            path + ("gain_dbi",), unit="dBi", min_value=-20, max_value=40),
        beamwidth_deg=ctx.number(m.get("beamwidth_deg", default_beam), path + ("beamwidth_deg",),
                                 unit="degrees", positive=True, max_value=360),
        height_m=ctx.number(m.get("height_m", default_height_m), path + ("height_m",), unit="m",
                            min_value=0.0, max_value=20.0),
    )


def _transmitter(ctx: _Ctx, value: Any, path: Path_) -> TransmitterSpec:
    m = ctx.mapping(value, path, {"id": False, "position_m": True, "antenna": False,
                                  "tx_power_dbm": False})
    return TransmitterSpec(
        id=ctx.string(m.get("id", "tx"), path + ("id",)),
        position_m=ctx.point(m["position_m"], path + ("position_m",)),
        antenna=_antenna(ctx, m.get("antenna", {}), path + ("antenna",), 1.5),
        tx_power_dbm=ctx.number(m.get("tx_power_dbm", 20.0), path + ("tx_power_dbm",),
                                unit="dBm", min_value=-30, max_value=40),
    )


def _robots(ctx: _Ctx, value: Any, path: Path_, base: Path) -> dict[str, RobotSpec]:
    if not isinstance(value, dict) or not value:
        raise ctx.error(path, f"expected a mapping of robot name -> robot, got {_describe(value)}")
    robots = {}
    for name, item in value.items():
        p = path + (str(name),)
        m = ctx.mapping(item, p, {"role": True, "base": False, "servo": False, "rssi": False,
                                  "antenna": False, "start_pose": False, "calibration": False})
        role = ctx.string(m["role"], p + ("role",), choices=ROLES)
        base_url = None
        agent_key_file = None
        if "base" in m:
            b = ctx.mapping(m["base"], p + ("base",), {"url": True, "key_file": False})
            base_url = ctx.string(b["url"], p + ("base", "url"))
            is_agent = base_url.startswith(AGENT_URL_SCHEMES)
            if "key_file" in b:
                if not is_agent:
                    raise ctx.error(p + ("base", "key_file"), "a key file goes with an agent URL "
                                    "(mavlink+udp://HOST:PORT or mavlink+tcp://HOST:PORT)")
                agent_key_file = str(base / ctx.string(b["key_file"], p + ("base", "key_file")))
            elif is_agent:
                raise ctx.error(p + ("base",), "an agent URL needs key_file: the MAVLink 2 "
                                "signing key shared with the robot's agent")
        calibration = None
        if "calibration" in m:
            calibration = str(base / ctx.string(m["calibration"], p + ("calibration",)))
        servo = None
        if "servo" in m:
            servo = _servo(ctx, m["servo"], p + ("servo",), calibration)
        rssi_url, rssi_source = None, "sim"
        if "rssi" in m:
            r = ctx.mapping(m["rssi"], p + ("rssi",), {"url": False, "source": False})
            rssi_source = ctx.string(r.get("source", "serial"), p + ("rssi", "source"),
                                     choices=RSSI_SOURCES)
            rssi_url = ctx.string(r["url"], p + ("rssi", "url")) if "url" in r else None
        start_xy, start_heading = (0.0, 0.0), 0.0
        if "start_pose" in m:
            sp = ctx.mapping(m["start_pose"], p + ("start_pose",),
                             {"x_m": True, "y_m": True, "heading_deg": False})
            start_xy = (ctx.number(sp["x_m"], p + ("start_pose", "x_m"), unit="m"),
                        ctx.number(sp["y_m"], p + ("start_pose", "y_m"), unit="m"))
            start_heading = ctx.number(sp.get("heading_deg", 0.0),
                                       p + ("start_pose", "heading_deg"), unit="degrees",
                                       min_value=-360, max_value=360)
        robots[str(name)] = RobotSpec(
            name=str(name), role=role, base_url=base_url, rssi_url=rssi_url,
            rssi_source=rssi_source,
            antenna=_antenna(ctx, m.get("antenna", {}), p + ("antenna",), 0.27),
            servo=servo, start_xy_m=start_xy, start_heading_deg=start_heading,
            calibration=calibration, agent_key_file=agent_key_file)
    return robots


def _calibrated_span(ctx: _Ctx, calibration: str | None, path: Path_
                     ) -> tuple[float, float] | None:
    """The angle span of the servo table in a robot's calibration file, if it has one; a
    `servo:` section the driver would reject is an error here, with the file and the reason."""
    if calibration is None:
        return None
    from daq.devices.servo import CalibrationError, NoServoSection, ServoCalibration

    try:
        return ServoCalibration.load(calibration).span_deg
    except NoServoSection:
        return None
    except CalibrationError as exc:
        raise ctx.error(path, f"unusable servo calibration: {exc}") from None


def _servo(ctx: _Ctx, value: Any, p: Path_, calibration: str | None) -> ServoSpec:
    s = ctx.mapping(value, p, {"url": False, "min_deg": False, "max_deg": False,
                               "mount_yaw_deg": False})
    span = _calibrated_span(ctx, calibration, p)
    lo_default, hi_default = span if span is not None else (-60.0, 60.0)
    servo = ServoSpec(
        url=ctx.string(s["url"], p + ("url",)) if "url" in s else None,
        min_deg=ctx.number(s.get("min_deg", lo_default), p + ("min_deg",), unit="degrees",
                           min_value=-180, max_value=180),
        max_deg=ctx.number(s.get("max_deg", hi_default), p + ("max_deg",), unit="degrees",
                           min_value=-180, max_value=180),
        mount_yaw_deg=ctx.number(s.get("mount_yaw_deg", 0.0), p + ("mount_yaw_deg",),
                                 unit="degrees", min_value=-180, max_value=180),
    )
    if servo.max_deg <= servo.min_deg:
        raise ctx.error(p + ("max_deg",), "must be greater than min_deg")
    if span is not None:
        for key, angle in (("min_deg", servo.min_deg), ("max_deg", servo.max_deg)):
            if not span[0] - 1e-9 <= angle <= span[1] + 1e-9:
                raise ctx.error(p + (key,), f"{angle:g} degrees is beyond what the servo "
                                f"reaches: {span[0]:g}..{span[1]:g} degrees per its calibration "
                                f"{calibration}")
    return servo


def _measurement(ctx: _Ctx, value: Any, path: Path_) -> MeasurementSpec:
    m = ctx.mapping(value, path, {"mode": False, "spacing_wavelengths": False,
                                  "sample_rate_hz": False, "packets_per_stop": False,
                                  "dwell_s": False})
    return MeasurementSpec(
        mode=ctx.string(m.get("mode", "continuous"), path + ("mode",), choices=MEASUREMENT_MODES),
        spacing_wavelengths=ctx.number(m.get("spacing_wavelengths", 0.25),
                                       path + ("spacing_wavelengths",), unit="wavelengths",
                                       positive=True, max_value=1000),
        sample_rate_hz=ctx.number(m.get("sample_rate_hz", 20.0), path + ("sample_rate_hz",),
                                  unit="Hz", positive=True, max_value=10_000),
        packets_per_stop=ctx.integer(m.get("packets_per_stop", 10), path + ("packets_per_stop",),
                                     min_value=1),
        dwell_s=ctx.number(m.get("dwell_s", 1.0), path + ("dwell_s",), unit="s", min_value=0,
                           max_value=3600),
    )


def _suspenders(ctx: _Ctx, value: Any, path: Path_) -> SuspenderSpec:
    m = ctx.mapping(value, path, {"low_battery_v": False, "resume_battery_v": False,
                                  "link_timeout_s": False, "max_suspend_s": False})
    low = ctx.number(m.get("low_battery_v", 11.0), path + ("low_battery_v",), unit="V",
                     min_value=0, max_value=60)
    resume = ctx.number(m.get("resume_battery_v", max(low, 11.5)), path + ("resume_battery_v",),
                        unit="V", min_value=low, max_value=60)
    return SuspenderSpec(
        low_battery_v=low, resume_battery_v=resume,
        link_timeout_s=ctx.number(m.get("link_timeout_s", 3.0), path + ("link_timeout_s",),
                                  unit="s", positive=True, max_value=600),
        max_suspend_s=ctx.number(m.get("max_suspend_s", 30.0), path + ("max_suspend_s",),
                                 unit="s", positive=True, max_value=86_400),
    )


def _plan(ctx: _Ctx, value: Any, path: Path_) -> Plan:
    if not isinstance(value, dict):
        raise ctx.error(path, f"expected a mapping with kind: {'|'.join(PLAN_KINDS)}, "
                        f"got {_describe(value)}")
    kind = ctx.string(value.get("kind"), path + ("kind",), choices=PLAN_KINDS)
    speed_key = {"speed_m_s": False}
    if kind == "survey":
        m = ctx.mapping(value, path, {"kind": True, "routes": True, **speed_key})
        routes_value = m["routes"]
        if not isinstance(routes_value, list) or not routes_value:
            raise ctx.error(path + ("routes",), "expected a non-empty list of routes")
        routes, names = [], set()
        for i, r in enumerate(routes_value):
            rp = path + ("routes", i)
            rm = ctx.mapping(r, rp, {"name": True, "points_m": True})
            rname = ctx.string(rm["name"], rp + ("name",))
            if rname in names:
                raise ctx.error(rp + ("name",), f"route name {rname!r} is used twice; "
                                "names must be unique (they make the step ids)")
            names.add(rname)
            pts = ctx.points(rm["points_m"], rp + ("points_m",), min_points=2)
            for j, (a, b) in enumerate(zip(pts, pts[1:], strict=False)):
                if math.dist(a, b) < 1e-6:
                    raise ctx.error(rp + ("points_m", j + 1), "repeats the previous point")
            routes.append(Route(rname, tuple(pts)))
        return SurveyPlan(routes=tuple(routes), speed_m_s=_speed(ctx, m, path))
    if kind == "sweep":
        m = ctx.mapping(value, path, {"kind": True, "structure_m": True, "angles_deg": True,
                                      "step_m": True, "standoff_m": True, **speed_key})
        angles = m["angles_deg"]
        if not isinstance(angles, list) or not angles:
            raise ctx.error(path + ("angles_deg",), "expected a non-empty list of angles (degrees)")
        return SweepPlan(
            structure_m=ctx.rect(m["structure_m"], path + ("structure_m",)),
            angles_deg=tuple(ctx.number(a, path + ("angles_deg", i), unit="degrees",
                                        min_value=-360, max_value=360)
                             for i, a in enumerate(angles)),
            step_m=ctx.number(m["step_m"], path + ("step_m",), unit="m", positive=True),
            standoff_m=ctx.number(m["standoff_m"], path + ("standoff_m",), unit="m",
                                  positive=True),
            speed_m_s=_speed(ctx, m, path))
    m = ctx.mapping(value, path, {"kind": True, "perimeter_m": True, "pairs": True, "seed": False,
                                  "forbidden_m": False, "margin_m": False, **speed_key})
    forbidden = []
    for i, seg in enumerate(m.get("forbidden_m") or []):
        pts = ctx.points(seg, path + ("forbidden_m", i), min_points=2)
        if len(pts) != 2:
            raise ctx.error(path + ("forbidden_m", i), "expected a segment [[x, y], [x, y]]")
        forbidden.append((pts[0], pts[1]))
    return RandomPlan(
        perimeter_m=ctx.rect(m["perimeter_m"], path + ("perimeter_m",)),
        pairs=ctx.integer(m["pairs"], path + ("pairs",), min_value=1),
        seed=ctx.integer(m.get("seed", 0), path + ("seed",)),
        forbidden_m=tuple(forbidden),
        margin_m=ctx.number(m.get("margin_m", 0.3), path + ("margin_m",), unit="m", min_value=0),
        speed_m_s=_speed(ctx, m, path))


def _speed(ctx: _Ctx, m: dict[str, Any], path: Path_) -> float:
    # A Pioneer 3-AT tops out at 0.7 m/s.
    return ctx.number(m.get("speed_m_s", 0.3), path + ("speed_m_s",), unit="m/s", positive=True,
                      max_value=0.7)


def _sim(ctx: _Ctx, value: Any, path: Path_) -> SimSpec:
    m = ctx.mapping(value, path, {"seed": False, "channel": False})
    channel = m.get("channel", {})
    if not isinstance(channel, dict):
        raise ctx.error(path + ("channel",), f"expected a mapping, got {_describe(channel)}")
    from daq.sim.channel import ChannelConfigError, ChannelParams

    try:
        ChannelParams.from_mapping(channel, source=f"{ctx.source}:{ctx.line(path + ('channel',))}")
    except ChannelConfigError as exc:
        raise SpecError(str(exc)) from exc
    return SimSpec(seed=ctx.integer(m.get("seed", 0), path + ("seed",)), channel=dict(channel))


def _check_roles(ctx: _Ctx, spec: CampaignSpec) -> None:
    rx = spec.robots_with_role("rx")
    tx = spec.robots_with_role("tx")
    if len(rx) != 1:
        raise ctx.error(("robots",), f"expected exactly one robot with role: rx, found {len(rx)}")
    if len(tx) > 1:
        raise ctx.error(("robots",), f"expected at most one robot with role: tx, found {len(tx)}")
    kind = spec.plan.kind
    if kind == "survey" and spec.transmitter is None and not tx:
        raise ctx.error(("transmitter",), "a survey needs a fixed transmitter (transmitter:) "
                        "or a robot with role: tx")
    if kind in ("sweep", "random"):
        if not tx:
            raise ctx.error(("robots",), f"a {kind} plan moves two robots: add one with role: tx")
        if spec.transmitter is not None:
            raise ctx.error(("transmitter",), f"a {kind} plan uses the TX robot, not a fixed "
                            "transmitter; remove transmitter:")


def _check_geometry(ctx: _Ctx, spec: CampaignSpec) -> None:
    """Positions inside the floor plan; robot start poses too."""
    fp = spec.floor_plan
    if fp is None:
        return

    def inside(p: tuple[float, float], path: Path_) -> None:
        x0, y0, x1, y1 = fp.bounds_m
        if not (x0 <= p[0] <= x1 and y0 <= p[1] <= y1):
            raise ctx.error(path, f"point {list(p)} is outside the floor plan bounds "
                            f"{list(fp.bounds_m)} (metres)")

    for name, robot in spec.robots.items():
        inside(robot.start_xy_m, ("robots", name, "start_pose"))
    if spec.transmitter is not None:
        inside(spec.transmitter.position_m, ("transmitter", "position_m"))
    plan = spec.plan
    if isinstance(plan, SurveyPlan):
        for i, route in enumerate(plan.routes):
            for j, p in enumerate(route.points_m):
                inside(p, ("plan", "routes", i, "points_m", j))
    elif isinstance(plan, RandomPlan):
        x0, y0, x1, y1 = plan.perimeter_m
        for j, corner in enumerate([(x0, y0), (x1, y1)]):
            inside(corner, ("plan", "perimeter_m", 2 * j))
