"""A synthetic run journal of RSSI samples, written as the runner writes them (documents in the
journal's JSON-lines form, without fsyncs), for exports, datasets and their measurements."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

_NUMBERS = (("rssi_dbm", "dBm"), ("rx_x_m", "m"), ("rx_y_m", "m"), ("rx_heading_deg", "deg"),
            ("rx_z_m", "m"), ("tx_x_m", "m"), ("tx_y_m", "m"), ("tx_z_m", "m"),
            ("channel_mhz", "MHz"), ("noise_dbm", "dBm"))


def write_synthetic_journal(path: Path, n: int, *, per_step: int = 5000,
                            rssi_dbm: np.ndarray | None = None, campaign: str = "synth",
                            t0_s: float = 1e9) -> None:
    """`journal.jsonl` at `path` (its folder names the run) holding `n` RSSI samples in steps of
    `per_step` samples, 0.05 s apart from `t0_s` (Unix s): receiver moving 5 mm a sample along
    one route per step, fixed TX. `rssi_dbm` (dBm, length n) defaults to −60 − (i mod 17)."""
    if rssi_dbm is not None and len(rssi_dbm) != n:
        raise ValueError(f"rssi_dbm holds {len(rssi_dbm)} values for {n} samples")
    path.parent.mkdir(parents=True, exist_ok=True)
    uid = path.parent.name
    enc = json.JSONEncoder(separators=(",", ":"))
    keys: dict[str, dict[str, object]] = {
        k: {"dtype": "number", "shape": [], "units": u, "source": ""} for k, u in _NUMBERS}
    for k in ("tx_id", "rx_id", "antenna", "route"):
        keys[k] = {"dtype": "string", "shape": [], "units": "", "source": ""}
    keys["seq"] = {"dtype": "integer", "shape": [], "units": "", "source": ""}
    with path.open("w") as f:
        f.write(enc.encode({"type": "start", "uid": uid, "time": t0_s, "campaign": campaign,
                            "clock": "virtual", "clock_s": 0.0, "resumes": []}) + "\n")
        f.write(enc.encode({"type": "descriptor", "uid": f"{uid}/rssi", "run_start": uid,
                            "name": "rssi", "data_keys": keys, "time": t0_s}) + "\n")
        for i in range(n):
            step = f"r{i // per_step:04d}/leg00"
            rssi = -60.0 - i % 17 if rssi_dbm is None else float(rssi_dbm[i])
            f.write(enc.encode({
                "type": "event", "descriptor": f"{uid}/rssi", "seq_num": i + 1,
                "time": t0_s + i * 0.05,
                "data": {"rssi_dbm": rssi, "rx_x_m": 1.0 + 0.005 * (i % per_step),
                         "rx_y_m": 2.5 + i // per_step, "rx_heading_deg": 0.0, "rx_z_m": 0.27,
                         "tx_x_m": 0.0, "tx_y_m": 0.0, "tx_z_m": 1.5, "tx_id": "ap1",
                         "rx_id": "rx1", "antenna": "omni/omni", "route": step[:5],
                         "channel_mhz": 2437.0, "seq": i, "noise_dbm": -95.0},
                "timestamps": {}, "step_id": step, "attempt": 0, "clock_s": i * 0.05}) + "\n")
            if (i + 1) % per_step == 0 or i == n - 1:
                f.write(enc.encode({"type": "step_done", "run_start": uid, "step_id": step,
                                    "time": t0_s + i * 0.05, "n_events": per_step,
                                    "attempt": 0}) + "\n")
        f.write(enc.encode({"type": "stop", "run_start": uid, "time": t0_s + n * 0.05,
                            "exit_status": "success", "reason": ""}) + "\n")


# Run as `python -c EXPORT_PROBE RUNS ROOT` in a fresh process: it exports RUNS/warmup (which
# loads every module the export uses), then RUNS/big, and prints the big export's rows and
# files, the RSS before it and the peak (bytes, Linux /proc), and its wall and CPU seconds.
EXPORT_PROBE = """
import gc, json, sys, time
from daq.store.dataset import export_dataset

def rss(field):
    for line in open("/proc/self/status"):
        if line.startswith(field):
            return int(line.split()[1]) * 1024

runs, root = sys.argv[1], sys.argv[2]
export_dataset(runs + "/warmup", root + "/warmup")
gc.collect()
base = rss("VmRSS:")
t0, c0 = time.perf_counter(), time.process_time()
done = export_dataset(runs + "/big", root + "/big")
print(json.dumps({"rows": done.rows, "files": done.files, "base": base, "peak": rss("VmHWM:"),
                  "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}))
"""
