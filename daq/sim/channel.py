"""The radio channel model: received power between poses in a floor plan, as RSSI samples.

Received power in dBm at 3-D TX–RX distance d (docs/guide/channel-analysis.md#the-model):

    P = β − 10 η log10(d/d0) + S + F − A_obst + G_tx + G_rx + offset + noise

- path loss: β (dBm at d0 with 0 dBi antennas), exponent η, reference distance d0; d is
  clamped at `min_distance_m`;
- S: Gudmundson shadowing N(0, σ²), exp(−Δ/Xc) correlated: exact AR(1) over each route's
  travelled distance (`shadowing_mode="route"`, RX plus TX path length), or a 2-D Gaussian
  field over the plan per TX (`"field"`, fixed transmitters);
- F: small-scale fading, Nakagami m, decorrelating over ≈0.4λ (`daq.sim.channel_fading`);
- A_obst: the exact line integral of dB/m along the TX–RX segment through the floor plan;
- G: antenna gains toward each other given each antenna's pointing (`channel_antenna`);
- offset: the receiver card's calibration offset (dB); noise: white receiver noise (dB std).

The receiver then quantises to integer dBm (`quantize`) and applies its sensitivity floor:
a power below `sensitivity_dbm` gives NaN (the packet is lost, as a real card reports
nothing) and sets `below_sensitivity`; the true power stays in `true_power_dbm`, so analyses
can treat these samples as censored. Independent random packet loss (`loss_probability`)
also gives NaN. Everything is seeded (`seed`) and vectorised over samples.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from daq.errors import ConfigError
from daq.floorplan import FloorPlan
from daq.sim.channel_antenna import AntennaPattern, off_boresight_deg
from daq.sim.channel_fading import SPEED_OF_LIGHT_M_S, SosFading, filtered_route_gain
from daq.sim.channel_shadowing import (
    ShadowingField,
    ar1_shadowing_db,
    gaussian_field_db,
    route_distance_m,
)
from daq.yamlsafe import YamlError, read_yaml_file

MAX_FIELD_CELLS = 1024 * 1024


class ChannelConfigError(ConfigError, ValueError):
    """A channel configuration that cannot be used; the message names the key."""


@dataclass(frozen=True)
class ChannelParams:
    """Parameters of the channel model (dB, dBm, metres, MHz)."""

    beta_dbm: float = -40.0
    eta: float = 3.0
    d0_m: float = 1.0
    min_distance_m: float = 0.1
    shadowing_sigma_db: float = 4.0
    shadowing_xc_m: float = 2.0
    shadowing_mode: str = "route"  # "route" | "field" | "none"
    field_cell_m: float | None = None  # default Xc/8
    nakagami_m: float | None = 1.3  # None: no small-scale fading
    fading_method: str = "filtered"  # "filtered" (along routes) | "sos" (position field)
    sinusoids: int = 32
    carrier_mhz: float = 2437.0
    tx_antenna: AntennaPattern = field(default_factory=AntennaPattern.omni)
    rx_antenna: AntennaPattern = field(default_factory=AntennaPattern.omni)
    tx_height_m: float = 1.5
    rx_height_m: float = 0.27
    card_offset_db: float = 0.0
    noise_db: float = 0.0
    quantize: bool = True
    sensitivity_dbm: float | None = -95.0
    loss_probability: float = 0.0

    @property
    def wavelength_m(self) -> float:
        return SPEED_OF_LIGHT_M_S / (self.carrier_mhz * 1e6)

    def validate(self) -> ChannelParams:
        checks = [
            (self.d0_m > 0, "d0_m must be > 0"),
            (self.min_distance_m > 0, "min_distance_m must be > 0"),
            (self.shadowing_sigma_db >= 0, "shadowing.sigma_db must be >= 0"),
            (self.shadowing_xc_m > 0, "shadowing.xc_m must be > 0"),
            (self.shadowing_mode in ("route", "field", "none"), "shadowing.mode must be route, field or none"),
            (self.nakagami_m is None or self.nakagami_m >= 0.5, "fading.nakagami_m must be >= 0.5 or null"),
            (self.fading_method in ("filtered", "sos"), "fading.method must be filtered or sos"),
            (self.carrier_mhz > 0, "carrier_mhz must be > 0"),
            (self.noise_db >= 0, "receiver.noise_db must be >= 0"),
            (0 <= self.loss_probability < 1, "receiver.loss_probability must be in [0, 1)"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ChannelConfigError(f"channel parameters: {msg}")
        return self

    @classmethod
    def from_mapping(cls, data: dict[str, Any] | None, *, source: str = "<channel>") -> ChannelParams:
        """From the `channel:` YAML mapping (nested `shadowing`, `fading`, `receiver`, `antennas`)."""
        data = dict(data or {})
        kw: dict[str, Any] = {}
        flat = {"beta_dbm", "eta", "d0_m", "min_distance_m", "carrier_mhz", "tx_height_m", "rx_height_m"}
        nested = {
            "shadowing": {"sigma_db": "shadowing_sigma_db", "xc_m": "shadowing_xc_m", "mode": "shadowing_mode",
                          "cell_m": "field_cell_m"},
            "fading": {"nakagami_m": "nakagami_m", "method": "fading_method", "sinusoids": "sinusoids"},
            "receiver": {"offset_db": "card_offset_db", "noise_db": "noise_db", "quantize": "quantize",
                         "sensitivity_dbm": "sensitivity_dbm", "loss_probability": "loss_probability"},
        }
        try:
            for key, value in data.items():
                if key in flat:
                    kw[key] = float(value)
                elif key in nested:
                    if not isinstance(value, dict):
                        raise ChannelConfigError(f"{source}: channel.{key} must be a mapping")
                    for sub, v in value.items():
                        if sub not in nested[key]:
                            raise ChannelConfigError(
                                f"{source}: unknown key channel.{key}.{sub} (known: {sorted(nested[key])})")
                        name = nested[key][sub]
                        if name in ("shadowing_mode", "fading_method"):
                            kw[name] = str(v)
                        elif name == "quantize":
                            kw[name] = bool(v)
                        elif name == "sinusoids":
                            kw[name] = int(v)
                        else:
                            kw[name] = None if v is None else float(v)
                elif key == "antennas":
                    if not isinstance(value, dict):
                        raise ChannelConfigError(f"{source}: channel.antennas must be a mapping with tx/rx")
                    for end in ("tx", "rx"):
                        if end in value:
                            kw[f"{end}_antenna"] = AntennaPattern.from_spec(value[end])
                else:
                    raise ChannelConfigError(f"{source}: unknown key channel.{key}")
        except (TypeError, ValueError) as exc:
            if isinstance(exc, ChannelConfigError):
                raise
            raise ChannelConfigError(f"{source}: bad channel value: {exc}") from exc
        try:
            return cls(**kw).validate()
        except ChannelConfigError as exc:
            raise ChannelConfigError(f"{source}: {exc}") from None


@dataclass
class ChannelWorld:
    """A floor plan, channel parameters and a seed: everything a simulated RSSI needs."""

    params: ChannelParams = field(default_factory=ChannelParams)
    plan: FloorPlan | None = None
    seed: int = 0
    _fields: dict[str, ShadowingField] = field(default_factory=dict, repr=False)

    @classmethod
    def from_yaml(cls, path: str | Path, *, plan: FloorPlan | None = None) -> ChannelWorld:
        """A config file with `channel:`, optional `seed:` and `floor_plan:` (inline or a path)."""
        path = Path(path)
        try:
            data = read_yaml_file(path, what="channel config") or {}
        except YamlError as exc:
            raise ChannelConfigError(str(exc)) from None
        if not isinstance(data, dict):
            raise ChannelConfigError(f"{path}: channel config must be a mapping")
        params = ChannelParams.from_mapping(data.get("channel"), source=str(path))
        fp = data.get("floor_plan")
        if plan is None and isinstance(fp, str):
            plan = FloorPlan.from_yaml(path.parent / fp)
        elif plan is None and isinstance(fp, dict):
            plan = FloorPlan.from_mapping(fp, source=f"{path}: floor_plan", base_dir=path.parent)
        return cls(params, plan, int(data.get("seed", 0)))

    def rng(self, *keys: object) -> np.random.Generator:
        """An independent generator per purpose and link, derived from the seed."""
        words = [zlib.crc32(str(k).encode()) for k in keys]
        return np.random.default_rng([self.seed, *words])

    def shadowing_field(self, tx_id: str) -> ShadowingField:
        """The 2-D shadowing field of one transmitter over the plan bounds (+ 2 Xc margin)."""
        if tx_id not in self._fields:
            p = self.params
            if self.plan is None:
                raise ChannelConfigError("shadowing.mode 'field' needs a floor plan (its bounds)")
            cell = p.field_cell_m or p.shadowing_xc_m / 8.0
            xmin, ymin, xmax, ymax = self.plan.bounds_m
            margin = 2 * p.shadowing_xc_m
            shape = (int(np.ceil((ymax - ymin + 2 * margin) / cell)), int(np.ceil((xmax - xmin + 2 * margin) / cell)))
            if shape[0] * shape[1] > MAX_FIELD_CELLS:
                raise ChannelConfigError(
                    f"shadowing field of {shape[1]} x {shape[0]} cells ({cell:g} m) is too large "
                    f"(max {MAX_FIELD_CELLS}); set channel.shadowing.cell_m larger or use mode: route")
            self._fields[tx_id] = gaussian_field_db(
                shape, cell, p.shadowing_sigma_db, p.shadowing_xc_m, self.rng("field", tx_id),
                origin_m=(xmin - margin, ymin - margin))
        return self._fields[tx_id]

    # ---- deterministic parts ----------------------------------------------------------------
    def mean_power_dbm(
        self, tx_xyz: np.ndarray, rx_xyz: np.ndarray,
        tx_pointing_deg: np.ndarray | None = None, rx_pointing_deg: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """Path loss, obstacle loss and antenna gains (no random parts), per sample."""
        p = self.params
        tx = np.atleast_2d(np.asarray(tx_xyz, float))
        rx = np.atleast_2d(np.asarray(rx_xyz, float))
        tx, rx = np.broadcast_arrays(tx, rx)
        d = np.maximum(np.linalg.norm(rx - tx, axis=1), p.min_distance_m)
        path = p.beta_dbm - 10.0 * p.eta * np.log10(d / p.d0_m)
        obst = self.plan.attenuation_db(tx[:, :2], rx[:, :2]) if self.plan is not None else np.zeros(len(d))
        # Missing pointing = aimed at the other end in azimuth and elevation (aligned antennas);
        # a given azimuth pointing keeps the antenna level (elevation 0).
        g_tx = _gain(p.tx_antenna, tx, rx, tx_pointing_deg)
        g_rx = _gain(p.rx_antenna, rx, tx, rx_pointing_deg)
        return {"distance_m": d, "path_loss_dbm": path, "obstacle_db": obst, "tx_gain_db": g_tx, "rx_gain_db": g_rx}

    def receive(self, true_dbm: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Receiver: noise, quantisation, sensitivity floor and random loss -> (rssi_dbm, below)."""
        p = self.params
        x = true_dbm + (rng.normal(0.0, p.noise_db, len(true_dbm)) if p.noise_db > 0 else 0.0)
        if p.quantize:
            x = np.round(x)
        below = np.zeros(len(x), bool) if p.sensitivity_dbm is None else x < p.sensitivity_dbm
        out = np.where(below, np.nan, x)
        if p.loss_probability > 0:
            out = np.where(rng.random(len(x)) < p.loss_probability, np.nan, out)
        return out, below

    # ---- tables -------------------------------------------------------------------------
    def simulate_table(self, route: pd.DataFrame) -> pd.DataFrame:
        """Simulate one RSSI sample per row of `route` (poses), returning a measurement table.

        Needs `rx_x_m`, `rx_y_m`, `tx_x_m`, `tx_y_m` and `t_s` (default: row index × 0.02 s);
        uses `route`, `tx_id`, `rx_z_m`, `tx_z_m`, `rx_pointing_deg`, `tx_pointing_deg` when
        present (pointing defaults to aimed at the other end). Adds `rssi_dbm`, `channel_mhz`,
        `seq` and truth columns `true_power_dbm`, `shadowing_db`, `fading_db`, `obstacle_db`,
        `antenna_gain_db`, `distance_m`, `below_sensitivity`.
        """
        required = ("rx_x_m", "rx_y_m", "tx_x_m", "tx_y_m")
        missing = [c for c in required if c not in route.columns]
        if missing:
            raise ChannelConfigError(f"route table lacks columns {missing} (needs {list(required)})")
        df = route.copy().reset_index(drop=True)
        p = self.params
        n = len(df)
        if "t_s" not in df:
            df["t_s"] = np.arange(n) * 0.02
        if "route" not in df:
            df["route"] = "0"
        if "tx_id" not in df:
            df["tx_id"] = "0"
        df["route"] = df["route"].astype(str)
        df["tx_id"] = df["tx_id"].astype(str)
        if "rx_z_m" not in df:
            df["rx_z_m"] = p.rx_height_m
        if "tx_z_m" not in df:
            df["tx_z_m"] = p.tx_height_m
        tx = df[["tx_x_m", "tx_y_m", "tx_z_m"]].to_numpy(float)
        rx = df[["rx_x_m", "rx_y_m", "rx_z_m"]].to_numpy(float)
        if not (np.all(np.isfinite(tx)) and np.all(np.isfinite(rx))):
            raise ChannelConfigError("route table has non-finite positions")
        tp = df["tx_pointing_deg"].to_numpy(float) if "tx_pointing_deg" in df else None
        rp = df["rx_pointing_deg"].to_numpy(float) if "rx_pointing_deg" in df else None
        det = self.mean_power_dbm(tx, rx, tp, rp)
        shadow = np.zeros(n)
        fading = np.zeros(n)
        t_s = df["t_s"].to_numpy(float)
        for (route_id, tx_id), idx in df.groupby(["route", "tx_id"], sort=False).indices.items():
            idx = idx[np.argsort(t_s[idx], kind="stable")]  # route distance follows time order
            s = route_distance_m(rx[idx, :2], tx[idx, :2])
            if p.shadowing_mode == "route" and p.shadowing_sigma_db > 0:
                shadow[idx] = ar1_shadowing_db(s, p.shadowing_sigma_db, p.shadowing_xc_m,
                                               self.rng("shadow", route_id, tx_id))
            elif p.shadowing_mode == "field" and p.shadowing_sigma_db > 0:
                shadow[idx] = self.shadowing_field(tx_id).at(rx[idx, :2])
            if p.nakagami_m is not None:
                if p.fading_method == "filtered":
                    gain = filtered_route_gain(s, p.wavelength_m, p.nakagami_m,
                                               self.rng("fading", route_id, tx_id))
                else:
                    gain = SosFading.create(p.carrier_mhz, p.nakagami_m, self.rng("sos", tx_id),
                                            p.sinusoids).gain_power(rx[idx, :2], tx[idx, :2])
                fading[idx] = 10.0 * np.log10(np.maximum(gain, 1e-12))
        gains = det["tx_gain_db"] + det["rx_gain_db"]
        true = det["path_loss_dbm"] + shadow + fading - det["obstacle_db"] + gains + p.card_offset_db
        rssi, below = self.receive(true, self.rng("receiver"))
        df["rssi_dbm"] = rssi
        df["channel_mhz"] = p.carrier_mhz
        if "seq" not in df:
            df["seq"] = df.groupby("tx_id").cumcount().astype("int64")
        df["true_power_dbm"] = true
        df["shadowing_db"] = shadow
        df["fading_db"] = fading
        df["obstacle_db"] = det["obstacle_db"]
        df["antenna_gain_db"] = gains
        df["distance_m"] = det["distance_m"]
        df["below_sensitivity"] = below
        return df

    def stream(self, tx_id: str = "0", route_id: str = "live") -> ChannelStream:
        """A per-sample generator of the same model for live simulated sensors."""
        return ChannelStream(self, str(tx_id), str(route_id))


class ChannelStream:
    """One link sampled one pose at a time (scalar fast path of the same model).

    Shadowing continues the exact AR(1) over the travelled distance (RX plus TX) or reads the
    per-TX field; fading is the SoS field, so standing still repeats the same value.
    """

    def __init__(self, world: ChannelWorld, tx_id: str, route_id: str) -> None:
        self.world = world
        p = world.params
        self._rng = world.rng("stream", route_id, tx_id)
        self._fading = (SosFading.create(p.carrier_mhz, p.nakagami_m, world.rng("sos", tx_id), p.sinusoids)
                        if p.nakagami_m is not None else None)
        self._tx_id = tx_id
        self._last: tuple[float, float, float, float] | None = None  # tx x, y, rx x, y
        self._shadow_db: float | None = None

    def _shadowing(self, tx: tuple[float, ...], rx: tuple[float, ...]) -> float:
        p = self.world.params
        if p.shadowing_sigma_db <= 0 or p.shadowing_mode == "none":
            return 0.0
        if p.shadowing_mode == "field":
            return float(self.world.shadowing_field(self._tx_id).at(np.array([rx[:2]]))[0])
        sigma = p.shadowing_sigma_db
        z = float(self._rng.standard_normal())
        if self._shadow_db is None or self._last is None:
            value = sigma * z
        else:
            step = (math.hypot(rx[0] - self._last[2], rx[1] - self._last[3])
                    + math.hypot(tx[0] - self._last[0], tx[1] - self._last[1]))
            rho = math.exp(-step / p.shadowing_xc_m)
            value = rho * self._shadow_db + sigma * math.sqrt(max(1.0 - rho * rho, 0.0)) * z
        self._shadow_db = value
        return value

    def sample(self, tx_xyz: Any, rx_xyz: Any, tx_pointing_deg: float | None = None,
               rx_pointing_deg: float | None = None) -> tuple[float, float]:
        """(rssi_dbm or NaN, true power dBm) for the current poses (m) and pointing (deg)."""
        w = self.world
        p = w.params
        tx = tuple(float(v) for v in tx_xyz)
        rx = tuple(float(v) for v in rx_xyz)
        d = max(math.dist(tx, rx), p.min_distance_m)
        power = p.beta_dbm - 10.0 * p.eta * math.log10(d / p.d0_m) + p.card_offset_db
        if w.plan is not None:
            power -= float(w.plan.attenuation_db(np.array(tx[:2]), np.array(rx[:2])))
        if p.tx_antenna.kind != "omni" or p.rx_antenna.kind != "omni":
            t3, r3 = np.array([tx]), np.array([rx])
            power += float(_gain(p.tx_antenna, t3, r3, None if tx_pointing_deg is None
                                 else np.array([tx_pointing_deg]))[0])
            power += float(_gain(p.rx_antenna, r3, t3, None if rx_pointing_deg is None
                                 else np.array([rx_pointing_deg]))[0])
        else:
            power += p.tx_antenna.gain_dbi + p.rx_antenna.gain_dbi
        power += self._shadowing(tx, rx)
        self._last = (tx[0], tx[1], rx[0], rx[1])
        if self._fading is not None:
            gain = self._fading.gain_power_at(rx[0], rx[1], tx[0], tx[1])
            power += 10.0 * math.log10(max(gain, 1e-12))
        x = power + (float(self._rng.normal(0.0, p.noise_db)) if p.noise_db > 0 else 0.0)
        if p.quantize:
            x = float(round(x))
        if p.sensitivity_dbm is not None and x < p.sensitivity_dbm:
            x = math.nan
        if p.loss_probability > 0 and float(self._rng.random()) < p.loss_probability:
            x = math.nan
        return x, power


def _gain(pattern: AntennaPattern, here: np.ndarray, there: np.ndarray,
          pointing_deg: np.ndarray | None) -> np.ndarray:
    if pattern.kind == "omni":
        return np.full(len(here), pattern.gain_dbi)
    if pointing_deg is None:
        return pattern.gain_db(np.zeros(len(here)), 0.0)
    az, el = off_boresight_deg(here, there, pointing_deg)
    return pattern.gain_db(az, el)


def with_params(world: ChannelWorld, **changes: Any) -> ChannelWorld:
    """A copy of `world` with some parameters changed (fresh shadowing fields)."""
    return ChannelWorld(replace(world.params, **changes).validate(), world.plan, world.seed)
