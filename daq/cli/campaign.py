"""`daq campaign plan|run|resume|extend`: expand, execute, continue and extend campaign files."""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import click
from rich.console import Console
from rich.table import Table

from daq.campaign.plans import expand, summarize
from daq.campaign.robot import RobotError
from daq.campaign.spec import SpecError, load_campaign
from daq.store.journal import JournalError


def _duration(seconds: float) -> str:
    minutes, s = divmod(int(round(seconds)), 60)
    hours, m = divmod(minutes, 60)
    return f"{hours}h{m:02d}m{s:02d}s" if hours else f"{m}m{s:02d}s"


@click.group("campaign")
def campaign() -> None:
    """Plan, run and resume measurement campaigns (YAML files, see README 'Campaign files')."""


@campaign.command("plan")
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print every step as JSON.")
@click.option("--limit", type=int, default=40, show_default=True,
              help="Steps to list in the table (0: all).")
def plan(file: str, as_json: bool, limit: int) -> None:
    """Validate FILE and print its steps, total distance and estimated duration.

    Touches no hardware.
    """
    try:
        spec = load_campaign(file)
        steps = expand(spec)
    except SpecError as exc:
        raise click.ClickException(str(exc)) from exc
    summary = summarize(spec, steps)
    if as_json:
        click.echo(json.dumps({
            "campaign": spec.name, "plan": spec.plan.kind, "n_steps": summary.n_steps,
            "distance_m": summary.distance_m, "total_distance_m": summary.total_distance_m,
            "estimated_duration_s": summary.duration_s,
            "steps": [s.to_dict() for s in steps]}, indent=2))
        return
    console = Console()
    table = Table("#", "step", "robot", "from (m)", "to (m)", "heading", "servo", "sampling")
    shown = steps if limit <= 0 else steps[:limit]
    for step in shown:
        for i, t in enumerate(step.targets):
            end = f"({t.end_xy_m[0]:.2f}, {t.end_xy_m[1]:.2f})" if t.end_xy_m else "-"
            table.add_row(str(step.index) if i == 0 else "", step.step_id if i == 0 else "",
                          t.robot, f"({t.start_xy_m[0]:.2f}, {t.start_xy_m[1]:.2f})", end,
                          f"{t.heading_deg:.1f}°",
                          "-" if t.servo_deg is None else f"{t.servo_deg:.1f}°", step.sampling)
    console.print(table)
    if len(shown) < len(steps):
        console.print(f"... {len(steps) - len(shown)} more steps (--limit 0 lists all)")
    distance = ", ".join(f"{k} {v:.1f} m" for k, v in summary.distance_m.items())
    console.print(f"[bold]{spec.name}[/]: {spec.plan.kind} plan, {summary.n_steps} steps, "
                  f"distance {summary.total_distance_m:.1f} m ({distance}), estimated "
                  f"{_duration(summary.duration_s)} at {spec.plan.speed_m_s:g} m/s")


def _quiet_console_logging() -> None:
    """Driver warnings go to the run's run.log, not over the progress display."""
    logging.getLogger("daq").addHandler(logging.NullHandler())


EXIT_FAILED = 1
"""Exit code of a run that failed (a step failed too often, a device did not answer)."""
EXIT_RESUMABLE = 3
"""Exit code of a run stopped at a checkpoint and resumable with `daq campaign resume`: paused
or aborted by the operator (Ctrl-C), or the disk filled up."""


def _report(result: object) -> None:
    from daq.campaign.runner import RunResult

    assert isinstance(result, RunResult)
    click.echo(json.dumps({
        "uid": result.uid, "run_dir": str(result.run_dir), "exit_status": result.exit_status,
        "reason": result.reason, "steps_planned": result.steps_planned,
        "steps_done": result.steps_done, "steps_skipped": result.steps_skipped,
        "rssi_samples": result.n_rssi, "disk_full": result.disk_full,
        "paused": result.paused, "problems": result.problems}))
    if result.disk_full:
        click.echo(f"disk full: robots stopped, journal closed at {result.run_dir}; "
                   f"free space, then `daq campaign resume {result.run_dir}`", err=True)
        sys.exit(EXIT_RESUMABLE)
    if result.paused:
        click.echo(f"stopped by the operator; continue with `daq campaign resume "
                   f"{result.run_dir}`", err=True)
        sys.exit(EXIT_RESUMABLE)
    if result.exit_status != "success":
        sys.exit(EXIT_FAILED)


@campaign.command("run")
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--out", "out", required=True, type=click.Path(file_okay=False),
              help="Runs folder: the run is written to OUT/<uid>/journal.jsonl.")
@click.option("--sim", is_flag=True,
              help="Simulate the devices in this process on virtual time (reproducible, as fast "
                   "as the CPU allows) and drive them through the real drivers instead of the "
                   "URLs in FILE.")
@click.option("--time-scale", type=float, default=1.0, show_default=True,
              help="Simulated seconds per real second for --sim --agents (agent processes run "
                   "on real time; plain --sim needs no scale).")
@click.option("--seed", type=int, default=None, help="Seed of the simulators (default: sim.seed).")
@click.option("--no-progress", is_flag=True, help="No live progress display.")
@click.option("--notes", default="", help="Operator notes for the start document.")
@click.option("--agents", is_flag=True,
              help="With --sim: serve each simulated robot by its own `daq agent serve` process "
                   "and drive it over signed MAVLink 2 on loopback.")
def run(file: str, out: str, sim: bool, time_scale: float, seed: int | None, no_progress: bool,
        notes: str, agents: bool) -> None:
    """Run campaign FILE on its robots (or on simulators with --sim).

    Robots whose base URL is mavlink+udp:// or mavlink+tcp:// are driven through their agents.
    """
    from daq.agent.launch import AgentLauncher
    from daq.campaign.launch import run_campaign

    if time_scale <= 0:
        raise click.BadParameter(f"must be > 0, got {time_scale}", param_hint="--time-scale")
    if agents and not sim:
        raise click.UsageError("--agents goes with --sim (real robots name their agents in FILE)")
    _quiet_console_logging()
    try:
        with AgentLauncher(sim_agents=agents) as launcher:
            result = run_campaign(file, out, sim=sim, time_scale=time_scale, seed=seed,
                                  progress=not no_progress, notes=notes,
                                  robot_factory=launcher.factory)
    except (SpecError, RobotError, JournalError, OSError) as exc:
        raise click.ClickException(str(exc)) from exc
    _report(result)


@campaign.command("resume")
@click.argument("run_dir", type=click.Path(file_okay=False, exists=True))
@click.option("--sim/--no-sim", default=None,
              help="Use simulators (default: as the interrupted run did).")
@click.option("--time-scale", type=float, default=None,
              help="With --agents: simulated seconds per real second (default: as the "
                   "interrupted run).")
@click.option("--no-progress", is_flag=True, help="No live progress display.")
@click.option("--agents", is_flag=True,
              help="With simulators: serve each simulated robot by its own agent process.")
def resume(run_dir: str, sim: bool | None, time_scale: float | None, no_progress: bool,
           agents: bool) -> None:
    """Continue the interrupted run in RUN_DIR: a new run that redoes the steps not done."""
    from daq.agent.launch import AgentLauncher
    from daq.campaign.launch import resume_campaign

    _quiet_console_logging()
    try:
        with AgentLauncher(sim_agents=agents) as launcher:
            result = resume_campaign(run_dir, sim=sim, time_scale=time_scale,
                                     progress=not no_progress, robot_factory=launcher.factory)
    except (SpecError, RobotError, JournalError, OSError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    _report(result)


@campaign.command("extend")
@click.argument("run_dir", type=click.Path(file_okay=False, exists=True))
@click.option("--pairs", "n_pairs", type=int, required=True, help="Pairs to add.")
@click.option("--rule", type=click.Choice(["adhoc", "variance"]), default="adhoc",
              show_default=True,
              help="adhoc: rays through the least-covered cells; variance: through the most "
                   "uncertain cells (BCS).")
@click.option("--estimator", type=click.Choice(["tv", "bcs"]), default=None,
              help="Map estimate between pairs (default: tv for adhoc, bcs for variance).")
@click.option("--batch", type=int, default=1, show_default=True,
              help="Pairs chosen per estimate, each batch one run in the chain (1: fully online).")
@click.option("--grid", "grid_n", type=int, nargs=2, default=None, metavar="NX NY",
              help="Estimation grid cells (default: the perimeter box).")
@click.option("--cell-m", type=float, default=0.1, show_default=True, help="Cell size (m).")
@click.option("--origin", type=float, nargs=2, default=None, metavar="X Y",
              help="Lower-left grid corner (m; default: the perimeter's).")
@click.option("--spacing-m", type=float, default=0.5, show_default=True,
              help="Spacing of candidate positions along the perimeter (m).")
@click.option("--eta", type=float, default=None,
              help="Path-loss exponent (default: fitted; 2 when the links span too few distances).")
@click.option("--sim/--no-sim", default=None,
              help="Use simulators (default: as the run being extended did).")
@click.option("--time-scale", type=float, default=None,
              help="With --agents: simulated seconds per real second (default: as the run "
                   "being extended).")
@click.option("--agents", is_flag=True,
              help="With simulators: serve each simulated robot by its own agent process.")
@click.option("--no-progress", is_flag=True, help="No live progress display.")
def extend(run_dir: str, n_pairs: int, rule: str, estimator: str | None, batch: int,
           grid_n: tuple[int, int] | None, cell_m: float, origin: tuple[float, float] | None,
           spacing_m: float, eta: float | None, sim: bool | None, time_scale: float | None,
           agents: bool, no_progress: bool) -> None:
    """Add adaptively chosen TX/RX pairs to the random-plan run in RUN_DIR.

    Re-estimates the map after each batch and measures the next pairs as a new run resuming
    RUN_DIR (steps adaptive/NNN), so `daq export` of the last run gives one table.
    """
    from daq.agent.launch import AgentLauncher
    from daq.campaign.adaptive import ExtendError, default_grid, extend_run, extension_summary
    from daq.campaign.spec import RandomPlan
    from daq.mapping.grid import Grid

    if time_scale is not None and time_scale <= 0:
        raise click.BadParameter(f"must be > 0, got {time_scale}", param_hint="--time-scale")
    if agents and sim is False:
        raise click.UsageError("--agents goes with simulators (real robots name their agents "
                               "in the campaign file)")
    _quiet_console_logging()
    try:
        grid = None
        if grid_n is not None or origin is not None or cell_m != 0.1:
            from daq.campaign.adaptive import _latest, _spec_of

            spec, _ = _spec_of(_latest(Path(run_dir))[1])
            assert isinstance(spec.plan, RandomPlan)
            box = default_grid(spec.plan, cell_m)
            grid = Grid(grid_n[0] if grid_n else box.nx, grid_n[1] if grid_n else box.ny,
                        cell_m, origin if origin is not None else box.origin_m)
        with AgentLauncher(sim_agents=agents) as launcher:
            result = extend_run(run_dir, n_pairs, rule=rule, estimator=estimator, batch=batch,
                                grid=grid, spacing_m=spacing_m, eta=eta, sim=sim,
                                time_scale=time_scale,
                                progress=not no_progress, robot_factory=launcher.factory)
    except (ExtendError, SpecError, RobotError, JournalError, OSError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(json.dumps(extension_summary(result)))
    if result.exit_status != "success":
        sys.exit(1)


def _route_counts(text: str | None) -> list[int] | None:
    if text is None:
        return None
    try:
        counts = sorted({int(v) for v in text.split(",") if v.strip()})
    except ValueError:
        raise click.BadParameter(f"expected route counts like 5,10,20, got {text!r}",
                                 param_hint="--routes") from None
    if not counts or counts[0] < 1:
        raise click.BadParameter(f"route counts must be >= 1, got {text!r}", param_hint="--routes")
    return counts


@campaign.command("simulate")
@click.argument("file", type=click.Path(dir_okay=False, exists=True))
@click.option("--repeat", "repeats", type=click.IntRange(min=2), default=10, show_default=True,
              help="Simulated campaigns per plan, seeds sim.seed, sim.seed+1, ...")
@click.option("--seed", type=int, default=None, help="First seed (default: sim.seed).")
@click.option("--routes", "routes_text", default=None, metavar="K1,K2,...",
              help="Also predict for the plan cut to its first K routes, for each K (a study of "
                   "how many routes the plan needs).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Write prediction.json and prediction.png here.")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Worker processes of the local Dask cluster (default: one per core).")
@click.option("--scheduler", default=None, metavar="tcp://HOST:PORT",
              help="Run on this existing Dask cluster instead of a local one.")
@click.option("--json", "as_json", is_flag=True, help="Print the prediction as JSON.")
@click.option("--no-progress", is_flag=True, help="No progress bar over the runs.")
def simulate(file: str, repeats: int, seed: int | None, routes_text: str | None,
             out_dir: Path | None, workers: int | None, scheduler: str | None, as_json: bool,
             no_progress: bool) -> None:
    """Predict what campaign FILE will measure: N seeded simulated runs (virtual time) as Dask
    tasks, and the spread and 95 % interval of η, β, σ, Xc and m over them.
    """
    from daq.campaign.predict import ESTIMATES, PredictError, plot_prediction, predict
    from daq.scale import SchedulerError

    _quiet_console_logging()
    try:
        result = predict(file, repeats=repeats, seed=seed, routes=_route_counts(routes_text),
                         scheduler=scheduler, workers=workers,
                         progress=None if not no_progress else False)
    except (PredictError, SpecError, SchedulerError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "prediction.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
        plot_prediction(result, out_dir / "prediction.png")
    if as_json:
        click.echo(json.dumps(result, indent=2, default=float))
        return
    table = Table(title=f"{result['campaign']}: {repeats} simulated campaigns per plan")
    table.add_column("routes", justify="right")
    for key in ESTIMATES:
        table.add_column(key, justify="right")
    truth = result["truth"]
    table.add_row("truth", *("" if truth.get(k) is None else f"{float(truth[k]):.3g}"
                            for k in ESTIMATES))
    for plan in result["plans"]:
        cells = []
        for key in ESTIMATES:
            s = plan["summary"][key]
            cells.append("—" if not s.get("n") else
                         f"{s['mean']:.3g} [{s['interval_lo']:.3g}, {s['interval_hi']:.3g}]")
        table.add_row(str(plan["routes"]) + (f" ({plan['failed']} failed)" if plan["failed"] else ""),
                      *cells)
    Console().print(table)
    if "levelling_off" in result:
        for key, k in result["levelling_off"].items():
            click.echo(f"{key}: " + (f"the 95 % interval stops narrowing (< 10 % per step) after "
                                     f"{k} routes" if k is not None else
                                     "the interval still narrows at the largest plan"))
    if out_dir is not None:
        click.echo(f"wrote {out_dir / 'prediction.json'} and {out_dir / 'prediction.png'}")
