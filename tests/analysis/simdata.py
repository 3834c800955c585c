"""Small seeded generators of channel data with known parameters (path loss, AR(1)/GRF shadowing,
Nakagami fading), for recovery tests of the estimators."""

from __future__ import annotations

import numpy as np
import pandas as pd

LAMBDA_M = 0.125


def log_uniform_distances(rng: np.random.Generator, n: int, lo_m: float, hi_m: float) -> np.ndarray:
    return np.exp(rng.uniform(np.log(lo_m), np.log(hi_m), n))


def ar1_shadowing(
    rng: np.random.Generator, s_m: np.ndarray, xc_m: float, sigma_db: float
) -> np.ndarray:
    """Gaussian shadowing with covariance σ² exp(−|Δs|/Xc) along sorted positions s (m)."""
    out = np.empty(s_m.size)
    out[0] = rng.normal(0.0, sigma_db)
    rho = np.exp(-np.diff(s_m) / xc_m)
    innovations = rng.normal(0.0, 1.0, s_m.size - 1) * sigma_db * np.sqrt(1.0 - rho**2)
    for i in range(1, s_m.size):
        out[i] = rho[i - 1] * out[i - 1] + innovations[i - 1]
    return out


def ar1_fast(rng: np.random.Generator, n: int, rho: float, sigma_db: float) -> np.ndarray:
    """AR(1) with constant spacing, vectorised through scipy's lfilter."""
    from scipy.signal import lfilter

    e = rng.normal(0.0, sigma_db * np.sqrt(1.0 - rho * rho), n)
    e[0] = rng.normal(0.0, sigma_db)
    return lfilter([1.0], [1.0, -rho], e)


def radial_route_table(
    rng: np.random.Generator,
    *,
    d_lo_m: float = 1.0,
    d_hi_m: float = 30.0,
    spacing_m: float = 0.01,
    beta_db: float = -40.0,
    eta: float = 3.0,
    sigma_db: float = 4.0,
    xc_m: float = 2.0,
    m: float | None = 1.25,
    route: str = "r1",
) -> pd.DataFrame:
    """A receiver driving straight away from a TX at the origin (z = 0): measurement table rows."""
    s = np.arange(0.0, d_hi_m - d_lo_m, spacing_m)
    d = d_lo_m + s
    shadow = ar1_fast(rng, s.size, float(np.exp(-spacing_m / xc_m)), sigma_db)
    fading_db = 10 * np.log10(rng.gamma(m, 1.0 / m, s.size)) if m else 0.0
    power = beta_db - 10 * eta * np.log10(d) + shadow + fading_db
    return pd.DataFrame(
        {
            "t_s": s / 0.5,
            "rx_x_m": d,
            "rx_y_m": np.zeros_like(d),
            "tx_x_m": 0.0,
            "tx_y_m": 0.0,
            "rssi_dbm": power,
            "route": route,
            "channel_mhz": 2398.3,
        }
    )
