"""From a measurement table to the centred attenuation vector ỹ = Ψα + w (dB).

Model (dB): y_m = β − 10·η·log10(d_m / 1 m) − Σ_k ℓ_mk·α_k + w_m, so ỹ = (β̂ − 10·η̂·log10 d) − y ≥ 0
on average for obstructed links. β, η come from an OLS fit on line-of-sight links, or are given.
Repeated samples at one TX/RX pose pair are averaged in dB (count and standard deviation kept).
Also the unit conversions between the project and the two conventions of the reference
(Gonzalez-Ruiz 2012, docs/references.md#gr).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from daq.store import schema

# the link's two ends (REQUIRED[:4]: tx x, y, then rx x, y) and the power
REQUIRED = (*schema.link_end_columns(), "rssi_dbm")
DB_PER_NEPER_POWER = 10.0 * np.log10(np.e)  # 4.3429: α_dB = 4.3429·α_nat
LN10 = float(np.log(10.0))


def alpha_nat_to_db(alpha_nat: np.ndarray | float) -> np.ndarray | float:
    """Natural power decay rate (1/m, P ∝ exp(−Σℓα)) to dB/m."""
    return DB_PER_NEPER_POWER * alpha_nat


def alpha_db_to_nat(alpha_db: np.ndarray | float) -> np.ndarray | float:
    return alpha_db / DB_PER_NEPER_POWER


def alpha_db_to_ch5(alpha_db: np.ndarray | float) -> np.ndarray | float:
    """dB/m to the reference's Chapter-5 α (rows ψ = length × log10 e): α_Ch5 = ln(10)·α_dB."""
    return LN10 * alpha_db


def alpha_ch5_to_db(alpha_ch5: np.ndarray | float) -> np.ndarray | float:
    return alpha_ch5 / LN10


def alpha_nat_to_ch3(alpha_nat: np.ndarray | float) -> np.ndarray | float:
    """The reference's Chapter-3 α is the negated natural decay rate (P ∝ exp(Σ r α))."""
    return -alpha_nat


def alpha_ch3_to_nat(alpha_ch3: np.ndarray | float) -> np.ndarray | float:
    return -alpha_ch3


def eta_project_to_ch5(eta: float) -> float:
    """The Chapter-5 η absorbs the factor 10: η_Ch5 = 10·η."""
    return 10.0 * eta


def eta_ch5_to_project(eta_ch5: float) -> float:
    return eta_ch5 / 10.0


@dataclass(frozen=True)
class PathLoss:
    """y [dBm] = beta_dbm − 10·eta·log10(d / 1 m); `sigma_db` is the fit's residual standard deviation."""

    beta_dbm: float
    eta: float
    sigma_db: float | None = None
    n_links: int = 0

    def predict_dbm(self, distance_m: np.ndarray) -> np.ndarray:
        return self.beta_dbm - 10.0 * self.eta * np.log10(np.maximum(distance_m, 1e-3))


@dataclass(frozen=True)
class Links:
    """Averaged links: one row per distinct TX/RX pose pair."""

    tx_xy_m: np.ndarray
    rx_xy_m: np.ndarray
    distance_m: np.ndarray
    rssi_dbm: np.ndarray
    count: np.ndarray
    std_db: np.ndarray
    los: np.ndarray
    dropped_lost: int

    def __len__(self) -> int:
        return int(self.rssi_dbm.size)


def links_from_table(
    table: pd.DataFrame, *, source: str = "<table>", pose_resolution_m: float = 1e-3
) -> Links:
    """Average repeated samples per link: per campaign step (`step_id`) when the table has one,
    else per TX/RX pose pair (poses rounded to `pose_resolution_m`); poses are averaged too.

    Rows with NaN `rssi_dbm` (packet lost) are dropped and counted. An optional boolean `los`
    column marks line-of-sight links; an optional `tx_z_m`/`rx_z_m` gives 3-D distance.
    """
    missing = [c for c in REQUIRED if c not in table.columns]
    if missing:
        raise ValueError(f"{source}: measurement table lacks column(s) {', '.join(missing)}")
    df = table.copy()
    for c in REQUIRED[:4]:
        bad = ~np.isfinite(pd.to_numeric(df[c], errors="coerce").to_numpy(dtype=float))
        if bad.any():
            raise ValueError(
                f"{source}: column {c} row {int(np.flatnonzero(bad)[0])} is not a finite number"
            )
    lost = df["rssi_dbm"].isna().to_numpy()
    df = df.loc[~lost]
    if df.empty:
        raise ValueError(f"{source}: no usable rows (every rssi_dbm is missing)")
    if "step_id" in df.columns and df["step_id"].notna().all():
        # one stop of a campaign step: the logged poses jitter, the link is the step
        key_df = pd.DataFrame(
            {"k0": df["step_id"].astype(str).to_numpy(), "k1": 0, "k2": 0, "k3": 0}
        )
    else:
        keys = [
            (df[c].to_numpy(dtype=float) / pose_resolution_m).round().astype(np.int64)
            for c in REQUIRED[:4]
        ]
        key_df = pd.DataFrame({f"k{i}": k for i, k in enumerate(keys)})
    extra = [c for c in ("tx_id", "rx_id") if c in df.columns]
    for c in extra:
        key_df[c] = df[c].astype(str).to_numpy()
    key_df["tz"] = df["tx_z_m"].to_numpy(dtype=float) if "tx_z_m" in df.columns else 0.0
    key_df["rz"] = df["rx_z_m"].to_numpy(dtype=float) if "rx_z_m" in df.columns else 0.0
    key_df["rssi"] = df["rssi_dbm"].to_numpy(dtype=float)
    for c in REQUIRED[:4]:
        key_df[c] = df[c].to_numpy(dtype=float)
    key_df["los"] = df["los"].astype(bool).to_numpy() if "los" in df.columns else False
    grouped = key_df.groupby([f"k{i}" for i in range(4)] + extra, sort=False)
    agg = grouped.agg(
        tx_x=("tx_x_m", "mean"),
        tx_y=("tx_y_m", "mean"),
        rx_x=("rx_x_m", "mean"),
        rx_y=("rx_y_m", "mean"),
        tz=("tz", "mean"),
        rz=("rz", "mean"),
        rssi=("rssi", "mean"),
        n=("rssi", "size"),
        std=("rssi", "std"),
        los=("los", "max"),
    )
    tx = agg[["tx_x", "tx_y"]].to_numpy()
    rx = agg[["rx_x", "rx_y"]].to_numpy()
    dz = (agg["tz"] - agg["rz"]).to_numpy()
    dist = np.sqrt(np.sum((tx - rx) ** 2, axis=1) + dz**2)
    return Links(
        tx,
        rx,
        dist,
        agg["rssi"].to_numpy(),
        agg["n"].to_numpy(),
        agg["std"].fillna(0.0).to_numpy(),
        agg["los"].to_numpy(dtype=bool),
        int(lost.sum()),
    )


def fit_pathloss(
    distance_m: np.ndarray,
    rssi_dbm: np.ndarray,
    *,
    weights: np.ndarray | None = None,
    std_db: np.ndarray | None = None,
    eta: float | None = None,
) -> PathLoss:
    """OLS fit of y = β − 10·η·log10(d); σ (dB) is per sample.

    For averaged links give `weights` (samples per link) and `std_db` (their spread): σ then pools
    the within-link spread and the weighted residuals of the means (dof = samples − 2).
    With `eta` given only β is fitted.
    """
    d = np.asarray(distance_m, dtype=float)
    y = np.asarray(rssi_dbm, dtype=float)
    if d.size < (1 if eta is not None else 3):
        raise ValueError(
            f"path-loss fit needs at least 3 line-of-sight links (1 with a given η), got {d.size}"
        )
    if eta is None and np.ptp(np.log10(np.maximum(d, 1e-3))) < 0.05:
        raise ValueError(
            "path-loss fit needs line-of-sight links over a range of distances (these span "
            f"{d.min():.2f}–{d.max():.2f} m): give the exponent η (--eta) to fit β alone"
        )
    w = np.ones_like(y) if weights is None else np.asarray(weights, dtype=float)
    a = np.column_stack([np.ones_like(d), -10.0 * np.log10(np.maximum(d, 1e-3))])
    sw = np.sqrt(w)
    if eta is not None:  # β only, η given
        beta = float(np.sum(w * (y - a[:, 1] * eta)) / np.sum(w))
        coef = np.array([beta, float(eta)])
    else:
        coef, *_ = np.linalg.lstsq(a * sw[:, None], y * sw, rcond=None)
    resid = y - a @ coef
    within = (
        0.0 if std_db is None else float(np.sum((w - 1.0) * np.asarray(std_db, dtype=float) ** 2))
    )
    dof = max(float(w.sum()) - (1.0 if eta is not None else 2.0), 1.0)
    sigma = float(np.sqrt((np.sum(w * resid**2) + within) / dof))
    return PathLoss(float(coef[0]), float(coef[1]), sigma, int(d.size))


def attenuation_db(links: Links, pathloss: PathLoss) -> np.ndarray:
    """ỹ = predicted path loss − measured RSSI (dB), positive where obstacles attenuate."""
    return pathloss.predict_dbm(links.distance_m) - links.rssi_dbm
