"""`daq map`: see-through obstacle mapping from measurement tables (thin: parse, call, print)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click
import numpy as np

METHOD_CHOICES = (
    "tv",
    "tv-iso",
    "bcs",
    "wavelet",
    "space-bp",
    "omp",
    "romp",
    "fourier",
    "tikhonov",
)
ITERATIVE_METHODS = ("tv", "tv-iso", "wavelet", "space-bp", "fourier", "bcs")


@click.group("map")
def map_group() -> None:
    """Reconstruct obstacle maps (dB/m per cell) from RSSI between robot pairs; run studies."""


@map_group.command("reconstruct")
@click.argument("input_path", metavar="INPUT", type=click.Path(exists=True, path_type=Path))
@click.option("--grid", "grid_size", nargs=2, type=int, required=True, help="NX NY cells")
@click.option("--cell-m", type=float, required=True, help="cell size in metres")
@click.option(
    "--origin",
    nargs=2,
    type=float,
    default=(0.0, 0.0),
    show_default=True,
    help="X Y of the lower-left corner (m)",
)
@click.option("--method", type=click.Choice(METHOD_CHOICES), default="tv", show_default=True)
@click.option(
    "--laser-map",
    type=click.Path(exists=True, path_type=Path),
    help="map_server YAML (PGM) occupancy map",
)
@click.option(
    "--pathloss",
    nargs=2,
    type=float,
    default=None,
    help="BETA_DBM ETA (else fitted on line-of-sight links)",
)
@click.option(
    "--eta",
    type=float,
    default=None,
    help="path-loss exponent: fit only β on the line-of-sight links",
)
@click.option(
    "--sigma-db", type=float, default=None, help="noise σ0 in dB (else from the path-loss fit)"
)
@click.option(
    "--alpha-th",
    type=float,
    default=None,
    help="binary threshold in dB/m (default: half the maximum)",
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--out",
    "out_path",
    type=click.Path(path_type=Path),
    required=True,
    help="output .npz (plus .json)",
)
@click.option(
    "--png", "png_path", type=click.Path(path_type=Path), default=None, help="figure of the map"
)
@click.option(
    "--min-rays",
    type=click.IntRange(min=1),
    default=3,
    show_default=True,
    help="coverage indicator: count the cells crossed by fewer rays than this",
)
@click.option(
    "--max-iter",
    type=click.IntRange(min=1),
    default=None,
    help="iteration cap of the iterative solvers (tv, tv-iso, wavelet, space-bp, fourier, bcs)",
)
@click.option(
    "--strict",
    is_flag=True,
    help="exit non-zero (after writing the result) when the solver did not converge",
)
@click.pass_context
def reconstruct_cmd(
    ctx: click.Context,
    input_path: Path,
    grid_size: tuple[int, int],
    cell_m: float,
    origin: tuple[float, float],
    method: str,
    laser_map: Path | None,
    pathloss: tuple[float, float] | None,
    eta: float | None,
    sigma_db: float | None,
    alpha_th: float | None,
    seed: int,
    out_path: Path,
    png_path: Path | None,
    min_rays: int,
    max_iter: int | None,
    strict: bool,
) -> None:
    """Reconstruct a map from INPUT (a run directory, or a .csv/.parquet measurement table).

    Prints one JSON line: the solve, and `quality` (residual against the noise radius ε,
    cells crossed by fewer than --min-rays rays, sampling rate M/N) with hints. A solver that
    did not converge prints a warning on stderr, recorded as `warnings` in the result's JSON;
    with --strict that is an error (exit code 1) once the result is written.
    """
    from daq.mapping.grid import Grid
    from daq.mapping.occupancy import index_sets_from_map_file
    from daq.mapping.reconstruct import reconstruct
    from daq.store.load import read_measurement_table

    opts: dict[str, Any] = {}
    if max_iter is not None:
        if method not in ITERATIVE_METHODS:
            raise click.UsageError(
                f"--max-iter applies to {', '.join(ITERATIVE_METHODS)}, not to {method}"
            )
        opts["max_iter"] = max_iter
    try:
        grid = Grid(grid_size[0], grid_size[1], cell_m, origin)
        table = read_measurement_table(input_path)
        laser = index_sets_from_map_file(laser_map, grid) if laser_map else None
        result = reconstruct(
            table,
            grid,
            method,
            pathloss=pathloss,
            eta=eta,
            sigma0_db=sigma_db,
            laser=laser,
            alpha_th=alpha_th,
            seed=seed,
            source=str(input_path),
            min_rays=min_rays,
            **opts,
        )
    except ValueError as exc:
        raise click.ClickException(str(exc)) from exc
    result.save(out_path)
    if png_path is not None:
        from daq.mapping.figures import save_map_figure

        ends = [table[[f"{end}_x_m", f"{end}_y_m"]].to_numpy(float) for end in ("tx", "rx")
                if f"{end}_x_m" in table.columns and f"{end}_y_m" in table.columns]
        robots = np.unique(np.round(np.vstack(ends), 3), axis=0) if ends else None
        save_map_figure(result, png_path, robots_xy_m=robots)
    keys = (
        "method",
        "solver",
        "rows",
        "sampling_rate",
        "beta_dbm",
        "eta",
        "sigma0_db",
        "eps",
        "iterations",
        "converged",
        "alpha_th",
    )
    summary: dict[str, Any] = {k: result.info.get(k) for k in keys}
    summary["alpha_max_db_per_m"] = float(result.alpha_db_per_m.max())
    summary["occupied_cells"] = int((result.binary == 1).sum())
    summary["quality"] = result.info.get("quality")
    summary["warnings"] = result.info.get("warnings", [])
    summary["out"] = str(out_path)
    for line in summary["warnings"]:
        click.echo(f"warning: {line}", err=True)
    click.echo(json.dumps(summary))
    if strict and summary["warnings"]:
        from daq.errors import exit_code_of
        from daq.mapping.quality import NotConvergedError

        error = NotConvergedError("; ".join(summary["warnings"]) + " (--strict)")
        click.echo(f"Error: {error}", err=True)
        ctx.exit(exit_code_of(error))


@map_group.command("study")
@click.argument("name")
@click.option(
    "--out", "out_dir", type=click.Path(path_type=Path), required=True, help="output directory"
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--quick", is_flag=True, help="smaller grids and fewer seeds (minutes → seconds)")
@click.option(
    "--workers",
    metavar="N",
    type=click.IntRange(min=1),
    default=None,
    help="run the study's units as Dask tasks on a local cluster of N single-threaded worker "
    "processes",
)
@click.option(
    "--scheduler",
    metavar="tcp://HOST:PORT",
    default=None,
    help="run the study's units as Dask tasks on the running cluster of this scheduler",
)
def study_cmd(
    name: str,
    out_dir: Path,
    seed: int,
    quick: bool,
    workers: int | None,
    scheduler: str | None,
) -> None:
    """Run study NAME (or 'all'; 'list' names them): writes NAME.png and NAME.json into --out.

    Without --workers or --scheduler the study's units (seeds × configurations) run one after
    another in this process, with no cluster to start. With either, they run as Dask tasks with
    a progress bar over tasks; the rows are the same as in the serial run (only the timing
    fields differ). The workers import `daq` themselves: they need the same version installed.
    """
    from daq.mapping.studies import STUDIES, run_study

    if name == "list":
        for key, fn in STUDIES.items():
            click.echo(f"{key}: {(fn.__doc__ or '').strip().splitlines()[0]}")
        return
    names = list(STUDIES) if name == "all" else [name]
    for n in names:
        if n not in STUDIES:
            raise click.ClickException(
                f"unknown study {n!r}: choose one of {', '.join(STUDIES)} or 'all'"
            )
    if workers is not None and scheduler is not None:
        raise click.UsageError(
            "--workers sizes a local cluster; a cluster named by --scheduler has its own workers"
        )

    def run_all(client: object = None) -> None:
        for n in names:
            table = run_study(n, out_dir, seed=seed, quick=quick, client=client)
            click.echo(
                json.dumps(
                    {
                        "study": n,
                        "json": str(out_dir / f"{n}.json"),
                        "png": str(out_dir / f"{n}.png"),
                        "findings": table.get("findings", {}),
                    }
                )
            )

    if workers is None and scheduler is None:
        run_all()
        return
    from daq.scale import SchedulerError, dask_client

    try:
        with dask_client(scheduler, workers) as client:
            run_all(client)
    except SchedulerError as exc:
        raise click.ClickException(str(exc)) from exc
