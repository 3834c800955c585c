"""`daq analyze DATASET`: the out-of-core analysis equals the in-memory analysis of the same rows
(per group and pooled, streamed or not), with tasks on a real local Dask cluster too."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from scipy.signal import lfilter

from daq.analysis import outofcore
from daq.analysis.errors import AnalysisError
from daq.analysis.fit_quality import gof_sample
from daq.analysis.gudmundson import _subsample, choose_stretches, thinned
from daq.analysis.outofcore import analyze_dataset
from daq.analysis.pipeline import AnalysisConfig, analyze_table
from daq.cli import main
from daq.store.dataset import export_dataset, read_dataset, write_partition

FAST = dict(n_boot=200, xc_boot=50, gof_boot=20, pool_chains=True)
# The exponential least-squares Xc is a bounded two-parameter fit whose objective is nearly flat
# along a ridge: it amplifies last-digit differences of its inputs to ~1e-8.
LOOSE = {"xc_exp_ls_m", "amplitude_exp_ls"}


def differences(a: Any, b: Any, path: str = "", rel: float = 1e-9) -> list[str]:
    """Where two result documents differ beyond `rel` (relative, plus the same absolute)."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return [f"{path}: keys {sorted(set(a) ^ set(b))}"]
        out: list[str] = []
        for k in a:
            out += differences(a[k], b[k], f"{path}/{k}", 1e-6 if k in LOOSE else rel)
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} != {len(b)} items"]
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True))
                for d in differences(x, y, f"{path}[{i}]", rel)]
    if isinstance(a, float | int) and isinstance(b, float | int) and not isinstance(a, bool):
        return [] if abs(a - b) <= rel * (1.0 + abs(a)) else [f"{path}: {a!r} != {b!r}"]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def assert_same(in_memory: Any, out_of_core: Any) -> None:
    a, b = in_memory.to_dict(), out_of_core.to_dict()
    a.pop("provenance")
    b.pop("provenance")
    found = differences(a, b)
    assert not found, "\n".join(found[:20])


def survey(rng: np.random.Generator, run: str, routes: int = 4, per_route: int = 1500,
           spacing: float = 0.02) -> pd.DataFrame:
    """Straight routes with one 40° turn (two stationary sections each) around two
    transmitters (two links), two antenna set-ups, AR(1) shadowing (σ = 4 dB, Xc = 2 m),
    Nakagami fading (m = 1.3), 1-dB RSSI and 2 % lost packets; route names repeat across runs."""
    frames = []
    for k in range(routes):
        tx = k % 2
        heading = rng.uniform(0, 2 * math.pi)
        h = np.where(np.arange(per_route) < per_route // 2, heading, heading + math.radians(40))
        x = rng.uniform(-30, 30) + np.concatenate([[0.0], np.cumsum(np.cos(h[1:]) * spacing)])
        y = rng.uniform(-30, 30) + np.concatenate([[0.0], np.cumsum(np.sin(h[1:]) * spacing)])
        tx_xy = ((0.0, 0.0), (15.0, -5.0))[tx]
        d = np.maximum(np.hypot(x - tx_xy[0], y - tx_xy[1]), 0.5)
        rho = math.exp(-spacing / 2.0)
        e = rng.normal(0, 4 * math.sqrt(1 - rho * rho), per_route)
        e[0] = rng.normal(0, 4)
        power = (-40 - 5 * tx - 30 * np.log10(d) + lfilter([1.0], [1.0, -rho], e)
                 + 10 * np.log10(rng.gamma(1.3, 1 / 1.3, per_route)))
        power = np.round(power)
        power[rng.random(per_route) < 0.02] = np.nan
        frames.append(pd.DataFrame({
            "t_s": np.arange(per_route) * 0.05, "rx_x_m": x, "rx_y_m": y, "tx_x_m": tx_xy[0],
            "tx_y_m": tx_xy[1], "rssi_dbm": power, "route": f"r{k:02d}", "tx_id": f"ap{tx}",
            "rx_id": "rx1", "rx_heading_deg": np.degrees(h) % 360,
            "antenna": "omni/dir" if k % 3 == 0 else "omni/omni", "channel_mhz": 2437.0,
            "tx_z_m": 1.5, "rx_z_m": 0.27, "run_uid": run,
            "step_id": [f"r{k:02d}/leg{int(i >= per_route // 2):02d}" for i in range(per_route)],
        }))
    return pd.concat(frames, ignore_index=True)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("dataset")
    rng = np.random.default_rng(7)
    for campaign in ("alpha", "beta"):
        for k in range(3):
            run = f"{campaign}-{k}"
            write_partition(root, campaign, run, survey(rng, run))
    return root


@pytest.fixture(scope="module")
def table(dataset: Path) -> pd.DataFrame:
    return read_dataset(dataset)


@pytest.mark.parametrize(("by", "rows_per_task"), [
    ((), 8_000),  # pooled streamed: two links (one β each), Xc from seeded thinned stretches
    (("campaign", "route"), 3_000),  # groups (3 runs × 1500 rows) streamed as well
    (("campaign", "route"), 10**9),  # everything in one task: analyze_group itself
    (("step_id",), 5_000),  # a column that changes along a track: groups share tracks
])
def test_dataset_analysis_equals_in_memory(dataset: Path, table: pd.DataFrame,
                                           by: tuple[str, ...], rows_per_task: int) -> None:
    config = AnalysisConfig(by=by, **FAST)
    assert_same(analyze_table(table, config),
                analyze_dataset(dataset, config, rows_per_task=rows_per_task))


def test_streamed_results_draw_the_same_subsets(dataset: Path, table: pd.DataFrame) -> None:
    config = AnalysisConfig(**FAST)
    pooled = analyze_dataset(dataset, config, rows_per_task=8_000).pooled
    reference = analyze_table(table, config).pooled
    assert pooled.gudmundson is not None and reference.gudmundson is not None
    assert any("seeded random stretches" in w for w in pooled.gudmundson.warnings)
    assert pooled.gudmundson.n_samples == reference.gudmundson.n_samples
    assert pooled.path_loss is not None and pooled.path_loss.beta_by_device_db is not None
    for key, ci in reference.path_loss.ci.items():
        assert pooled.path_loss.ci[key] == pytest.approx(ci, rel=1e-9)
    assert len(pooled.fading) == len(reference.fading) > 0
    assert 0 < len(pooled.frame) <= outofcore.FIGURE_ROWS
    assert {"local_mean_10_db", "route_s_m", "_route"} <= set(pooled.frame.columns)


def test_selections_match_the_in_memory_subsamples() -> None:
    rng = np.random.default_rng(0)
    counts = rng.integers(0, 400_000, 9)
    tracks = np.arange(9) * 3
    n = int(counts.sum())
    rules = outofcore._stride_selection(tracks, counts, seed=5)
    offsets = np.cumsum(counts) - counts
    chosen = np.concatenate([o + np.flatnonzero((np.arange(c) + o - rules[t][1]) % rules[t][2]
                                                == 0)
                             for t, c, o in zip(tracks, counts, offsets, strict=True)])
    np.testing.assert_array_equal(chosen, gof_sample(np.arange(n), seed=5))
    # thinned stretches of the Xc subset: ranks among each track's thinned samples
    sizes = counts[:4] // 40
    s = np.concatenate([np.cumsum(rng.uniform(0.0, 0.06, c)) for c in sizes])
    codes = np.concatenate([np.full(c, t) for t, c in zip(tracks[:4], sizes, strict=True)])
    pick, _ = _subsample(s, codes, 12_000, 0.1, 3.0, np.random.default_rng(1), True)
    thin = thinned(s, codes, 0.1)
    n_thin = np.array([int(thin[codes == t].sum()) for t in tracks[:4]])
    ranges, _ = choose_stretches(int(n_thin.sum()), 12_000, 0.1, 3.0, np.random.default_rng(1))
    per_track = outofcore._ranges_selection(tracks[:4], n_thin, ranges)
    mine = np.sort(np.concatenate([np.flatnonzero(codes == t)[thin[codes == t]][ranks]
                                   for t, ranks in per_track.items()]))
    np.testing.assert_array_equal(mine, pick)


def test_exact_percentiles_from_collected_keys() -> None:
    rng = np.random.default_rng(3)
    d = np.exp(rng.normal(1.0, 0.8, 200_001))
    keys, counts = outofcore._value_counts(outofcore._distance_keys(d))
    ranks = outofcore._percentile_ranks(d.size, (10.0, 90.0))
    wanted, first = outofcore._keys_for_ranks(dict(zip(keys.tolist(), counts.tolist(),
                                                        strict=True)), ranks)
    values = d[np.isin(outofcore._distance_keys(d), list(wanted))]
    lo, hi = outofcore._percentiles_from(np.sort(values), ranks, first)
    assert values.size < d.size / 100
    assert (lo, hi) == pytest.approx(tuple(np.percentile(d, [10, 90])), rel=1e-15)


def test_unsupported_requests_are_clear_errors(dataset: Path) -> None:
    with pytest.raises(AnalysisError, match="tobit"):
        analyze_dataset(dataset, AnalysisConfig(censoring="tobit"))
    with pytest.raises(AnalysisError, match="--by 'floor'"):
        analyze_dataset(dataset, AnalysisConfig(by=("floor",)))


def test_two_simulated_runs_on_a_local_cluster(sim_runs: list[Path], tmp_path: Path) -> None:
    from daq.scale import dask_client

    root = tmp_path / "ds"
    for run in sim_runs:
        export_dataset(run, root)
    config = AnalysisConfig(by=("campaign", "route"), **FAST)
    reference = analyze_table(read_dataset(root), config)
    with dask_client(workers=2) as client:
        streamed = analyze_dataset(root, config, client=client, rows_per_task=1_000,
                                   progress=False)
    assert_same(reference, streamed)
    assert [g.label for g in streamed.groups][:2] == [{"campaign": "demo", "route": "r1"},
                                                     {"campaign": "demo", "route": "r2"}]
    assert streamed.provenance["run_ids"] == sorted(r.name for r in sim_runs)
    assert streamed.provenance["out_of_core"]["pooled_streamed"]


def test_analyze_cli_on_a_dataset(dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "result.json"
    runner = CliRunner()
    result = runner.invoke(main, ["analyze", str(dataset), "--by", "campaign,route",
                                  "--workers", "1", "--n-boot", "100", "--json", str(out)])
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    # two transmitters: each route's group is also labelled by its link
    assert len(doc["groups"]) == 8 and doc["groups"][0]["group"] == {
        "campaign": "alpha", "route": "r00", "tx_id": "ap0", "rx_id": "rx1"}
    assert doc["provenance"]["campaigns"] == ["alpha", "beta"]
    table = tmp_path / "t.csv"
    read_dataset(dataset).head(100).to_csv(table, index=False)
    misuse = runner.invoke(main, ["analyze", str(table), "--workers", "2"])
    assert misuse.exit_code != 0 and "apply to a DATASET input" in misuse.output


def test_interleaved_antennas_and_sparse_windows_out_of_core(tmp_path: Path) -> None:
    """Antennas alternating within a track (local means never mix them) and a 0.4λ window too
    sparse for σ: streamed results equal the in-memory ones."""
    rng = np.random.default_rng(21)
    root = tmp_path / "ds"
    for run in ("a", "b"):
        table = survey(rng, run, routes=2, per_route=2000, spacing=0.04)
        table["antenna"] = np.where(np.arange(len(table)) % 2 == 0, "omni", "dir")
        table.loc[table["antenna"] == "dir", "rssi_dbm"] -= 6.0
        write_partition(root, "gamma", run, table)
    config = AnalysisConfig(**FAST)
    reference = analyze_table(read_dataset(root), config)
    assert any("distinct position" in w for w in reference.pooled.warnings)
    assert all(s.window_lambda != 0.4 for s in reference.pooled.shadowing)
    assert_same(reference, analyze_dataset(root, config, rows_per_task=2_000))
