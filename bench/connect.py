"""Benchmark: start-up and connect time of a fresh process, ours beside ARIA's `simpleConnect`.

Each trial starts a new process that connects to a simulated P3-AT over TCP (`daq sim pioneer`
in its own process, real time) and measures, from the spawn to "connected": wall time and the
process's CPU time. Ours: `daq pioneer info` (imports, ARIA's handshake, CONFIGpac, one SIP)
and `daq --help`. ARIA's: the AriaCoda example `simpleConnect` (until it prints "Connected to
robot."), when ARIA_EXAMPLES_DIR names the folder that holds it. The result is verified: every
trial must reach the robot (`info` prints the simulator's serial SIM, ARIA prints its line).

Goals: `daq --help` and `daq pioneer info` take <= 0.3 s CPU each; a fresh `daq pioneer info`
is connected no later than ARIA's `simpleConnect` (median wall time; only with ARIA). Prints
goal, measured and ratio, the load average; writes bench/results/connect.json; exit 1 on a
wrong result, 2 with --check on a missed goal.

Usage: python bench/connect.py [--trials 10] [--check]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results" / "connect.json"
GOAL_CPU_S = 0.3
DAQ = [sys.executable, "-m", "daq.cli"]


def start_simulator() -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen([*DAQ, "sim", "pioneer", "--tcp", "127.0.0.1:0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    url = proc.stdout.readline().strip()
    if not url.startswith("socket://"):
        proc.kill()
        raise SystemExit(f"simulator did not start: {url!r} {proc.communicate()[1]}")
    return proc, url


def trial(argv: list[str], done: str) -> dict[str, float | bool]:
    """Run `argv`; wall time from spawn to the first output line containing `done` (or the
    end), CPU time of the whole child (user + system)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    reached_s = None
    for line in proc.stdout:
        if reached_s is None and done in line:
            reached_s = time.perf_counter() - t0
    proc.wait(timeout=60)
    end_s = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": reached_s if reached_s is not None else end_s, "cpu_s": cpu_s,
            "ok": reached_s is not None and proc.returncode == 0}


def series(argv: list[str], done: str, trials: int) -> dict[str, object]:
    runs = [trial(argv, done) for _ in range(trials)]
    return {"argv": argv[-4:], "runs": runs, "ok": all(r["ok"] for r in runs),
            "wall_s": statistics.median(float(r["wall_s"]) for r in runs),
            "cpu_s": statistics.median(float(r["cpu_s"]) for r in runs)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--check", action="store_true", help="exit 2 when a goal is missed")
    args = parser.parse_args()
    load0 = os.getloadavg()
    print(f"load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} (1/5/15 min) "
          f"on {os.cpu_count()} cores; {args.trials} trials each, medians")
    sim, url = start_simulator()
    host, port = url.removeprefix("socket://").rsplit(":", 1)
    try:
        help_ = series([*DAQ, "--help"], "Commands:", args.trials)
        info = series([*DAQ, "pioneer", "info", "--url", url], '"serial": "SIM"', args.trials)
        aria_exe = Path(os.environ.get("ARIA_EXAMPLES_DIR", "/nonexistent")) / "simpleConnect"
        aria = (series([str(aria_exe), "-rh", host, "-rrtp", port], "Connected to robot.",
                       args.trials) if aria_exe.is_file() else None)
    finally:
        sim.terminate()
        sim.communicate(timeout=30)
    rows: list[tuple[str, str, float, float]] = [
        ("daq --help, CPU", f"<= {GOAL_CPU_S:g} s", float(help_["cpu_s"]), GOAL_CPU_S),
        ("daq pioneer info, CPU", f"<= {GOAL_CPU_S:g} s", float(info["cpu_s"]), GOAL_CPU_S),
    ]
    if aria is not None:
        rows.append(("pioneer info connected, wall", "<= ARIA", float(info["wall_s"]),
                     float(aria["wall_s"])))
    print(f"{'':<32}{'goal':>10}{'measured':>10}{'ratio':>8}")
    missed = False
    for name, goal, measured, limit in rows:
        ratio = limit / measured if measured > 0 else float("inf")  # >= 1: goal met
        missed |= ratio < 1.0
        print(f"{name:<32}{goal:>10}{measured:>9.3f}s{ratio:>8.2f}")
    print(f"  daq pioneer info: connected and printed in {float(info['wall_s']):.3f} s wall")
    if aria is None:
        print("  ARIA simpleConnect: not measured (set ARIA_EXAMPLES_DIR to the AriaCoda examples)")
    else:
        print(f"  ARIA simpleConnect: connected in {float(aria['wall_s']):.3f} s wall, "
              f"{float(aria['cpu_s']):.3f} s CPU (whole run)")
    wrong = [name for name, s in (("help", help_), ("info", info), ("aria", aria))
             if s is not None and not s["ok"]]
    load1 = os.getloadavg()
    print(f"  load average after: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    if wrong:
        print(f"  FAILED: {', '.join(wrong)} did not reach the robot in every trial")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "machine": platform.platform(), "cpus": os.cpu_count(), "python": sys.version.split()[0],
        "load_average_before": load0, "load_average_after": load1, "trials": args.trials,
        "help": help_, "pioneer_info": info, "aria_simple_connect": aria,
        "goal_cpu_s": GOAL_CPU_S, "identical": not wrong,
    }, indent=2) + "\n")
    print(f"wrote {RESULTS.relative_to(ROOT)}")
    if wrong:
        return 1
    return 2 if (args.check and missed) else 0


if __name__ == "__main__":
    sys.exit(main())
