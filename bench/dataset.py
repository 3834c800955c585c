"""Benchmark: datasets (`daq export RUN --dataset DIR`, `daq analyze DATASET --by ...`).

1. Streaming export: a synthetic journal of `--samples` RSSI samples (default 1e6) exported into
   a dataset in a fresh process; peak memory above the process's baseline per sample (goal
   <= 1 KB), wall and CPU time. Verified: the streamed table equals the in-memory table
   (`journal_table`) of a smaller journal, and the export holds every sample.
2. Out-of-core analysis: a synthetic dataset of `--rows` rows (default 2e7; the issue's goal is
   1e8 rows on 2 cores within 4 GB) in runs of 1e6 rows (4 campaigns, 20 straight routes per
   run, η = 3, σ = 4 dB, Xc = 2 m, Nakagami m = 1.3), analysed `--by campaign,route` on a local
   Dask cluster of `--workers` (2) worker processes; wall and CPU time (this process and the
   workers), peak RSS of all processes (goal <= 4 GB). Verified: on a dataset that fits, the
   out-of-core results equal the in-memory analysis to 1e-9 (the exponential-LS Xc to 1e-6);
   on the large one, the pooled fits recover the simulated parameters and report no error.

Prints goal, measured, ratio, CPU time and the load average; writes bench/results/dataset.json.
Exits 1 on a wrong result; with --check, 2 when a goal is missed. --quick: 1e5 samples, 2e6 rows.

Usage: python bench/dataset.py [--samples 1e6] [--rows 2e7] [--workers 2] [--check] [--quick]
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from benchlib import Bench, arguments
from scipy.signal import lfilter

from daq.store.synthetic import EXPORT_PROBE, write_synthetic_journal

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results" / "dataset.json"
EXPORT_GOAL_B = 1024.0
RSS_GOAL_GB = 4.0
ROWS_PER_RUN = 1_000_000
ROUTES_PER_RUN = 20
SPACING_M = 0.005
TRUTH = {"eta": 3.0, "sigma_db": 4.0, "xc_m": 2.0, "m": 1.3}


def write_journal(path: Path, n: int, per_step: int = 5000) -> None:
    """A journal of `n` RSSI samples as the runner writes them (steps of `per_step` samples)."""
    rssi = np.round(-60 + 6 * np.random.default_rng(0).standard_normal(n))
    write_synthetic_journal(path, n, per_step=per_step, rssi_dbm=rssi, campaign="bench",
                            t0_s=1.7e9)


def bench_export(n: int, work: Path) -> dict[str, Any]:
    from daq.store.export import iter_table_batches, journal_table
    from daq.store.table import validate_measurement_table

    runs = work / "runs"
    write_journal(runs / "check" / "journal.jsonl", 20_000, per_step=3000)
    legacy = validate_measurement_table(journal_table(runs / "check"))
    streamed = pd.concat(list(iter_table_batches(runs / "check", batch_rows=7_000)),
                         ignore_index=True)
    problems = []
    try:
        pd.testing.assert_frame_equal(legacy, streamed)
    except AssertionError as exc:
        problems.append(f"streamed table differs from journal_table: {exc}")
    write_journal(runs / "warmup" / "journal.jsonl", 2_000)
    t0 = time.perf_counter()
    write_journal(runs / "big" / "journal.jsonl", n)
    write_s = time.perf_counter() - t0
    size_mb = (runs / "big" / "journal.jsonl").stat().st_size / 1e6
    out = subprocess.run([sys.executable, "-c", EXPORT_PROBE, str(runs), str(work / "ds")],
                         capture_output=True, text=True, check=True)
    probe = json.loads(out.stdout)
    if probe["rows"] != n:
        problems.append(f"exported {probe['rows']} of {n} samples")
    per_sample = (probe["peak"] - probe["base"]) / n
    shutil.rmtree(work / "ds", ignore_errors=True)
    shutil.rmtree(runs, ignore_errors=True)
    return {"samples": n, "journal_mb": size_mb, "journal_write_s": write_s,
            "baseline_rss_mb": probe["base"] / 1e6, "peak_rss_mb": probe["peak"] / 1e6,
            "bytes_per_sample": per_sample, "goal_bytes_per_sample": EXPORT_GOAL_B,
            "ratio": per_sample / EXPORT_GOAL_B, "wall_s": probe["wall_s"],
            "cpu_s": probe["cpu_s"], "samples_per_s": n / probe["wall_s"],
            "files": probe["files"], "problems": problems, "ok": not problems}


def run_table(rng: np.random.Generator, run: str, rows: int, routes: int) -> pd.DataFrame:
    """Straight routes (5 mm spacing) through a 150 m square around a TX at the origin."""
    per = rows // routes
    k = np.repeat(np.arange(routes), per)
    s = np.tile(np.arange(per) * SPACING_M, routes)
    heading = rng.uniform(0, 2 * math.pi, routes)
    start = rng.uniform(-75, 75, (routes, 2))
    x = start[k, 0] + s * np.cos(heading[k])
    y = start[k, 1] + s * np.sin(heading[k])
    rho = math.exp(-SPACING_M / TRUTH["xc_m"])
    e = rng.normal(0, TRUTH["sigma_db"] * math.sqrt(1 - rho * rho), (routes, per))
    e[:, 0] = rng.normal(0, TRUTH["sigma_db"], routes)
    shadow = lfilter([1.0], [1.0, -rho], e, axis=1).ravel()
    d = np.maximum(np.hypot(x, y), 0.5)
    power = np.round(-40 - 10 * TRUTH["eta"] * np.log10(d) + shadow
                     + 10 * np.log10(rng.gamma(TRUTH["m"], 1 / TRUTH["m"], k.size)))
    names = np.array([f"r{i:03d}" for i in range(routes)], dtype=object)
    return pd.DataFrame({
        "t_s": s / 0.5, "rx_x_m": x, "rx_y_m": y, "tx_x_m": 0.0, "tx_y_m": 0.0, "tx_z_m": 1.5,
        "rx_z_m": 0.27, "rssi_dbm": power, "route": names[k],
        "rx_heading_deg": np.degrees(heading[k]), "channel_mhz": 2437.0, "run_uid": run})


def make_dataset(root: Path, rows: int, *, rows_per_run: int = ROWS_PER_RUN,
                 routes: int = ROUTES_PER_RUN, seed: int = 0) -> int:
    from daq.store.dataset import write_partition

    rng = np.random.default_rng(seed)
    n_runs = max(1, rows // rows_per_run)
    total = 0
    for r in range(n_runs):
        run = f"run{r:04d}"
        table = run_table(rng, run, rows_per_run, routes)
        write_partition(root, f"c{r % 4}", run, table)
        total += len(table)
    return total


class PeakRss:
    """Peak summed RSS of this process and all its children, sampled every 0.2 s."""

    def __init__(self) -> None:
        import psutil

        self._me = psutil.Process()
        self.peak = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)

    def _watch(self) -> None:
        import psutil

        while not self._stop.is_set():
            total = 0
            for proc in [self._me, *self._me.children(recursive=True)]:
                try:
                    total += proc.memory_info().rss
                except psutil.Error:
                    pass
            self.peak = max(self.peak, total)
            self._stop.wait(0.2)

    def __enter__(self) -> PeakRss:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def verify_small(work: Path) -> dict[str, Any]:
    """Out of core vs in memory on a dataset that fits, streamed (small tasks) and not."""
    from daq.analysis.outofcore import analyze_dataset
    from daq.analysis.pipeline import AnalysisConfig, analyze_table
    from daq.store.dataset import read_dataset

    root = work / "small"
    make_dataset(root, 240_000, rows_per_run=60_000, routes=6, seed=1)
    # a dataset pools its receive chains (analyze_dataset sets pool_chains): so does the reference
    config = AnalysisConfig(by=("campaign", "route"), n_boot=200, xc_boot=100, pool_chains=True)
    reference = analyze_table(read_dataset(root), config).to_dict()
    worst, problems = 0.0, []
    for rows_per_task in (25_000, 10**9):
        got = analyze_dataset(root, config, rows_per_task=rows_per_task).to_dict()
        for doc in (reference, got):
            doc.pop("provenance", None)
        rel, found = _compare(reference, got)
        worst = max(worst, rel)
        problems += [f"rows_per_task={rows_per_task}: {p}" for p in found[:5]]
    shutil.rmtree(root, ignore_errors=True)
    return {"rows": 240_000, "max_rel_diff": worst, "problems": problems, "ok": not problems}


def _compare(a: Any, b: Any, key: str = "") -> tuple[float, list[str]]:
    loose = key in ("xc_exp_ls_m", "amplitude_exp_ls")
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return math.inf, [f"{key}: keys differ"]
        worst, found = 0.0, []
        for k in a:
            w, f = _compare(a[k], b[k], k)
            worst, found = max(worst, w), found + f
        return worst, found
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return math.inf, [f"{key}: lengths differ"]
        worst, found = 0.0, []
        for x, y in zip(a, b, strict=True):
            w, f = _compare(x, y, key)
            worst, found = max(worst, w), found + f
        return worst, found
    if isinstance(a, float | int) and isinstance(b, float | int) and not isinstance(a, bool):
        rel = abs(a - b) / (1.0 + abs(a))
        return (0.0 if loose else rel), ([] if rel <= (1e-6 if loose else 1e-9)
                                         else [f"{key}: {a!r} != {b!r}"])
    return (0.0, []) if a == b else (math.inf, [f"{key}: {a!r} != {b!r}"])


def bench_analysis(rows: int, workers: int, work: Path, by: tuple[str, ...]) -> dict[str, Any]:
    from daq.analysis.outofcore import ROWS_PER_TASK, analyze_dataset
    from daq.analysis.pipeline import AnalysisConfig
    from daq.scale import dask_client

    root = work / "big"
    t0 = time.perf_counter()
    n = make_dataset(root, rows)
    generate_s = time.perf_counter() - t0
    disk_gb = sum(f.stat().st_size for f in root.rglob("*.parquet")) / 1e9
    config = AnalysisConfig(by=by)
    load_before = os.getloadavg()
    with PeakRss() as rss:
        t0, c0 = time.perf_counter(), time.process_time()
        with dask_client(workers=workers) as client:
            result = analyze_dataset(root, config, client=client, progress=False)
            worker_cpu = sum(client.run(time.process_time).values())
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0 + worker_cpu
    pooled = result.pooled
    found = {
        "eta": pooled.path_loss.eta if pooled.path_loss else None,
        "sigma_0.4lambda_db": pooled.shadowing[0].sigma_db if pooled.shadowing else None,
        "xc_m": pooled.gudmundson.xc_m if pooled.gudmundson else None,
        "m": pooled.fading_all.m if pooled.fading_all else None,
    }
    problems = [f"pooled {k}: {v}" for k, v in pooled.errors.items()]
    bands = {"eta": (2.9, 3.1), "sigma_0.4lambda_db": (3.5, 4.8), "xc_m": (1.2, 3.0),
             "m": (1.0, 1.6)}
    for key, (lo, hi) in bands.items():
        value = found[key]
        if value is None or not lo <= value <= hi:
            problems.append(f"pooled {key} = {value} outside [{lo}, {hi}]")
    if pooled.n_rows != n:
        problems.append(f"analysed {pooled.n_rows} of {n} rows")
    shutil.rmtree(root, ignore_errors=True)
    peak_gb = rss.peak / 1e9
    return {"rows": n, "runs": max(1, rows // ROWS_PER_RUN), "by": list(by),
            "groups": len(result.groups), "workers": workers, "rows_per_task": ROWS_PER_TASK,
            "tasks": result.provenance["out_of_core"]["tasks"],
            "streamed_groups": result.provenance["out_of_core"]["streamed_groups"],
            "generate_s": generate_s, "dataset_gb_on_disk": disk_gb, "wall_s": wall,
            "cpu_s": cpu, "rows_per_s": n / wall,
            "extrapolated_1e8_rows_s": wall * 1e8 / n, "peak_rss_gb": peak_gb,
            "goal_peak_rss_gb": RSS_GOAL_GB, "ratio": peak_gb / RSS_GOAL_GB,
            "load_average_before": load_before, "load_average_after": os.getloadavg(),
            "found": found, "truth": TRUTH, "problems": problems, "ok": not problems}


def main() -> int:
    args = arguments(__doc__, samples={"type": float, "default": 1e6,
                                       "help": "journal samples to export"},
                     rows={"type": float, "default": 2e7, "help": "rows of the analysed dataset"},
                     workers={"type": int, "default": 2}, by={"default": "campaign,route"},
                     skip_export={"action": "store_true"},
                     skip_analysis={"action": "store_true"}).parse_args()
    bench = Bench("dataset", args)
    by = tuple(c for c in args.by.split(",") if c)
    samples, rows = (int(args.samples), int(args.rows)) if not args.quick else (100_000, 2_000_000)
    out: dict[str, Any] = {}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=RESULTS.parent) as tmp:
        work = Path(tmp)
        if not args.skip_export:
            e = bench_export(samples, work)
            out["export"] = e
            bench.check("the streamed table equals journal_table's; every sample exported",
                        e["ok"], "; ".join(e["problems"]))
            bench.goal("export: peak memory per sample", e["bytes_per_sample"], EXPORT_GOAL_B,
                       "bytes", higher_is_better=False)
            print(f"  {e['samples']:,} samples ({e['journal_mb']:.0f} MB journal) in "
                  f"{e['wall_s']:.1f} s wall, {e['cpu_s']:.1f} s CPU "
                  f"({e['samples_per_s']:,.0f} samples/s); peak RSS {e['peak_rss_mb']:.0f} MB "
                  f"over a {e['baseline_rss_mb']:.0f} MB baseline")
        if not args.skip_analysis:
            v = verify_small(work)
            out["verification"] = v
            bench.check(f"out of core = in memory on {v['rows']:,} rows (1e-9; exponential-LS "
                        "Xc 1e-6)", v["ok"], "; ".join(v["problems"]))
            print(f"  out of core vs in memory: max relative difference {v['max_rel_diff']:.1e}")
            a = bench_analysis(rows, args.workers, work, by)
            out["analysis"] = a
            bench.check("large dataset: pooled fits recover the simulated η, σ, Xc, m; no "
                        "error; every row analysed", a["ok"], "; ".join(a["problems"]))
            bench.goal(f"analyze DATASET ({a['rows']:,} rows): peak RSS, all processes",
                       a["peak_rss_gb"], RSS_GOAL_GB, "GB", higher_is_better=False)
            print(f"  {a['rows']:,} rows --by {','.join(by)} ({a['groups']} groups, "
                  f"{a['tasks']} tasks, {a['workers']} workers): {a['wall_s']:.1f} s wall, "
                  f"{a['cpu_s']:.1f} s CPU (this process and the workers), "
                  f"{a['rows_per_s']:,.0f} rows/s; 1e8 rows would take about "
                  f"{a['extrapolated_1e8_rows_s'] / 60:.1f} min")
            f = a["found"]
            print(f"  pooled η = {f['eta']}, σ_0.4λ = {f['sigma_0.4lambda_db']} dB, "
                  f"Xc = {f['xc_m']} m, m = {f['m']} (simulated 3, 4, 2, 1.3)")
    return bench.finish(**out)


if __name__ == "__main__":
    sys.exit(main())
