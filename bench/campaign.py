"""Benchmark: journal write throughput with the fsync policy (goal >= 40,000 samples per CPU
second), beside a plain JSON-lines writer with the same flush and fsync policy (the peer a user
would write instead), and the full 70-route basement survey on simulated devices in virtual time
(goal <= 60 s wall on 2 cores). Checks: the journal reads back complete with every document;
the survey succeeds (every planned step done, samples, heard or lost, on every route). Exit 1 on
a failed check, 2 with --check on a missed goal; writes bench/results/campaign.json.

Usage: python bench/campaign.py [--skip-survey] [--samples 200000] [--check] [--quick]
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from benchlib import Bench, arguments

from daq.campaign.runner import RSSI_KEYS
from daq.clock import host_monotonic_s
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
SAMPLES_PER_STEP = 500  # one fsync checkpoint + step_done per this many samples


def _sample(i: int, step: int) -> dict[str, object]:
    return {"rssi_dbm": -60.0 - (i % 30), "rx_x_m": 1.0 + i * 0.01, "rx_y_m": 2.5,
            "rx_heading_deg": 0.0, "rx_z_m": 0.27, "tx_x_m": 2.0, "tx_y_m": 10.0,
            "tx_z_m": 1.5, "tx_id": "location1", "rx_id": "rx1",
            "antenna": "omni/omni", "route": f"r{step:03d}", "channel_mhz": 2437.0,
            "seq": i, "noise_dbm": -95.0}


def plain_jsonl_throughput(n_samples: int, directory: Path) -> dict[str, float]:
    """The peer: `json.dumps` of a dict per sample, written and flushed, fsync at each step and
    every 2 s (the same durability), no documents, no checks."""
    path = directory / f"plain-{time.monotonic_ns()}.jsonl"
    t0, c0 = time.perf_counter(), time.process_time()
    with open(path, "ab") as f:
        last_sync = host_monotonic_s()
        step = 0
        for i in range(n_samples):
            f.write((json.dumps({"time": 1.7e9 + i * 0.05, "step_id": f"r{step:03d}/leg00",
                                 **_sample(i, step)}, separators=(",", ":")) + "\n").encode())
            f.flush()
            if (i + 1) % SAMPLES_PER_STEP == 0 or host_monotonic_s() - last_sync >= 2.0:
                os.fsync(f.fileno())
                last_sync = host_monotonic_s()
                step += (i + 1) % SAMPLES_PER_STEP == 0
        os.fsync(f.fileno())
    wall_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
    path.unlink()
    return {"samples": n_samples, "wall_s": wall_s, "cpu_s": cpu_s,
            "samples_per_s": n_samples / wall_s, "samples_per_cpu_s": n_samples / cpu_s}


def journal_throughput(n_samples: int, directory: Path) -> dict[str, float]:
    """Write `n_samples` RSSI events as the runner does (one document per sample, flushed;
    fsync at each step checkpoint and every 2 s); samples per second of wall and CPU time."""
    path = directory / f"journal-{time.monotonic_ns()}.jsonl"
    t0, c0 = time.perf_counter(), time.process_time()
    with JournalWriter(path) as journal:
        journal.write(start_document(uid="bench", time_s=0.0, campaign="bench"))
        desc = descriptor_document(run_start="bench", name="rssi", data_keys=RSSI_KEYS, time_s=0.0)
        journal.write(desc)
        step = 0
        for i in range(n_samples):
            t = 1.7e9 + i * 0.05
            journal.write(event_document(
                descriptor=desc, seq_num=i + 1, time_s=t, step_id=f"r{step:03d}/leg00",
                data=_sample(i, step)))
            if (i + 1) % SAMPLES_PER_STEP == 0:
                journal.checkpoint()
                journal.write(step_done_document(run_start="bench", step_id=f"r{step:03d}/leg00",
                                                 time_s=t, n_events=SAMPLES_PER_STEP))
                step += 1
        journal.write(stop_document(run_start="bench", time_s=0.0, exit_status="success"))
        fsyncs = journal.fsyncs
    wall_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
    size_mb = path.stat().st_size / 1e6
    t1 = time.perf_counter()
    journal = read_journal(path)
    read_s = time.perf_counter() - t1
    complete = journal.complete and len(journal.documents) == n_samples + 3 + step
    path.unlink()
    return {"samples": n_samples, "wall_s": wall_s, "cpu_s": cpu_s,
            "samples_per_s": n_samples / wall_s, "samples_per_cpu_s": n_samples / cpu_s,
            "fsyncs": fsyncs, "journal_mb": size_mb, "complete": complete,
            "read_docs_per_s": len(journal.documents) / read_s}


SURVEY_GOAL_S = 60.0
JOURNAL_GOAL = 40_000  # samples per CPU second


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
    args = arguments(__doc__, samples={"type": int, "default": 200_000},
                     repeats={"type": int, "default": 5},
                     skip_survey={"action": "store_true"}).parse_args()
    bench = Bench("campaign", args)
    samples = 50_000 if args.quick else args.samples
    repeats = 3 if args.quick else args.repeats
    with tempfile.TemporaryDirectory(dir=ROOT / "bench" / "results") as tmp:
        runs, peers = [], []
        for _ in range(repeats):  # alternated, so that both see the same machine
            runs.append(journal_throughput(samples, Path(tmp)))
            peers.append(plain_jsonl_throughput(samples, Path(tmp)))
        bench.check("journal reads back complete", all(r["complete"] for r in runs))
        rate = statistics.median(r["samples_per_cpu_s"] for r in runs)
        peer = statistics.median(r["samples_per_cpu_s"] for r in peers)
        bench.goal("journal write", rate, JOURNAL_GOAL, "samples/CPU-s", higher_is_better=True)
        print(f"  journal {rate:,.0f} samples per CPU second "
              f"({statistics.median(r['samples_per_s'] for r in runs):,.0f}/s wall); plain "
              f"JSON lines, same flush and fsync: {peer:,.0f} per CPU second "
              f"(journal/plain {rate / peer:.2f})")
        bench.results["journal"] = {"runs": runs, "plain_jsonl": peers,
                                    "median_samples_per_cpu_s": rate,
                                    "plain_median_samples_per_cpu_s": peer}
        if not args.skip_survey and not args.quick:
            s = survey(Path(tmp) / "runs")
            wall = float(s["wall_s"])
            bench.results["survey"] = s
            bench.check("survey succeeded", bool(s["ok"]), str(s["problems"]))
            bench.goal("70-route survey", wall, SURVEY_GOAL_S, "s wall", higher_is_better=False)
            print(f"  survey {s['exit_status']}: {s['steps']}/{s['steps_planned']} steps, "
                  f"{s['rssi_samples']} samples, CPU {float(s['cpu_s']):.1f} s, "
                  f"spacing median {float(s['median_spacing_m']) * 100:.2f} cm, "
                  f"p90 {float(s['p90_spacing_m']) * 100:.2f} cm, "
                  f"lost {float(s['lost_fraction']) * 100:.1f} % "
                  f"(lambda/4 = {float(s['wavelength_quarter_m']) * 100:.2f} cm)")
    return bench.finish()


if __name__ == "__main__":
    sys.exit(main())
