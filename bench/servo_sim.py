"""Servo node simulation speed and driver command latency.

- simavr batch harness: simulated seconds per wall second for the production ELF (10 s runs
  with a command every 0.5 s);
- COMMAND_LONG -> COMMAND_ACK round trip through `daq.devices.servo` against the Python model
  and against the firmware in simavr (real time, over a pty).

Checks: every command is acknowledged as accepted with the expected output pulse; the batch
run ends with the output at the last commanded pulse. Goals: simavr runs the firmware at least
at real time (1 simulated second per wall second); an ACK round trip through the firmware is at
most twice the line time of the command and its ACK at 57 600 baud (what a real link costs).
Writes bench/results/servo_sim.json (exit 1 on a failed check, 2 with --check on a missed
goal). Needs `make -C firmware` for the simavr rows.
"""

from __future__ import annotations

import os
import statistics
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from benchlib import Bench, arguments  # noqa: E402
from pymavlink.dialects.v20 import common  # noqa: E402

from daq.devices.servo import ServoController  # noqa: E402
from daq.sim.servo import serve_servo_model  # noqa: E402
from daq.sim.simavr import DEFAULT_BUILD_DIR, SimavrBridge, run_batch  # noqa: E402
from daq.transport import open_transport  # noqa: E402

ELF = DEFAULT_BUILD_DIR / "servo.elf"
BYTE_S = 10 / 57_600  # 8N1


def command_and_ack_line_s() -> float:
    """Line time of one COMMAND_LONG and its COMMAND_ACK (MAVLink 2, unsigned) at 57 600 baud."""
    host = common.MAVLink(None, srcSystem=255, srcComponent=190)
    cmd = host.command_long_encode(1, 140, 183, 0, 1, 1500, 0, 0, 0, 0, 0).pack(host)
    ack = host.command_ack_encode(183, 0).pack(host)
    return (len(cmd) + len(ack)) * BYTE_S


def batch_speed(bench: Bench, runs: int = 5, sim_s: float = 10.0) -> list[float]:
    host = common.MAVLink(None, srcSystem=255, srcComponent=190)
    pulses = [1000 + 50 * (i % 20) for i in range(int(sim_s * 2))]
    injections = [(500.0 * i + 100, host.command_long_encode(1, 140, 183, 0, 1, us,
                                                            0, 0, 0, 0, 0).pack(host))
                  for i, us in enumerate(pulses)]
    ratios = []
    for _ in range(runs):
        start = time.perf_counter()
        result = run_batch(ELF, sim_s * 1000, injections)
        ratios.append(sim_s / (time.perf_counter() - start))
        widths = result.widths_us()
        bench.check("batch: output ends at the last commanded pulse",
                    bool(widths) and abs(widths[-1] - pulses[-1]) <= 1.0,
                    f"last width {widths[-1] if widths else None} µs, commanded {pulses[-1]} µs")
    return ratios


def ack_latency(bench: Bench, controller: ServoController, label: str, n: int = 20) -> list[float]:
    controller.connect(resume=False)
    latencies = []
    for i in range(n):
        pulse = 1400 + 10 * (i % 2)
        start = time.perf_counter()
        out = controller.set_pulse_us(pulse, wait=False)  # raises unless ACCEPTED
        latencies.append((time.perf_counter() - start) * 1000)
        bench.check(f"{label}: accepted with the expected output", out == pulse,
                    f"{out} for {pulse}")
    return latencies


def main() -> int:
    args = arguments(__doc__).parse_args()
    bench = Bench("servo_sim", args)
    rows: dict[str, list[float]] = {}
    server, path = serve_servo_model()
    try:
        with ServoController(open_transport(path)) as node:
            rows["ack_round_trip_ms_model"] = ack_latency(bench, node, "model")
    finally:
        server.stop()
    built = all((DEFAULT_BUILD_DIR / name).exists() for name in ("servo.elf", "sim_batch", "sim_pty"))
    if built:
        rows["simavr_batch_sim_s_per_wall_s"] = batch_speed(bench, runs=2 if args.quick else 5)
        with SimavrBridge(ELF) as bridge:
            with ServoController(open_transport(f"{bridge.slave_path}?baud=57600")) as node:
                rows["ack_round_trip_ms_firmware_simavr"] = ack_latency(bench, node, "firmware")
    else:
        print("firmware not built (make -C firmware): simavr measurements skipped")
    print(f"{'measure':40s} {'median':>10s} {'min':>10s} {'max':>10s}")
    for name, values in rows.items():
        print(f"{name:40s} {statistics.median(values):10.2f} {min(values):10.2f} {max(values):10.2f}")
    if built:
        bench.goal("simavr speed", statistics.median(rows["simavr_batch_sim_s_per_wall_s"]), 1.0,
                   "sim-s/s", higher_is_better=True)
        line_ms = 1000 * command_and_ack_line_s()
        bench.goal("ACK round trip, firmware", statistics.median(rows["ack_round_trip_ms_firmware_simavr"]),
                   2 * line_ms, "ms", higher_is_better=False)
    return bench.finish(**{name: {"median": statistics.median(v), "min": min(v), "max": max(v),
                                  "n": len(v)} for name, v in rows.items()})


if __name__ == "__main__":
    sys.exit(main())
