"""Benchmark: Pioneer command latency, from the driver API call to the bytes being readable on
the pty master (the robot's end of the serial line), split into the driver's own share (from the
call until it returns, the write to the line included) and the delivery (from the return until
the robot's process holds the bytes: the kernel's pty and the scheduler waking that process).
Goal: the driver's own work p99 < 1 ms, as CPU time of the calling thread during the call (its
wall time is printed too: under load the thread waits for a core). The end-to-end p99 is
printed beside it: its tail is the operating system's and grows with the machine's load, which
the driver cannot change.

The robot end is a simulated P3-AT model served by this script on the pty master, so the
timestamps of arriving bytes are taken where a robot would receive them. Commands are spaced
20 ms apart so the driver's 4 ms inter-command gap never adds a wait. Checks: every command
arrives with the value it was given. Writes bench/results/p2os_latency.json (exit 1 on a failed
check, 2 with --check on a missed goal).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import queue
import select
import statistics
import sys
import time
from collections.abc import Callable

from benchlib import Bench, arguments

from daq.clock import RealClock
from daq.devices.pioneer import Pioneer
from daq.protocols.p2os import Cmd, CommandDecoder
from daq.sim.pioneer import PioneerModel
from daq.transport import open_pty_pair, open_transport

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
    driver_ms: list[float] = []
    driver_cpu_ms: list[float] = []
    for i in range(1, N_CALLS + 1):
        time.sleep(SPACING_S)
        rig.poll()
        start = len(rig.arrivals)
        expected = value(i)
        c_call = time.thread_time()
        t_call = time.perf_counter()
        call(expected)
        driver_ms.append((time.perf_counter() - t_call) * 1000.0)
        driver_cpu_ms.append((time.thread_time() - c_call) * 1000.0)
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
    driver_ms.sort()
    driver_cpu_ms.sort()
    p99 = int(0.99 * (len(latencies_ms) - 1))
    return {
        "command": name,
        "calls": len(latencies_ms),
        "p50_ms": round(statistics.median(latencies_ms), 4),
        "p99_ms": round(latencies_ms[p99], 4),
        "max_ms": round(latencies_ms[-1], 4),
        "mean_ms": round(statistics.fmean(latencies_ms), 4),
        "driver_p50_ms": round(statistics.median(driver_ms), 4),
        "driver_p99_ms": round(driver_ms[p99], 4),
        "driver_cpu_p99_ms": round(driver_cpu_ms[p99], 4),
    }


def main() -> int:
    args = arguments(__doc__).parse_args()
    bench = Bench("p2os_latency", args)
    logging.getLogger("daq.devices.pioneer").setLevel(logging.ERROR)  # SIP-gap warnings under load
    rig = PtyRobot()
    robot = Pioneer(open_transport(f"{rig.slave_path}?baud=115200"), clock=RealClock())
    robot.connect()
    rows = []
    try:
        for name, cmd, value, call in (
                ("VEL (set_velocity)", Cmd.VEL, lambda i: i, lambda v: robot.set_velocity(v)),
                ("MOVE (move)", Cmd.MOVE, lambda i: i, lambda v: robot.move(v)),
                ("DHEAD (turn)", Cmd.DHEAD, lambda i: i % 89 + 1, lambda v: robot.turn(v))):
            try:
                rows.append(measure(rig, name, cmd, value, call))
                bench.check(f"{name}: every command arrived with its value", True)
            except RuntimeError as exc:
                bench.check(f"{name}: every command arrived with its value", False, str(exc))
    finally:
        robot.close()
        rig.close()
    print(f"{'command':<22}{'calls':>7}{'p50 ms':>10}{'p99 ms':>10}{'max ms':>10}"
          f"{'call p99':>10}{'CPU p99':>10}")
    for r in rows:
        print(f"{r['command']:<22}{r['calls']:>7}{r['p50_ms']:>10.3f}{r['p99_ms']:>10.3f}"
              f"{r['max_ms']:>10.3f}{r['driver_p99_ms']:>10.3f}{r['driver_cpu_p99_ms']:>10.3f}")
    if rows:
        worst_cpu = max(float(r["driver_cpu_p99_ms"]) for r in rows)
        worst_call = max(float(r["driver_p99_ms"]) for r in rows)
        worst_total = max(float(r["p99_ms"]) for r in rows)
        bench.goal("driver's own work, p99", worst_cpu, TARGET_P99_MS, "CPU ms",
                   higher_is_better=False)
        print(f"  end to end p99 {worst_total:.3f} ms; the call returns within {worst_call:.3f} ms "
              f"(p99) and costs {worst_cpu:.3f} ms of CPU: the rest is waiting for a core, the "
              "kernel's pty and the robot process's wake-up, which grow with the load")
    return bench.finish(results=rows, what="driver API call to bytes readable on the pty master")


if __name__ == "__main__":
    sys.exit(main())
