"""`calibration/<robot>.yaml`: the `odometry:` section, read and written without touching the others.

One file per robot, independent sections (`robot`, `odometry`, `servo`, ...). Writers replace only their
own section and write atomically (temporary file + rename) so a crash never leaves half a file.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from daq.errors import ConfigError
from daq.localization.gyro import GYRO_CENTRE_COUNTS, GYRO_SCALER_NOMINAL
from daq.localization.odometry import NOMINAL_WHEELBASE_MM, WheelGeometry
from daq.yamlsafe import YamlError, read_yaml_file

SECTION = "odometry"


class CalibrationFileError(ConfigError, ValueError):
    """A calibration file that cannot be read or written as asked; the message names file and key."""


@dataclass
class OdometryCalibration:
    """Everything the toolkit and the drivers apply for one robot's dead reckoning.

    Toolkit (Mode A) values: `ticks_mm_basis` (the TicksMM the raw encoder ticks are divided by),
    `distance_scale` E_s = d_true/d_odo, `wheel_ratio` E_d = D_R/D_L, `wheelbase_mm` b_eff,
    gyro bias (counts), per-direction GyroScaler, bias temperature coefficient (counts per raw unit
    of the GYROpac temperature byte, around `gyro_temp_ref_raw`).
    Controller working values to send (TICKSMM #93, REVCOUNT #88, DRIFTFACTOR #89; GYROCALCW/CCW
    #38/#39 for firmware fusion): None when not calibrated.
    """

    ticks_mm_basis: float = 138.0
    distance_scale: float = 1.0
    wheel_ratio: float = 1.0
    wheelbase_mm: float = NOMINAL_WHEELBASE_MM
    gyro_bias_counts: float = GYRO_CENTRE_COUNTS
    gyro_scale_ccw: float = GYRO_SCALER_NOMINAL
    gyro_scale_cw: float = GYRO_SCALER_NOMINAL
    gyro_temp_coeff_counts_per_unit: float = 0.0
    gyro_temp_ref_raw: float | None = None
    ticks_mm: int | None = None
    rev_count: int | None = None
    drift_factor: int | None = None
    gyro_cw: int | None = None
    gyro_ccw: int | None = None
    gyro_type: int | None = None
    uncertainties: dict[str, float] = field(default_factory=dict)
    date: str | None = None
    procedure: list[str] = field(default_factory=list)
    raw: dict[str, Any] = field(default_factory=dict)

    @property
    def geometry(self) -> WheelGeometry:
        """Per-wheel mm per tick and effective track for the encoder integrator."""
        return WheelGeometry.from_factors(self.ticks_mm_basis, self.distance_scale, self.wheel_ratio, self.wheelbase_mm)

    def validate(self, source: str = "<calibration>") -> OdometryCalibration:
        """Raise CalibrationFileError naming the first implausible value."""
        checks: list[tuple[str, float, float, float]] = [
            ("ticks_mm_basis", self.ticks_mm_basis, 1.0, 10000.0),
            ("distance_scale", self.distance_scale, 0.5, 1.5),
            ("wheel_ratio", self.wheel_ratio, 0.8, 1.25),
            ("wheelbase_mm", self.wheelbase_mm, 100.0, 2000.0),
            ("gyro_bias_counts", self.gyro_bias_counts, 0.0, 1023.0),
            ("gyro_scale_ccw", self.gyro_scale_ccw, 0.5, 5.0),
            ("gyro_scale_cw", self.gyro_scale_cw, 0.5, 5.0),
        ]
        for key, value, lo, hi in checks:
            if not isinstance(value, (int, float)) or not math.isfinite(value) or not lo <= value <= hi:
                raise CalibrationFileError(f"{source}: odometry.{key} = {value!r} is outside [{lo}, {hi}]")
        for key in ("ticks_mm", "rev_count", "drift_factor", "gyro_cw", "gyro_ccw", "gyro_type"):
            value = getattr(self, key)
            if value is not None and not isinstance(value, int):
                raise CalibrationFileError(f"{source}: odometry.{key} must be an integer, got {value!r}")
        if self.ticks_mm is not None and not 1 <= self.ticks_mm <= 32767:
            raise CalibrationFileError(f"{source}: odometry.ticks_mm = {self.ticks_mm} is outside [1, 32767]")
        if self.rev_count is not None and not 1 <= self.rev_count <= 65535:
            raise CalibrationFileError(f"{source}: odometry.rev_count = {self.rev_count} is outside [1, 65535]")
        if self.drift_factor is not None and not -32767 <= self.drift_factor <= 32767:
            raise CalibrationFileError(f"{source}: odometry.drift_factor = {self.drift_factor} is outside ±32767")
        return self

    def to_mapping(self) -> dict[str, Any]:
        """Plain YAML-safe mapping of the section."""
        data = _plain(dataclasses.asdict(self))
        return {k: v for k, v in data.items() if not (v is None or (isinstance(v, (dict, list)) and not v))}

    @classmethod
    def from_mapping(cls, data: dict[str, Any], *, source: str = "<calibration>") -> OdometryCalibration:
        """Build from the `odometry:` mapping; unknown keys are an error naming file and key."""
        if not isinstance(data, dict):
            raise CalibrationFileError(f"{source}: the odometry section must be a mapping, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        for key in data:
            if key not in known:
                raise CalibrationFileError(f"{source}: unknown key odometry.{key} (known: {', '.join(sorted(known))})")
        values = dict(data)
        for key in ("ticks_mm_basis", "distance_scale", "wheel_ratio", "wheelbase_mm", "gyro_bias_counts",
                    "gyro_scale_ccw", "gyro_scale_cw", "gyro_temp_coeff_counts_per_unit"):
            if key in values:
                try:
                    values[key] = float(values[key])
                except (TypeError, ValueError):
                    raise CalibrationFileError(f"{source}: odometry.{key} must be a number, got {values[key]!r}") from None
        if values.get("date") is not None:
            values["date"] = str(values["date"])
        return cls(**values).validate(source)

    def stamped(self, procedure: str) -> OdometryCalibration:
        """A copy with today's UTC date and `procedure` appended to the procedure list."""
        now = _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()
        return dataclasses.replace(self, date=now, procedure=[*self.procedure, procedure])


def calibration_path(robot: str, directory: str | Path = "calibration") -> Path:
    """`<directory>/<robot>.yaml`; the robot name must be a plain file name."""
    if not robot or "/" in robot or "\\" in robot or robot.startswith("."):
        raise CalibrationFileError(f"robot name {robot!r} must be a plain name like 'rx1'")
    return Path(directory) / f"{robot}.yaml"


def read_document(path: str | Path) -> dict[str, Any]:
    """The whole calibration file as a mapping ({} when it does not exist)."""
    p = Path(path)
    if not p.exists():
        return {}
    try:
        data = read_yaml_file(p, what="calibration file")
    except YamlError as exc:
        raise CalibrationFileError(str(exc)) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise CalibrationFileError(f"{p}: a calibration file must be a mapping of sections, got {type(data).__name__}")
    return data


def load_odometry_calibration(path: str | Path) -> OdometryCalibration:
    """The `odometry:` section of a calibration file, validated; raises if the file or section is missing."""
    p = Path(path)
    if not p.exists():
        raise CalibrationFileError(f"{p}: no such calibration file (run `daq calibrate all` for this robot)")
    doc = read_document(p)
    if SECTION not in doc:
        raise CalibrationFileError(f"{p}: has no odometry section (run `daq calibrate all` for this robot)")
    return OdometryCalibration.from_mapping(doc[SECTION], source=str(p))


def load_or_default(path: str | Path, ticks_mm_basis: float | None = None) -> OdometryCalibration:
    """The stored calibration, or the nominal one (with `ticks_mm_basis` if given) when there is none."""
    p = Path(path)
    if p.exists() and SECTION in read_document(p):
        return load_odometry_calibration(p)
    cal = OdometryCalibration()
    if ticks_mm_basis is not None:
        cal.ticks_mm_basis = float(ticks_mm_basis)
    return cal


def save_odometry_calibration(path: str | Path, calibration: OdometryCalibration, *, robot: str | None = None) -> Path:
    """Replace the `odometry:` section, keep every other section, write atomically."""
    p = Path(path)
    calibration.validate(str(p))
    doc = read_document(p)
    if robot is not None:
        doc.setdefault("robot", robot)
    doc[SECTION] = _plain(calibration.to_mapping())
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            yaml.safe_dump(doc, fh, sort_keys=False, default_flow_style=None)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


def _plain(value: Any) -> Any:
    """Numpy scalars, tuples and the like turned into YAML-safe builtins."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "item") and callable(value.item):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value
