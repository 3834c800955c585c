"""`daq demo --out DIR`: a simulated P3-AT driven round a 1 m square by the real driver over a pty.

The simulator runs as its own process (`daq sim pioneer --pty`); the driver reaches it only
through the pty, exactly as it would a robot on a serial port. Ground truth comes over the
same wire as SIMSTAT packets (as from MobileSim), so the odometry error is measured the way
it would be against MobileSim.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import click

from daq.clock import RealClock
from daq.devices.pioneer import Pioneer, PioneerError
from daq.protocols.p2os import SimStatPacket
from daq.transport import TransportError

# Mild systematic errors of a real skid-steer base, so the odometry error is not zero.
DEMO_ERRORS = {
    "left_wheel_scale": 1.004,
    "right_wheel_scale": 0.998,
    "wheelbase_scale": 1.03,
}
TRACE_COLUMNS = ["t_s", "leg", "odo_x_mm", "odo_y_mm", "odo_th_deg", "true_x_mm", "true_y_mm", "true_th_deg"]


def _start_simulator(out: Path, time_scale: float, seed: int, ideal: bool) -> tuple[subprocess.Popen[str], str]:
    args = [sys.executable, "-c", "from daq.cli import main; main()", "sim", "pioneer", "--pty",
            "--time-scale", str(time_scale), "--seed", str(seed)]
    if not ideal:
        errors_file = out / "sim-errors.yaml"
        errors_file.write_text("".join(f"{k}: {v}\n" for k, v in DEMO_ERRORS.items()))
        args += ["--errors", str(errors_file)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    path = proc.stdout.readline().strip()
    if not path.startswith("/"):
        proc.kill()
        proc.wait()
        raise click.ClickException(f"the simulator did not start (first line {path!r})")
    return proc, path


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def run_square(url: str, *, side_mm: float, speed_mm_s: float, time_scale: float) -> dict[str, Any]:
    """Drive a square (CCW) on `url`, recording odometry against SIMSTAT truth each cycle."""
    rows: list[dict[str, Any]] = []
    leg = [0]
    with Pioneer.open(url, clock=RealClock(time_scale)) as robot:
        lock = threading.Lock()

        def on_truth(p: SimStatPacket, t_s: float) -> None:
            pose = robot.pose
            with lock:
                rows.append({"t_s": round(t_s, 3), "leg": leg[0],
                             "odo_x_mm": round(pose.x_mm, 1), "odo_y_mm": round(pose.y_mm, 1),
                             "odo_th_deg": round(pose.th_deg, 2), "true_x_mm": p.true_x_mm,
                             "true_y_mm": p.true_y_mm, "true_th_deg": p.true_th_deg})

        robot.subscribe(SimStatPacket, on_truth)
        robot.reset_odometry()
        robot.request_sim_stat(2)
        for side in range(4):
            leg[0] = 2 * side + 1
            robot.drive_distance(side_mm, speed_mm_s)
            leg[0] = 2 * side + 2
            robot.rotate(90.0)
        asked_s = robot.clock.now()
        robot.request_sim_stat(1)  # one last truth sample, taken at rest
        robot.wait_for(SimStatPacket, timeout_s=robot.link_timeout_s, after_s=asked_s)
        robot.request_sim_stat(0)
        identity = robot.identity
    with lock:
        trace = list(rows)
    if not trace:
        raise click.ClickException("no SIMSTAT truth received from the simulator")
    last = trace[-1]
    error_mm = math.hypot(last["odo_x_mm"] - last["true_x_mm"], last["odo_y_mm"] - last["true_y_mm"])
    return {
        "robot": {"name": identity.name if identity else None,
                  "subclass": identity.subclass if identity else None, "url": url},
        "side_mm": side_mm,
        "speed_mm_s": speed_mm_s,
        "time_scale": time_scale,
        "samples": len(trace),
        "final_odometry": {"x_mm": last["odo_x_mm"], "y_mm": last["odo_y_mm"], "th_deg": last["odo_th_deg"]},
        "final_truth": {"x_mm": last["true_x_mm"], "y_mm": last["true_y_mm"], "th_deg": last["true_th_deg"]},
        "odometry_error_mm": round(error_mm, 1),
        "heading_error_deg": round(_wrap_deg(last["odo_th_deg"] - last["true_th_deg"]), 2),
        "trace": trace,
    }


@click.command("demo")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="runs/demo", show_default=True,
              help="Folder for pose_trace.csv and summary.json.")
@click.option("--side-mm", type=float, default=1000.0, show_default=True, help="Side of the square, mm.")
@click.option("--speed-mm-s", type=float, default=300.0, show_default=True, help="Driving speed, mm/s.")
@click.option("--time-scale", type=float, default=10.0, show_default=True,
              help="Simulated seconds per real second.")
@click.option("--seed", type=int, default=0, show_default=True, help="Simulator noise seed.")
@click.option("--ideal", is_flag=True, help="A simulated robot without systematic errors.")
def demo(out_dir: str, side_mm: float, speed_mm_s: float, time_scale: float, seed: int, ideal: bool) -> None:
    """Drive a simulated P3-AT round a square over a pty; print odometry vs truth and the error."""
    if side_mm <= 0 or speed_mm_s <= 0 or time_scale <= 0:
        raise click.BadParameter("--side-mm, --speed-mm-s and --time-scale must be > 0")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    proc, url = _start_simulator(out, time_scale, seed, ideal)
    try:
        click.echo(f"simulated Pioneer 3-AT on {url} (time scale {time_scale:g})")
        result = run_square(url, side_mm=side_mm, speed_mm_s=speed_mm_s, time_scale=time_scale)
    except (PioneerError, TransportError) as exc:
        raise click.ClickException(str(exc)) from exc
    finally:
        proc.terminate()
        proc.wait(10)
        if proc.stdout is not None:
            proc.stdout.close()
    trace = result.pop("trace")
    with (out / "pose_trace.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=TRACE_COLUMNS)
        writer.writeheader()
        writer.writerows(trace)
    (out / "summary.json").write_text(json.dumps(result, indent=2) + "\n")
    _print_trace(trace)
    click.echo(f"final odometry {result['final_odometry']}  truth {result['final_truth']}")
    click.echo(f"odometry error after the {side_mm:.0f} mm square: {result['odometry_error_mm']:.1f} mm, "
               f"heading {result['heading_error_deg']:+.2f}°")
    click.echo(f"wrote {out / 'pose_trace.csv'} and {out / 'summary.json'}")


def _print_trace(trace: list[dict[str, Any]]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="pose trace: odometry vs SIMSTAT truth (every 10th sample)")
    for column in TRACE_COLUMNS:
        table.add_column(column, justify="right")
    for row in trace[::10] + ([trace[-1]] if (len(trace) - 1) % 10 else []):
        table.add_row(*(str(row[c]) for c in TRACE_COLUMNS))
    Console().print(table)
