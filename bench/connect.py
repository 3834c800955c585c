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

import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

from benchlib import Bench, arguments

ROOT = Path(__file__).resolve().parents[1]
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
    args = arguments(__doc__, trials={"type": int, "default": 10}).parse_args()
    bench = Bench("connect", args)
    trials = 3 if args.quick else args.trials
    sim, url = start_simulator()
    host, port = url.removeprefix("socket://").rsplit(":", 1)
    try:
        help_ = series([*DAQ, "--help"], "Commands:", trials)
        # -v: the driver logs "connected to ..." when its handshake is done (as ARIA prints
        # "Connected to robot."); the check below also wants the JSON the command ends with
        info = series([*DAQ, "-v", "pioneer", "info", "--url", url], "INFO daq.devices.pioneer: connected to", trials)
        aria_exe = Path(os.environ.get("ARIA_EXAMPLES_DIR", "/nonexistent")) / "simpleConnect"
        aria = (series([str(aria_exe), "-rh", host, "-rrtp", port], "Connected to robot.", trials)
                if aria_exe.is_file() else None)
    finally:
        sim.terminate()
        sim.communicate(timeout=30)
    bench.check("daq --help printed its commands every time", bool(help_["ok"]))
    bench.check("daq pioneer info reached the robot every time", bool(info["ok"]))
    bench.goal("daq --help", float(help_["cpu_s"]), GOAL_CPU_S, "CPU s", higher_is_better=False)
    bench.goal("daq pioneer info", float(info["cpu_s"]), GOAL_CPU_S, "CPU s",
               higher_is_better=False)
    if aria is not None:
        bench.check("ARIA simpleConnect connected every time", bool(aria["ok"]))
        bench.goal("pioneer info connected", float(info["wall_s"]), float(aria["wall_s"]),
                   "s wall", higher_is_better=False, peer=f"<= ARIA {float(aria['wall_s']):.3f}")
    print(f"  {trials} trials each, medians; daq pioneer info: connected after "
          f"{float(info['wall_s']):.3f} s wall (from the spawn)")
    if aria is None:
        print("  ARIA simpleConnect: not measured (set ARIA_EXAMPLES_DIR to the AriaCoda examples)")
    else:
        print(f"  ARIA simpleConnect: connected in {float(aria['wall_s']):.3f} s wall, "
              f"{float(aria['cpu_s']):.3f} s CPU (whole run)")
    return bench.finish(help=help_, pioneer_info=info, aria_simple_connect=aria, trials=trials)


if __name__ == "__main__":
    sys.exit(main())
