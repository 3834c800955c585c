"""P2OS framing + parse throughput on a synthetic one-hour wire log, with every decoded field
checked against what was encoded.

The log holds what a P3-AT streams with every stream on: a SIP every 100 ms (16 sonar readings
and the trailing fields, 89 bytes), a GYROpac before each SIP (4 readings: 40 Hz) and an
ENCODERpac after it. It is decoded with the client-side ServerPacketDecoder fed in chunks of
several sizes (64 B is a USB-serial adapter's typical read). Every packet must come back as the
type that was sent, with the positions, heading, wheel speeds, sonar ranges, gyro readings and
encoder ticks that were encoded (an `UnknownPacket` or a wrong field fails the benchmark).

Goal: framing + parse >= 150,000 packets per CPU second at 64-byte chunks (CPU time, so other
load on the machine matters less than for wall time). Writes bench/results/p2os_decode.json;
exit 1 on a wrong decode, 2 with --check on a missed goal.
Run: .venv/bin/python bench/p2os_decode.py [--check] [--quick]
"""

from __future__ import annotations

import gc
import math
import statistics
import sys
import time

from benchlib import Bench, arguments

from daq.protocols.p2os import (
    EncoderPacket,
    FrameDecoder,
    GyroPacket,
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
GOAL_PACKETS_PER_CPU_S = 150_000


def synthetic_log(gyro_packets_per_sip: int = 1,
                  duration_s: int = DURATION_S) -> tuple[bytes, list[object]]:
    """R2C bytes from a robot driving a slow circle, and the packets they encode, in order."""
    out = bytearray()
    sent: list[object] = []
    x = y = th = 0.0
    left = right = 0
    readings_per_packet = 4 // gyro_packets_per_sip
    for i in range(duration_s * SIP_HZ):
        v, w = 300.0, math.radians(5.0)
        th += w / SIP_HZ
        x += v / SIP_HZ * math.cos(th)
        y += v / SIP_HZ * math.sin(th)
        left += 4100 + (i % 7)
        right += 4160 + (i % 5)
        for _ in range(gyro_packets_per_sip):
            gyro = GyroPacket(tuple((507 + (i + k) % 3, 25) for k in range(readings_per_packet)))
            out += encode_gyro(list(gyro.readings))
            sent.append(gyro)
        sip = Sip(
            0x33, round(x / 0.465) & 0x7FFF, round(y / 0.465) & 0x7FFF,
            deg_to_th_raw(math.degrees(th)), 285, 315, 13.0, 0, 0, 0x1F, 0,
            tuple((n, 5000 - 10 * n - i % 3) for n in range(16)), 0, 0, 0, 0xFF, 0xFF, 13.0, 0,
            5.0, 0, 0, -127, 0,
        )
        out += encode_sip(sip)
        sent.append(sip)
        out += encode_encoder(left, right)
        sent.append(EncoderPacket(left, right))
    return bytes(out), sent


def mismatches(decoded: list[object], sent: list[object]) -> list[str]:
    """Where the decoded packets differ from the encoded ones (first few)."""
    if len(decoded) != len(sent):
        return [f"{len(decoded)} packets decoded, {len(sent)} sent"]
    bad = []
    for k, (got, want) in enumerate(zip(decoded, sent, strict=False)):
        if type(got) is not type(want):
            bad.append(f"packet {k}: {type(got).__name__} instead of {type(want).__name__}")
        elif isinstance(want, Sip):
            fields = ("packet_type", "x_raw", "y_raw", "th_raw", "left_vel_mm_s",
                      "right_vel_mm_s", "flags", "sonar")
            diff = [f for f in fields if getattr(got, f) != getattr(want, f)]
            if diff or not math.isclose(got.battery_v, want.battery_v, abs_tol=0.05):  # type: ignore[attr-defined]
                bad.append(f"SIP {k}: {diff or 'battery_v'} differ")
        elif got != want:
            bad.append(f"packet {k}: {got!r} != {want!r}")
        if len(bad) >= 5:
            break
    return bad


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


def main() -> int:
    args = arguments(__doc__).parse_args()
    bench = Bench("p2os_decode", args)
    duration_s = 600 if args.quick else DURATION_S
    repeats = 3 if args.quick else REPEATS
    rows = []
    for gyro_split, label in ((1, "GYROpac 4 readings/SIP"), (4, "GYROpac 1 reading, 40/s")):
        log, sent = synthetic_log(gyro_split, duration_s)
        packets = len(sent)
        whole = ServerPacketDecoder()
        bench.check(f"every field decoded as encoded ({label})",
                    not (bad := mismatches(whole.feed(log), sent)), "; ".join(bad))
        bench.check(f"no framing errors ({label})",
                    whole.stats.bad_checksum == whole.stats.garbage_bytes == 0,
                    f"{whole.stats}")
        cases = [(False, c, False) for c in CHUNKS] + [(False, None, True)]
        cases += [(True, c, False) for c in CHUNKS]
        for framing_only, chunk, gc_off in cases:
            times, cpus = [], []
            for _ in range(repeats):
                dt, cpu, n = time_decode(log, chunk, framing_only, gc_off)
                bench.check(f"{n} of {packets} packets", n == packets)
                times.append(dt)
                cpus.append(cpu)
            med, med_cpu = statistics.median(times), statistics.median(cpus)
            rows.append({
                "log": label,
                "stage": ("framing" if framing_only else "framing+parse")
                + (", gc off" if gc_off else ""),
                "chunk_bytes": chunk if chunk is not None else len(log),
                "packets": packets, "log_bytes": len(log),
                "median_s": round(med, 4), "median_cpu_s": round(med_cpu, 4),
                "packets_per_s": round(packets / med),
                "packets_per_cpu_s": round(packets / med_cpu),
                "mb_per_s": round(len(log) / med / 1e6, 2),
            })
    header = (f"{'log':26} {'stage':22} {'chunk B':>9} {'packets':>8} {'median s':>9} "
              f"{'packets/s':>10} {'per CPU s':>10} {'MB/s':>6}")
    print(header)
    print("-" * len(header))
    for r in rows:
        print(f"{r['log']:26} {r['stage']:22} {r['chunk_bytes']:>9} {r['packets']:>8} "
              f"{r['median_s']:>9.3f} {r['packets_per_s']:>10,} {r['packets_per_cpu_s']:>10,} "
              f"{r['mb_per_s']:>6}")
    print("chunk = whole log: every decoded packet stays alive until the end, so CPython's cyclic "
          "GC\nrescans them (the 'gc off' row); a live link feeds small chunks and keeps nothing.")
    at_64 = min(r["packets_per_cpu_s"] for r in rows
                if r["stage"] == "framing+parse" and r["chunk_bytes"] == 64)
    bench.goal("framing+parse, 64 B chunks", at_64, GOAL_PACKETS_PER_CPU_S, "pkt/CPU-s",
               higher_is_better=True)
    return bench.finish(rows=rows, duration_s=duration_s, repeats=repeats)


if __name__ == "__main__":
    sys.exit(main())
