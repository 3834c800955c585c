"""Link geometry of a measurement table: wavelength, 3-D link distance, route distance (m)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

SPEED_OF_LIGHT_M_S = 299_792_458.0
DEFAULT_CARRIER_MHZ = 2400.0


def wavelength_m(carrier_mhz: float) -> float:
    """Free-space wavelength λ = c/f in metres for a carrier in MHz (0.125 m at 2.4 GHz)."""
    if not np.isfinite(carrier_mhz) or carrier_mhz <= 0:
        raise ValueError(f"carrier frequency must be a positive number of MHz, got {carrier_mhz!r}")
    return SPEED_OF_LIGHT_M_S / (carrier_mhz * 1e6)


def table_carrier_mhz(df: pd.DataFrame, default_mhz: float = DEFAULT_CARRIER_MHZ) -> float:
    """The carrier in MHz: median of `channel_mhz` when present and finite, else `default_mhz`."""
    if "channel_mhz" in df.columns:
        values = pd.to_numeric(df["channel_mhz"], errors="coerce").to_numpy(dtype=float)
        if values.size and values[0] > 0 and bool(np.all(values == values[0])):
            return float(values[0])  # one carrier (the median, without sorting)
        values = values[np.isfinite(values) & (values > 0)]
        if values.size:
            return float(np.median(values))
    return float(default_mhz)


def link_distance_m(
    df: pd.DataFrame, *, tx_z_m: float | None = None, rx_z_m: float | None = None
) -> np.ndarray:
    """3-D TX–RX distance in metres per row.

    Heights come from the `tx_z_m`/`rx_z_m` columns, else from the arguments, else 0 (planar).
    """
    dx = df["rx_x_m"].to_numpy(dtype=float) - df["tx_x_m"].to_numpy(dtype=float)
    dy = df["rx_y_m"].to_numpy(dtype=float) - df["tx_y_m"].to_numpy(dtype=float)
    tz = _height(df, "tx_z_m", tx_z_m)
    rz = _height(df, "rx_z_m", rx_z_m)
    return np.sqrt(dx * dx + dy * dy + (tz - rz) ** 2)


def heights_known(df: pd.DataFrame, tx_z_m: float | None, rx_z_m: float | None) -> bool:
    """True when both antenna heights come from columns or arguments."""
    return ("tx_z_m" in df.columns or tx_z_m is not None) and (
        "rx_z_m" in df.columns or rx_z_m is not None
    )


def _height(df: pd.DataFrame, column: str, default: float | None) -> np.ndarray | float:
    if column in df.columns:
        values = df[column].to_numpy(dtype=float)
        if bool(np.all(np.isfinite(values))):
            return values
        if default is not None:
            values = np.where(np.isfinite(values), values, default)
        return np.where(np.isfinite(values), values, 0.0)
    return 0.0 if default is None else float(default)


def route_distance_m(df: pd.DataFrame, group_columns: Sequence[str] = ()) -> np.ndarray:
    """Cumulative planar path length s (m) of the receiver, per group, in the order of the rows.

    Rows must already be sorted by `t_s` within each group. Standing still adds samples, not
    distance; rows with NaN RSSI count (s is computed before per-link NaN removal).
    """
    x = df["rx_x_m"].to_numpy(dtype=float)
    y = df["rx_y_m"].to_numpy(dtype=float)
    s = np.zeros(len(df))
    if len(df) == 0:
        return s
    columns = [c for c in group_columns if c in df.columns]
    if columns:
        codes = df.groupby(columns, sort=False, dropna=False).ngroup().to_numpy()
    else:
        codes = np.zeros(len(df), dtype=np.int64)
    # Rows of one group may be interleaved with other groups' rows: accumulate in group order.
    order = np.argsort(codes, kind="stable")
    xs, ys, cs = x[order], y[order], codes[order]
    step = np.hypot(np.diff(xs), np.diff(ys))
    step = np.where(np.isfinite(step) & (cs[1:] == cs[:-1]), step, 0.0)
    cumulative = np.cumsum(np.concatenate([[0.0], step]))
    starts = np.concatenate([[True], cs[1:] != cs[:-1]])
    base = np.maximum.accumulate(np.where(starts, cumulative, 0.0))
    s[order] = cumulative - base
    return s
