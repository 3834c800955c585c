"""`daq analyze`: channel characterisation of a run directory, a measurement table, or a dataset
(many runs, analysed out of core on a Dask cluster)."""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import click

from daq.analysis.errors import AnalysisError
from daq.analysis.pipeline import AnalysisConfig, AnalysisResult, analyze_table
from daq.cli.allocator import kept_freed_memory


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as stream:
        for chunk in iter(lambda: stream.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _provenance(path: Path) -> dict[str, Any]:
    prov: dict[str, Any] = {"input": str(path)}
    if path.is_dir() or path.name.endswith(".jsonl"):
        from daq.store.export import run_chain
        from daq.store.journal import journal_path

        runs = []
        starts = []
        runs_root = journal_path(path).parent.parent
        for journal in run_chain(path):
            start, stop = journal.start, journal.stop or {}
            starts.append(start)
            campaign = start.get("campaign")
            runs.append({
                "uid": journal.uid,
                "campaign": campaign.get("name") if isinstance(campaign, dict) else campaign,
                "exit_status": stop.get("exit_status"),
                "calibration": sorted(start.get("calibration", {}) or {}),
                "version": start.get("version") or None,
                "journal_sha256": _sha256(journal_path(runs_root / journal.uid)),
            })
        prov["runs"] = runs
        prov["start_documents"] = starts
    else:
        prov["sha256"] = _sha256(path)
    return prov


def _analyze_dataset(path: Path, config: AnalysisConfig, scheduler: str | None,
                     workers: int | None, rows_per_task: int | None) -> AnalysisResult:
    from daq.analysis.outofcore import ROWS_PER_TASK, analyze_dataset
    from daq.scale import SchedulerError, dask_client
    from daq.store.dataset import DatasetError

    try:
        with dask_client(scheduler, workers) as client:
            return analyze_dataset(path.resolve(), config, client=client,
                                   rows_per_task=rows_per_task or ROWS_PER_TASK)
    except (SchedulerError, DatasetError) as exc:
        raise click.ClickException(str(exc)) from exc


def _summary(result: AnalysisResult) -> str:
    lines = []
    for name, g in [("pooled", result.pooled)] + [
        (", ".join(f"{k}={v}" for k, v in grp.label.items()), grp) for grp in result.groups
    ]:
        pl = g.path_loss
        head = f"[{name}] "
        if pl is not None:
            ci = pl.ci.get("eta")
            ci_text = f" (95% CI {ci[0]:.2f}–{ci[1]:.2f})" if ci else ""
            head += (f"β = {pl.beta_db:.2f} dBm, η = {pl.eta:.3f}{ci_text}, "
                     f"σ = {pl.sigma_db:.2f} dB, n = {pl.n}")
        shadows = ", ".join(f"σ_{s.window_lambda:g}λ = {s.sigma_db:.2f} dB" for s in g.shadowing)
        if shadows:
            head += f"; {shadows}"
        if g.gudmundson is not None:
            head += f"; Xc = {g.gudmundson.xc_m:.2f} m"
        if g.fading_all is not None:
            head += f"; m = {g.fading_all.m:.2f}"
            if g.fading_all.m_leakage_corrected is not None:
                head += f" (leakage-corrected {g.fading_all.m_leakage_corrected:.2f})"
        lines.append(head)
        lines.extend(f"  could not fit {k}: {v}" for k, v in g.errors.items())
    return "\n".join(lines)


@click.command()
@click.argument("input_path", metavar="INPUT", type=click.Path(exists=True, path_type=Path))
@click.option("--json", "json_out", type=click.Path(path_type=Path, allow_dash=True),
              help="Write every number to this JSON file ('-' for stdout).")
@click.option("--report", "report_out", type=click.Path(path_type=Path),
              help="Write the self-contained HTML report here.")
@click.option("--by", "by", multiple=True, help="Also fit per value of these columns (comma "
              "separated or repeated), e.g. --by campaign,route.")
@click.option("--window-lambda", "windows", multiple=True,
              type=click.FloatRange(min=0, min_open=True),
              help="Local-mean windows in wavelengths (repeatable; default 0.4, 1, 10).")
@click.option("--fading-window-lambda", type=click.FloatRange(min=0, min_open=True),
              default=10.0, show_default=True,
              help="Local-mean window (wavelengths) that normalises power for Nakagami m.")
@click.option("--carrier-mhz", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Carrier frequency (MHz) for λ; default the channel_mhz column, else 2400 "
              "MHz with a warning.")
@click.option("--d-min-m", type=click.FloatRange(min=0), default=1.0, show_default=True,
              help="Exclude samples closer than this 3-D distance (m).")
@click.option("--not-heard-dbm", "not_heard", multiple=True, type=float,
              help="An RSSI value that means 'not heard' (repeatable), e.g. -200: such samples "
              "are lost (censored with tobit), never power. Values below -150 dBm and a spike "
              "at the table minimum are detected anyway.")
@click.option("--pool-antennas", is_flag=True, default=False,
              help="Also fit all receive chains (antennas, channels, links) pooled; by default "
              "each chain is fitted on its own.")
@click.option("--allow-partial", is_flag=True, default=False,
              help="Exit 0 even when some fits could not be made (they are listed).")
@click.option("--censoring", type=click.Choice(["none", "tobit"]), default="none",
              show_default=True, help="Fit samples at the receiver floor as censored (Tobit).")
@click.option("--sensitivity-dbm", type=float, help="Receiver floor for --censoring tobit "
              "(default: inferred from the data, and the report says so).")
@click.option("--loss-model", type=click.Choice(["missing", "censored"]), default="missing",
              show_default=True, help="Whether lost packets count as below sensitivity.")
@click.option("--n-boot", type=click.IntRange(min=0), default=1000, show_default=True,
              help="Route-block bootstrap resamples for path-loss CIs.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of every bootstrap and random subset.")
@click.option("--floor-plan", "floor_plan_path", type=click.Path(exists=True, path_type=Path),
              help="Floor-plan YAML to draw under the power map.")
@click.option("--figure-groups", type=click.IntRange(min=0), default=6, show_default=True,
              help="Draw figures for this many groups (the pooled data always).")
@click.option("--workers", metavar="N", type=click.IntRange(min=1), default=None,
              help="DATASET only: a local Dask cluster of N single-threaded worker processes "
              "(default: one per core).")
@click.option("--scheduler", metavar="tcp://HOST:PORT", default=None,
              help="DATASET only: run on the running Dask cluster of this scheduler (its workers "
              "must see DATASET at the same path and have daq installed).")
@click.option("--rows-per-task", type=click.IntRange(min=1000), default=None,
              help="DATASET only: rows per task (memory per worker grows with it; default "
              "1,000,000).")
def analyze(
    input_path: Path, json_out: Path | None, report_out: Path | None, by: tuple[str, ...],
    windows: tuple[float, ...], fading_window_lambda: float, carrier_mhz: float | None,
    d_min_m: float, not_heard: tuple[float, ...], pool_antennas: bool, allow_partial: bool,
    censoring: str, sensitivity_dbm: float | None,
    loss_model: str, n_boot: int, seed: int, floor_plan_path: Path | None, figure_groups: int,
    workers: int | None, scheduler: str | None, rows_per_task: int | None,
) -> None:
    """Fit path loss, shadowing, Xc, fading and antennas; write a JSON file and an HTML report.

    INPUT is a run directory (or its journal.jsonl), a measurement table (.csv, .parquet), or a
    DATASET directory written by `daq export RUN --dataset DIR`. A dataset is analysed out of
    core on a Dask cluster (a local one unless --scheduler names one): the same numbers as the
    table in memory, for data of any size.
    """
    from daq.store.dataset import is_dataset
    from daq.store.load import read_measurement_table
    from daq.store.table import TableError

    by = tuple(part.strip() for value in by for part in value.split(",") if part.strip())
    dataset = is_dataset(input_path)
    if not dataset and (workers is not None or scheduler is not None
                        or rows_per_task is not None):
        raise click.UsageError("--workers, --scheduler and --rows-per-task apply to a DATASET "
                               f"input; {input_path} is not one (no campaign=*/run=* partitions)")
    if workers is not None and scheduler is not None:
        raise click.UsageError(
            "--workers sizes a local cluster; a cluster named by --scheduler has its own workers")
    table = None
    if not dataset:
        try:
            table = read_measurement_table(input_path)
        except (TableError, FileNotFoundError) as exc:
            raise click.ClickException(str(exc)) from exc
        except Exception as exc:  # a journal that cannot be read: say which file and why
            raise click.ClickException(f"{input_path}: cannot read: {exc}") from exc
    if sensitivity_dbm is not None and censoring != "tobit":
        raise click.BadParameter("--sensitivity-dbm applies to --censoring tobit",
                                 param_hint="--sensitivity-dbm")
    if table is not None and carrier_mhz is None and "channel_mhz" not in table.columns:
        click.echo("warning: no --carrier-mhz and no channel_mhz column: λ from 2400 MHz",
                   err=True)
    try:
        config = AnalysisConfig(
            windows_lambda=tuple(windows) or AnalysisConfig.windows_lambda,
            fading_window_lambda=fading_window_lambda, carrier_mhz=carrier_mhz,
            d_min_m=d_min_m, censoring=censoring, sensitivity_dbm=sensitivity_dbm,
            loss_model=loss_model, n_boot=n_boot, seed=seed, by=tuple(by),
            not_heard_dbm=tuple(not_heard), pool_chains=pool_antennas or dataset,
        )
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from exc
    provenance = _provenance(input_path) if table is not None else {}
    starts = provenance.pop("start_documents", [])
    try:
        if table is not None:
            with kept_freed_memory():  # temporaries of n × 8 bytes reused, not mapped afresh
                # per-row arrays only the report's figures read are kept only for a report
                result = analyze_table(table, config, provenance=provenance,
                                       keep_rows=report_out is not None)
        else:
            result = _analyze_dataset(input_path, config, scheduler, workers, rows_per_task)
    except AnalysisError as exc:
        raise click.ClickException(f"{input_path}: {exc}") from exc
    truth = simulator_truth(starts)
    if truth:
        result = replace(result, truth=truth)
    plan = None
    if floor_plan_path is not None:
        from daq.floorplan import FloorPlan

        plan = FloorPlan.from_yaml(floor_plan_path)
    from daq.report import write_report

    if json_out is not None and str(json_out) == "-":
        click.echo(json.dumps(result.to_dict(), indent=1, allow_nan=False))
        json_out = None
    else:
        click.echo(_summary(result), file=sys.stdout)
    write_report(result, report_out, json_out, floor_plan=plan, figure_groups=figure_groups)
    for label, path in (("json", json_out), ("report", report_out)):
        if path is not None:
            click.echo(f"{label}: {path}", err=True)
    failed = failed_fits(result)
    if failed and not allow_partial:
        raise click.ClickException(
            f"{len(failed)} fit(s) could not be made ({', '.join(failed[:4])}"
            + (", ..." if len(failed) > 4 else "") + "); the results written hold the others; "
            "pass --allow-partial to accept this")


def failed_fits(result: AnalysisResult) -> list[str]:
    """Names ('group: fit') of the fits that failed, the pooled result skipped when chains
    were not pooled on purpose."""
    out = []
    for name, g in [("pooled", result.pooled)] + [
            (", ".join(f"{k}={v}" for k, v in grp.label.items()), grp) for grp in result.groups]:
        out += [f"{name}: {k}" for k, v in g.errors.items()
                if k != "pooled" and "is fitted per link" not in v]
    return out


def simulator_truth(starts: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The channel model's parameters of a simulated run, from its start document (the
    campaign's `sim.channel`, with the model's defaults for what it does not set)."""
    sims = [s for s in starts if s.get("sim")]
    if not sims:
        return None
    import yaml

    from daq.sim.channel import ChannelConfigError, ChannelParams

    start = sims[-1]
    try:
        doc = yaml.safe_load(start.get("campaign_yaml") or "") or {}
        channel = (doc.get("sim") or {}).get("channel") if isinstance(doc, dict) else None
        params = ChannelParams.from_mapping(channel, source=f"run {start.get('uid')}")
    except (yaml.YAMLError, ChannelConfigError, AttributeError) as exc:
        return {"error": f"simulator parameters unreadable: {exc}"}
    shadowing = params.shadowing_mode != "none"
    return {
        "source": f"start document of simulated run {start.get('uid')} (seed {start.get('seed')})",
        "beta_dbm": params.beta_dbm + params.card_offset_db,
        "eta": params.eta,
        "sigma_db": params.shadowing_sigma_db if shadowing else 0.0,
        "xc_m": params.shadowing_xc_m if shadowing else None,
        "nakagami_m": params.nakagami_m,
        "carrier_mhz": params.carrier_mhz,
        "sensitivity_dbm": params.sensitivity_dbm,
        "dual_slope": False,
        "note": "β is the model's β plus the card offset (0 dBi antennas at boresight); "
                "obstacles and antenna patterns lower the received power further",
    }
