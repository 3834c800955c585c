"""Channel simulator throughput (targets: 1e6 route samples with shadowing and fading < 2 s;
a 256×256 shadowing field < 1 s).

Cases: 1e6 samples along 10 routes of 1 km each (1 cm spacing, fixed TX, a floor plan with
walls and a column), with AR(1) shadowing, Jakes-filtered Nakagami fading, obstacle line
integrals, quantisation and the sensitivity floor (`ChannelWorld.simulate_table`); the same
without the floor plan; the fading alone; and one 256×256 FFT shadowing field. Medians of
REPEATS runs. Prints a table and writes bench/results/channel_sim.json.
Run: .venv/bin/python bench/channel_sim.py
"""

from __future__ import annotations

import json
import platform
import statistics
import time
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from daq.floorplan import FloorPlan
from daq.sim.channel import ChannelParams, ChannelWorld
from daq.sim.channel_fading import filtered_route_gain
from daq.sim.channel_shadowing import gaussian_field_db

REPEATS = 5
N_SAMPLES = 1_000_000
N_ROUTES = 10

PLAN = {
    "name": "bench",
    "bounds_m": [-10, -10, 300, 300],
    "walls": [{"points": [[5, -10], [5, 300]], "thickness_m": 0.2, "attenuation_db_per_m": 20.0},
              {"points": [[-10, 50], [300, 50], [300, 60]], "thickness_m": 0.15, "attenuation_db_per_m": 15.0}],
    "obstacles": [{"name": "column", "polygon": [[20, 20], [21, 20], [21, 21], [20, 21]],
                   "attenuation_db_per_m": 30.0}],
}


def routes() -> pd.DataFrame:
    per = N_SAMPLES // N_ROUTES
    frames = []
    for r in range(N_ROUTES):
        ang = np.deg2rad(9 * r)
        s = np.arange(per) * 0.01 + 1.0
        frames.append(pd.DataFrame({"t_s": np.arange(per) * 0.02, "rx_x_m": s * np.cos(ang),
                                    "rx_y_m": s * np.sin(ang), "tx_x_m": 0.0, "tx_y_m": 0.0,
                                    "route": f"r{r}"}))
    return pd.concat(frames, ignore_index=True)


def median_time(fn: Callable[[], object]) -> float:
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    route = routes()
    params = ChannelParams(shadowing_sigma_db=4.0, shadowing_xc_m=2.0, nakagami_m=1.3, noise_db=0.5)
    with_plan = ChannelWorld(params, FloorPlan.from_mapping(PLAN, source="bench"), seed=1)
    no_plan = ChannelWorld(params, None, seed=1)
    s = np.arange(N_SAMPLES) * 0.01
    rng = np.random.default_rng(0)
    cases = [
        ("route samples, plan (3 walls, 1 column)", N_SAMPLES, 2.0, lambda: with_plan.simulate_table(route)),
        ("route samples, no plan", N_SAMPLES, 2.0, lambda: no_plan.simulate_table(route)),
        ("fading only (Jakes-filtered, m=1.3)", N_SAMPLES, None,
         lambda: filtered_route_gain(s, params.wavelength_m, 1.3, rng)),
        ("shadowing field 256x256 (FFT)", 256 * 256, 1.0,
         lambda: gaussian_field_db((256, 256), 0.25, 4.0, 2.0, rng)),
    ]
    rows = []
    print(f"{'case':44s} {'n':>9s} {'median s':>9s} {'target s':>9s} {'ratio':>6s} {'Msamples/s':>10s}")
    for name, n, target, fn in cases:
        med = median_time(fn)
        ratio = med / target if target else None
        rows.append({"case": name, "n": n, "median_s": med, "target_s": target, "ratio_to_target": ratio,
                     "msamples_per_s": n / med / 1e6})
        print(f"{name:44s} {n:9d} {med:9.3f} {target if target else '-':>9} "
              f"{(f'{ratio:.2f}' if ratio else '-'):>6s} {n / med / 1e6:10.2f}")
    out = Path(__file__).parent / "results" / "channel_sim.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps({"repeats": REPEATS, "python": platform.python_version(),
                               "machine": platform.machine(), "cases": rows}, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
