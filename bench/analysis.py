"""Benchmark: the full channel analysis on 10 million samples (goal <= 15 s CPU), and the
Nakagami fit (gamma-shape MLE) against `scipy.stats.nakagami.fit(r, floc=0)` on the same
sections (same m within 1e-3 relative, goal >= 30x faster).

Checks of the result, on an independent generator with known truth (both antennas see the same
channel, so the receive chains are fitted pooled as well): η within 0.05 of the truth and its
CI covering it; the shadowing σ of the 0.4λ local means within 10 % of 4 dB; Xc within 25 % of
2 m; the leakage-corrected Nakagami m within 5 % of 1.3. The 1e7 case runs the same pipeline as
1e6 (every bootstrap included); its goals are CPU time and the process's peak RSS during the
analysis (≤ 2 GB, the input table included; Linux /proc). The analysis runs as `daq analyze`
runs it: freed blocks stay in the heap for the next temporaries (`daq.cli.allocator`), and each
repeat starts from a trimmed heap, as a fresh process would, and returns it afterwards. Writes bench/results/analysis.json;
exit 1 on a failed check, 2 with --check on a missed goal.

Usage: python bench/analysis.py [--repeats 3] [--samples 1e7] [--allocator kept|glibc] [--check]
       [--quick]
"""

from __future__ import annotations

import gc
import math
import statistics
import sys
import time
from contextlib import nullcontext

import numpy as np
import pandas as pd
from benchlib import Bench, arguments
from scipy import stats
from scipy.signal import lfilter

from daq.analysis.fading import nakagami_m_by_section, nakagami_mle
from daq.analysis.pipeline import AnalysisConfig, analyze_table
from daq.cli.allocator import kept_freed_memory, release_freed_memory

N_SAMPLES = 10_000_000
N_ROUTES = 200
SPACING_M = 0.005
TRUTH = {"beta_db": -40.0, "eta": 3.0, "sigma_db": 4.0, "xc_m": 2.0, "m": 1.3}


def survey(seed: int = 0, n: int = N_SAMPLES, routes: int = N_ROUTES) -> pd.DataFrame:
    """Straight routes through a 150 m square around a TX at the origin, AR(1) shadowing
    (σ = 4 dB, Xc = 2 m along the route), iid Nakagami m = 1.3 power, η = 3."""
    rng = np.random.default_rng(seed)
    per = n // routes
    s = np.arange(per) * SPACING_M
    frames = []
    rho = math.exp(-SPACING_M / TRUTH["xc_m"])
    for k in range(routes):
        heading = rng.uniform(0, 2 * math.pi)
        start = rng.uniform(-75, 75, 2)
        x = start[0] + s * math.cos(heading)
        y = start[1] + s * math.sin(heading)
        e = rng.normal(0, TRUTH["sigma_db"] * math.sqrt(1 - rho * rho), per)
        e[0] = rng.normal(0, TRUTH["sigma_db"])
        d = np.maximum(np.hypot(x, y), 0.5)
        power = (TRUTH["beta_db"] - 10 * TRUTH["eta"] * np.log10(d) + lfilter([1.0], [1.0, -rho], e)
                 + 10 * np.log10(rng.gamma(TRUTH["m"], 1 / TRUTH["m"], per)))
        frames.append(pd.DataFrame({
            "t_s": s / 0.5, "rx_x_m": x, "rx_y_m": y, "tx_x_m": 0.0, "tx_y_m": 0.0,
            "tx_z_m": 1.5, "rx_z_m": 0.27, "rssi_dbm": np.round(power),
            "route": f"r{k:03d}", "rx_heading_deg": math.degrees(heading),
            "antenna": "omni-omni" if k % 2 else "omni-dir", "channel_mhz": 2437.0,
        }))
    return pd.concat(frames, ignore_index=True)


def _status_gb(key: str) -> float | None:
    """A VmRSS/VmHWM figure of this process (GB), None where /proc does not have it."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024 / 1e9
    except OSError:
        pass
    return None


def _reset_peak() -> bool:
    """Restart the peak-RSS count (Linux: writing 5 to clear_refs resets VmHWM)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def bench_full(repeats: int, n: int, allocator: str = "kept") -> dict[str, object]:
    table = survey(n=n)
    times, cpu, peaks = [], [], []
    rss_table = _status_gb("VmRSS")
    result = None
    for _ in range(repeats):
        result = None  # the previous result's arrays are not part of this run's peak
        gc.collect()
        release_freed_memory()  # a trimmed heap, as a fresh process has
        reset = _reset_peak()
        t0, c0 = time.perf_counter(), time.process_time()
        # as `daq analyze --json` runs it: no figures, so no per-row arrays kept for them;
        # freed blocks kept in the heap unless --allocator glibc asks for glibc's defaults
        with kept_freed_memory() if allocator == "kept" else nullcontext():
            result = analyze_table(table, AnalysisConfig(pool_chains=True), keep_rows=False)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        peak = _status_gb("VmHWM") if reset else None
        if peak is not None:
            peaks.append(peak)
    assert result is not None
    pooled = result.pooled
    return {
        "n_samples": len(table),
        "routes": N_ROUTES,
        "seconds": times,
        "median_s": statistics.median(times),
        "cpu_seconds": cpu,
        "median_cpu_s": statistics.median(cpu),
        "rss_with_table_gb": rss_table,
        "peak_rss_gb": max(peaks) if peaks else None,
        "allocator": allocator,  # the whole process, input table included
        "errors": pooled.errors,
        "eta": pooled.path_loss.eta if pooled.path_loss else None,
        "eta_ci": pooled.path_loss.ci.get("eta") if pooled.path_loss else None,
        "sigma_0.4lambda_db": pooled.shadowing[0].sigma_db if pooled.shadowing else None,
        "xc_m": pooled.gudmundson.xc_m if pooled.gudmundson else None,
        "m_all": pooled.fading_all.m if pooled.fading_all else None,
        "m_corrected": pooled.fading_all.m_leakage_corrected if pooled.fading_all else None,
        "sigma_db": pooled.path_loss.sigma_db if pooled.path_loss else None,
        "fading_sections": len(pooled.fading),
        "truth": TRUTH,
    }


def bench_nakagami(n_sections: int = 300, size: int = 500, seed: int = 1) -> dict[str, object]:
    rng = np.random.default_rng(seed)
    m_true = rng.uniform(0.7, 5.0, n_sections)
    sections = [rng.gamma(m, 1.0 / m, size) for m in m_true]
    t0 = time.perf_counter()
    ours = np.array([nakagami_mle(p)[0] for p in sections])
    t_ours = time.perf_counter() - t0
    flat = np.concatenate(sections)
    labels = np.repeat(np.arange(n_sections), size)
    t0 = time.perf_counter()
    vectorised = nakagami_m_by_section(flat, labels)
    t_vec = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = np.array([stats.nakagami.fit(np.sqrt(p), floc=0)[0] for p in sections])
    t_ref = time.perf_counter() - t0
    rel = np.abs(ours / ref - 1)
    return {
        "sections": n_sections,
        "samples_per_section": size,
        "ours_ms_per_fit": 1e3 * t_ours / n_sections,
        "vectorised_ms_per_fit": 1e3 * t_vec / n_sections,
        "scipy_nakagami_fit_ms_per_fit": 1e3 * t_ref / n_sections,
        "speedup": t_ref / t_ours,
        "speedup_vectorised": t_ref / t_vec,
        "max_rel_diff": float(rel.max()),
        "median_rel_diff": float(np.median(rel)),
        "max_rel_diff_vectorised_vs_scalar": float(np.max(np.abs(vectorised / ours - 1))),
        "target_speedup": 30.0,
        "target_rel_diff": 1e-3,
    }


def main() -> int:
    args = arguments(__doc__, repeats={"type": int, "default": 3},
                     samples={"type": float, "default": N_SAMPLES},
                     allocator={"choices": ["kept", "glibc"], "default": "kept",
                                "help": "kept: freed blocks stay in the heap (daq analyze); "
                                        "glibc: the C library's default thresholds"}).parse_args()
    bench = Bench("analysis", args)
    n = 1_000_000 if args.quick else int(args.samples)
    naka = bench_nakagami()
    full = bench_full(1 if args.quick else args.repeats, n, args.allocator)
    t = TRUTH
    eta, ci = full["eta"], full["eta_ci"]
    bench.check("path loss fitted", eta is not None, str(full["errors"]))
    if eta is not None:
        bench.check(f"η {eta:.3f} within 0.05 of {t['eta']}", abs(eta - t["eta"]) <= 0.05)
        bench.check("η CI covers the truth", bool(ci) and ci[0] <= t["eta"] <= ci[1], str(ci))
    # shadowing σ from the 0.4λ local means (the samples' own spread about the path loss holds
    # the fading too: √(σ² + σ_fading²))
    for name, key, truth, tol in (("shadowing σ (0.4λ local means)", "sigma_0.4lambda_db",
                                   t["sigma_db"], 0.10),
                                  ("Xc", "xc_m", t["xc_m"], 0.25),
                                  ("leakage-corrected m", "m_corrected", t["m"], 0.05)):
        value = full[key]
        bench.check(f"{name} {value if value is None else round(float(value), 3)} within "
                    f"{tol:.0%} of {truth}",
                    value is not None and abs(float(value) / truth - 1) <= tol)
    bench.check("Nakagami MLE equals scipy's fit", naka["max_rel_diff"] <= 1e-3,
                f"max relative difference {naka['max_rel_diff']:.2e}")
    if full["peak_rss_gb"] is not None:
        print(f"  peak RSS during the analysis {full['peak_rss_gb']:.2f} GB (the input table and "
              f"interpreter alone: {full['rss_with_table_gb']:.2f} GB)")
    print(f"  {n:,} samples: {full['median_s']:.2f} s wall, {full['median_cpu_s']:.2f} s CPU; "
          f"η {full['eta']}, σ {full['sigma_db']}, Xc {full['xc_m']}, m {full['m_all']} "
          f"(leakage-corrected {full['m_corrected']})")
    print(f"  Nakagami: {naka['ours_ms_per_fit']:.3f} ms per fit (vectorised "
          f"{naka['vectorised_ms_per_fit']:.4f}), scipy {naka['scipy_nakagami_fit_ms_per_fit']:.3f}")
    if n >= N_SAMPLES:
        bench.goal("full analysis, 1e7 samples", float(full["median_cpu_s"]), 15.0, "CPU s",
                   higher_is_better=False)
        if full["peak_rss_gb"] is not None:
            bench.goal("peak RSS of the analysis, 1e7 samples", float(full["peak_rss_gb"]), 2.0,
                       "GB", higher_is_better=False)
    bench.goal("Nakagami MLE vs scipy.stats.nakagami.fit", float(naka["speedup"]), 30.0, "x",
               higher_is_better=True)
    return bench.finish(full_analysis=full, nakagami=naka)


if __name__ == "__main__":
    sys.exit(main())
