"""P2OS decode throughput on a synthetic one-hour wire log (target: >= 100,000 packets/s).

The log holds what a P3-AT streams with every stream on: a SIP every 100 ms (16 sonar readings
and the trailing fields, 89 bytes), a GYROpac before each SIP (4 readings: 40 Hz) and an
ENCODERpac after it. It is decoded with the client-side ServerPacketDecoder fed in chunks of
several sizes (64 B is a USB-serial adapter's typical read). Prints a table and writes
bench/results/p2os_decode.json. Run: .venv/bin/python bench/p2os_decode.py
"""

from __future__ import annotations

import gc
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

from daq.protocols.p2os import (
    FrameDecoder,
    ServerPacketDecoder,
    Sip,
    deg_to_th_raw,
    encode_encoder,
    encode_gyro,
    encode_sip,
)

DURATION_S = 3600
SIP_HZ = 10
REPEATS = 5
CHUNKS = (64, 4096, None)  # None: the whole log in one feed
TARGET_PACKETS_S = 100_000


def synthetic_log(gyro_packets_per_sip: int = 1) -> tuple[bytes, int]:
    """One hour of R2C bytes from a robot driving a slow circle; returns (bytes, packets)."""
    out = bytearray()
    packets = 0
    x = y = th = 0.0
    left = right = 0
    readings_per_packet = 4 // gyro_packets_per_sip
    for i in range(DURATION_S * SIP_HZ):
        v, w = 300.0, math.radians(5.0)
        th += w / SIP_HZ
        x += v / SIP_HZ * math.cos(th)
        y += v / SIP_HZ * math.sin(th)
        left += 4100 + (i % 7)
        right += 4160 + (i % 5)
        for _ in range(gyro_packets_per_sip):
            out += encode_gyro([(507 + (i + k) % 3, 25) for k in range(readings_per_packet)])
            packets += 1
        out += encode_sip(Sip(
            0x33, round(x / 0.465) & 0x7FFF, round(y / 0.465) & 0x7FFF,
            deg_to_th_raw(math.degrees(th)), 285, 315, 13.0, 0, 0, 0x1F, 0,
            tuple((n, 5000 - 10 * n) for n in range(16)), 0, 0, 0, 0xFF, 0xFF, 13.0, 0, 5.0,
            0, 0, -127, 0,
        ))
        out += encode_encoder(left, right)
        packets += 2
    return bytes(out), packets


def time_decode(log: bytes, chunk: int | None, framing_only: bool,
                gc_off: bool = False) -> tuple[float, float, int]:
    """Decode ``log``; returns (wall seconds, process CPU seconds, packets)."""
    dec = FrameDecoder() if framing_only else ServerPacketDecoder()
    n = 0
    if gc_off:
        gc.disable()
    t0 = time.perf_counter()
    c0 = time.process_time()
    if chunk is None:
        n = len(dec.feed(log))
    else:
        feed = dec.feed
        for i in range(0, len(log), chunk):
            n += len(feed(log[i:i + chunk]))
    dt = time.perf_counter() - t0
    cpu = time.process_time() - c0
    gc.enable()
    return dt, cpu, n


def main() -> None:
    rows = []
    for gyro_split, label in ((1, "GYROpac 4 readings/SIP"), (4, "GYROpac 1 reading, 40/s")):
        log, packets = synthetic_log(gyro_split)
        cases = [(False, c, False) for c in CHUNKS] + [(False, None, True)]
        cases += [(True, c, False) for c in CHUNKS]
        for framing_only, chunk, gc_off in cases:
            times, cpus = [], []
            for _ in range(REPEATS):
                dt, cpu, n = time_decode(log, chunk, framing_only, gc_off)
                if n != packets:
                    sys.exit(f"decoded {n} packets, expected {packets}")
                times.append(dt)
                cpus.append(cpu)
            med = statistics.median(times)
            med_cpu = statistics.median(cpus)
            rows.append({
                "log": label,
                "stage": ("framing" if framing_only else "framing+parse")
                + (", gc off" if gc_off else ""),
                "chunk_bytes": chunk if chunk is not None else len(log),
                "packets": packets,
                "log_bytes": len(log),
                "median_s": round(med, 4),
                "median_cpu_s": round(med_cpu, 4),
                "packets_per_s": round(packets / med),
                "packets_per_cpu_s": round(packets / med_cpu),
                "mb_per_s": round(len(log) / med / 1e6, 2),
                "ratio_to_target": round(packets / med / TARGET_PACKETS_S, 2),
                "cpu_ratio_to_target": round(packets / med_cpu / TARGET_PACKETS_S, 2),
            })
    header = f"{'log':26} {'stage':22} {'chunk B':>9} {'packets':>8} {'median s':>9} " \
             f"{'packets/s':>10} {'per CPU s':>10} {'MB/s':>6} {'x target':>8} {'CPU x':>6}"
    print(header)
    print("-" * len(header))
    for r in rows:
        print(f"{r['log']:26} {r['stage']:22} {r['chunk_bytes']:>9} {r['packets']:>8} "
              f"{r['median_s']:>9.3f} {r['packets_per_s']:>10,} {r['packets_per_cpu_s']:>10,} "
              f"{r['mb_per_s']:>6} {r['ratio_to_target']:>8} {r['cpu_ratio_to_target']:>6}")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    print(f"load average at the end: {load}; 'per CPU s' uses process CPU time (less sensitive "
          "to other load than wall time)")
    result = {
        "benchmark": "p2os_decode",
        "load_average_1min": load,
        "target_packets_per_s": TARGET_PACKETS_S,
        "duration_s": DURATION_S,
        "repeats": REPEATS,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "rows": rows,
        "min_packets_per_s_full_parse": min(
            r["packets_per_s"] for r in rows if r["stage"] == "framing+parse"),
        "min_packets_per_cpu_s_full_parse": min(
            r["packets_per_cpu_s"] for r in rows if r["stage"] == "framing+parse"),
    }
    print("chunk = whole log: every decoded packet stays alive until the end, so CPython's cyclic "
          "GC\nrescans them (the 'gc off' row); a live link feeds small chunks and keeps nothing.")
    out = Path(__file__).parent / "results" / "p2os_decode.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
