"""The full analysis on simulated tables (known parameters) and on bad input: each failed fit is
named with its reason and the other fits are still reported."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from daq.analysis.errors import AnalysisError
from daq.analysis.pipeline import AnalysisConfig, analyze_table
from daq.sim.channel import ChannelParams, ChannelWorld

FAST = dict(n_boot=200, xc_boot=100, gof_boot=0)


def _star_routes(spacing_m: float = 0.02, length_m: float = 60.0) -> pd.DataFrame:
    """Four radial routes from 1 m to `length_m` away from a TX at the origin."""
    frames = []
    for k, angle in enumerate(np.radians([0.0, 90.0, 180.0, 270.0])):
        r = np.arange(1.0, length_m, spacing_m)
        frames.append(pd.DataFrame({
            "rx_x_m": r * np.cos(angle), "rx_y_m": r * np.sin(angle), "tx_x_m": 0.0,
            "tx_y_m": 0.0, "route": f"r{k}", "t_s": np.arange(r.size) * 0.05,
        }))
    return pd.concat(frames, ignore_index=True)


def _simulate(seed: int, **params: object) -> pd.DataFrame:
    world = ChannelWorld(ChannelParams(sensitivity_dbm=None, quantize=False, **params), seed=seed)
    return world.simulate_table(_star_routes()).drop(columns=["distance_m"])


def test_recovers_path_loss_shadowing_and_xc_from_the_channel_model() -> None:
    # 4 routes × 59 m with Xc = 2 m: one realisation's σ has an SE of about σ·√(Xc/L) ≈ 0.37 dB
    # and Xc about 25 %, so we take medians over 6 seeds (SE ≈ 0.15 dB, 10 %) with tolerances
    # of about 2.5 SE, and ask the 95 % bootstrap CIs to hold the truth in ≥ 5 of 6 seeds.
    etas, sigmas, xcs, eta_hits, xc_hits = [], [], [], 0, 0
    for seed in range(6):
        table = _simulate(seed, nakagami_m=None, shadowing_sigma_db=4.0, shadowing_xc_m=2.0)
        result = analyze_table(table, AnalysisConfig(**FAST, seed=seed))
        assert result.pooled.errors == {}
        pl, gd = result.pooled.path_loss, result.pooled.gudmundson
        assert pl is not None and gd is not None and gd.ci is not None
        etas.append(pl.eta)
        sigmas.append(result.pooled.shadowing[0].sigma_db)  # 0.4λ: barely smooths Xc = 2 m
        xcs.append(gd.xc_m)
        eta_hits += pl.ci["eta"][0] <= 3.0 <= pl.ci["eta"][1]
        xc_hits += gd.ci[0] <= 2.0 <= gd.ci[1]
    assert np.median(etas) == pytest.approx(3.0, abs=0.1)
    assert np.median(sigmas) == pytest.approx(4.0, abs=0.4)
    assert np.median(xcs) == pytest.approx(2.0, rel=0.25)
    assert eta_hits >= 5 and xc_hits >= 5


def test_recovers_nakagami_m_from_the_channel_model() -> None:
    # No shadowing, m = 1.3. n_eff ≈ 3800 gives SE(m) ≈ 0.03; normalising by the 10λ local mean
    # (≈ 20 independent samples per window) raises m by about 1/20, so the band is +0 to +10 %.
    table = _simulate(1, nakagami_m=1.3, shadowing_sigma_db=0.0)
    result = analyze_table(table, AnalysisConfig(n_boot=0, xc_boot=0, gof_boot=50))
    fit = result.pooled.fading_all
    assert fit is not None
    assert 1.3 <= fit.m <= 1.3 * 1.10
    assert fit.loglik_nakagami > fit.loglik_lognormal
    sections = result.pooled.fading
    assert len(sections) == 4  # one per route (no heading column)
    assert all(1.2 <= s.m <= 1.5 for s in sections)


def test_json_has_the_documented_keys() -> None:
    table = _simulate(2, nakagami_m=1.3)
    doc = analyze_table(table, AnalysisConfig(**FAST)).to_dict()
    json.dumps(doc, allow_nan=False)
    assert {"beta_db", "eta", "sigma_db", "d0_m", "n", "ci"} <= set(doc["path_loss"])
    assert [s["window_lambda"] for s in doc["shadowing"]] == [0.4, 1.0, 10.0]
    assert all("sigma_db" in s for s in doc["shadowing"])
    assert {"xc_m", "ci", "warning"} <= set(doc["gudmundson"])
    for section in doc["fading"]:
        assert {"m", "m_corrected", "n", "k_rice", "ks_nakagami", "ks_lognormal",
                "loglik_nakagami", "loglik_lognormal"} <= set(section)
    assert doc["antennas"][0]["antenna"] == "unspecified"
    assert doc["errors"] == {}
    assert doc["provenance"]["package_version"]


def _small(seed: int = 0, n: int = 400) -> pd.DataFrame:
    return _simulate(seed, nakagami_m=1.3).iloc[:: max(1, 23600 // n)].reset_index(drop=True)


def test_empty_table_is_a_clear_error() -> None:
    empty = _small().iloc[:0]
    with pytest.raises(AnalysisError, match="empty"):
        analyze_table(empty)
    with pytest.raises(AnalysisError, match="missing column"):
        analyze_table(pd.DataFrame({"t_s": [0.0]}))


def test_tiny_table_reports_every_failed_fit() -> None:
    result = analyze_table(_small().iloc[:2], AnalysisConfig(**FAST))
    errors = result.pooled.errors
    assert "only 2 usable samples" in errors["path_loss"]
    assert "distinct position" in errors["gudmundson"]
    assert any("distinct position" in w for w in result.pooled.warnings)
    assert result.to_dict()["errors"] == errors


def test_single_distance_keeps_the_fading_fit() -> None:
    rng = np.random.default_rng(0)
    n = 2000
    angle = np.arange(n) * 0.02 / 5.0  # 2 cm steps on a circle of 5 m around the TX
    table = pd.DataFrame({
        "t_s": np.arange(n) * 0.1, "rx_x_m": 5.0 * np.cos(angle),
        "rx_y_m": 5.0 * np.sin(angle), "tx_x_m": 0.0, "tx_y_m": 0.0, "tx_z_m": 0.0,
        "rx_z_m": 0.0, "rssi_dbm": -60 + 10 * np.log10(rng.gamma(1.3, 1 / 1.3, n)),
    })
    result = analyze_table(table, AnalysisConfig(**FAST, windows_lambda=(10.0,)))
    assert "single distance" in result.pooled.errors["path_loss"]
    assert "shadowing[10λ]" in result.pooled.errors
    assert result.pooled.fading_all is not None
    assert result.pooled.fading_all.m == pytest.approx(1.3, rel=0.15)


def test_sensitivity_at_or_above_every_sample_is_a_clear_error() -> None:
    table = _small()
    table["rssi_dbm"] = -100.0
    with pytest.raises(AnalysisError, match="at or above every real sample"):
        analyze_table(table, AnalysisConfig(**FAST, censoring="tobit", sensitivity_dbm=-100.0))


def test_tobit_through_the_pipeline_uses_the_sensitivity() -> None:
    world = ChannelWorld(ChannelParams(nakagami_m=None, quantize=False, sensitivity_dbm=-85.0,
                                       shadowing_sigma_db=6.0), seed=3)
    table = world.simulate_table(_star_routes()).drop(columns=["distance_m"])
    assert table["rssi_dbm"].isna().mean() > 0.02
    quick = dict(FAST, n_boot=40)
    ols = analyze_table(table, AnalysisConfig(**quick))
    tobit = analyze_table(table, AnalysisConfig(**quick, censoring="tobit",
                                                sensitivity_dbm=-85.0, loss_model="censored"))
    assert tobit.pooled.path_loss is not None and ols.pooled.path_loss is not None
    assert tobit.pooled.path_loss.method == "tobit"
    assert tobit.pooled.path_loss.n_censored > 0
    # Dropping the lost samples flattens the line (η ≈ 2.3 here); the censored fit restores it.
    assert ols.pooled.path_loss.eta < 2.6
    assert tobit.pooled.path_loss.eta == pytest.approx(3.0, abs=0.15)
    assert "tobit" in tobit.pooled.path_loss.ci_method



def test_nan_positions_unsorted_times_and_duplicates_are_cleaned_and_reported() -> None:
    clean = _small(4, n=3000)
    base = analyze_table(clean, AnalysisConfig(**FAST))
    messy = pd.concat([clean, clean.iloc[:50]], ignore_index=True)  # 50 duplicates
    messy = messy.sample(frac=1.0, random_state=1).reset_index(drop=True)  # shuffled times
    bad = pd.DataFrame([clean.iloc[0].to_dict()] * 3)
    bad["rx_x_m"] = np.nan
    bad["t_s"] = [1e6, 1e6 + 1, 1e6 + 2]
    messy = pd.concat([messy, bad], ignore_index=True)
    result = analyze_table(messy, AnalysisConfig(**FAST))
    warnings = " | ".join(result.pooled.warnings)
    assert "50 duplicate rows dropped" in warnings
    assert "3 rows with NaN/inf time or position dropped" in warnings
    assert "not in time order" in warnings
    assert result.pooled.path_loss.eta == pytest.approx(base.pooled.path_loss.eta, abs=1e-9)
    assert result.pooled.gudmundson.xc_m == pytest.approx(base.pooled.gudmundson.xc_m, abs=1e-9)


def test_groups_by_route_and_link() -> None:
    table = _simulate(5, nakagami_m=1.3)
    result = analyze_table(table, AnalysisConfig(**FAST, by=("route",)))
    assert [g.label for g in result.groups] == [{"route": f"r{k}"} for k in range(4)]
    assert all(g.path_loss is not None for g in result.groups)
    spread = result.data["eta_by_group"]
    etas = [g.path_loss.eta for g in result.groups]
    assert spread["min"] == min(etas) and spread["max"] == max(etas) and spread["n_groups"] == 4
    with pytest.raises(AnalysisError, match="no such column"):
        analyze_table(table, AnalysisConfig(by=("floor",)))


def test_kolakowski_reference_recipe_through_the_pipeline(kolakowski: pd.DataFrame) -> None:
    config = AnalysisConfig(d_min_m=0.0, windows_lambda=(10.0,), n_boot=200, xc_boot=0,
                            gof_boot=0, h_max_m=3.0, pool_chains=True)
    result = analyze_table(kolakowski, config)
    bands = {"1": (1.515, 7.70, 6.27), "2": (2.536, 6.35, 4.88), "3": (1.841, 5.06, 3.50),
             "4": (2.227, 7.36, 5.84), "5": (3.124, 6.04, 4.72), "6": (2.036, 6.83, 5.39)}
    assert [g.label["tx_id"] for g in result.groups] == sorted(bands)
    for g in result.groups:
        eta, sigma_raw, sigma_10 = bands[g.label["tx_id"]]
        assert g.path_loss.eta == pytest.approx(eta, abs=0.15)
        assert g.path_loss.sigma_db == pytest.approx(sigma_raw, abs=0.25)
        assert g.shadowing[0].sigma_db == pytest.approx(sigma_10, abs=0.3)
        # Route blocks of 5·Xc on a route that revisits a small flat: CIs far wider than OLS.
        lo, hi = g.path_loss.ci["eta"]
        assert hi - lo > 6 * g.path_loss.se_ols["eta"]
        assert g.fading_all.loglik_nakagami > g.fading_all.loglik_lognormal
        # 249 m of route inside a flat about 10 m across: one patch of the shadowing field.
        assert "record too small for Xc" in (g.gudmundson.warning or "")
        dual = g.dual_slope
        assert not dual.selected or 0.5 <= min(dual.eta1, dual.eta2) <= max(dual.eta1, dual.eta2)
    assert any("pooled over 6 links: one β per link" in w for w in result.pooled.warnings)
    pooled = result.pooled.path_loss
    assert sorted(pooled.beta_by_device_db) == [f"tx_id={k}, rx_id=tag" for k in "123456"]
    # The common η lies between the anchors' own exponents, and separate β per anchor explain
    # more than a single β (σ 6.97 dB with one β).
    assert 1.515 < pooled.eta < 3.124
    assert pooled.sigma_db < 6.9
    assert "dual slope is fitted per link" in result.pooled.errors["dual_slope"]


def test_missing_labels_form_their_own_group() -> None:
    table = _simulate(6, nakagami_m=1.3).iloc[::4].reset_index(drop=True)
    table["route"] = table["route"].astype(object)
    table.loc[table["route"] == "r3", "route"] = None
    result = analyze_table(table, AnalysisConfig(**FAST, by=("route",)))
    assert [g.label["route"] for g in result.groups] == ["nan", "r0", "r1", "r2"]
    assert result.groups[0].n_rows == int(table["route"].isna().sum())


def test_heading_dependent_gain_is_warned() -> None:
    table = _simulate(7, nakagami_m=None, shadowing_sigma_db=2.0).iloc[::4].reset_index(drop=True)
    table["rx_heading_deg"] = np.repeat([0.0, 90.0, 180.0, 270.0], np.ceil(len(table) / 4))[
        :len(table)]
    quiet = analyze_table(table, AnalysisConfig(**FAST))
    assert not any("depends on heading" in w for w in quiet.pooled.warnings)
    table.loc[table["rx_heading_deg"] == 90.0, "rssi_dbm"] += 8.0  # a directional antenna
    loud = analyze_table(table, AnalysisConfig(**FAST))
    assert any("depends on heading" in w for w in loud.pooled.warnings)


def test_moving_transmitter_is_flagged_for_xc() -> None:
    table = _simulate(8, nakagami_m=1.3).iloc[::2].reset_index(drop=True)
    fixed = analyze_table(table, AnalysisConfig(**FAST))
    assert "transmitter moves" not in (fixed.pooled.gudmundson.warning or "")
    table["tx_x_m"] = np.linspace(0.0, 2.0, len(table))  # both ends move
    moving = analyze_table(table, AnalysisConfig(**FAST))
    assert "transmitter moves by up to 2 m" in moving.pooled.gudmundson.warning


def test_without_keep_rows_the_same_estimates_and_no_figure_arrays() -> None:
    table = _simulate(7, nakagami_m=1.3, shadowing_sigma_db=4.0, shadowing_xc_m=2.0)
    table.loc[table.index[::37], "rssi_dbm"] = np.nan  # lost samples: not every row usable
    config = AnalysisConfig(**FAST, by=("route",))
    kept = analyze_table(table, config)
    lean = analyze_table(table, config, keep_rows=False)
    assert json.dumps(lean.to_dict(), sort_keys=True) == json.dumps(kept.to_dict(),
                                                                    sort_keys=True)
    for full, small in zip((kept.pooled, *kept.groups), (lean.pooled, *lean.groups),
                           strict=True):
        assert full.shadowing and all(s.residual_db.size == full.n_rows for s in full.shadowing)
        assert all(s.residual_db.size == 0 for s in small.shadowing)
        figure_columns = [c for c in full.frame.columns if c.startswith("local_mean_")]
        assert len(figure_columns) == len(config.windows_lambda)
        assert not [c for c in small.frame.columns if c.startswith("local_mean_")]
        assert list(small.frame.columns) == [c for c in full.frame.columns
                                             if c not in figure_columns]
