"""Shared tables for the report tests: a simulated survey and the Kolakowski BLE fixture."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from daq.sim.channel import ChannelParams, ChannelWorld

ANALYSIS_TESTS = Path(__file__).resolve().parents[1] / "analysis"


def star_routes(spacing_m: float = 0.03, length_m: float = 30.0) -> pd.DataFrame:
    """Four radial routes from a TX at the origin; two antenna setups, a heading column."""
    frames = []
    for k, angle in enumerate(np.radians([0.0, 90.0, 180.0, 270.0])):
        r = np.arange(1.0, length_m, spacing_m)
        frames.append(pd.DataFrame({
            "rx_x_m": r * np.cos(angle), "rx_y_m": r * np.sin(angle), "tx_x_m": 0.0,
            "tx_y_m": 0.0, "route": f"r{k}", "t_s": np.arange(r.size) * 0.05,
            "rx_heading_deg": np.degrees(angle), "antenna": "omni-omni" if k < 2 else "omni-dir",
        }))
    return pd.concat(frames, ignore_index=True)


@pytest.fixture(scope="session")
def survey_table() -> pd.DataFrame:
    world = ChannelWorld(ChannelParams(nakagami_m=1.3, sensitivity_dbm=-95.0), seed=4)
    return world.simulate_table(star_routes()).drop(columns=["distance_m"])


@pytest.fixture(scope="session")
def kolakowski() -> pd.DataFrame:
    spec = importlib.util.spec_from_file_location("report_kolakowski",
                                                  ANALYSIS_TESTS / "kolakowski.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.load_table()
