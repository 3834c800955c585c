"""Benchmark: journal write throughput with the fsync policy (target >= 20,000 samples/s) and the
full 70-route basement survey on the simulators at a time scale (wall time, target < 10 min on
2 cores). Prints a table, writes bench/results/campaign.json.

Usage: python bench/campaign.py [--time-scale 20] [--skip-survey] [--samples 200000]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

from daq.campaign.runner import RSSI_KEYS
from daq.store.documents import (
    descriptor_document,
    event_document,
    start_document,
    step_done_document,
    stop_document,
)
from daq.store.export import journal_table
from daq.store.journal import JournalWriter, read_journal

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results" / "campaign.json"
SAMPLES_PER_STEP = 500  # one fsync checkpoint + step_done per this many samples


def journal_throughput(n_samples: int, directory: Path) -> dict[str, float]:
    """Write `n_samples` RSSI events as the runner does (one document per sample, flushed;
    fsync at each step checkpoint and every 2 s); samples per second of wall time."""
    path = directory / f"journal-{time.monotonic_ns()}.jsonl"
    t0 = time.perf_counter()
    with JournalWriter(path) as journal:
        journal.write(start_document(uid="bench", time_s=0.0, campaign="bench"))
        desc = descriptor_document(run_start="bench", name="rssi", data_keys=RSSI_KEYS, time_s=0.0)
        journal.write(desc)
        step = 0
        for i in range(n_samples):
            t = 1.7e9 + i * 0.05
            journal.write(event_document(
                descriptor=desc, seq_num=i + 1, time_s=t, step_id=f"r{step:03d}/leg00",
                data={"rssi_dbm": -60.0 - (i % 30), "rx_x_m": 1.0 + i * 0.01, "rx_y_m": 2.5,
                      "rx_heading_deg": 0.0, "rx_z_m": 0.27, "tx_x_m": 2.0, "tx_y_m": 10.0,
                      "tx_z_m": 1.5, "tx_id": "location1", "rx_id": "rx1",
                      "antenna": "omni/omni", "route": f"r{step:03d}", "channel_mhz": 2437.0,
                      "seq": i, "noise_dbm": -95.0}))
            if (i + 1) % SAMPLES_PER_STEP == 0:
                journal.checkpoint()
                journal.write(step_done_document(run_start="bench", step_id=f"r{step:03d}/leg00",
                                                 time_s=t, n_events=SAMPLES_PER_STEP))
                step += 1
        journal.write(stop_document(run_start="bench", time_s=0.0, exit_status="success"))
        fsyncs = journal.fsyncs
    wall_s = time.perf_counter() - t0
    size_mb = path.stat().st_size / 1e6
    t1 = time.perf_counter()
    journal = read_journal(path)
    read_s = time.perf_counter() - t1
    assert journal.complete and len(journal.documents) == n_samples + 3 + step
    path.unlink()
    return {"samples": n_samples, "wall_s": wall_s, "samples_per_s": n_samples / wall_s,
            "fsyncs": fsyncs, "journal_mb": size_mb, "read_docs_per_s": len(journal.documents) / read_s}


def survey(time_scale: float, out: Path) -> dict[str, float | int | str]:
    """The 70-route basement survey on the simulators; wall time and what it recorded."""
    from daq.campaign.launch import run_campaign
    from daq.campaign.plans import expand, summarize
    from daq.campaign.spec import load_campaign

    campaign = ROOT / "campaigns" / "basement-survey.yaml"
    spec = load_campaign(campaign)
    summary = summarize(spec, expand(spec))
    t0 = time.perf_counter()
    result = run_campaign(campaign, out, sim=True, time_scale=time_scale, progress=False,
                          handle_signals=False)
    wall_s = time.perf_counter() - t0
    df = journal_table(result.run_dir)
    spacing = []
    for _, g in df.groupby("step_id"):
        d = (g["rx_x_m"].diff() ** 2 + g["rx_y_m"].diff() ** 2) ** 0.5
        spacing.extend(d.dropna().tolist())
    return {"exit_status": str(result.exit_status), "reason": result.reason,
            "time_scale": time_scale, "wall_s": wall_s, "wall_min": wall_s / 60.0,
            "steps": result.steps_done, "routes": len(spec.plan.routes),  # type: ignore[union-attr]
            "rssi_samples": len(df), "planned_distance_m": summary.total_distance_m,
            "estimated_sim_s": summary.duration_s,
            "median_spacing_m": statistics.median(spacing) if spacing else math.nan,
            "p90_spacing_m": statistics.quantiles(spacing, n=10)[-1] if len(spacing) > 10
            else math.nan,
            "lost_fraction": float(df["rssi_dbm"].isna().mean()),
            "wavelength_quarter_m": spec.wavelength_m / 4}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--time-scale", type=float, default=20.0)
    parser.add_argument("--samples", type=int, default=200_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--skip-survey", action="store_true")
    args = parser.parse_args()
    results: dict[str, object] = {"machine": platform.platform(), "cpus": os.cpu_count(),
                                  "python": sys.version.split()[0]}
    with tempfile.TemporaryDirectory(dir=ROOT / "bench" / "results") as tmp:
        runs = [journal_throughput(args.samples, Path(tmp)) for _ in range(args.repeats)]
        rates = [r["samples_per_s"] for r in runs]
        results["journal"] = {"runs": runs, "median_samples_per_s": statistics.median(rates),
                              "target_samples_per_s": 20_000,
                              "ratio_to_target": statistics.median(rates) / 20_000}
        print(f"{'journal write':<28}{'median':>14}{'target':>12}{'ratio':>8}")
        print(f"{'  samples/s (fsync policy)':<28}{statistics.median(rates):>14,.0f}"
              f"{20_000:>12,}{statistics.median(rates) / 20_000:>8.1f}")
        print(f"{'  read docs/s':<28}{statistics.median(r['read_docs_per_s'] for r in runs):>14,.0f}")
        if not args.skip_survey:
            s = survey(args.time_scale, Path(tmp) / "runs")
            results["survey"] = {**s, "target_wall_min": 10.0,
                                 "ratio_to_target": float(s["wall_min"]) / 10.0}
            print(f"{'70-route survey (sim)':<28}{'wall':>14}{'target':>12}{'ratio':>8}")
            print(f"{'  at time scale ' + str(args.time_scale):<28}{float(s['wall_min']):>13.2f}m"
                  f"{10:>11}m{float(s['wall_min']) / 10:>8.2f}")
            print(f"  {s['exit_status']}: {s['steps']} steps, {s['rssi_samples']} samples, "
                  f"spacing median {float(s['median_spacing_m']) * 100:.2f} cm, "
                  f"p90 {float(s['p90_spacing_m']) * 100:.2f} cm, "
                  f"lost {float(s['lost_fraction']) * 100:.1f} % "
                  f"(lambda/4 = {float(s['wavelength_quarter_m']) * 100:.2f} cm)")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {RESULTS.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
