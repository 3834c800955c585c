"""`daq demo --out DIR`: the toolkit end to end on simulated devices, in under two minutes.

1. Odometry check: a simulated P3-AT (`daq.sim.pioneer`, on an `inproc://` pipe) driven round
   a square by the real driver over P2OS; ground truth comes over the same wire as SIMSTAT
   packets (as from MobileSim), so the odometry error is measured as against MobileSim.
2. Campaign: `campaigns/demo.yaml` run with `--sim` (simulated Pioneer, RSSI sensor fed by the
   channel model, all through the real drivers), its journal in DIR/runs/<uid>/.
3. The measurement table exported to DIR/table.parquet and DIR/table.csv, then the channel
   analysis (DIR/analysis.json) and the HTML report (DIR/report.html).
"""

from __future__ import annotations

import csv
import json
import math
import threading
from pathlib import Path
from typing import Any

import click

from daq.clock import Clock, VirtualClock
from daq.devices.pioneer import Pioneer, PioneerError
from daq.geometry import wrap_deg
from daq.protocols.p2os import SimStatPacket
from daq.sim.pioneer import PioneerErrors, PioneerModel, PioneerSimServer
from daq.transport import TransportError

# Mild systematic errors of a real skid-steer base, so the odometry error is not zero.
DEMO_ERRORS = {
    "left_wheel_scale": 1.004,
    "right_wheel_scale": 0.998,
    "wheelbase_scale": 1.03,
}
TRACE_COLUMNS = ["t_s", "leg", "odo_x_mm", "odo_y_mm", "odo_th_deg", "true_x_mm", "true_y_mm", "true_th_deg"]


def _simulator(clock: VirtualClock, seed: int, ideal: bool) -> PioneerSimServer:
    """A simulated P3-AT (with mild systematic errors unless `ideal`) on `inproc://`."""
    errors = PioneerErrors() if ideal else PioneerErrors(**DEMO_ERRORS)
    server = PioneerSimServer(PioneerModel(errors=errors, seed=seed), clock=clock)
    server.serve_inproc("demo-p3at")
    return server


def run_square(url: str, *, side_mm: float, speed_mm_s: float, clock: Clock) -> dict[str, Any]:
    """Drive a square (CCW) on `url`, recording odometry against SIMSTAT truth each cycle."""
    rows: list[dict[str, Any]] = []
    leg = [0]
    with Pioneer.open(url, clock=clock) as robot:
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
        "clock": clock.kind,
        "samples": len(trace),
        "final_odometry": {"x_mm": last["odo_x_mm"], "y_mm": last["odo_y_mm"], "th_deg": last["odo_th_deg"]},
        "final_truth": {"x_mm": last["true_x_mm"], "y_mm": last["true_y_mm"], "th_deg": last["true_th_deg"]},
        "odometry_error_mm": round(error_mm, 1),
        "heading_error_deg": round(wrap_deg(last["odo_th_deg"] - last["true_th_deg"]), 2),
        "trace": trace,
    }


# shipped as package data (also `campaigns/demo.yaml` in a checkout)
DEFAULT_CAMPAIGN = Path(__file__).resolve().parents[1] / "examples" / "campaigns" / "demo.yaml"


def run_campaign_stage(campaign: Path, out: Path, *, seed: int | None,
                       progress: bool) -> dict[str, Any]:
    """Run the demo campaign on simulators, export its table, analyse it, write the report."""
    from daq.campaign.launch import run_campaign
    from daq.campaign.robot import RobotError
    from daq.campaign.spec import SpecError, load_campaign
    from daq.store.export import export_run
    from daq.store.journal import JournalError

    try:
        spec = load_campaign(campaign)
        result = run_campaign(campaign, out / "runs", sim=True, seed=seed,
                              progress=progress, notes="daq demo")
    except (SpecError, RobotError, JournalError, OSError) as exc:
        raise click.ClickException(str(exc)) from exc
    if result.exit_status != "success":
        raise click.ClickException(f"the demo campaign ended {result.exit_status}: {result.reason} "
                                   f"(journal in {result.run_dir})")
    rows = export_run(result.run_dir, out / "table.parquet", fmt="parquet")
    export_run(result.run_dir, out / "table.csv", fmt="csv")
    info: dict[str, Any] = {"run_dir": str(result.run_dir), "uid": result.uid,
                            "steps": result.steps_done, "rssi_samples": rows,
                            "table": str(out / "table.parquet")}
    info.update(_analysis_stage(result.run_dir, out, spec.floor_plan))
    return info


def _analysis_stage(run_dir: Path, out: Path, floor_plan: Any) -> dict[str, Any]:
    """Channel analysis JSON and HTML report of the run."""
    from daq.analysis.errors import AnalysisError
    from daq.analysis.pipeline import AnalysisConfig, analyze_table
    from daq.report import write_report
    from daq.store.load import read_measurement_table

    table = read_measurement_table(run_dir)
    try:
        result = analyze_table(table, AnalysisConfig(n_boot=200, xc_boot=100, gof_boot=100),
                               provenance={"input": str(run_dir), "source": "daq demo"})
    except AnalysisError as exc:
        return {"analysis": f"failed: {exc}"}
    write_report(result, out / "report.html", out / "analysis.json", floor_plan=floor_plan)
    pooled = result.pooled
    summary: dict[str, Any] = {"analysis_json": str(out / "analysis.json"),
                               "report_html": str(out / "report.html")}
    if pooled.path_loss is not None:
        summary["path_loss"] = {"beta_db": round(pooled.path_loss.beta_db, 2),
                                "eta": round(pooled.path_loss.eta, 3),
                                "sigma_db": round(pooled.path_loss.sigma_db, 2)}
    if pooled.fading_all is not None:
        summary["nakagami_m"] = round(pooled.fading_all.m, 2)
    return summary


@click.command("demo")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="runs/demo", show_default=True,
              help="Folder for the run, the table, the analysis and the report.")
@click.option("--campaign", "campaign_file", type=click.Path(dir_okay=False, path_type=Path),
              default=DEFAULT_CAMPAIGN, show_default="the shipped demo campaign",
              help="Campaign to run on the simulators.")
@click.option("--side-mm", type=float, default=1000.0, show_default=True,
              help="Side of the odometry-check square, mm.")
@click.option("--speed-mm-s", type=float, default=300.0, show_default=True,
              help="Driving speed of the odometry check, mm/s.")
@click.option("--seed", type=int, default=None,
              help="Simulator seed (default: 0 for the odometry check, sim.seed for the campaign).")
@click.option("--ideal", is_flag=True, help="Odometry check on a robot without systematic errors.")
@click.option("--no-progress", is_flag=True, help="No live progress display for the campaign.")
def demo(out_dir: str, campaign_file: Path, side_mm: float, speed_mm_s: float,
         seed: int | None, ideal: bool, no_progress: bool) -> None:
    """Odometry check, then the demo campaign on simulators, its table, analysis and report.

    Everything runs on virtual time in this process: the same options give the same results
    on any machine, however busy."""
    if side_mm <= 0 or speed_mm_s <= 0:
        raise click.BadParameter("--side-mm and --speed-mm-s must be > 0")
    if not campaign_file.exists():
        raise click.ClickException(f"{campaign_file}: no such campaign file (--campaign FILE)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    click.echo("== 1. odometry check: the real driver round a square on a simulated P3-AT")
    clock = VirtualClock()
    server = _simulator(clock, 0 if seed is None else seed, ideal)
    try:
        click.echo(f"simulated Pioneer 3-AT on {server.url()} (virtual time)")
        result = run_square(server.url(), side_mm=side_mm, speed_mm_s=speed_mm_s, clock=clock)
    except (PioneerError, TransportError) as exc:
        raise click.ClickException(str(exc)) from exc
    finally:
        server.stop()
        clock.detach()
    trace = result.pop("trace")
    with (out / "pose_trace.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=TRACE_COLUMNS)
        writer.writeheader()
        writer.writerows(trace)
    _print_trace(trace)
    click.echo(f"final odometry {result['final_odometry']}  truth {result['final_truth']}")
    click.echo(f"odometry error after the {side_mm:.0f} mm square: {result['odometry_error_mm']:.1f} mm, "
               f"heading {result['heading_error_deg']:+.2f}°")
    click.echo(f"== 2. campaign {campaign_file.name} on simulated devices")
    result["campaign"] = run_campaign_stage(campaign_file, out, seed=seed,
                                            progress=not no_progress)
    (out / "summary.json").write_text(json.dumps(result, indent=2) + "\n")
    c = result["campaign"]
    click.echo(f"run {c['uid']}: {c['steps']} steps, {c['rssi_samples']} RSSI samples -> {c['table']}")
    if "path_loss" in c:
        pl = c["path_loss"]
        click.echo(f"path loss: beta {pl['beta_db']} dBm, eta {pl['eta']}, sigma {pl['sigma_db']} dB"
                   + (f"; Nakagami m {c['nakagami_m']}" if "nakagami_m" in c else ""))
    if "report_html" in c:
        click.echo(f"analysis {c['analysis_json']}, report {c['report_html']}")
    else:
        click.echo(f"analysis {c.get('analysis')}")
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
