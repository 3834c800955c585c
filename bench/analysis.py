"""Benchmark: the full channel analysis on 10 million samples (target < 20 s), and the Nakagami
fit (gamma-shape MLE) against `scipy.stats.nakagami.fit(r, floc=0)` on the same sections
(same m within 1e-3 relative, target ≥ 30× faster). Prints a table, writes
bench/results/analysis.json."""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats
from scipy.signal import lfilter

from daq.analysis.fading import nakagami_m_by_section, nakagami_mle
from daq.analysis.pipeline import AnalysisConfig, analyze_table

RESULTS = Path(__file__).parent / "results" / "analysis.json"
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


def bench_full(repeats: int) -> dict[str, object]:
    table = survey()
    times, cpu = [], []
    result = None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        result = analyze_table(table, AnalysisConfig())
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    assert result is not None
    pooled = result.pooled
    return {
        "n_samples": len(table),
        "routes": N_ROUTES,
        "seconds": times,
        "median_s": statistics.median(times),
        "cpu_seconds": cpu,
        "median_cpu_s": statistics.median(cpu),
        "load_average_1min": os.getloadavg()[0],
        "target_s": 20.0,
        "errors": pooled.errors,
        "eta": pooled.path_loss.eta if pooled.path_loss else None,
        "eta_ci": pooled.path_loss.ci.get("eta") if pooled.path_loss else None,
        "sigma_0.4lambda_db": pooled.shadowing[0].sigma_db if pooled.shadowing else None,
        "xc_m": pooled.gudmundson.xc_m if pooled.gudmundson else None,
        "m_all": pooled.fading_all.m if pooled.fading_all else None,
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


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    naka = bench_nakagami()
    full = bench_full(repeats)
    rows = [
        ("full analysis, 10^7 samples (median wall s)", f"{full['median_s']:.2f}", "< 20",
         "ok" if full["median_s"] < 20 else "SLOW"),
        ("  CPU time of the process (median s)", f"{full['median_cpu_s']:.2f}", "", ""),
        ("  load average during the run", f"{full['load_average_1min']:.1f}", "", ""),
        ("  η / σ_0.4λ / Xc / m recovered",
         f"{full['eta']:.3f} / {full['sigma_0.4lambda_db']:.2f} / {full['xc_m']:.2f} / "
         f"{full['m_all']:.2f}", "3 / ≈4 / ≈2 / ≈1.3", ""),
        ("Nakagami MLE (ms per fit)", f"{naka['ours_ms_per_fit']:.3f}", "", ""),
        ("  vectorised over sections (ms per fit)", f"{naka['vectorised_ms_per_fit']:.4f}", "",
         ""),
        ("scipy nakagami.fit floc=0 (ms per fit)", f"{naka['scipy_nakagami_fit_ms_per_fit']:.3f}",
         "", ""),
        ("speed-up (per-fit / vectorised)", f"{naka['speedup']:.0f}× / "
         f"{naka['speedup_vectorised']:.0f}×", "≥ 30×", "ok" if naka["speedup"] >= 30 else "SLOW"),
        ("max relative difference in m", f"{naka['max_rel_diff']:.2e}", "≤ 1e-3",
         "ok" if naka["max_rel_diff"] <= 1e-3 else "DIFF"),
    ]
    width = max(len(r[0]) for r in rows)
    print(f"{'measure':<{width}}  {'value':>28}  {'target':>18}")
    for name, value, target, flag in rows:
        print(f"{name:<{width}}  {value:>28}  {target:>18}  {flag}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "machine": {"python": platform.python_version(), "platform": platform.platform()},
        "full_analysis": full, "nakagami": naka,
    }, indent=1, default=float))
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
