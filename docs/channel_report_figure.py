"""Regenerate docs/channel-report.png: four figures of `daq analyze`'s report on simulated data
(daq.sim.channel: β = −40 dBm, η = 3, σ = 4 dB, Xc = 2 m, Nakagami m = 1.3, two walls,
−95 dBm sensitivity fitted as censored; six routes across a 30 m × 20 m floor).

    .venv/bin/python docs/channel_report_figure.py
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.image import imread

from daq.analysis.pipeline import AnalysisConfig, analyze_table
from daq.floorplan import FloorPlan
from daq.report import figures
from daq.sim.channel import ChannelParams, ChannelWorld

OUT = Path(__file__).parent / "channel-report.png"


PLAN = {
    "name": "docs", "bounds_m": [0.0, 0.0, 30.0, 20.0],
    "walls": [
        {"points": [[12.0, 0.0], [12.0, 8.0]], "thickness_m": 0.2, "attenuation_db_per_m": 30.0},
        {"points": [[20.0, 11.0], [20.0, 20.0]], "thickness_m": 0.2, "attenuation_db_per_m": 30.0},
    ],
}


def survey(plan: FloorPlan) -> pd.DataFrame:
    """Six back-and-forth routes across a 30 m × 20 m floor, TX at (3, 10)."""
    frames = []
    x = np.arange(1.0, 29.0, 0.02)
    for k, y in enumerate((2.0, 5.0, 8.0, 12.0, 15.0, 18.0)):
        xs = x if k % 2 == 0 else x[::-1]
        frames.append(pd.DataFrame({
            "rx_x_m": xs, "rx_y_m": y, "tx_x_m": 3.0, "tx_y_m": 10.0, "route": f"r{k}",
            "t_s": np.arange(xs.size) * 0.05,
        }))
    world = ChannelWorld(ChannelParams(nakagami_m=1.3, sensitivity_dbm=-95.0), plan=plan, seed=7)
    return world.simulate_table(pd.concat(frames, ignore_index=True)).drop(columns=["distance_m"])


def main() -> None:
    plan = FloorPlan.from_mapping(PLAN, source="docs")
    config = AnalysisConfig(n_boot=300, xc_boot=100, gof_boot=50, censoring="tobit",
                            sensitivity_dbm=-95.0, loss_model="censored")
    result = analyze_table(survey(plan), config)
    g = result.pooled
    panels = [figures.power_vs_distance(g), figures.autocovariance(g), figures.shadowing(g),
              figures.power_map(g, plan)]
    fig = Figure(figsize=(12, 8.5))
    for k, panel in enumerate(panels):
        ax = fig.add_subplot(2, 2, k + 1)
        ax.imshow(imread(io.BytesIO(figures.to_png(panel)), format="png"))
        ax.axis("off")
    fig.subplots_adjust(left=0, right=1, top=1, bottom=0, wspace=0.02, hspace=0.02)
    fig.savefig(OUT, dpi=90)
    print(f"wrote {OUT} ({OUT.stat().st_size // 1024} KB)")


if __name__ == "__main__":
    main()
