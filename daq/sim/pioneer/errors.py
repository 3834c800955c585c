"""Systematic and random errors of the simulated Pioneer, from a YAML mapping (`--errors`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from daq.errors import ConfigError
from daq.yamlsafe import YamlError, read_yaml_file

__all__ = ["PioneerErrors", "PioneerErrorsError"]


class PioneerErrorsError(ConfigError, ValueError):
    """An errors file or mapping has an unknown key or a bad value."""


@dataclass
class PioneerErrors:
    """Systematic and random errors injected between the true motion and the robot's sensors.

    Scales are true/nominal ratios (1.0 = perfect). ``gyro_scale_cw``/``_ccw`` are the true
    GyroScaler over the nominal 1.626 per turn direction (a client using 1.626 × scale reads
    rates exactly). Noise terms: ``gyro_noise_deg_s`` std per 25 ms reading;
    ``encoder_noise_ticks`` std per wheel per 100 mm of wheel travel; ``slip_fraction`` std of
    the per-step multiplicative ground slip of each wheel; ``turn_skid_fraction`` std of the
    per-step multiplicative error of the true turn rate. ``move_stop_short_mm`` and
    ``head_stop_short_deg``: the robot's position control ends a MOVE / HEAD or DHEAD this far
    before its target, as MobileSim/AMRISim and real ARCOS may (0: lands on the target).
    """

    left_wheel_scale: float = 1.0
    right_wheel_scale: float = 1.0
    wheelbase_scale: float = 1.0
    ticks_mm_scale: float = 1.0
    gyro_bias_deg_s: float = 0.0
    gyro_scale_cw: float = 1.0
    gyro_scale_ccw: float = 1.0
    gyro_noise_deg_s: float = 0.0
    gyro_temp_coeff_deg_s_per_c: float = 0.0
    encoder_noise_ticks: float = 0.0
    slip_fraction: float = 0.0
    turn_skid_fraction: float = 0.0
    gyro_bias_walk_deg_s_per_sqrt_s: float = 0.0
    temperature_c: float = 25.0
    temperature_ramp_c_per_h: float = 0.0
    move_stop_short_mm: float = 0.0
    head_stop_short_deg: float = 0.0

    _POSITIVE = ("left_wheel_scale", "right_wheel_scale", "wheelbase_scale", "ticks_mm_scale",
                 "gyro_scale_cw", "gyro_scale_ccw")
    _NON_NEGATIVE = ("gyro_noise_deg_s", "encoder_noise_ticks", "slip_fraction",
                     "turn_skid_fraction", "gyro_bias_walk_deg_s_per_sqrt_s",
                     "move_stop_short_mm", "head_stop_short_deg")

    def __post_init__(self) -> None:
        self.validate("PioneerErrors")

    def validate(self, source: str) -> None:
        """Raise PioneerErrorsError naming ``source`` and the field if a value is unusable."""
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise PioneerErrorsError(f"{source}: {f.name} must be a finite number, got {v!r}")
            setattr(self, f.name, float(v))
        for name in self._POSITIVE:
            if getattr(self, name) <= 0:
                raise PioneerErrorsError(f"{source}: {name} must be > 0, got {getattr(self, name)}")
        for name in self._NON_NEGATIVE:
            if getattr(self, name) < 0:
                raise PioneerErrorsError(
                    f"{source}: {name} must be >= 0, got {getattr(self, name)}"
                )

    @classmethod
    def keys(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    @classmethod
    def from_mapping(cls, data: Any, source: str = "errors") -> PioneerErrors:
        """Build from a mapping; unknown keys and bad values raise naming ``source``."""
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise PioneerErrorsError(
                f"{source}: expected a mapping of error names to numbers, got "
                f"{type(data).__name__}"
            )
        known = set(cls.keys())
        for key in data:
            if key not in known:
                raise PioneerErrorsError(
                    f"{source}: unknown key {key!r}; known keys: {', '.join(cls.keys())}"
                )
        try:
            obj = cls.__new__(cls)
            for f in fields(cls):
                setattr(obj, f.name, data.get(f.name, f.default))
        except TypeError as exc:  # pragma: no cover - defensive
            raise PioneerErrorsError(f"{source}: {exc}") from exc
        obj.validate(source)
        return obj

    @classmethod
    def from_yaml(cls, path: str | Path) -> PioneerErrors:
        """Load from a YAML mapping file; unknown keys -> error naming the file and key."""
        p = Path(path)
        try:
            data = read_yaml_file(p, what="errors file")
        except YamlError as exc:
            raise PioneerErrorsError(str(exc)) from None
        return cls.from_mapping(data, source=str(p))

    def any_systematic(self) -> bool:
        """True if any field differs from a perfect robot (SIMSTAT flag bit 2)."""
        return any(getattr(self, f.name) != f.default for f in fields(self)
                   if f.name not in ("temperature_c",))
