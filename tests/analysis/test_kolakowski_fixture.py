"""Kolakowski BLE robot dataset (CC BY 4.0), reference recipe of the channel-analysis spec §10.1:
every anchor's fits fall inside the published bands."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from daq.analysis.fading import fit_fading
from daq.analysis.geometry import link_distance_m, route_distance_m
from daq.analysis.gudmundson import fit_gudmundson
from daq.analysis.local_mean import local_mean
from daq.analysis.pathloss import fit_path_loss
from daq.analysis.shadowing import fit_shadowing

LAMBDA_M = 0.125
# anchor: (β, η, σ_raw, σ_10λ, m_10λ, Xc log-fit); bands ±0.5 dB, ±0.15, ±0.25 dB, ±0.3 dB, ±0.2, ±0.35 m
REFERENCE = {
    "1": (-52.06, 1.515, 7.70, 6.27, 1.57, 2.16),
    "2": (-45.18, 2.536, 6.35, 4.88, 1.70, 1.47),
    "3": (-47.08, 1.841, 5.06, 3.50, 2.03, 1.13),
    "4": (-43.44, 2.227, 7.36, 5.84, 1.53, 1.46),
    "5": (-41.86, 3.124, 6.04, 4.72, 1.82, 1.30),
    "6": (-44.79, 2.036, 6.83, 5.39, 1.62, 2.06),
}
BANDS = (0.5, 0.15, 0.25, 0.3, 0.2, 0.35)


def _anchor(table: pd.DataFrame, anchor: str) -> pd.DataFrame:
    return table[table["tx_id"] == anchor].reset_index(drop=True)


def _recipe(g: pd.DataFrame, window_lambda: float = 10.0):
    s = route_distance_m(g)  # all rows in file order, before NaN removal
    d = link_distance_m(g)
    p = g["rssi_dbm"].to_numpy()
    lm = local_mean(s, p, window_lambda=window_lambda, wavelength_m=LAMBDA_M)
    shadow = fit_shadowing(d, lm, d_min_m=0.0)
    pn = 10 ** ((p - lm.mean_db) / 10)
    fading = fit_fading(pn[np.isfinite(pn)])
    return s, d, p, lm, shadow, fading


@pytest.mark.parametrize("anchor", sorted(REFERENCE))
def test_anchor_inside_reference_bands(kolakowski: pd.DataFrame, anchor: str) -> None:
    g = _anchor(kolakowski, anchor)
    s, d, p, lm, shadow, fading = _recipe(g)
    raw = fit_path_loss(d, p, d_min_m=0.0)
    xc = fit_gudmundson(
        g["rx_x_m"], g["rx_y_m"], shadow.residual_db, route_s_m=s, h_max_m=3.0, n_boot=0
    )
    got = (raw.beta_db, raw.eta, raw.sigma_db, shadow.sigma_db, fading.m, xc.xc_m)
    for name, value, ref, band in zip(
        ("beta", "eta", "sigma_raw", "sigma_10", "m_10", "xc"), got, REFERENCE[anchor], BANDS,
        strict=True,
    ):
        assert abs(value - ref) <= band, f"anchor {anchor} {name}: {value:.3f} vs {ref} ± {band}"
    # Nakagami beats lognormal by likelihood and KS distance at 10λ.
    assert fading.loglik_nakagami > fading.loglik_lognormal
    assert fading.ks_nakagami < fading.ks_lognormal


def test_anchor_4_near_field_cut_raises_eta(kolakowski: pd.DataFrame) -> None:
    g = _anchor(kolakowski, "4")
    d, p = link_distance_m(g), g["rssi_dbm"].to_numpy()
    fit = fit_path_loss(d, p, d_min_m=1.0)
    assert fit.eta > 2.4
    assert fit.n_excluded > 0


def test_anchor_1_sigma_and_m_fall_with_the_window(kolakowski: pd.DataFrame) -> None:
    g = _anchor(kolakowski, "1")
    sigmas, ms = [], []
    for w in (0.4, 1.0, 10.0, 40.0):
        *_, shadow, fading = _recipe(g, w)
        sigmas.append(shadow.sigma_db)
        ms.append(fading.m)
    assert sigmas == sorted(sigmas, reverse=True)
    assert ms == sorted(ms, reverse=True)
