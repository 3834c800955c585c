"""Benchmark: start-up and connect time of a fresh process, ours beside ARIA's `simpleConnect`.

Each trial starts a new process that connects to a simulated P3-AT over TCP (`daq sim pioneer`
in its own process, real time) and measures, from the spawn, the wall time to two points of the
handshake, and the process's CPU time:
- SYNC2 answered: where ARIA prints "Connected to robot." (OPEN and CONFIG still to come); ours
  logs "synced with";
- handshake done (OPEN, CONFIG, limits, ENABLE as ARIA sends them, packet for packet): ARIA's
  connector then prints "Connected to simulator, ..."; ours logs "connected to".
Ours runs `daq -v pioneer info`; ARIA's, the AriaCoda example `simpleConnect` when
ARIA_EXAMPLES_DIR names the folder that holds it. Checks: every trial reaches both points and
`info` prints the simulator's serial SIM. Goals: `daq --help` and `daq pioneer info` take
<= 0.3 s CPU each; with ARIA, each point is reached no later than ARIA reaches it (medians).
Writes bench/results/connect.json; exit 1 on a failed check, 2 with --check on a missed goal.

Usage: python bench/connect.py [--trials 10] [--check] [--quick]
"""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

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


def trial(argv: list[str], marks: tuple[str, ...]) -> dict[str, Any]:
    """Run `argv`; wall time from the spawn to the first output line holding each of `marks`
    (None when it never came), and CPU time of the whole child (user + system)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    reached: list[float | None] = [None] * len(marks)
    for line in proc.stdout:
        for k, mark in enumerate(marks):
            if reached[k] is None and mark in line:
                reached[k] = time.perf_counter() - t0
    proc.wait(timeout=60)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"marks_s": reached, "cpu_s": cpu_s,
            "ok": all(r is not None for r in reached) and proc.returncode == 0}


def series(argv: list[str], marks: tuple[str, ...] | str, trials: int) -> dict[str, Any]:
    marks = (marks,) if isinstance(marks, str) else marks
    runs = [trial(argv, marks) for _ in range(trials)]
    ok = all(r["ok"] for r in runs)
    return {"argv": argv[-4:], "runs": runs, "ok": ok,
            "marks_s": [statistics.median(r["marks_s"][k] for r in runs) if ok else None
                        for k in range(len(marks))],
            "cpu_s": statistics.median(float(r["cpu_s"]) for r in runs)}


def main() -> int:
    args = arguments(__doc__, trials={"type": int, "default": 10}).parse_args()
    bench = Bench("connect", args)
    trials = 3 if args.quick else args.trials
    sim, url = start_simulator()
    host, port = url.removeprefix("socket://").rsplit(":", 1)
    try:
        help_ = series([*DAQ, "--help"], ("Commands:",), trials)
        # -v: the driver logs "synced with" once SYNC2 is answered (where ARIA prints "Connected
        # to robot.") and "connected to" when its whole handshake is done (where ARIA's connector
        # goes on: "Connected to simulator, ..."); the JSON at the end is checked too
        info = series([*DAQ, "-v", "pioneer", "info", "--url", url],
                      ("INFO daq.devices.pioneer: synced with",
                       "INFO daq.devices.pioneer: connected to", '"serial": "SIM"'), trials)
        aria_exe = Path(os.environ.get("ARIA_EXAMPLES_DIR", "/nonexistent")) / "simpleConnect"
        aria = (series([str(aria_exe), "-rh", host, "-rrtp", port],
                       ("Connected to robot.", "Connected to simulator", "Connected to simulator"),
                       trials) if aria_exe.is_file() else None)
    finally:
        sim.terminate()
        sim.communicate(timeout=30)
    bench.check("daq --help printed its commands every time", bool(help_["ok"]))
    bench.check("daq pioneer info reached the robot every time", bool(info["ok"]))
    bench.goal("daq --help", float(help_["cpu_s"]), GOAL_CPU_S, "CPU s", higher_is_better=False)
    bench.goal("daq pioneer info", float(info["cpu_s"]), GOAL_CPU_S, "CPU s",
               higher_is_better=False)
    synced_s, connected_s = (info["marks_s"][0], info["marks_s"][1])
    if aria is not None:
        bench.check("ARIA simpleConnect connected every time", bool(aria["ok"]))
        if aria["ok"] and info["ok"]:
            bench.goal("SYNC2 answered", synced_s, aria["marks_s"][0], "s wall",
                       higher_is_better=False, peer=f"<= ARIA {aria['marks_s'][0]:.3f}")
            bench.goal("handshake done", connected_s, aria["marks_s"][1], "s wall",
                       higher_is_better=False, peer=f"<= ARIA {aria['marks_s'][1]:.3f}")
    if info["ok"]:
        print(f"  {trials} trials each, medians from the spawn: daq pioneer info synced after "
              f"{synced_s:.3f} s, handshake done after {connected_s:.3f} s")
    if aria is None:
        print("  ARIA simpleConnect: not measured (set ARIA_EXAMPLES_DIR to the AriaCoda examples)")
    elif aria["ok"]:
        print(f"  ARIA simpleConnect: 'Connected to robot.' after {aria['marks_s'][0]:.3f} s, "
              f"its connector done after {aria['marks_s'][1]:.3f} s; {float(aria['cpu_s']):.3f} s "
              "CPU (whole run)")
    return bench.finish(help=help_, pioneer_info=info, aria_simple_connect=aria, trials=trials)


if __name__ == "__main__":
    sys.exit(main())
