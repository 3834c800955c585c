"""Statistics of the channel model against its parameters, with tolerances from sample sizes.

Each tolerance is 4 standard errors of the estimator for the stated (effective) sample size,
so a correct model fails with probability < 1e-4 per check; seeds are fixed.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.special import digamma, j0

from daq.floorplan import FloorPlan
from daq.sim.channel import ChannelConfigError, ChannelParams, ChannelWorld
from daq.sim.channel_antenna import AntennaPattern
from daq.sim.channel_fading import SosFading, filtered_route_gain
from daq.sim.channel_shadowing import ar1_shadowing_db, gaussian_field_db

LAMBDA = 299_792_458.0 / 2437e6


def circle_route(n: int, spacing_m: float, radius_m: float = 300.0) -> pd.DataFrame:
    """RX on an arc at constant distance from a TX at the origin (path loss constant)."""
    ang = np.arange(n) * spacing_m / radius_m
    return pd.DataFrame({"rx_x_m": radius_m * np.cos(ang), "rx_y_m": radius_m * np.sin(ang),
                         "tx_x_m": 0.0, "tx_y_m": 0.0, "rx_z_m": 1.5, "tx_z_m": 1.5})


def test_path_loss_slope_and_intercept() -> None:
    n, m, sigma = 2000, 1.3, 4.0
    rng = np.random.default_rng(5)
    d = np.exp(rng.uniform(np.log(1.0), np.log(60.0), n))
    phi = rng.uniform(0, 2 * np.pi, n)
    route = pd.DataFrame({"rx_x_m": d * np.cos(phi), "rx_y_m": d * np.sin(phi), "tx_x_m": 0.0,
                          "tx_y_m": 0.0, "rx_z_m": 1.0, "tx_z_m": 1.0, "route": np.arange(n)})
    world = ChannelWorld(ChannelParams(beta_dbm=-40, eta=3.0, shadowing_sigma_db=sigma, nakagami_m=m,
                                       sensitivity_dbm=None), seed=3)
    t = world.simulate_table(route)
    x = -10 * np.log10(t["distance_m"].to_numpy())
    y = t["rssi_dbm"].to_numpy()
    eta_hat, beta_hat = np.polyfit(x, y, 1)
    resid = y - (beta_hat + eta_hat * x)
    se_eta = resid.std(ddof=2) / (x.std() * np.sqrt(n))
    se_beta = resid.std(ddof=2) * np.sqrt(1 / n + x.mean() ** 2 / (n * x.var()))
    mean_fading_db = 10 / np.log(10) * (digamma(m) - np.log(m))  # E[10 log10 p], p ~ Gamma(m, 1/m)
    assert abs(eta_hat - 3.0) < 4 * se_eta, (eta_hat, se_eta)
    assert abs(beta_hat - (-40 + mean_fading_db)) < 4 * se_beta, (beta_hat, se_beta)


def test_shadowing_sigma_and_decorrelation_distance() -> None:
    sigma, xc, dx, n = 4.0, 2.0, 0.05, 40000  # 2 km of route: n_eff ≈ L/(2 Xc) = 500
    world = ChannelWorld(ChannelParams(beta_dbm=-30, eta=2.0, shadowing_sigma_db=sigma, shadowing_xc_m=xc,
                                       nakagami_m=None, quantize=False, sensitivity_dbm=None), seed=11)
    t = world.simulate_table(circle_route(n, dx, radius_m=400.0))
    s = t["rssi_dbm"].to_numpy() - (t["true_power_dbm"] - t["shadowing_db"]).to_numpy()
    n_eff = n * dx / (2 * xc)
    assert abs(s.std() - sigma) < 4 * sigma / np.sqrt(2 * n_eff)
    # AR(1) lag-one estimator: sd(φ̂) = √((1−φ²)/n), propagated to Xc = −Δ/ln φ
    phi = np.exp(-dx / xc)
    phi_hat = np.sum(s[1:] * s[:-1]) / np.sum(s[:-1] ** 2)
    xc_hat = -dx / np.log(phi_hat)
    sd_xc = np.sqrt((1 - phi**2) / n) * dx / (phi * np.log(phi) ** 2)
    assert abs(xc_hat - xc) < 4 * sd_xc, (xc_hat, sd_xc)
    # exponential shape: ρ at lag Xc ≈ e^{-1}, at 2 Xc ≈ e^{-2}
    k = int(xc / dx)
    rho1 = np.corrcoef(s[:-k], s[k:])[0, 1]
    rho2 = np.corrcoef(s[:-2 * k], s[2 * k:])[0, 1]
    assert abs(rho1 - np.exp(-1)) < 0.1 and abs(rho2 - np.exp(-2)) < 0.1


def test_ar1_exact_for_irregular_spacing_and_standing_still() -> None:
    rng = np.random.default_rng(2)
    steps = rng.choice([0.0, 0.01, 0.3, 2.5], size=60001)
    s = np.cumsum(steps)
    v = ar1_shadowing_db(s, 3.0, 1.0, rng)
    assert np.all(v[1:][steps[1:] == 0] == v[:-1][steps[1:] == 0])  # no move, same value
    sel = steps[1:] == 0.3
    pairs = np.corrcoef(v[:-1][sel], v[1:][sel])[0, 1]
    assert abs(pairs - np.exp(-0.3)) < 4 * (1 - np.exp(-0.6)) / np.sqrt(sel.sum())
    assert abs(v.std() - 3.0) < 0.15


def test_nakagami_m_of_the_fading() -> None:
    m = 1.8
    world = ChannelWorld(ChannelParams(beta_dbm=-30, eta=2.0, shadowing_sigma_db=0.0, nakagami_m=m,
                                       quantize=False, sensitivity_dbm=None), seed=4)
    n = 20000  # one sample per wavelength: |ρ_power| ≤ J0²(2π) ≈ 0.05
    t = world.simulate_table(circle_route(n, LAMBDA))
    p = 10 ** (t["fading_db"].to_numpy() / 10)
    m_hat = p.mean() ** 2 / p.var()
    se = np.sqrt(2 * m * (m + 1) / n)  # asymptotic sd of the moment estimator of a gamma shape
    assert abs(m_hat - m) < 4 * se * 1.2, (m_hat, se)  # 1.2: residual correlation at λ spacing
    assert abs(p.mean() - 1.0) < 4 * np.sqrt(1 / m / n) * 1.2


def test_fading_decorrelates_like_clarke() -> None:
    s = np.arange(400000) * LAMBDA / 40
    g = filtered_route_gain(s, LAMBDA, 1.0, np.random.default_rng(9))
    for lag_lambda in (0.1, 0.2, 0.38, 0.5, 1.0):
        k = int(round(lag_lambda * 40))
        rho = np.corrcoef(g[:-k], g[k:])[0, 1]
        expected = j0(2 * np.pi * k / 40) ** 2  # Rayleigh power correlation = |J0|²
        assert abs(rho - expected) < 0.04, (lag_lambda, rho, expected)
    assert abs(g.mean() - 1) < 0.05 and abs(g.var() - 1) < 0.1


def test_sos_field_mean_correlation_and_reproducibility() -> None:
    f = SosFading.create(2437, 1.0, np.random.default_rng(1), sinusoids=32)
    x = np.column_stack([np.arange(200000) * LAMBDA / 20, np.zeros(200000)])
    g = f.gain_power(x, np.zeros(2))
    assert abs(g.mean() - 1) < 0.1
    k = 8  # 0.4 λ
    assert abs(np.corrcoef(g[:-k], g[k:])[0, 1]) < 0.1
    f2 = SosFading.create(2437, 1.0, np.random.default_rng(1), sinusoids=32)
    assert np.array_equal(f2.gain_power(x[:100], np.zeros(2)), g[:100])


def test_gaussian_field_sigma_and_correlation() -> None:
    sigma, xc, cell = 4.0, 2.0, 0.25
    vals = []
    rhos = []
    for seed in range(4):
        f = gaussian_field_db((256, 256), cell, sigma, xc, np.random.default_rng(seed))
        v = f.values_db
        vals.append(v.var())
        k = int(xc / cell)
        a = v - v.mean()
        rhos.append(np.mean(a[:, :-k] * a[:, k:]) / a.var())
        assert f.clipped_eigen_share < 1e-3
    # 4 fields of 64 m × 64 m with Xc = 2 m: each holds ≈ (64/2)²/(2π) ≈ 160 independent patches
    assert abs(np.sqrt(np.mean(vals)) - sigma) < 0.5
    assert abs(np.mean(rhos) - np.exp(-1)) < 0.08


def test_obstacle_loss_along_known_segment_is_exact() -> None:
    plan = FloorPlan.from_mapping({
        "name": "t", "bounds_m": [0, 0, 20, 20],
        "walls": [{"points": [[5, 0], [5, 20]], "thickness_m": 0.2, "attenuation_db_per_m": 20.0}],
        "obstacles": [{"name": "box", "polygon": [[8, 9], [9, 9], [9, 11], [8, 11]],
                       "attenuation_db_per_m": 10.0}],
    }, source="t")
    params = ChannelParams(quantize=False, sensitivity_dbm=None)
    route = pd.DataFrame({"rx_x_m": np.linspace(12, 14, 50), "rx_y_m": 10.0, "tx_x_m": 1.0, "tx_y_m": 10.0})
    free = ChannelWorld(params, None, seed=1).simulate_table(route)
    walled = ChannelWorld(params, plan, seed=1).simulate_table(route)
    np.testing.assert_allclose(walled["obstacle_db"], 0.2 * 20 + 1.0 * 10)
    np.testing.assert_allclose(free["rssi_dbm"] - walled["rssi_dbm"], 14.0, atol=1e-9)


def test_directional_antennas_and_pointing() -> None:
    ant = AntennaPattern.directional()
    assert ant.gain_db(0.0) == 15.0
    assert ant.gain_db(10.5) == pytest.approx(12.0)  # half the 21° beam: −3 dB
    assert ant.gain_db(0.0, 8.5) == pytest.approx(12.0)
    assert ant.gain_db(180.0) == pytest.approx(-15.0)  # front-to-back 30 dB
    params = ChannelParams(tx_antenna=ant, rx_antenna=ant, shadowing_sigma_db=0, nakagami_m=None,
                           quantize=False, sensitivity_dbm=None, tx_height_m=1.0, rx_height_m=1.0)
    route = pd.DataFrame({"rx_x_m": [10.0, 10.0, 10.0], "rx_y_m": 0.0, "tx_x_m": 0.0, "tx_y_m": 0.0,
                          "tx_pointing_deg": [0.0, 10.5, 0.0], "rx_pointing_deg": [180.0, 180.0, 0.0]})
    t = ChannelWorld(params, seed=0).simulate_table(route)
    assert t["antenna_gain_db"].tolist() == pytest.approx([30.0, 27.0, 0.0])


def test_quantisation_sensitivity_floor_and_seed() -> None:
    params = ChannelParams(beta_dbm=-40, eta=3.0, sensitivity_dbm=-85.0, noise_db=1.0)
    route = pd.DataFrame({"rx_x_m": np.linspace(1, 80, 3000), "rx_y_m": 0.0, "tx_x_m": 0.0, "tx_y_m": 0.0})
    a = ChannelWorld(params, seed=7).simulate_table(route)
    b = ChannelWorld(params, seed=7).simulate_table(route)
    c = ChannelWorld(params, seed=8).simulate_table(route)
    pd.testing.assert_frame_equal(a, b)
    assert not np.allclose(a["true_power_dbm"], c["true_power_dbm"])
    got = a["rssi_dbm"].dropna()
    assert np.all(got == np.round(got)) and got.min() >= -85
    below = a["below_sensitivity"].to_numpy()
    assert below.any() and np.all(np.isnan(a["rssi_dbm"].to_numpy()[below]))
    assert list(a.columns[:6]) == ["rx_x_m", "rx_y_m", "tx_x_m", "tx_y_m", "t_s", "route"]


def test_stream_matches_statistics_and_config_errors(tmp_path) -> None:
    world = ChannelWorld(ChannelParams(shadowing_sigma_db=0, nakagami_m=None, quantize=True), seed=1)
    stream = world.stream()
    rssi, true = stream.sample(np.array([0, 0, 1.5]), np.array([10, 0, 0.27]))
    d = np.hypot(10, 1.23)
    assert true == pytest.approx(-40 - 30 * np.log10(d)) and rssi == round(true)
    with pytest.raises(ChannelConfigError, match="channel.fading.bogus"):
        ChannelParams.from_mapping({"fading": {"bogus": 1}}, source="c.yaml")
    with pytest.raises(ChannelConfigError, match="nakagami_m"):
        ChannelParams.from_mapping({"fading": {"nakagami_m": 0.2}}, source="c.yaml")
    cfg = tmp_path / "c.yaml"
    cfg.write_text("seed: 4\nchannel: {eta: 2.5, shadowing: {sigma_db: 3, xc_m: 1.5, mode: field}}\n"
                   "floor_plan: {name: x, bounds_m: [0, 0, 10, 10]}\n")
    w = ChannelWorld.from_yaml(cfg)
    assert w.params.eta == 2.5 and w.seed == 4 and w.plan is not None
    s = w.stream()
    vals = [s.sample(np.array([0, 0, 1.5]), np.array([x, 5, 0.27]))[1] for x in (2.0, 2.0, 8.0)]
    assert vals[0] == vals[1]


def test_field_mode_gives_the_same_shadowing_where_routes_cross() -> None:
    plan = FloorPlan.from_mapping({"name": "f", "bounds_m": [0, 0, 20, 20]}, source="t")
    params = ChannelParams(shadowing_mode="field", shadowing_sigma_db=4.0, nakagami_m=None,
                           quantize=False, sensitivity_dbm=None)
    x = np.linspace(1, 19, 181)
    route = pd.DataFrame({"rx_x_m": np.concatenate([x, np.full_like(x, 10.0)]),
                          "rx_y_m": np.concatenate([np.full_like(x, 10.0), x]),
                          "tx_x_m": 0.0, "tx_y_m": 0.0, "route": ["h"] * 181 + ["v"] * 181})
    t = ChannelWorld(params, plan, seed=2).simulate_table(route)
    h = t[(t["route"] == "h") & np.isclose(t["rx_x_m"], 10.0)]["shadowing_db"].iloc[0]
    v = t[(t["route"] == "v") & np.isclose(t["rx_y_m"], 10.0)]["shadowing_db"].iloc[0]
    assert h == pytest.approx(v) and t["shadowing_db"].std() > 0.5
    big = FloorPlan.from_mapping({"name": "big", "bounds_m": [0, 0, 5000, 5000]}, source="t")
    with pytest.raises(ChannelConfigError, match="too large"):
        ChannelWorld(params, big, seed=2).simulate_table(route)


def test_standing_still_only_receiver_noise_varies_and_offset_shifts() -> None:
    n, noise = 2000, 1.5
    route = pd.DataFrame({"rx_x_m": np.full(n, 7.0), "rx_y_m": 3.0, "tx_x_m": 0.0, "tx_y_m": 0.0})
    base = ChannelParams(noise_db=noise, quantize=False, sensitivity_dbm=None)
    t = ChannelWorld(base, seed=3).simulate_table(route)
    assert t["true_power_dbm"].nunique() == 1  # shadowing and fading are functions of place
    assert abs(t["rssi_dbm"].std() - noise) < 4 * noise / np.sqrt(2 * n)
    shifted = ChannelWorld(ChannelParams(noise_db=noise, quantize=False, sensitivity_dbm=None,
                                         card_offset_db=-6.0), seed=3).simulate_table(route)
    np.testing.assert_allclose(shifted["rssi_dbm"] - t["rssi_dbm"], -6.0)


def test_stream_fast_path_matches_table_deterministic_parts() -> None:
    plan = FloorPlan.from_mapping({
        "name": "t", "bounds_m": [0, 0, 20, 20],
        "walls": [{"points": [[5, 0], [5, 20]], "thickness_m": 0.3, "attenuation_db_per_m": 10.0}]}, source="t")
    ant = AntennaPattern.directional()
    params = ChannelParams(tx_antenna=ant, rx_antenna=ant, shadowing_sigma_db=0, nakagami_m=None,
                           quantize=False, sensitivity_dbm=None, card_offset_db=-3.0)
    world = ChannelWorld(params, plan, seed=0)
    poses = [((1.0, 2.0, 1.5), (9.0, 4.0, 0.3), 10.0, 200.0), ((1.0, 2.0, 1.5), (12.0, 9.0, 0.3), None, None)]
    route = pd.DataFrame({"tx_x_m": [1.0, 1.0], "tx_y_m": [2.0, 2.0], "tx_z_m": 1.5, "rx_x_m": [9.0, 12.0],
                          "rx_y_m": [4.0, 9.0], "rx_z_m": 0.3, "tx_pointing_deg": [10.0, np.nan],
                          "rx_pointing_deg": [200.0, np.nan]})
    table = world.simulate_table(route.iloc[:1])
    stream = world.stream()
    assert stream.sample(*poses[0])[1] == pytest.approx(table["true_power_dbm"].iloc[0])
    aligned = world.simulate_table(route.iloc[1:].drop(columns=["tx_pointing_deg", "rx_pointing_deg"]))
    assert stream.sample(*poses[1])[1] == pytest.approx(aligned["true_power_dbm"].iloc[0])
