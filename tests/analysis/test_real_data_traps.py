"""Traps of real tables: sentinels, correlated samples and model choice, grid data for Xc,
pooled receive chains, sparse sampling, window leakage in m, CLI validation, simulator truth.
Every table is drawn here by an independent generator with known parameters."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from scipy.signal import lfilter

from daq.analysis.errors import AnalysisError
from daq.analysis.fading import window_leakage_var_db2
from daq.analysis.pipeline import AnalysisConfig, analyze_table
from daq.analysis.sentinels import minimum_spike, not_heard
from daq.cli import main

FAST = dict(n_boot=0, xc_boot=0, gof_boot=0)


def line_route(seed: int, *, length_m: float = 300.0, spacing_m: float = 0.0625, m: float = 1.3,
               sigma_db: float = 4.0, xc_m: float = 2.0, eta: float = 3.0,
               eta2: float | None = None, break_m: float = 13.0, d_start_m: float = 1.0,
               offset_db: float = 0.0, antenna: str | None = None) -> pd.DataFrame:
    """A receiver on a straight line away from a TX: AR(1) shadowing along the route (exact
    exp(−Δs/Xc) correlation), independent Nakagami fading per λ/2 step."""
    rng = np.random.default_rng(seed)
    s = np.arange(0.0, length_m, spacing_m)
    rho = np.exp(-spacing_m / xc_m)
    e = rng.normal(0.0, sigma_db * np.sqrt(1 - rho * rho), s.size)
    e[0] = rng.normal(0.0, sigma_db)
    shadow = lfilter([1.0], [1.0, -rho], e)
    d = d_start_m + s
    mean = -40.0 - 10 * eta * np.log10(d)
    if eta2 is not None:
        mean -= 10 * (eta2 - eta) * np.log10(np.maximum(d / break_m, 1.0))
    power = mean + shadow + 10 * np.log10(rng.gamma(m, 1.0 / m, s.size)) + offset_db
    out = pd.DataFrame({"t_s": s, "rx_x_m": d, "rx_y_m": 0.0, "tx_x_m": 0.0, "tx_y_m": 0.0,
                        "rssi_dbm": power, "channel_mhz": 2400.0})
    if antenna is not None:
        out["antenna"] = antenna
    return out


# 1. sentinels -------------------------------------------------------------------------------

def test_sentinels_are_never_fitted_as_power() -> None:
    clean = line_route(1, length_m=60.0)
    table = clean.copy()
    weakest = table["rssi_dbm"] < np.percentile(table["rssi_dbm"], 8)
    table.loc[weakest, "rssi_dbm"] = -200.0  # a public dataset's "not heard"
    reference = analyze_table(clean[~weakest], AnalysisConfig(**FAST, dual_slope=False))
    result = analyze_table(table, AnalysisConfig(**FAST, dual_slope=False))
    assert result.data["not_heard"]["n_not_heard"] == int(weakest.sum())
    assert any("not heard" in w for w in result.pooled.warnings)
    # The same samples as the table without them: never −200 dBm "power".
    assert result.pooled.path_loss.eta == pytest.approx(reference.pooled.path_loss.eta, abs=1e-9)
    tobit = analyze_table(table, AnalysisConfig(**FAST, dual_slope=False, censoring="tobit"))
    lowest_real = float(table.loc[~weakest, "rssi_dbm"].min())
    assert tobit.data["sensitivity_dbm"] == pytest.approx(lowest_real)
    assert tobit.data["sensitivity_inferred"]
    # Censored are the sentinels only: the lowest real sample is not censored by itself.
    assert tobit.pooled.path_loss.n_censored == int(weakest.sum())
    assert tobit.pooled.path_loss.eta > reference.pooled.path_loss.eta


def test_named_sentinel_and_minimum_spike() -> None:
    rng = np.random.default_rng(3)
    real = np.round(rng.normal(-70, 6, 5000))  # 1-dB quantised, a natural tail
    assert minimum_spike(real) is None
    spiked = np.concatenate([real, np.full(300, -110.0)])  # far below the rest
    assert minimum_spike(spiked) == -110.0
    floor = np.where(real > -75, real, -75.0)  # a card reporting its floor for anything weaker
    assert minimum_spike(floor) == -75.0
    found = not_heard(np.r_[real, -100.0, -100.0], named_dbm=(-100.0,))
    assert found.n_named == 2 and found.n == 2


def test_no_sentinel_is_found_in_the_real_ble_fixture(kolakowski: pd.DataFrame) -> None:
    for _, anchor in kolakowski.groupby("tx_id"):
        assert not_heard(anchor["rssi_dbm"].to_numpy()).n == 0
    spiked = kolakowski["rssi_dbm"].fillna(-200.0).to_numpy()  # NaN shipped as −200 instead
    found = not_heard(spiked)
    assert found.n == int(kolakowski["rssi_dbm"].isna().sum()) and found.n_below_floor == found.n


def test_sensitivity_above_every_sample_is_refused() -> None:
    with pytest.raises(AnalysisError, match="at or above every real sample"):
        analyze_table(line_route(0, length_m=20.0), AnalysisConfig(
            **FAST, censoring="tobit", sensitivity_dbm=0.0))


# 2. model selection on correlated samples ----------------------------------------------------

@pytest.mark.parametrize("seed", range(4))
def test_single_slope_is_kept_on_correlated_single_slope_data(seed: int) -> None:
    result = analyze_table(line_route(100 + seed, length_m=120.0, spacing_m=0.02),
                           AnalysisConfig(**FAST))
    dual = result.pooled.dual_slope
    assert dual is not None and not dual.selected, dual.criterion
    assert dual.n_eff is not None and dual.n_eff < dual.n / 20  # far fewer than the samples


def test_a_true_break_is_found() -> None:
    routes = []
    for k in range(24):  # radial routes in different directions
        r = line_route(7 + k, length_m=60.0, spacing_m=0.05, eta=2.0, eta2=4.0, break_m=13.0,
                       sigma_db=3.0)
        angle = k * np.pi / 12
        r["rx_x_m"], r["rx_y_m"] = r["rx_x_m"] * np.cos(angle), r["rx_x_m"] * np.sin(angle)
        r["route"] = f"r{k}"
        routes.append(r)
    table = pd.concat(routes, ignore_index=True)
    dual = analyze_table(table, AnalysisConfig(**FAST)).pooled.dual_slope
    assert dual.selected, dual.criterion
    assert dual.break_m == pytest.approx(13.0, rel=0.2)
    assert dual.eta1 == pytest.approx(2.0, abs=0.3) and dual.eta2 == pytest.approx(4.0, abs=0.3)


def test_uncorrelated_residuals_count_every_sample() -> None:
    white = analyze_table(line_route(8, length_m=60.0, spacing_m=0.05, xc_m=1e-4),
                          AnalysisConfig(**FAST)).pooled
    # White shadowing: the 10λ running mean makes an Xc of about W/2, but its share of the
    # residual variance is small, so most samples count.
    assert white.dual_slope.n_eff > white.dual_slope.n / 4 and not white.dual_slope.selected



@pytest.mark.slow
def test_single_slope_chosen_in_95_percent_of_seeds() -> None:
    chosen = [not analyze_table(line_route(1000 + k, length_m=150.0, spacing_m=0.02),
                                AnalysisConfig(**FAST)).pooled.dual_slope.selected
              for k in range(100)]
    assert np.mean(chosen) >= 0.95


# 3. Xc on a grid -----------------------------------------------------------------------------

def grid_table(seed: int, step_m: float, n_side: int = 20, xc_m: float = 2.0,
               per_position: int = 5) -> pd.DataFrame:
    """A lawnmower over a square grid, a 2-D exponential shadowing field (exact Cholesky)."""
    rng = np.random.default_rng(seed)
    axis = 2.0 + np.arange(n_side) * step_m
    pts = np.array([(x, y) for i, y in enumerate(axis)
                    for x in (axis if i % 2 == 0 else axis[::-1])])
    h = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    field = np.linalg.cholesky(16.0 * np.exp(-h / xc_m) + 1e-9 * np.eye(len(pts))) \
        @ rng.normal(size=len(pts))
    xy = np.repeat(pts, per_position, axis=0)
    d = np.hypot(xy[:, 0], xy[:, 1])
    power = -40 - 30 * np.log10(d) + np.repeat(field, per_position) \
        + 10 * np.log10(rng.gamma(1.3, 1 / 1.3, d.size))
    return pd.DataFrame({"t_s": np.arange(d.size, dtype=float), "rx_x_m": xy[:, 0],
                         "rx_y_m": xy[:, 1], "tx_x_m": 0.0, "tx_y_m": 0.0, "rssi_dbm": power})


def test_xc_on_a_grid_gives_an_estimate_or_a_reason() -> None:
    fine = analyze_table(grid_table(0, 0.6), AnalysisConfig(n_boot=0, xc_boot=40, gof_boot=0))
    gud = fine.pooled.gudmundson
    assert gud is not None and 0.5 < gud.xc_m < 6.0  # a 0.6 m grid resolves Xc = 2 m
    assert gud.n_boot_failed >= 0 and ("failed" in gud.ci_method) == (gud.n_boot_failed > 0)
    # The 0.6 m lag, computed from many different coordinates, lies in one 0.1 m bin, not two.
    assert gud.pairs[5] == 0 and gud.h_m[6] == pytest.approx(0.6, abs=1e-9)
    coarse = analyze_table(grid_table(0, 1.2), AnalysisConfig(**FAST)).pooled
    assert coarse.gudmundson is None
    reason = coarse.errors["gudmundson"]
    assert "\n" not in reason and "position" in reason


# 4. receive chains ---------------------------------------------------------------------------

def test_interleaved_antennas_are_fitted_apart() -> None:
    a = line_route(11, length_m=150.0, antenna="omni")
    b = line_route(12, length_m=150.0, offset_db=-8.0, antenna="dir")
    b["t_s"] += 0.01  # interleaved in time on the same route
    table = pd.concat([a, b]).sort_values("t_s", kind="stable").reset_index(drop=True)
    result = analyze_table(table, AnalysisConfig(**FAST, dual_slope=False))
    assert result.pooled.path_loss is None and "not pooled" in result.pooled.errors["pooled"]
    assert [g.label for g in result.groups] == [{"antenna": "dir"}, {"antenna": "omni"}]
    for g in result.groups:
        assert g.fading_all.m == pytest.approx(1.3, rel=0.12)
    pooled = analyze_table(table, AnalysisConfig(**FAST, dual_slope=False, pool_chains=True))
    # Pooled on request, local means still never mix the two antennas.
    assert pooled.pooled.fading_all.m == pytest.approx(1.3, rel=0.12)


# 5. sampling density -------------------------------------------------------------------------

def test_sparse_windows_give_no_sigma_and_positions_set_n_eff() -> None:
    sparse = line_route(5, length_m=144.0, spacing_m=1.2)
    result = analyze_table(sparse, AnalysisConfig(**FAST, dual_slope=False))
    assert result.pooled.shadowing == ()
    assert any("distinct position" in w for w in result.pooled.warnings)
    assert result.pooled.fading_all is None
    dense = line_route(5, length_m=60.0, spacing_m=0.02)
    fit = analyze_table(dense, AnalysisConfig(**FAST, dual_slope=False)).pooled.fading_all
    # 3000 samples, 60 m of route: about 960 independent λ/2 positions.
    assert fit.n_eff == pytest.approx(60.0 / 0.0625, rel=0.02)


# 6. m with window leakage --------------------------------------------------------------------

def test_leakage_variance_closed_form_matches_simulation() -> None:
    rng = np.random.default_rng(0)
    step, xc, w = 0.01, 2.0, 1.25
    rho = np.exp(-step / xc)
    e = rng.normal(0, np.sqrt(1 - rho * rho), 400_000)
    x = lfilter([1.0], [1.0, -rho], e)
    k = round(w / step)
    running = np.convolve(x, np.ones(k + 1) / (k + 1), mode="valid")
    centre = x[k // 2: k // 2 + running.size]
    assert np.var(centre - running) == pytest.approx(window_leakage_var_db2(1.0, xc, w),
                                                     rel=0.05)


def test_leakage_corrected_m_removes_the_bias() -> None:
    ms, corrected, covered = [], [], 0
    for seed in range(4):
        f = analyze_table(line_route(200 + seed), AnalysisConfig(
            **FAST, dual_slope=False)).pooled.fading_all
        ms.append(f.m)
        corrected.append(f.m_leakage_corrected)
        covered += f.m_leakage_ci[0] <= 1.3 <= f.m_leakage_ci[1]
    assert np.mean(ms) < 1.27  # shadowing inside the 10λ window lowers m̂
    assert np.mean(corrected) == pytest.approx(1.3, abs=0.03)
    assert covered >= 2


@pytest.mark.slow
def test_leakage_corrected_m_ci_coverage() -> None:
    covered = []
    for seed in range(60):
        f = analyze_table(line_route(5000 + seed), AnalysisConfig(
            **FAST, dual_slope=False)).pooled.fading_all
        covered.append(f.m_leakage_ci[0] <= 1.3 <= f.m_leakage_ci[1])
    assert 0.85 <= np.mean(covered) <= 1.0


# 7. CLI --------------------------------------------------------------------------------------

@pytest.mark.parametrize(("args", "text"), [
    (["--n-boot", "-5"], "--n-boot"),
    (["--d-min-m", "-1"], "--d-min-m"),
    (["--carrier-mhz", "0"], "--carrier-mhz"),
    (["--censoring", "tobit", "--sensitivity-dbm", "0"], "at or above every real sample"),
    (["--sensitivity-dbm", "-90"], "--censoring tobit"),
])
def test_cli_rejects_bad_arguments_in_one_line(tmp_path: Path, args: list[str],
                                               text: str) -> None:
    path = tmp_path / "t.csv"
    line_route(0, length_m=20.0).to_csv(path, index=False)
    result = CliRunner().invoke(main, ["analyze", str(path), *args])
    assert result.exit_code != 0 and text in result.output


def test_cli_failed_fit_exits_non_zero_unless_partial(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    line_route(2, length_m=144.0, spacing_m=1.2).to_csv(path, index=False)
    base = ["analyze", str(path), "--n-boot", "0", "--json", str(tmp_path / "o.json")]
    failed = CliRunner().invoke(main, base)
    assert failed.exit_code != 0 and "--allow-partial" in failed.output
    partial = CliRunner().invoke(main, base + ["--allow-partial", "--carrier-mhz", "2437"])
    assert partial.exit_code == 0, partial.output
    doc = json.loads((tmp_path / "o.json").read_text())
    assert doc["path_loss"]["beta_dbm"] == doc["path_loss"]["beta_db"]
    assert "beta_db" in doc["deprecations"]
    assert doc["config"]["carrier_mhz"] == 2437.0


# 8. simulator truth --------------------------------------------------------------------------

def test_truth_of_a_simulated_run_sits_beside_the_estimates() -> None:
    from dataclasses import replace

    from daq.cli.analyze import simulator_truth

    start = {"uid": "u1", "sim": True, "seed": 4, "campaign_yaml":
             "sim:\n  channel:\n    eta: 3.0\n    beta_dbm: -40\n"
             "    shadowing: {sigma_db: 4.0, xc_m: 2.0}\n    fading: {nakagami_m: 1.3}\n"}
    truth = simulator_truth([start])
    assert truth is not None and truth["eta"] == 3.0 and truth["nakagami_m"] == 1.3
    assert simulator_truth([{**start, "sim": False}]) is None
    result = analyze_table(line_route(9, length_m=100.0), AnalysisConfig(
        n_boot=100, xc_boot=0, gof_boot=0))
    doc = replace(result, truth=truth).to_dict()
    rows = {r["parameter"]: r for r in doc["truth_comparison"]}
    assert {"beta_dbm", "eta", "sigma_db", "xc_m", "nakagami_m", "dual_slope"} <= set(rows)
    assert rows["eta"]["truth"] == 3.0 and rows["eta"]["estimate"] == pytest.approx(
        result.pooled.path_loss.eta)
    assert rows["nakagami_m"]["estimate"] == result.pooled.fading_all.m_leakage_corrected


def test_analyze_a_simulated_run_shows_its_truth(sim_runs: list[Path], tmp_path: Path) -> None:
    out, html = tmp_path / "r.json", tmp_path / "r.html"
    result = CliRunner().invoke(main, ["analyze", str(sim_runs[0]), "--n-boot", "0",
                                       "--allow-partial", "--json", str(out),
                                       "--report", str(html)])
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert doc["truth"]["eta"] is not None and "seed 4" in doc["truth"]["source"]
    comparison = doc["truth_comparison"] or [row for g in doc["groups"]
                                             for row in g["truth_comparison"]]
    assert {"eta", "beta_dbm"} <= {row["parameter"] for row in comparison}
    assert "Simulator truth beside the estimates" in html.read_text()
