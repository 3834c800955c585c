"""Load the Kolakowski BLE fixture (CC BY 4.0, see tests/data/kolakowski-ble/README.md) as a
measurement table: one row per (sample, anchor); anchors are transmitters, the tag at 1.3 m."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pandas as pd

FIXTURE = Path(__file__).resolve().parents[1] / "data" / "kolakowski-ble"
SHA256 = {
    "calibration_df.csv": "70016148cec0c10f320ee7078c7635d7614cb029f0a7a5142fda20fad059c50b",
    "anchors.csv": "debf6ce6d821ec1726b357f8bb71966b0875498aa83d5a686a8b0bafbc72950b",
}
TAG_HEIGHT_M = 1.3


def verify_checksums() -> None:
    for name, digest in SHA256.items():
        actual = hashlib.sha256((FIXTURE / name).read_bytes()).hexdigest()
        if actual != digest:
            raise AssertionError(f"{FIXTURE / name}: sha256 {actual} != {digest}")


def load_table() -> pd.DataFrame:
    """Long measurement table in file order (anchor-major blocks, time order inside each)."""
    verify_checksums()
    raw = pd.read_csv(FIXTURE / "calibration_df.csv", index_col=0)
    anchors = pd.read_csv(FIXTURE / "anchors.csv")
    frames = []
    for a in anchors.itertuples():
        frames.append(
            pd.DataFrame(
                {
                    "t_s": (raw["ts"].to_numpy() - raw["ts"].iloc[0]) * 1e-9,
                    "rx_x_m": raw["x"].to_numpy(),
                    "rx_y_m": raw["y"].to_numpy(),
                    "rx_z_m": TAG_HEIGHT_M,
                    "tx_x_m": a.x,
                    "tx_y_m": a.y,
                    "tx_z_m": a.z,
                    "tx_id": str(a.id),
                    "rx_id": "tag",
                    "route": "calibration",
                    "rx_heading_deg": np.degrees(raw["heading"].to_numpy()),
                    "channel_mhz": 2400.0,
                    "rssi_dbm": raw[f"rssi_{a.id}"].to_numpy(),
                }
            )
        )
    return pd.concat(frames, ignore_index=True)
