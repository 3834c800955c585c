"""Benchmark: floor-plan attenuation per sample, as the survey simulator asks for it.

The simulator asks `FloorPlan.attenuation_db(tx, rx)` once per RSSI sample. Against the shipped
basement survey's floor plan, N random TX–RX segments inside its bounds are evaluated one at a
time three ways: the compiled polygons (bounding boxes and edge normals made once per plan,
what the simulator uses), the same through the vectorised path one segment at a time, and the
reference a plain implementation would run (wall rectangles rebuilt and every polygon clipped
for each sample, `chord_length_m` per polygon). Check: all three agree to 1e-9 dB on every
segment, and the vectorised call on all segments at once agrees too. Goal: the compiled
per-sample path >= 5x faster than the reference in CPU time. Writes
bench/results/floorplan.json; exit 1 on a failed check, 2 with --check on a missed goal.

Usage: python bench/floorplan.py [--samples 5000] [--check] [--quick]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from benchlib import Bench, arguments, timed

from daq.floorplan import FloorPlan, chord_length_m

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = ROOT / "daq" / "examples" / "campaigns" / "basement-survey.yaml"
GOAL_SPEEDUP = 5.0


def reference_db(plan: FloorPlan, a: np.ndarray, b: np.ndarray) -> float:
    """One segment the plain way: rectangles from the walls, every polygon clipped."""
    total = 0.0
    for poly, att in plan.polygons():  # rebuilt for every sample
        total += att * float(chord_length_m(poly, a[None, :], b[None, :])[0])
    return total


def main() -> int:
    args = arguments(__doc__, samples={"type": int, "default": 5_000}).parse_args()
    bench = Bench("floorplan", args)
    n = 2_000 if args.quick else args.samples
    plan = FloorPlan.from_yaml(CAMPAIGN)
    x0, y0, x1, y1 = plan.bounds_m
    rng = np.random.default_rng(0)
    tx = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)])
    rx = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)])
    polygons = len(plan.polygons())

    compiled, t_compiled = timed(lambda: [plan.attenuation_db(tx[i], rx[i]) for i in range(n)], 3)
    vector_one, t_vector_one = timed(
        lambda: [float(plan.attenuation_db(tx[i:i + 1], rx[i:i + 1])[0]) for i in range(n)], 1)
    reference, t_reference = timed(lambda: [reference_db(plan, tx[i], rx[i]) for i in range(n)], 1)
    batch, t_batch = timed(lambda: plan.attenuation_db(tx, rx), 3)

    ref = np.asarray(reference)
    for name, values in (("compiled", compiled), ("vectorised, one at a time", vector_one),
                         ("vectorised, all at once", batch)):
        err = float(np.max(np.abs(np.asarray(values, float) - ref)))
        bench.check(f"{name} = reference", err <= 1e-9, f"max difference {err:.3g} dB")
    bench.check("segments cross walls", float(np.mean(ref > 0)) > 0.5,
                f"{np.mean(ref > 0):.0%} of segments attenuated")

    print(f"  {n} segments, {polygons} attenuating polygons; per segment (CPU):")
    for name, t in (("compiled, per sample", t_compiled), ("vectorised, per sample", t_vector_one),
                    ("reference, per sample", t_reference), ("vectorised, all at once", t_batch)):
        print(f"    {name:<26}{1e6 * t.cpu_s / n:>9.2f} µs  ({t.wall_s:.3f} s wall)")
    speedup = t_reference.cpu_s / t_compiled.cpu_s
    bench.goal("compiled vs reference, per sample", speedup, GOAL_SPEEDUP, "x CPU",
               higher_is_better=True)
    return bench.finish(samples=n, polygons=polygons,
                        us_per_sample={"compiled": 1e6 * t_compiled.cpu_s / n,
                                       "vectorised_one": 1e6 * t_vector_one.cpu_s / n,
                                       "reference": 1e6 * t_reference.cpu_s / n,
                                       "vectorised_batch": 1e6 * t_batch.cpu_s / n})


if __name__ == "__main__":
    sys.exit(main())
