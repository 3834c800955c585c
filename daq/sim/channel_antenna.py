"""Antenna gain patterns with pointing: omni, and a directional beam (default 15 dBi, 21° H / 17° V).

The directional pattern is the parabolic-in-dB beam of 3GPP TR 38.901 Table 7.3-1:
A_H = −min(12 (φ/φ_3dB)², A_m), A_V = −min(12 (θ/θ_3dB)², SLA_V),
G = G_max − min(−(A_H + A_V), A_m), with φ, θ the azimuth/elevation angles off boresight
(degrees) and A_m the front-to-back ratio (dB). At φ = φ_3dB/2 the gain is 3 dB below peak.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from daq.geometry import wrap_deg_array


@dataclass(frozen=True)
class AntennaPattern:
    """Gain (dBi) as a function of the off-boresight azimuth and elevation (degrees)."""

    kind: str = "omni"  # "omni" | "directional"
    gain_dbi: float = 0.0
    hpbw_h_deg: float = 360.0
    hpbw_v_deg: float = 180.0
    front_to_back_db: float = 30.0
    side_lobe_v_db: float = 30.0

    @classmethod
    def omni(cls, gain_dbi: float = 0.0) -> AntennaPattern:
        return cls("omni", gain_dbi)

    @classmethod
    def directional(cls, gain_dbi: float = 15.0, hpbw_h_deg: float = 21.0, hpbw_v_deg: float = 17.0,
                    front_to_back_db: float = 30.0) -> AntennaPattern:
        return cls("directional", gain_dbi, hpbw_h_deg, hpbw_v_deg, front_to_back_db, front_to_back_db)

    @classmethod
    def from_spec(cls, spec: Any) -> AntennaPattern:
        """`"omni"`, `"directional"` or a mapping `{kind, gain_dbi, hpbw_h_deg, hpbw_v_deg, ...}`."""
        if spec is None or spec == "omni":
            return cls.omni()
        if spec == "directional":
            return cls.directional()
        if isinstance(spec, dict):
            kind = spec.get("kind", "omni")
            args = {k: float(v) for k, v in spec.items() if k != "kind"}
            allowed = {"gain_dbi", "hpbw_h_deg", "hpbw_v_deg", "front_to_back_db"}
            if set(args) - allowed:
                raise ValueError(f"antenna: unknown keys {sorted(set(args) - allowed)}")
            if kind == "omni":
                return cls.omni(args.get("gain_dbi", 0.0))
            if kind == "directional":
                return cls.directional(**args)
        raise ValueError(f"antenna must be 'omni', 'directional' or a mapping with kind, got {spec!r}")

    def gain_db(self, off_az_deg: np.ndarray, off_el_deg: np.ndarray | float = 0.0) -> np.ndarray:
        """Gain (dBi) at the given angles off boresight (degrees, any range for azimuth)."""
        az = wrap_deg_array(off_az_deg)
        el = np.asarray(off_el_deg, float)
        if self.kind == "omni":
            return np.full(np.broadcast(az, el).shape, self.gain_dbi)
        a_h = np.minimum(12.0 * (az / self.hpbw_h_deg) ** 2, self.front_to_back_db)
        a_v = np.minimum(12.0 * (el / self.hpbw_v_deg) ** 2, self.side_lobe_v_db)
        return self.gain_dbi - np.minimum(a_h + a_v, self.front_to_back_db)


def off_boresight_deg(
    from_xyz: np.ndarray, to_xyz: np.ndarray, pointing_az_deg: np.ndarray, pointing_el_deg: np.ndarray | float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth and elevation (degrees) of `to` seen from `from`, relative to the pointing."""
    d = np.asarray(to_xyz, float) - np.asarray(from_xyz, float)
    bearing = np.degrees(np.arctan2(d[..., 1], d[..., 0]))
    elev = np.degrees(np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1])))
    return bearing - np.asarray(pointing_az_deg, float), elev - np.asarray(pointing_el_deg, float)
