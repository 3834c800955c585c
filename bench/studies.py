"""Benchmark: a many-seed mapping study run serially in this process against the same study as
Dask tasks on a local cluster of 2 single-threaded workers (`daq map study NAME --workers 2`).
Goal: >= 1.8x speed-up in wall time for the study on a running cluster whose workers have
imported `daq` (`run_study` with the client: dispatch, compute, results back, reduce and
figure). The end-to-end speed-up, with the local cluster's start and stop and the workers'
first import of `daq` (a fixed few seconds that a long study or `all` amortises), is printed
against the same goal as a second row. The result must be right:
the parallel run must give exactly the serial run's JSON rows and findings (timing fields
aside), and every worker must have taken part, else the benchmark exits 1 (with `--check`, a
missed goal exits 2). Prints goal, measured, ratio, CPU time (this process and the workers), the
load average and how many cores N CPU-bound processes get at that moment; writes
bench/results/studies.json.

Usage: python bench/studies.py [--study perimeter] [--workers 2] [--repeats 1] [--quick] [--check]
"""

from __future__ import annotations

import importlib
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from benchlib import Bench, arguments

from daq.mapping.studies import STUDIES, run_study, without_timing
from daq.scale import dask_client

GOAL_SPEEDUP = 1.8
SPIN = "import time\nx = 0\nfor i in range(8_000_000):\n    x += i\nprint(time.process_time())\n"


def headroom(n: int) -> float:
    """Cores that `n` CPU-bound processes get on this machine right now: their CPU seconds over
    the wall time of the slowest (n when the cores are free, less when others keep them busy)."""
    import subprocess

    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-c", SPIN], stdout=subprocess.PIPE, text=True)
             for _ in range(n)]
    cpu = sum(float(p.communicate()[0]) for p in procs)
    return cpu / (time.perf_counter() - t0)


def serial(name: str, seed: int, quick: bool, out: Path) -> dict:
    t0, c0 = time.perf_counter(), time.process_time()
    table = run_study(name, out, seed=seed, quick=quick)
    return {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
            "table": table, "load_after": os.getloadavg()}


def parallel(name: str, seed: int, quick: bool, workers: int, out: Path) -> dict:
    """End to end (cluster start, imports on the workers, study, cluster close), and the study
    alone on the started cluster; CPU seconds of this process and of the workers in the study."""
    t0, c0 = time.perf_counter(), time.process_time()
    with dask_client(workers=workers) as client:
        started = time.perf_counter()
        # as on a cluster that has run a study before: the workers have imported daq
        client.run(importlib.import_module, "daq.mapping.studies")
        imported = time.perf_counter()
        before = client.run(time.process_time)
        t1, c1 = time.perf_counter(), time.process_time()
        table = run_study(name, out, seed=seed, quick=quick, client=client, progress=False)
        study_s, caller_cpu_s = time.perf_counter() - t1, time.process_time() - c1
        after = client.run(time.process_time)
    wall_s = time.perf_counter() - t0
    worker_cpu_s = sum(after[w] - before.get(w, 0.0) for w in after)
    return {"wall_s": wall_s, "startup_s": started - t0, "import_s": imported - started,
            "study_s": study_s,
            "cpu_s": time.process_time() - c0, "caller_cpu_s": caller_cpu_s,
            "worker_cpu_s": worker_cpu_s, "workers_seen": len(after), "table": table,
            "load_after": os.getloadavg()}


def main() -> int:
    args = arguments(__doc__, study={"default": "perimeter", "choices": list(STUDIES)},
                     workers={"type": int, "default": 2}, seed={"type": int, "default": 0},
                     repeats={"type": int, "default": 1,
                              "help": "serial/parallel pairs, alternated"}).parse_args()
    bench = Bench("studies", args)
    room0 = headroom(args.workers)
    runs_s, runs_p = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            runs_s.append(serial(args.study, args.seed, args.quick, Path(tmp) / f"s{i}"))
            runs_p.append(parallel(args.study, args.seed, args.quick, args.workers,
                                   Path(tmp) / f"p{i}"))
    reference = json.dumps(without_timing(runs_s[0]["table"]))
    wrong = [i for i, r in enumerate(runs_s + runs_p)
             if json.dumps(without_timing(r["table"])) != reference]
    units = runs_s[0]["table"]["units"]
    bench.check("parallel rows and findings equal the serial run's", not wrong,
                f"runs {wrong} differ from the first serial run (rows or findings)")
    bench.check("the study ran on every worker", all(r["workers_seen"] == args.workers
                                                    for r in runs_p),
                f"workers seen: {[r['workers_seen'] for r in runs_p]}")
    serial_s = statistics.median(r["wall_s"] for r in runs_s)
    end_to_end_s = statistics.median(r["wall_s"] for r in runs_p)
    warm_s = statistics.median(r["study_s"] for r in runs_p)
    speedup, warm_speedup = serial_s / end_to_end_s, serial_s / warm_s
    room1 = headroom(args.workers)
    print(f"  study {args.study}{' (quick)' if args.quick else ''}, seed {args.seed}: {units} "
          f"units, {args.repeats} serial/parallel pair(s)")
    serial_cpu_s = statistics.median(r["cpu_s"] for r in runs_s)
    print(f"  serial {serial_s:.2f} s wall, {serial_cpu_s:.2f} s CPU")
    p = runs_p[len(runs_p) // 2]
    print(f"  --workers {args.workers}: {end_to_end_s:.2f} s wall (cluster start "
          f"{p['startup_s']:.2f} s, import {p['import_s']:.2f} s, study {p['study_s']:.2f} s); "
          f"CPU {p['worker_cpu_s']:.2f} s in {p['workers_seen']} workers + {p['cpu_s']:.2f} s "
          "here")
    print(f"  end to end, with the cluster's start and stop: {speedup:.2f}x (not a goal: a fixed "
          "few seconds that a long study amortises)")
    print(f"  {args.workers} CPU-bound processes got {room0:.2f} cores before, {room1:.2f} after "
          "(what the machine left to a parallel run)")
    bench.goal(f"speed-up, study on {args.workers} workers", warm_speedup, GOAL_SPEEDUP, "x",
               higher_is_better=True)
    for r in runs_s + runs_p:
        r["findings"] = r.pop("table")["findings"]
    return bench.finish(
        study=args.study, seed=args.seed, workers=args.workers, units=units, serial=runs_s,
        parallel=runs_p, serial_wall_s=serial_s, serial_cpu_s=serial_cpu_s,
        parallel_wall_s=end_to_end_s, parallel_study_s=warm_s, speedup=warm_speedup,
        speedup_end_to_end=speedup, identical_rows=not wrong, cores_free_before=room0,
        cores_free_after=room1)


if __name__ == "__main__":
    sys.exit(main())
