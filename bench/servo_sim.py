"""Servo node simulation speed and driver command latency.

- simavr batch harness: simulated seconds per wall second for the production ELF (10 s runs
  with a command every 0.5 s);
- COMMAND_LONG -> COMMAND_ACK round trip through `daq.devices.servo` against the Python model
  and against the firmware in simavr (real time, over a pty).

Prints a table and writes bench/results/servo_sim.json. Needs `make -C firmware`.
"""

from __future__ import annotations

import json
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common  # noqa: E402

from daq.devices.servo import ServoController  # noqa: E402
from daq.sim.servo import serve_servo_model  # noqa: E402
from daq.sim.simavr import DEFAULT_BUILD_DIR, SimavrBridge, run_batch  # noqa: E402
from daq.transport import open_transport  # noqa: E402

ELF = DEFAULT_BUILD_DIR / "servo.elf"
RESULTS = Path(__file__).parent / "results" / "servo_sim.json"


def batch_speed(runs: int = 5, sim_s: float = 10.0) -> list[float]:
    host = common.MAVLink(None, srcSystem=255, srcComponent=190)
    injections = [(500.0 * i + 100, host.command_long_encode(1, 140, 183, 0, 1, 1000 + 50 * (i % 20),
                                                            0, 0, 0, 0, 0).pack(host))
                  for i in range(int(sim_s * 2))]
    ratios = []
    for _ in range(runs):
        start = time.perf_counter()
        run_batch(ELF, sim_s * 1000, injections)
        ratios.append(sim_s / (time.perf_counter() - start))
    return ratios


def ack_latency(controller: ServoController, n: int = 20) -> list[float]:
    controller.connect(resume=False)
    latencies = []
    for i in range(n):
        start = time.perf_counter()
        controller.set_pulse_us(1400 + 10 * (i % 2), wait=False)
        latencies.append((time.perf_counter() - start) * 1000)
    return latencies


def main() -> None:
    rows: dict[str, list[float]] = {}
    server, path = serve_servo_model()
    try:
        with ServoController(open_transport(path)) as node:
            rows["ack_round_trip_ms_model"] = ack_latency(node)
    finally:
        server.stop()
    built = all((DEFAULT_BUILD_DIR / name).exists() for name in ("servo.elf", "sim_batch", "sim_pty"))
    if built:
        rows["simavr_batch_sim_s_per_wall_s"] = batch_speed()
        with SimavrBridge(ELF) as bridge:
            with ServoController(open_transport(f"{bridge.slave_path}?baud=57600")) as node:
                rows["ack_round_trip_ms_firmware_simavr"] = ack_latency(node)
    else:
        print("firmware not built (make -C firmware): simavr measurements skipped")
    print(f"{'measure':40s} {'median':>10s} {'min':>10s} {'max':>10s}")
    for name, values in rows.items():
        print(f"{name:40s} {statistics.median(values):10.2f} {min(values):10.2f} {max(values):10.2f}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({name: {"median": statistics.median(v), "min": min(v),
                                          "max": max(v), "n": len(v)}
                                   for name, v in rows.items()}, indent=2))


if __name__ == "__main__":
    main()
