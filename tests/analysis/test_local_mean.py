"""Local mean in linear power, the averaging-domain trap, and route distance."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from daq.analysis.errors import AnalysisError
from daq.analysis.geometry import link_distance_m, route_distance_m, wavelength_m
from daq.analysis.local_mean import local_mean


def test_wavelength_at_2_4_ghz() -> None:
    assert wavelength_m(2400.0) == pytest.approx(0.1249, abs=1e-4)
    with pytest.raises(ValueError, match="positive"):
        wavelength_m(0.0)


def test_db_averaging_of_rayleigh_power_is_biased() -> None:
    # 1e5 exponential samples: SE of the dB mean is 5.57/√1e5 = 0.018 dB, of the std ≈ 0.02 dB.
    rng = np.random.default_rng(5)
    p_db = 10 * np.log10(rng.exponential(1.0, 100_000))
    s = np.zeros(p_db.size)  # one window holding every sample
    lin = local_mean(s, p_db, window_lambda=1.0, wavelength_m=0.125)
    db = local_mean(s, p_db, window_lambda=1.0, wavelength_m=0.125, average="db")
    assert db.mean_db[0] == pytest.approx(-2.51, abs=0.05)
    assert np.std(p_db) == pytest.approx(5.57, abs=0.05)
    assert lin.mean_db[0] == pytest.approx(0.0, abs=0.05)


def test_local_mean_of_36_rayleigh_samples_spreads_0_73_db() -> None:
    # Exact from Gamma(36): std 0.73 dB, 83 % within ±1 dB; 1e4 windows give SE ≈ 0.005 dB and 0.4 %.
    rng = np.random.default_rng(6)
    windows, k = 10_000, 36
    groups = np.repeat(np.arange(windows), k)
    s = np.tile(np.arange(k) * 0.001, windows)  # 36 samples within 3.5 cm, window 12.5 cm
    p_db = 10 * np.log10(rng.exponential(1.0, windows * k))
    lm = local_mean(s, p_db, window_lambda=1.0, wavelength_m=0.125, groups=groups)
    first = lm.mean_db[::k]
    assert np.all(lm.n_window == k)
    assert np.std(first) == pytest.approx(0.73, abs=0.03)
    assert np.mean(np.abs(first) <= 1.0) == pytest.approx(0.83, abs=0.02)


def test_window_is_centred_and_skips_lost_samples() -> None:
    s = np.arange(10) * 0.1
    p = np.array([-50, -50, np.nan, -60, -50, -50, -50, -50, -50, -50], dtype=float)
    lm = local_mean(s, p, window_lambda=2.0, wavelength_m=0.1, min_samples=3)  # W = 0.2 m
    assert np.isnan(lm.mean_db[2])
    assert lm.n_window[3] == 2  # s = 0.2 (lost) and 0.3, 0.4 -> 0.3 and 0.4 valid
    expected = 10 * np.log10((10 ** -6 + 10 ** -5) / 2)
    assert lm.mean_db[3] == pytest.approx(expected)
    assert lm.fraction_below_min > 0


def test_bad_window_is_rejected() -> None:
    with pytest.raises(AnalysisError, match="window"):
        local_mean(np.zeros(3), np.zeros(3), window_lambda=0.0, wavelength_m=0.125)


def test_route_distance_ignores_standing_and_keeps_groups_apart() -> None:
    df = pd.DataFrame(
        {
            "rx_x_m": [0.0, 1.0, 1.0, 1.0, 5.0, 0.0, 2.0],
            "rx_y_m": [0.0] * 7,
            "route": ["a", "a", "a", "a", "a", "b", "b"],
        }
    )
    s = route_distance_m(df, ["route"])
    assert s.tolist() == [0.0, 1.0, 1.0, 1.0, 5.0, 0.0, 2.0]
    interleaved = df.iloc[[0, 5, 1, 6, 2, 3, 4]].reset_index(drop=True)
    s2 = route_distance_m(interleaved, ["route"])
    assert s2.tolist() == [0.0, 0.0, 1.0, 2.0, 1.0, 1.0, 5.0]


def test_link_distance_is_three_dimensional() -> None:
    df = pd.DataFrame(
        {"rx_x_m": [3.0], "rx_y_m": [0.0], "tx_x_m": [0.0], "tx_y_m": [0.0],
         "tx_z_m": [1.5], "rx_z_m": [0.27]}
    )
    assert link_distance_m(df)[0] == pytest.approx(np.hypot(3.0, 1.23))
    planar = df.drop(columns=["tx_z_m", "rx_z_m"])
    assert link_distance_m(planar)[0] == pytest.approx(3.0)
    assert link_distance_m(planar, tx_z_m=1.5, rx_z_m=0.27)[0] == pytest.approx(np.hypot(3.0, 1.23))
