"""`daq runs list|show` and `daq export`: the catalog of recorded runs and their tables."""

from __future__ import annotations

import datetime as dt
import json
import sys
from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.table import Table

from daq.store.catalog import Catalog, RunRecord
from daq.store.export import FORMATS, export_run
from daq.store.journal import JournalError, summarize_journal

DEFAULT_ROOT = "runs"


def _when(t_s: float | None) -> str:
    if t_s is None:
        return "-"
    return dt.datetime.fromtimestamp(t_s, tz=dt.UTC).strftime("%Y-%m-%d %H:%M:%S")


def _resolve(run: str, root: str) -> Path:
    """A run directory from a path, a uid or a unique uid prefix under `root`."""
    path = Path(run)
    if (path / "journal.jsonl").exists():
        return path
    try:
        with Catalog(root) as catalog:
            catalog.refresh()
            return Path(catalog.find(run).path)
    except LookupError as exc:
        raise click.ClickException(str(exc)) from exc


@click.group("runs")
def runs() -> None:
    """List and inspect recorded runs (journals under a runs folder)."""


@runs.command("list")
@click.option("--root", default=DEFAULT_ROOT, show_default=True, type=click.Path(file_okay=False),
              help="Folder holding one directory per run.")
@click.option("--rebuild", is_flag=True, help="Recreate the catalog from the journals first.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of a table.")
def list_runs(root: str, rebuild: bool, as_json: bool) -> None:
    """List the runs under ROOT (and in folders below it, as `daq demo` writes them), oldest
    first. Piped, one tab-separated line per run with full uids."""
    with Catalog(root) as catalog:
        problems = catalog.rebuild() if rebuild else catalog.refresh()
        records = catalog.runs()
    if as_json:
        click.echo(json.dumps({"runs": [r.to_dict() for r in records], "problems": problems},
                              indent=2))
        return
    header = ("uid", "campaign", "plan", "started (UTC)", "status", "steps", "rssi samples")
    rows = [(r.uid, r.campaign, r.plan_kind or "-", _when(r.start_time_s),
             r.exit_status or "incomplete", f"{r.steps_done}/{r.steps_planned or '?'}",
             str(r.n_rssi)) for r in records]
    if not sys.stdout.isatty():  # piped: tab-separated, nothing cut
        for row in (header, *rows):
            click.echo("\t".join(row))
        for problem in problems:
            click.echo(problem, err=True)
        return
    table = Table(*header)
    table.columns[0].no_wrap = True
    for row in rows:
        table.add_row(*row[:4], row[4] if row[4] != "incomplete" else "[yellow]incomplete",
                      *row[5:])
    console = Console()
    console.print(table)
    for problem in problems:
        console.print(f"[yellow]{problem}")


def _show(record: RunRecord, steps: list[tuple[str, float, int]]) -> dict[str, Any]:
    journal = summarize_journal(record.path)
    out = record.to_dict()
    out["problems"] = journal.problems
    out["steps"] = [{"step_id": s, "done_time_s": t, "n_events": n} for s, t, n in steps]
    out["time_scale"] = journal.start.get("time_scale")
    out["robots"] = journal.start.get("robots")
    return out


@runs.command("show")
@click.argument("run")
@click.option("--root", default=DEFAULT_ROOT, show_default=True, type=click.Path(file_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
def show_run(run: str, root: str, as_json: bool) -> None:
    """Show one RUN (uid, uid prefix or run directory): status, steps, problems."""
    path = _resolve(run, root)
    try:
        with Catalog(path.parent) as catalog:
            catalog.refresh()
            record = catalog.find(str(path))
            info = _show(record, catalog.steps(record.uid))
    except (LookupError, JournalError) as exc:
        raise click.ClickException(str(exc)) from exc
    if as_json:
        click.echo(json.dumps(info, indent=2, default=str))
        return
    console = Console()
    console.print(f"[bold]{record.uid}[/]  campaign {record.campaign} ({record.plan_kind})")
    console.print(f"  directory   {record.path}")
    console.print(f"  started     {_when(record.start_time_s)} UTC")
    console.print(f"  stopped     {_when(record.stop_time_s)} UTC  "
                  f"{record.exit_status or 'incomplete (no stop document)'}")
    if record.reason:
        console.print(f"  reason      {record.reason}")
    console.print(f"  steps done  {record.steps_done} of {record.steps_planned or '?'}")
    console.print(f"  events      {record.n_events} ({record.n_rssi} RSSI samples)")
    if record.resumes:
        console.print(f"  resumes     {', '.join(record.resumes)}")
    for problem in info["problems"]:
        console.print(f"  [yellow]{problem}")


@click.command("export")
@click.argument("run")
@click.option("--format", "fmt", type=click.Choice(FORMATS), default=None,
              help="Table format  [default: from the suffix of OUT, else parquet]")
@click.option("--out", "out", type=click.Path(dir_okay=False),
              help="File to write (.parquet or .csv).")
@click.option("--dataset", "dataset", type=click.Path(file_okay=False),
              help="Append to this dataset directory instead (hive-partitioned Parquet, "
              "DIR/campaign=<name>/run=<uid>/); re-exporting a run replaces its partition.")
@click.option("--root", default=DEFAULT_ROOT, show_default=True, type=click.Path(file_okay=False),
              help="Runs folder used to look RUN up by uid.")
def export(run: str, fmt: str | None, out: str | None, dataset: str | None, root: str) -> None:
    """Write the measurement table of RUN (one row per RSSI sample) to OUT, or add it to a
    dataset. A resumed run is exported with the runs it resumes; the journals are streamed.
    """
    if (out is None) == (dataset is None):
        raise click.UsageError("give exactly one of --out FILE and --dataset DIR")
    if fmt is None and out is not None:
        suffix = Path(out).suffix.lower().lstrip(".")
        if suffix not in FORMATS and suffix:
            raise click.BadParameter(f"cannot tell the format of {out!r} from its suffix: use "
                                     f".parquet or .csv, or give --format", param_hint="--out")
        fmt = suffix or "parquet"
    path = _resolve(run, root)
    if dataset is not None:
        from daq.store.dataset import DatasetError, export_dataset

        try:
            done = export_dataset(path, dataset)
        except (JournalError, ValueError, DatasetError) as exc:
            raise click.ClickException(str(exc)) from exc
        click.echo(json.dumps({"run": str(path), "dataset": dataset, "partition": str(done.path),
                               "campaign": done.campaign, "rows": done.rows,
                               "replaced": list(done.replaced)}))
        return
    assert fmt is not None and out is not None
    try:
        rows = export_run(path, out, fmt=fmt)
    except (JournalError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(json.dumps({"run": str(path), "out": out, "format": fmt, "rows": rows}))
