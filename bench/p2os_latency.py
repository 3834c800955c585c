"""Benchmark: Pioneer command latency, from the driver API call to the bytes being readable on
the pty master (the robot's end of the serial line). Target: p99 < 1 ms.

The robot end is a simulated P3-AT model served by this script on the pty master, so the
timestamps of arriving bytes are taken where a robot would receive them. Commands are spaced
20 ms apart so the driver's 4 ms inter-command gap never adds a wait. Prints a table, writes
bench/results/p2os_latency.json.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import platform
import queue
import select
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

from daq.clock import RealClock
from daq.devices.pioneer import Pioneer
from daq.protocols.p2os import Cmd, CommandDecoder
from daq.sim.pioneer import PioneerModel
from daq.transport import open_pty_pair, open_transport

RESULTS = Path(__file__).parent / "results" / "p2os_latency.json"
N_CALLS = 400
SPACING_S = 0.02
TARGET_P99_MS = 1.0


class PtyRobot:
    """A P3-AT model on the pty master, in its own process (no GIL shared with the driver), that
    timestamps every command as its bytes arrive (perf_counter is system-wide monotonic)."""

    def __init__(self) -> None:
        self.master, self.slave_path = open_pty_pair()
        ctx = multiprocessing.get_context("fork")
        self._queue: multiprocessing.Queue[tuple[float, int, int | None]] = ctx.Queue()
        self._stop = ctx.Event()
        self._proc = ctx.Process(target=self._serve, daemon=True)
        self._proc.start()
        self.arrivals: list[tuple[float, int, int | None]] = []

    def _serve(self) -> None:
        model, decoder = PioneerModel(seed=0), CommandDecoder()
        fd = self.master.fileno()
        t0 = time.monotonic()
        while not self._stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.01)
            now = time.monotonic() - t0
            if ready:
                data = os.read(fd, 4096)
                t_arrival = time.perf_counter()
                for cmd in decoder.feed(data, now):
                    self._queue.put((t_arrival, cmd.command, cmd.value))
                    for frame in model.handle(cmd, now):
                        self.master.write(frame)
            for frame in model.step(now):
                self.master.write(frame)

    def poll(self) -> None:
        """Collect the arrivals the robot process reported so far."""
        while True:
            try:
                self.arrivals.append(self._queue.get_nowait())
            except queue.Empty:
                return

    def close(self) -> None:
        self._stop.set()
        self._proc.join(2)
        self.master.close()


def measure(rig: PtyRobot, name: str, cmd: int, value: Callable[[int], int],
            call: Callable[[int], None]) -> dict[str, float | int | str]:
    """Latency of `call(value(i))` for i = 1..N_CALLS: until command `cmd` with that value arrives."""
    latencies_ms: list[float] = []
    for i in range(1, N_CALLS + 1):
        time.sleep(SPACING_S)
        rig.poll()
        start = len(rig.arrivals)
        expected = value(i)
        t_call = time.perf_counter()
        call(expected)
        deadline = time.monotonic() + 1.0
        found = None
        while found is None and time.monotonic() < deadline:
            rig.poll()
            for t_arrival, c, v in rig.arrivals[start:]:
                if c == cmd and v == expected:
                    found = t_arrival
                    break
            else:
                time.sleep(0.0001)
        if found is None:
            raise RuntimeError(f"{name} #{i} never arrived at the pty master")
        latencies_ms.append((found - t_call) * 1000.0)
    latencies_ms.sort()
    return {
        "command": name,
        "calls": len(latencies_ms),
        "p50_ms": round(statistics.median(latencies_ms), 4),
        "p99_ms": round(latencies_ms[int(0.99 * (len(latencies_ms) - 1))], 4),
        "max_ms": round(latencies_ms[-1], 4),
        "mean_ms": round(statistics.fmean(latencies_ms), 4),
    }


def main() -> int:
    logging.getLogger("daq.devices.pioneer").setLevel(logging.ERROR)  # SIP-gap warnings under load
    rig = PtyRobot()
    robot = Pioneer(open_transport(f"{rig.slave_path}?baud=115200"), clock=RealClock())
    robot.connect()
    try:
        rows = [
            measure(rig, "VEL (set_velocity)", Cmd.VEL, lambda i: i, lambda v: robot.set_velocity(v)),
            measure(rig, "MOVE (move)", Cmd.MOVE, lambda i: i, lambda v: robot.move(v)),
            measure(rig, "DHEAD (turn)", Cmd.DHEAD, lambda i: i % 89 + 1, lambda v: robot.turn(v)),
        ]
    finally:
        robot.close()
        rig.close()
    print(f"{'command':<22}{'calls':>7}{'p50 ms':>10}{'p99 ms':>10}{'max ms':>10}{'mean ms':>10}")
    for r in rows:
        print(f"{r['command']:<22}{r['calls']:>7}{r['p50_ms']:>10.3f}{r['p99_ms']:>10.3f}"
              f"{r['max_ms']:>10.3f}{r['mean_ms']:>10.3f}")
    worst_p99 = max(float(r["p99_ms"]) for r in rows)
    verdict = "meets" if worst_p99 < TARGET_P99_MS else "misses"
    load = os.getloadavg()[0]
    print(f"worst p99 {worst_p99:.3f} ms: {verdict} the {TARGET_P99_MS} ms target "
          f"(1-min load average {load:.1f} on {os.cpu_count()} CPUs)")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "benchmark": "p2os_latency",
        "what": "driver API call to bytes readable on the pty master",
        "target_p99_ms": TARGET_P99_MS,
        "worst_p99_ms": worst_p99,
        "meets_target": worst_p99 < TARGET_P99_MS,
        "results": rows,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "load_average_1min": round(load, 2),
    }, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
