"""Benchmark: journal write throughput with the fsync policy (goal >= 20,000 samples/s) and the
full 70-route basement survey on simulated devices in virtual time (goal <= 60 s wall on 2
cores). The survey must succeed: every planned step done, samples (heard or lost) on every route;
otherwise the benchmark exits 1 (with `--check`, a missed goal exits 2). Prints goal, measured,
ratio, CPU time and the load average; writes bench/results/campaign.json.

Usage: python bench/campaign.py [--skip-survey] [--samples 200000] [--check]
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


SURVEY_GOAL_S = 60.0
JOURNAL_GOAL = 20_000


def survey(out: Path) -> dict[str, float | int | str]:
    """The 70-route basement survey on the simulators; wall and CPU time and what it recorded."""
    from daq.campaign.launch import run_campaign
    from daq.campaign.plans import expand, summarize
    from daq.campaign.spec import load_campaign

    campaign = ROOT / "campaigns" / "basement-survey.yaml"
    spec = load_campaign(campaign)
    summary = summarize(spec, expand(spec))
    t0, c0 = time.perf_counter(), time.process_time()
    result = run_campaign(campaign, out, sim=True, progress=False, handle_signals=False)
    wall_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
    df = journal_table(result.run_dir)
    spacing = []
    for _, g in df.groupby("step_id"):
        d = (g["rx_x_m"].diff() ** 2 + g["rx_y_m"].diff() ** 2) ** 0.5
        spacing.extend(d.dropna().tolist())
    routes = len(spec.plan.routes)  # type: ignore[union-attr]
    problems = []
    if result.exit_status != "success":
        problems.append(f"run ended {result.exit_status}: {result.reason}")
    if result.steps_done != result.steps_planned:
        problems.append(f"{result.steps_done} of {result.steps_planned} steps done")
    recorded = df["route"].nunique() if len(df) else 0  # lost packets are rows too (NaN)
    if recorded != routes:
        problems.append(f"samples recorded on {recorded} of {routes} routes")
    return {"exit_status": str(result.exit_status), "reason": result.reason,
            "problems": "; ".join(problems), "ok": not problems,
            "wall_s": wall_s, "cpu_s": cpu_s, "steps": result.steps_done,
            "steps_planned": result.steps_planned, "routes": routes,
            "rssi_samples": len(df), "planned_distance_m": summary.total_distance_m,
            "estimated_sim_s": summary.duration_s,
            "median_spacing_m": statistics.median(spacing) if spacing else math.nan,
            "p90_spacing_m": statistics.quantiles(spacing, n=10)[-1] if len(spacing) > 10
            else math.nan,
            "lost_fraction": float(df["rssi_dbm"].isna().mean()),
            "wavelength_quarter_m": spec.wavelength_m / 4}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--check", action="store_true", help="exit 2 when a goal is missed")
    parser.add_argument("--samples", type=int, default=200_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--skip-survey", action="store_true")
    args = parser.parse_args()
    results: dict[str, object] = {"machine": platform.platform(), "cpus": os.cpu_count(),
                                  "python": sys.version.split()[0],
                                  "load_average_before": os.getloadavg()}
    failed = slow = False
    print(f"load average {os.getloadavg()[0]:.2f} (1 min) on {os.cpu_count()} cores")
    print(f"{'':<30}{'goal':>12}{'measured':>12}{'ratio':>8}")
    with tempfile.TemporaryDirectory(dir=ROOT / "bench" / "results") as tmp:
        runs = [journal_throughput(args.samples, Path(tmp)) for _ in range(args.repeats)]
        rate = statistics.median(r["samples_per_s"] for r in runs)
        results["journal"] = {"runs": runs, "median_samples_per_s": rate,
                              "goal_samples_per_s": JOURNAL_GOAL, "ratio": rate / JOURNAL_GOAL}
        slow |= rate < JOURNAL_GOAL
        print(f"{'journal write samples/s':<30}{'>= ' + format(JOURNAL_GOAL, ','):>12}"
              f"{rate:>12,.0f}{rate / JOURNAL_GOAL:>8.2f}")
        if not args.skip_survey:
            s = survey(Path(tmp) / "runs")
            wall = float(s["wall_s"])
            results["survey"] = {**s, "goal_wall_s": SURVEY_GOAL_S, "ratio": wall / SURVEY_GOAL_S}
            print(f"{'70-route survey wall s':<30}{'<= ' + format(SURVEY_GOAL_S, 'g'):>12}"
                  f"{wall:>12.1f}{wall / SURVEY_GOAL_S:>8.2f}   (CPU {float(s['cpu_s']):.1f} s)")
            print(f"  {s['exit_status']}: {s['steps']}/{s['steps_planned']} steps, "
                  f"{s['rssi_samples']} samples, "
                  f"spacing median {float(s['median_spacing_m']) * 100:.2f} cm, "
                  f"p90 {float(s['p90_spacing_m']) * 100:.2f} cm, "
                  f"lost {float(s['lost_fraction']) * 100:.1f} % "
                  f"(lambda/4 = {float(s['wavelength_quarter_m']) * 100:.2f} cm)")
            if not s["ok"]:
                failed = True
                print(f"  FAILED: {s['problems']}")
            slow |= wall > SURVEY_GOAL_S
    results["load_average_after"] = os.getloadavg()
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {RESULTS.relative_to(ROOT)}")
    if failed:
        return 1
    return 2 if (slow and args.check) else 0


if __name__ == "__main__":
    sys.exit(main())
