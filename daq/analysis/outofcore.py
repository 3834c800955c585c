"""The channel analysis of a dataset (`daq.store.dataset`) out of core, on a Dask cluster.

Results equal `analyze_table` on the whole dataset read into memory (`read_dataset`), per group
and pooled, while no process holds more than a task's share of the rows.

How: the unit of work is the *track* (the rows of one route, link and run, in time order),
which always lies within one run partition; everything along a route (route distance, local
means, stationary sections, route blocks) is computed within a track. A dataset-wide index
(dask.dataframe over the label columns only) gives the labels, tracks, groups and row counts.
Tracks are packed into tasks of about `rows_per_task` rows, and each task reads just its rows
and the columns the analysis needs (partition and row-group pruning).

- A group whose rows fit in one task (with every group sharing a track with it) is analysed
  there by `analyze_group` on exactly the rows the in-memory analysis gives it: identical
  results. The pooled result too, when the whole dataset fits in one task.
- Larger groups and the pooled result are *streamed*: three passes over the tasks, each task
  returning sufficient statistics (counts, means and centred moments per device, per route
  block, per candidate break, per heading bin, ...), which merge exactly across tasks, and the
  few samples some estimators need (the seeded Gudmundson subset, the KS/NMSE/MSE subsample,
  the figure rows, the values around the 10 and 90 % distance percentiles). Pass 1: path-loss
  sums, local means and the shadowing lines' sums, window counts, the record size for Xc, the
  fading sections (fitted within their track) and the fading sums; pass 2 (given the lines):
  shadowing residual moments, the Xc subset, heading bins, exact distance percentiles; pass 3
  (given Xc): route-block sums for the bootstrap CIs and the dual-slope sums. The fits are
  then made from the sums by the functions the in-memory analysis uses; bootstraps draw the
  same seeded resamples of the same blocks.

Exact up to floating-point summation order (agreement to about 1e-11 relative): path loss
(single, per device, weighted), dual slope, local means, shadowing σ and its fit quality,
Gudmundson Xc (log-fit) with its bootstrap CI, Nakagami m / m̂_bc / m̂_INV / K and the fading
fit quality, antenna fits, every bootstrap CI. The exponential-LS Xc, a two-parameter bounded
fit whose objective is nearly flat along a ridge, agrees to ~1e-8. Approximations: the figure
frame and residual arrays of a result are a regular subsample (≤ `FIGURE_ROWS` rows pooled,
`GROUP_FIGURE_ROWS` per group); a *streamed group* computes KS/NMSE/MSE on at most
`STREAMED_GROUP_GOF_SAMPLES` residuals (in memory and for the pooled result: at most 1e6),
which bounds what this process collects; the carrier (when not configured) is the median
`channel_mhz` of all rows rather than of the rows kept after cleaning; duplicate rows are
detected on the columns read (the analysis columns), not on every column. Not available out
of core: `censoring="tobit"` (its likelihood does not reduce to sums).
"""

from __future__ import annotations

import math
import re
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from daq.analysis.antennas import AntennaFit
from daq.analysis.errors import AnalysisError
from daq.analysis.fading import (
    FadingFit,
    _gamma_shape_scalar,
    fading_block_sums,
    fading_from_parts,
)
from daq.analysis.fit_quality import MAX_GOF_SAMPLES
from daq.analysis.geometry import heights_known, wavelength_m
from daq.analysis.gudmundson import (
    GudmundsonFit,
    choose_stretches,
    fit_gudmundson_subset,
    gudmundson_h_max,
    thinned,
)
from daq.analysis.local_mean import LocalMean, db_to_linear, local_means
from daq.analysis.pathloss import (
    DualSlopeFit,
    LineSums,
    PathLossFit,
    _check_spread_of,
    bootstrap_break_ci_sums,
    bootstrap_path_loss_sums,
    break_block_sums,
    distance_bins,
    dual_slope_sums,
    fit_dual_slope_sums,
    fit_path_loss_sums,
    line_block_sums,
    log_distance,
)
from daq.analysis.pipeline import (
    HEADING_SPREAD_WARN_DB,
    LABEL_COLUMNS,
    LINK_COLUMNS,
    REQUIRED,
    AnalysisConfig,
    AnalysisResult,
    GroupResult,
    TableContext,
    _attempt,
    _chain_stream,
    _version,
    analyze_group,
    correct_fading,
    fading_inputs,
    heading_bin_sums,
    heading_spread_from_bins,
    independent_positions,
    prepare_table,
    reselect_dual,
    section_fits,
    sparse_window_of,
    table_context,
)
from daq.analysis.sentinels import merge_not_heard, not_heard_warning
from daq.analysis.shadowing import ShadowingFit, shadowing_from_parts

ROWS_PER_TASK = 1_000_000
TASKS_PER_WORKER_ROUND = 8  # tasks per worker sent at a time (bounds the results held)
STREAMED_GROUP_GOF_SAMPLES = 100_000  # KS/NMSE/MSE subsample of a streamed group (see above)
FIGURE_ROWS = 50_000  # rows kept for the figures of the pooled result
GROUP_FIGURE_ROWS = 10_000  # and of each group
GUD_MAX_SAMPLES = 12_000  # fit_gudmundson's default subset size
POOLED = -1  # target id of the pooled result; groups are 0..G-1
_OPTIONAL_NUMERIC = ("tx_z_m", "rx_z_m", "rx_heading_deg", "channel_mhz")
# A section label carries "\x00track:k\x00" until all tasks are back; `relabel` then writes the
# section's number counted across tracks, as the in-memory analysis numbers them.
_SECTION = "\x00{}\x00"
_SECTION_TOKEN = re.compile("\x00(\\d+):(\\d+)\x00")


# ---- plan ----------------------------------------------------------------------------------------


def _shadow_per_track(window: float, piece: dict[str, Any]) -> np.ndarray:
    """A piece's per-track counts of the shadowing fit of `window` (λ)."""
    return np.asarray(piece["shadow"][window]["per_track"])


def _track_section_label(track: int, k: int) -> str:
    """The label of stationary section `k` of `track` in fading errors."""
    return _SECTION.format(f"{track}:{k}")


@dataclass(frozen=True)
class _Part:
    """The rows of one run partition that a task reads."""

    campaign: str
    run: str
    files: tuple[str, ...]
    routes: tuple[str, ...] | None  # pushdown filter on `route` (None: read all rows)
    all_tracks: bool  # every track of the partition is in the task


@dataclass(frozen=True)
class _Unit:
    """One task: whole tracks, and the groups (and pooled) it analyses in memory."""

    parts: tuple[_Part, ...]
    tracks: tuple[int, ...]
    groups: tuple[int, ...]  # group ids analysed here by analyze_group (POOLED for pooled)
    rows: int
    streamed: tuple[int, ...] = ()  # streamed targets with rows here


@dataclass(frozen=True)
class _Plan:
    """What every task needs: config, context, groups, streamed targets, columns to read."""

    config: AnalysisConfig
    context: TableContext
    columns: tuple[str, ...]  # file columns to read
    group_keys: tuple[str, ...]  # frame code columns that define the groups
    groups: tuple[tuple[int, ...], ...]  # code tuple of each group, sorted
    labels: tuple[dict[str, str], ...]
    streamed: tuple[int, ...]  # target ids analysed by streaming
    lam: float


@dataclass(frozen=True)
class _Task:
    unit: _Unit
    step: int
    params: dict[int, dict[str, Any]] = field(default_factory=dict)  # per streamed target


def _index(root: Path, partitions: Sequence[Any], label_columns: list[str],
           client: Any) -> tuple[pd.DataFrame, dict[float, int]]:
    from daq.store.dataset import label_counts

    keys, channels = label_counts(root, label_columns, partitions=partitions,
                                  count_column="channel_mhz", client=client)
    for c in keys.columns:
        if c != "_rows":
            keys[c] = keys[c].astype(object).where(keys[c].notna(), np.nan)
    return keys, {float(k): int(v) for k, v in channels.items()}


def _median(counts: dict[float, int]) -> float | None:
    """np.median of the values with these counts (finite, > 0 only)."""
    items = sorted((v, n) for v, n in counts.items() if math.isfinite(v) and v > 0 and n > 0)
    total = sum(n for _, n in items)
    if not total:
        return None
    lo_rank, hi_rank = (total - 1) // 2, total // 2
    out, seen = [], 0
    for value, n in items:
        if seen <= lo_rank < seen + n:
            out.append(value)
        if seen <= hi_rank < seen + n:
            out.append(value)
        seen += n
    return float(np.mean(out[:2])) if len(out) >= 2 else float(out[0])


def plan_dataset(root: str | Path, config: AnalysisConfig, *, rows_per_task: int = ROWS_PER_TASK,
                 client: Any = None) -> tuple[_Plan, list[_Unit], dict[str, Any]]:
    """Index the dataset, choose the groups analysed in memory and those streamed, and pack the
    tracks into tasks. Returns the plan, the tasks and the dataset's provenance."""
    from daq.store.dataset import list_partitions

    root = Path(root)
    if config.censoring == "tobit":
        raise AnalysisError("censoring='tobit' needs the rows in memory (its likelihood does not "
                            "reduce to sums): analyze a table, or use --censoring none")
    partitions = list_partitions(root)
    if not partitions:
        raise AnalysisError(f"{root}: no partitions (campaign=*/run=*/*.parquet)")
    from daq.store.dataset import dataset_schema

    schema = dataset_schema(root, partitions)
    columns = tuple(schema.names)
    missing = [c for c in REQUIRED if c not in columns]
    if missing:
        raise AnalysisError(f"{root}: the dataset lacks column(s) {missing}; needs {list(REQUIRED)}")
    for column in config.by:
        if column not in columns:
            raise AnalysisError(f"--by {column!r}: no such column (have {list(columns)})")
    label_columns = list(dict.fromkeys(
        [c for _, c in LABEL_COLUMNS] + list(config.by) + ["campaign"]))
    keys, channels = _index(root, partitions, label_columns, client)
    keys_full = keys.copy()
    for c in columns:
        if c not in keys_full.columns:
            keys_full[c] = np.nan
    carrier = config.carrier_mhz or _median(channels)
    if carrier is None:
        carrier = 2400.0
    context = table_context(keys_full[[c for c in columns]], config, carrier_mhz=carrier)
    context = replace(context, columns=columns)
    codes = context.codes(keys_full, config.by)
    group_keys = [f"_by_{c}" for c in config.by]
    if len(context.names["_link"]) > 1 and not set(config.by) & set(LINK_COLUMNS):
        group_keys.append("_link")
    rows = keys["_rows"].to_numpy(dtype=np.int64)
    track = codes["_track"]
    if group_keys:
        tuples = list(zip(*(codes[k].tolist() for k in group_keys), strict=True))
        groups = sorted(set(tuples))
        index_of = {g: i for i, g in enumerate(groups)}
        group_of = np.array([index_of[t] for t in tuples], dtype=np.int64)
    else:
        groups, group_of = [], np.full(len(keys), -1)
    labels = []
    for values in groups:
        label: dict[str, str] = {}
        for key, code in zip(group_keys, values, strict=True):
            text = context.names[key][int(code)]
            if key == "_link":
                for link_part in text.split(", "):
                    link_key, _, link_value = link_part.partition("=")
                    label[link_key] = link_value
            else:
                label[key[len("_by_"):]] = text
        labels.append(label)
    n_tracks = len(context.tracks)
    track_rows = np.bincount(track, weights=rows, minlength=n_tracks).astype(np.int64)
    # Groups sharing a track must be analysed together: connected components.
    parent = list(range(len(groups)))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    track_groups: dict[int, set[int]] = defaultdict(set)
    for t, g in zip(track.tolist(), group_of.tolist(), strict=True):
        if g >= 0:
            track_groups[t].add(g)
    for members in track_groups.values():
        first, *rest = sorted(members)
        for g in rest:
            parent[find(g)] = find(first)
    components: dict[int, list[int]] = defaultdict(list)
    for g in range(len(groups)):
        components[find(g)].append(g)
    component_tracks: dict[int, set[int]] = defaultdict(set)
    for t, members in track_groups.items():
        component_tracks[find(next(iter(members)))].add(t)
    total_rows = int(rows.sum())
    if total_rows == 0:
        raise AnalysisError(f"{root}: the dataset holds no rows: no fit can be made")
    # partition (campaign, run) of each track
    run_names = context.names["_run"]
    partition_of_run = {p.run: p for p in partitions}
    track_partition = [run_names[c] for _, _, c in context.tracks]
    order_key = {p.run: i for i, p in enumerate(partitions)}

    def first_position(tracks: list[int]) -> tuple[int, int]:
        t = min(tracks, key=lambda k: (order_key.get(track_partition[k], 0), k))
        return order_key.get(track_partition[t], 0), t

    items: list[tuple[list[int], int, list[int]]] = []  # (tracks, rows, in-memory groups)
    streamed: list[int] = []
    placed: set[int] = set()
    pooled_in_memory = total_rows <= rows_per_task
    if pooled_in_memory:
        items.append((list(range(n_tracks)), total_rows, list(range(len(groups))) + [POOLED]))
        placed.update(range(n_tracks))
    else:
        streamed.append(POOLED)
        for root_group, group_members in components.items():
            comp_tracks = sorted(component_tracks[root_group])
            n = int(track_rows[comp_tracks].sum())
            if n <= rows_per_task:
                items.append((comp_tracks, n, group_members))
                placed.update(comp_tracks)
            else:
                streamed.extend(group_members)
        for t in range(n_tracks):
            if t not in placed:
                items.append(([t], int(track_rows[t]), []))
    items.sort(key=lambda item: first_position(item[0]))
    units: list[_Unit] = []
    bins: list[tuple[list[int], int, list[int]]] = []
    for item in items:
        if bins and bins[-1][1] + item[1] <= rows_per_task:
            last = bins[-1]
            bins[-1] = (last[0] + item[0], last[1] + item[1], last[2] + item[2])
        else:
            bins.append(item)
    tracks_of_run: dict[str, set[int]] = defaultdict(set)
    for t, run in enumerate(track_partition):
        tracks_of_run[run].add(t)
    route_values = _route_values(keys_full, codes)
    streamed_set = set(streamed)
    for tracks, n, bin_members in bins:
        by_run: dict[str, list[int]] = defaultdict(list)
        for t in sorted(tracks):
            by_run[track_partition[t]].append(t)
        parts = []
        for run in sorted(by_run, key=lambda r: order_key.get(r, 0)):
            part = partition_of_run.get(run)
            if part is None:
                raise AnalysisError(f"run {run!r} of the index has no partition")
            mine = by_run[run]
            everything = set(mine) >= tracks_of_run[run]
            routes = None
            if not everything and "route" in columns:
                found = [route_values.get(context.tracks[t][0]) for t in mine]
                names = [v for v in found if isinstance(v, str)]
                if len(names) == len(found):
                    routes = tuple(sorted(set(names)))
            parts.append(_Part(part.campaign, part.run, tuple(str(f) for f in part.files),
                               routes, everything))
        present = {POOLED} if POOLED in streamed_set else set()
        for t in tracks:
            present |= track_groups.get(t, set()) & streamed_set
        units.append(_Unit(tuple(parts), tuple(sorted(tracks)), tuple(sorted(bin_members)), n,
                           tuple(sorted(present))))
    read = [c for c in columns if c in _needed_columns(config)]
    plan = _Plan(config=config, context=context, columns=tuple(read),
                 group_keys=tuple(group_keys), groups=tuple(groups), labels=tuple(labels),
                 streamed=tuple(sorted(streamed)), lam=float(wavelength_m(carrier)))
    provenance = _dataset_provenance(root, partitions)
    return plan, units, provenance


def _route_values(keys: pd.DataFrame, codes: dict[str, np.ndarray]) -> dict[int, Any]:
    """A `route` value (as stored) of each route code, for filters pushed to the reader."""
    if "route" not in keys.columns:
        return {}
    out: dict[int, Any] = {}
    for code, value in zip(codes["_route"].tolist(), keys["route"].tolist(), strict=True):
        out.setdefault(int(code), value)
    return out


def _needed_columns(config: AnalysisConfig) -> set[str]:
    return (set(REQUIRED) | set(_OPTIONAL_NUMERIC) | {c for _, c in LABEL_COLUMNS}
            | set(config.by) | {"campaign"})


def _dataset_provenance(root: Path, partitions: Sequence[Any]) -> dict[str, Any]:
    runs = []
    for part in partitions:
        prov = part.provenance
        runs.append({"campaign": part.campaign, "run": part.run,
                     "files": [str(f.relative_to(root)) for f in part.files],
                     "rows": prov.get("rows"), "package_version": prov.get("package_version"),
                     "source_journal": prov.get("source_journal"),
                     "chain": [{k: r.get(k) for k in ("uid", "sha256", "rows", "version")}
                               for r in prov.get("chain", [])]})
    run_ids = sorted({str(r["uid"]) for part in partitions
                      for r in part.provenance.get("chain", [])
                      or [{"uid": part.provenance.get("run_uid", part.run), "rows": 1}]
                      if r.get("rows")})
    return {"input": str(root), "dataset": runs, "run_ids": run_ids,
            "campaigns": sorted({p.campaign for p in partitions})}


# ---- tasks ---------------------------------------------------------------------------------------

def _read_unit(plan: _Plan, unit: _Unit) -> pd.DataFrame:
    """The unit's rows of the dataset, validated (as `read_dataset` would give them)."""
    from daq.store.dataset import read_rows
    from daq.store.table import validate_measurement_table

    frames = []
    for part in unit.parts:
        df = read_rows(part.files, plan.columns, campaign=part.campaign, run=part.run,
                       routes=part.routes)
        if not part.all_tracks:
            tracks = plan.context.codes(df, ())["_track"]
            df = df[np.isin(tracks, unit.tracks)]
        frames.append(df)
    df = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
    return validate_measurement_table(df.reset_index(drop=True), source="dataset task")


def _group_ids(plan: _Plan, frame: pd.DataFrame) -> np.ndarray:
    if not plan.group_keys:
        return np.full(len(frame), -1, dtype=np.int64)
    sizes = [len(plan.context.names[k]) for k in plan.group_keys]
    key = np.zeros(len(frame), dtype=np.int64)
    known = np.zeros(len(plan.groups), dtype=np.int64)
    for k, size in zip(plan.group_keys, sizes, strict=True):
        key = key * size + frame[k].to_numpy(dtype=np.int64)
    for i, values in enumerate(plan.groups):
        v = 0
        for code, size in zip(values, sizes, strict=True):
            v = v * size + int(code)
        known[i] = v
    order = np.argsort(known)
    pos = np.searchsorted(known[order], key)
    return order[np.minimum(pos, len(order) - 1)] if len(order) else np.full(len(frame), -1)


def thin_result(result: GroupResult, rows: int = GROUP_FIGURE_ROWS) -> GroupResult:
    """A result whose figure frame and residual arrays are a regular subsample of ≤ `rows`
    (copies: nothing of the full arrays is kept alive)."""
    step = max(1, -(-result.n_rows // rows))
    take = np.arange(0, len(result.frame), step)
    return replace(
        result,
        frame=result.frame.take(take).reset_index(drop=True).copy(deep=True),
        shadowing=tuple(replace(s, residual_db=s.residual_db[::step].copy())
                        for s in result.shadowing),
        antennas=tuple(replace(a, residual_db=a.residual_db[::step].copy())
                       for a in result.antennas),
    )


def _run_task(item: tuple[_Plan, _Task]) -> dict[str, Any]:
    """One pass over one task's rows (executed on a worker)."""
    plan, task = item
    df = _read_unit(plan, task.unit)
    prepared, data, _, names = prepare_table(df, plan.config, plan.context)
    del df
    out: dict[str, Any] = {"targets": {}}
    gid = _group_ids(plan, prepared)
    if task.step == 1:
        out["data"] = data
        out["routes"] = set(np.unique(prepared["_route"]).tolist())
        out["links"] = set(np.unique(prepared["_link"]).tolist())
        in_memory: dict[int, GroupResult] = {}
        for g in task.unit.groups:
            if g == POOLED:
                res = analyze_group(prepared, plan.config, plan.lam, {"pooled": "all"},
                                    names=names)
            else:
                res = analyze_group(prepared[gid == g].reset_index(drop=True), plan.config,
                                    plan.lam, plan.labels[g], names=names)
            in_memory[g] = thin_result(res, FIGURE_ROWS if g == POOLED else GROUP_FIGURE_ROWS)
        out["in_memory"] = in_memory
    for target in task.unit.streamed:
        mask = np.ones(len(prepared), bool) if target == POOLED else gid == target
        if not mask.any():
            continue
        frame = prepared if mask.all() else prepared[mask].reset_index(drop=True)
        rows = _Rows(frame, plan)
        if task.step == 1:
            out["targets"][target] = rows.pass1()
        elif task.step == 2:
            out["targets"][target] = rows.pass2(task.params[target])
        else:
            out["targets"][target] = rows.pass3(task.params[target])
    return out


class _Rows:
    """One streamed target's rows within a task (whole tracks, in track order)."""

    def __init__(self, frame: pd.DataFrame, plan: _Plan) -> None:
        self.frame = frame
        self.plan = plan
        self.config = plan.config
        self.d = frame["distance_m"].to_numpy()
        self.p = frame["power_db"].to_numpy()
        self.s = frame["route_s_m"].to_numpy()
        self.cens = frame["censored"].to_numpy()
        self.stream = frame["_track"].to_numpy()
        self.link = frame["_link"].to_numpy()
        # rows are grouped by track (the prepared frame's order)
        self.starts = np.flatnonzero(np.r_[True, self.stream[1:] != self.stream[:-1]]) \
            if self.stream.size else np.zeros(0, np.int64)
        self.tracks = self.stream[self.starts]
        self.sizes = np.diff(np.r_[self.starts, self.stream.size])
        self._locals: dict[float, LocalMean] | None = None

    @property
    def windows(self) -> list[float]:
        c = self.config
        return sorted(set(c.windows_lambda) | {c.xc_window_lambda, c.fading_window_lambda})

    def locals(self) -> dict[float, LocalMean]:
        if self._locals is None:
            with np.errstate(invalid="ignore"):
                linear = db_to_linear(self.p)
            self._locals = local_means(
                self.s, self.p, windows_lambda=self.windows, wavelength_m=self.plan.lam,
                groups=_chain_stream(self.frame, self.stream), censored=self.cens,
                min_samples=self.config.min_samples, linear=linear)
        return self._locals

    def per_track(self, mask: np.ndarray) -> np.ndarray:
        """Count of `mask` rows per track of this piece (aligned with self.tracks)."""
        return np.add.reduceat(mask.astype(np.int64), self.starts) if mask.size else \
            np.zeros(0, np.int64)

    def kept(self) -> np.ndarray:
        d, p = self.d, self.p
        return np.isfinite(d) & np.isfinite(p) & (d > 0) & (d >= self.config.d_min_m)

    def usable(self, lm: LocalMean) -> np.ndarray:
        d = self.d
        return np.isfinite(d) & np.isfinite(lm.mean_db) & (d > 0) & (d >= self.config.d_min_m)

    def _select(self, mask: np.ndarray, selection: dict[int, Any]) -> np.ndarray:
        """Row indices of the `mask` rows whose per-track rank is selected: `selection` maps a
        track to a (start, step) rule on the target-wide rank or to explicit local ranks."""
        out = []
        before = np.concatenate([[0], np.cumsum(mask)])  # mask rows before each row
        for t, a, n in zip(self.tracks.tolist(), self.starts.tolist(), self.sizes.tolist(),
                           strict=True):
            rule = selection.get(t)
            if rule is None:
                continue
            rows = np.flatnonzero(mask[a:a + n]) + a
            local = before[rows] - before[a]
            if isinstance(rule, tuple):
                offset, start, step = rule
                keep = ((local + offset - start) % step) == 0
                out.append(rows[keep])
            else:
                out.append(rows[np.asarray(rule, dtype=np.int64)])
        return np.concatenate(out) if out else np.zeros(0, np.int64)

    # -- pass 1
    def pass1(self) -> dict[str, Any]:
        c, f = self.config, self.frame
        d, p = self.d, self.p
        kept = self.kept()
        res: dict[str, Any] = {"n_rows": len(f), "links": set(np.unique(self.link).tolist()),
                               "tracks": self.tracks, "track_rows": self.sizes}
        res["pl"] = LineSums.of(d, p, self.link, d0_m=c.d0_m, d_min_m=c.d_min_m)
        if c.weights:
            with np.errstate(divide="ignore", invalid="ignore"):
                bins = distance_bins(np.where(d > 0, d, 1.0))
            res["pl_bins"] = LineSums.of(d, p, bins, d0_m=c.d0_m, d_min_m=c.d_min_m)
        if c.dual_slope:
            res["d_hist"] = _value_counts(_distance_keys(d[kept]))
        res["rx_x"] = (float(f["rx_x_m"].min()), float(f["rx_x_m"].max())) if len(f) else None
        tx = {}
        for link in res["links"]:
            sel = self.link == link
            tx[link] = (f["tx_x_m"].to_numpy()[sel].min(), f["tx_x_m"].to_numpy()[sel].max(),
                        f["tx_y_m"].to_numpy()[sel].min(), f["tx_y_m"].to_numpy()[sel].max())
        res["tx"] = tx
        locals_ = self.locals()
        shadow: dict[float, dict[str, Any]] = {}
        for w, lm in locals_.items():
            usable = self.usable(lm)
            values, counts = _value_counts(lm.n_window[np.isfinite(lm.mean_db)])
            positions = lm.n_positions if lm.n_positions is not None else lm.n_window
            p_values, p_counts = _value_counts(positions[np.isfinite(lm.mean_db)])
            shadow[w] = {"sums": LineSums.of(d, lm.mean_db, self.link, d0_m=c.d0_m,
                                             d_min_m=c.d_min_m),
                         "n_window": dict(zip(values.tolist(), counts.tolist(), strict=True)),
                         "n_positions": dict(zip(p_values.tolist(), p_counts.tolist(),
                                                 strict=True)),
                         "n_cens": int(np.count_nonzero(lm.n_censored[usable] > 0)),
                         "per_track": self.per_track(usable)}
        res["shadow"] = shadow
        # Gudmundson record: usable residuals at the Xc window
        lm_x = locals_[c.xc_window_lambda]
        x = f["rx_x_m"].to_numpy()
        y = f["rx_y_m"].to_numpy()
        ok = self.usable(lm_x) & np.isfinite(x) & np.isfinite(y) & np.isfinite(self.s)
        thin = np.zeros(len(f), bool)
        thin[np.flatnonzero(ok)] = thinned(self.s[ok], self.stream[ok], c.bin_m)
        s_lo = np.full(self.tracks.size, np.inf)
        s_hi = np.full(self.tracks.size, -np.inf)
        for i, (a, n) in enumerate(zip(self.starts.tolist(), self.sizes.tolist(), strict=True)):
            sel = ok[a:a + n]
            if sel.any():
                vals = self.s[a:a + n][sel]
                s_lo[i], s_hi[i] = vals.min(), vals.max()
        ext = {}
        for link in res["links"]:
            sel = ok & (self.link == link)
            if sel.any():
                ext[link] = (x[sel].min(), x[sel].max(), y[sel].min(), y[sel].max())
        res["gud"] = {"per_track": self.per_track(ok), "thin": self.per_track(thin),
                      "s_lo": s_lo, "s_hi": s_hi, "extent": ext}
        # fading
        lm_f = locals_[c.fading_window_lambda]
        pn, okf, sections = fading_inputs(f, lm_f, self.stream, c)
        found: list[tuple[int, int, FadingFit | None]] = []
        errors: dict[str, str] = {}
        small = 0
        n_sections = np.zeros(self.tracks.size, np.int64)
        for i, (a, n) in enumerate(zip(self.starts.tolist(), self.sizes.tolist(), strict=True)):
            sl = slice(a, a + n)
            track = int(self.tracks[i])
            fits, errs, sm = section_fits(pn[sl], okf[sl], sections[sl], self.s[sl],
                                          self.plan.lam, lm_f.window_lambda, c,
                                          label=partial(_track_section_label, track))
            small += sm
            codes_ok = sections[sl][okf[sl]]
            n_sections[i] = int(np.count_nonzero(np.diff(codes_ok)) + 1) if codes_ok.size else 0
            found.extend((int(self.tracks[i]), k, fit) for k, fit in fits)
            errors.update(errs)
        v = pn[okf]
        lr = np.log(np.sqrt(v))
        rr = np.sqrt(v) ** 2
        res["fading"] = {
            "sections": found, "errors": errors, "small": small, "n_sections": n_sections,
            "per_track": self.per_track(okf), "n": int(v.size),
            "sum_p": float(v.sum()), "sum_log_p": float(np.log(v).sum()),
            "sum_p2": float((v * v).sum()), "sum_rr": float(rr.sum()),
            "lr": _moments(lr), "p": _moments(v), "sum_lr": float(lr.sum()),
            "cells": independent_positions(self.s[okf], self.stream[okf], self.plan.lam / 2.0),
            "s_lo": np.minimum.reduceat(self.s, self.starts) if self.s.size else np.zeros(0),
            "s_hi": np.maximum.reduceat(self.s, self.starts) if self.s.size else np.zeros(0),
        }
        # antennas
        antenna = f["_antenna"].to_numpy()
        res["antennas"] = {int(a): LineSums.of(d[antenna == a], p[antenna == a],
                                               self.link[antenna == a], d0_m=c.d0_m,
                                               d_min_m=c.d_min_m)
                           for a in np.unique(antenna).tolist()}
        res["has_heading"] = "rx_heading_deg" in f.columns
        return res

    # -- pass 2
    def pass2(self, params: dict[str, Any]) -> dict[str, Any]:
        c, f = self.config, self.frame
        d, p = self.d, self.p
        locals_ = self.locals()
        out: dict[str, Any] = {"shadow": {}}
        devices = self.link if params["devices"] else None
        dd = np.where(d > 0, d, 1.0)
        for w, line in params["lines"].items():
            lm = locals_[w]
            usable = self.usable(lm)
            expected = line.predict_db(dd, devices)
            residual = np.where(usable, lm.mean_db - expected, np.nan)
            r = residual[usable]
            rows = self._select(usable, params["gof_shadow"][w])
            out["shadow"][w] = {"moments": _moments(r), "gof": residual[rows]}
        # figure rows
        fig_rows = self._select(np.ones(len(f), bool), params["figure"])
        figure = f.iloc[fig_rows].reset_index(drop=True)
        for w, lm in locals_.items():
            figure[f"local_mean_{w:g}_db"] = lm.mean_db[fig_rows]
        out["figure"] = (self.stream[fig_rows], fig_rows - self.starts[
            np.searchsorted(self.tracks, self.stream[fig_rows])], figure)
        fig_resid = {}
        for w, line in params["lines"].items():
            lm = locals_[w]
            usable = self.usable(lm)[fig_rows]
            exp = line.predict_db(dd[fig_rows], None if devices is None else devices[fig_rows])
            fig_resid[w] = np.where(usable, lm.mean_db[fig_rows] - exp, np.nan)
        out["figure_residual"] = fig_resid
        # antenna residuals on the figure rows
        antenna = f["_antenna"].to_numpy()
        ant = {}
        for a, fit in params["antenna_fits"].items():
            sel = fig_rows[antenna[fig_rows] == a]
            dk, pk = d[sel], p[sel]
            ok = np.isfinite(dk) & np.isfinite(pk) & (dk >= c.d_min_m) & (dk > 0)
            devk = None if devices is None else devices[sel][ok]
            ant[a] = pk[ok] - fit.predict_db(dk[ok], devk)
        out["antenna_residual"] = ant
        # Gudmundson subset
        gud = params.get("gud")
        if gud is not None:
            lm_x = locals_[c.xc_window_lambda]
            x = f["rx_x_m"].to_numpy()
            y = f["rx_y_m"].to_numpy()
            ok = self.usable(lm_x) & np.isfinite(x) & np.isfinite(y) & np.isfinite(self.s)
            line = params["lines"][c.xc_window_lambda]
            r = lm_x.mean_db - line.predict_db(dd, devices)
            if gud["mode"] == "thin":
                mask = np.zeros(len(f), bool)
                mask[np.flatnonzero(ok)] = thinned(self.s[ok], self.stream[ok], c.bin_m)
            else:
                mask = ok
            rows = self._select(mask, gud["selection"])
            out["gud"] = {"x": x[rows], "y": y[rows], "r": r[rows], "s": self.s[rows],
                          "track": self.stream[rows], "link": self.link[rows], "row": rows}
        pl = params.get("pl")
        if pl is not None and "rx_heading_deg" in f.columns:
            resid = p - pl.predict_db(dd, devices)
            out["heading"] = heading_bin_sums(f["rx_heading_deg"].to_numpy(), resid)
        if params.get("d_keys") is not None:
            kept = self.kept()
            dk = d[kept]
            sel = np.isin(_distance_keys(dk), params["d_keys"])
            out["d_values"] = dk[sel]
        fad = params.get("fading")
        if fad is not None:
            lm_f = locals_[c.fading_window_lambda]
            pn, okf, _ = fading_inputs(f, lm_f, self.stream, c)
            rows = self._select(okf, fad)
            out["fading_gof"] = np.sqrt(pn[rows])
        return out

    # -- pass 3
    def pass3(self, params: dict[str, Any]) -> dict[str, Any]:
        c, f = self.config, self.frame
        d, p = self.d, self.p
        out: dict[str, Any] = {}
        block_m = params["block_m"]
        k = np.floor(self.s / block_m).astype(np.int64)
        kept = self.kept()
        key_t, key_k = self.stream[kept], k[kept]
        x = log_distance(d[kept], c.d0_m)
        pk = p[kept]
        if params.get("pl"):
            out["pl_blocks"] = _block_sums(key_t, key_k, lambda b, n: line_block_sums(
                x, pk, b, n))
        antenna = f["_antenna"].to_numpy()[kept]
        if params.get("antennas"):
            ant = {}
            for a in params["antennas"]:
                sel = antenna == a
                xa, pa = log_distance(d[kept][sel], c.d0_m), pk[sel]
                ant[a] = _block_sums(key_t[sel], key_k[sel], partial(line_block_sums, xa, pa))
            out["antenna_blocks"] = ant
        if params.get("fading"):
            pn, okf, _ = fading_inputs(f, self.locals()[c.fading_window_lambda], self.stream, c)
            pf = pn[okf]
            out["fading_blocks"] = _block_sums(self.stream[okf], k[okf],
                                               lambda b, n: fading_block_sums(pf, b))
        if params.get("breaks") is not None:
            out["dual"] = dual_slope_sums(np.log10(d[kept]), pk, params["breaks"])
        if params.get("grid") is not None:
            grid = params["grid"]
            dk = d[kept]
            out["dual_blocks"] = _block_sums(
                key_t, key_k, lambda b, n: break_block_sums(dk, pk, b, n, grid))
        return out


def _moments(v: np.ndarray) -> np.ndarray:
    """[n, mean, M2] of a sample (mergeable)."""
    if v.size == 0:
        return np.zeros(3)
    m = float(v.mean())
    e = v - m
    return np.array([float(v.size), m, float(e @ e)])


def _merge3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if a[0] == 0:
        return b
    if b[0] == 0:
        return a
    n = a[0] + b[0]
    delta = b[1] - a[1]
    return np.array([n, a[1] + delta * b[0] / n, a[2] + b[2] + delta * delta * a[0] * b[0] / n])


def _block_sums(track: np.ndarray, k: np.ndarray, fn: Callable[[np.ndarray, int], Any]
                ) -> tuple[np.ndarray, Any]:
    """Sums per (track, block) of rows in route order (track, then block, non-decreasing):
    the keys of the blocks present (n × 2, sorted) and fn(block index per row, n)."""
    if track.size == 0:
        return np.zeros((0, 2), np.int64), None
    change = np.r_[True, (track[1:] != track[:-1]) | (k[1:] != k[:-1])]
    block = np.cumsum(change) - 1
    keys = np.column_stack([track[change], k[change]])
    return keys, fn(block, int(keys.shape[0]))


def _distance_keys(d: np.ndarray) -> np.ndarray:
    """The high 24 bits of each (positive) distance: ordered like the distances, 4096 keys per
    octave; the values behind a key are collected to find exact order statistics."""
    return np.ascontiguousarray(d, dtype=np.float64).view(np.uint64) >> np.uint64(40)


def _value_counts(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct integer values and their counts (bincount over a small range, else unique)."""
    if values.size == 0:
        return values[:0], np.zeros(0, np.int64)
    lo, hi = int(values.min()), int(values.max())
    if hi - lo < 10_000_000:
        counts = np.bincount((values - values.dtype.type(lo)).astype(np.int64),
                             minlength=hi - lo + 1)
        nz = np.flatnonzero(counts)
        return (nz + lo).astype(values.dtype), counts[nz]
    return np.unique(values, return_counts=True)


def _merge_blocks(pieces: list[tuple[np.ndarray, Any]]) -> tuple[np.ndarray, Any]:
    """Blocks of all tasks in route order ((track, k) sorted); a block lies in one task."""
    pieces = [p for p in pieces if p[0].shape[0]]
    if not pieces:
        return np.zeros((0, 2), np.int64), None
    keys = np.concatenate([p[0] for p in pieces])
    order = np.lexsort((keys[:, 1], keys[:, 0]))
    first = pieces[0][1]
    if isinstance(first, tuple):
        parts = tuple(np.concatenate([p[1][i] for p in pieces])[order]
                      for i in range(len(first)))
        return keys[order], parts
    return keys[order], np.concatenate([p[1] for p in pieces])[order]


# ---- the driver ----------------------------------------------------------------------------------

def _run_all(client: Any, plan: Any, tasks: list[_Task], description: str,
             progress: bool | None, consume: Callable[[dict[str, Any]], None]) -> None:
    """Run the tasks (with the plan, or a future of it on the cluster) on `client`, or here,
    handing each result to `consume`. On a cluster they go in rounds of a few tasks per
    worker, so that neither the workers nor this process hold more than a round's results."""
    if client is None:
        for t in tasks:
            consume(_run_task((plan, t)))
        return
    import uuid

    from daq.scale import map_tasks

    workers = max(1, len(client.scheduler_info().get("workers", {})))
    size = TASKS_PER_WORKER_ROUND * workers
    for first in range(0, len(tasks), size):
        chunk = tasks[first:first + size]
        for result in map_tasks(client, _run_task, [(plan, t) for t in chunk],
                                progress=progress, description=description,
                                key_prefix=f"analyze-dataset-{uuid.uuid4().hex[:8]}"):
            consume(result)


def analyze_dataset(
    root: str | Path,
    config: AnalysisConfig | None = None,
    *,
    client: Any = None,
    rows_per_task: int = ROWS_PER_TASK,
    progress: bool | None = None,
) -> AnalysisResult:
    """Every fit on a dataset directory, per group and pooled, out of core.

    With a `distributed.Client` the tasks run on its cluster (the workers must see `root` at
    the same path); without one, one after another in this process (same results, bounded
    memory, no parallelism).
    """
    # Groups are links (and `by`); antennas and channels are pooled, as `pool_chains` says.
    config = replace(config or AnalysisConfig(), pool_chains=True)
    plan, units, provenance = plan_dataset(root, config, rows_per_task=rows_per_task,
                                           client=client)
    shipped: Any = plan
    if client is not None:
        [shipped] = client.scatter([plan], broadcast=True)
    passes = "pass 1 of 3" if plan.streamed else "tasks"
    counts: dict[str, int] = defaultdict(int)
    routes: set[int] = set()
    links: set[int] = set()
    in_memory: dict[int, GroupResult] = {}
    streams = {t: _Stream(t, plan) for t in plan.streamed}
    sentinels: list[dict[str, Any]] = []

    def consume1(res: dict[str, Any]) -> None:
        sentinels.append(res["data"]["not_heard"])
        for key in ("n_rows_in", "n_duplicates_dropped", "n_bad_position_dropped",
                    "n_time_reversals", "n_censored", "n_lost", "n_rows"):
            counts[key] += int(res["data"][key])
        routes.update(res["routes"])
        links.update(res["links"])
        in_memory.update(res["in_memory"])
        for t, piece in res["targets"].items():
            streams[t].add1(piece)

    _run_all(client, shipped, [_Task(u, 1) for u in units], passes, progress, consume1)
    data: dict[str, Any] = {
        "n_rows_in": counts["n_rows_in"], "n_duplicates_dropped": counts["n_duplicates_dropped"],
        "n_bad_position_dropped": counts["n_bad_position_dropped"],
        "n_time_reversals": counts["n_time_reversals"],
        "carrier_mhz": plan.context.carrier_mhz, "wavelength_m": plan.lam,
        "sensitivity_dbm": None, "sensitivity_inferred": False,
        "not_heard": merge_not_heard(sentinels),
        "n_censored": counts["n_censored"], "n_lost": counts["n_lost"],
        "loss_model": config.loss_model, "n_rows": counts["n_rows"], "n_routes": len(routes),
        "n_links": len(links), "n_receive_chains": max(len(links), 1),
        "pooled_over_chains": len(links) > 1}
    if data["n_rows"] == 0:
        raise AnalysisError("measurement table is empty after cleaning: no fit can be made")
    warnings: list[str] = []
    if counts["n_bad_position_dropped"]:
        warnings.append(f"{counts['n_bad_position_dropped']} rows with NaN/inf time or position "
                        "dropped")
    if counts["n_duplicates_dropped"]:
        warnings.append(f"{counts['n_duplicates_dropped']} duplicate rows dropped")
    if counts["n_time_reversals"]:
        warnings.append(f"rows were not in time order ({counts['n_time_reversals']} steps back "
                        "in t_s): sorted by t_s")
    known = pd.DataFrame(columns=list(plan.context.columns))
    if not heights_known(known, config.tx_z_m, config.rx_z_m):
        warnings.append("antenna heights unknown (no tx_z_m/rx_z_m): planar distance used")
    if (sentinel_note := not_heard_warning(data["not_heard"])) is not None:
        warnings.append(sentinel_note)
    for st in streams.values():
        st.after1()

    def consume(step: int) -> Callable[[dict[str, Any]], None]:
        def take(res: dict[str, Any]) -> None:
            for t, piece in res["targets"].items():
                (streams[t].add2 if step == 2 else streams[t].add3)(piece)
        return take

    if streams:
        _run_all(client, shipped, [_Task(u, 2, {t: _trim(streams[t].params2, u)
                                                for t in u.streamed}) for u in units],
                 "pass 2 of 3", progress, consume(2))
        for st in streams.values():
            st.after2()
        _run_all(client, shipped, [_Task(u, 3, {t: streams[t].params3 for t in u.streamed})
                                   for u in units], "pass 3 of 3", progress, consume(3))
    results = dict(in_memory)
    for t, st in streams.items():
        label = {"pooled": "all"} if t == POOLED else plan.labels[t]
        results[t] = st.finish(label)
    pooled = results[POOLED]
    pooled = replace(pooled, warnings=tuple(warnings) + pooled.warnings)
    groups = tuple(results[g] for g in range(len(plan.groups)))
    etas = [g.path_loss.eta for g in groups if g.path_loss is not None]
    if len(etas) > 1:
        data["eta_by_group"] = {"min": float(np.min(etas)), "median": float(np.median(etas)),
                                "max": float(np.max(etas)), "n_groups": len(etas)}
    prov = dict(provenance)
    prov.setdefault("package_version", _version())
    prov["out_of_core"] = {"tasks": len(units), "rows_per_task": rows_per_task,
                           "streamed_groups": len([t for t in plan.streamed if t != POOLED]),
                           "pooled_streamed": POOLED in plan.streamed}
    return AnalysisResult(pooled=pooled, groups=groups, config=config, data=data,
                          provenance=prov)


def _trim(params: dict[str, Any], unit: _Unit) -> dict[str, Any]:
    """A target's pass parameters with the per-track selections cut to the unit's tracks."""
    tracks = set(unit.tracks)

    def cut(selection: Any) -> Any:
        return {t: v for t, v in selection.items() if t in tracks} if selection else selection

    out = dict(params)
    out["gof_shadow"] = {w: cut(sel) for w, sel in params["gof_shadow"].items()}
    out["figure"] = cut(params["figure"])
    out["fading"] = cut(params["fading"])
    if params.get("gud"):
        out["gud"] = {**params["gud"], "selection": cut(params["gud"]["selection"])}
    return out


class _Stream:
    """A streamed target: merges the tasks' pieces and makes the fits, as `analyze_group`."""

    def __init__(self, target: int, plan: _Plan) -> None:
        self.target = target
        self.plan = plan
        self.config = plan.config
        self.names = plan.context.names
        self.p1: list[dict[str, Any]] = []
        self.errors: dict[str, str] = {}
        self.warnings: list[str] = []
        self.params2: dict[str, Any] = {}
        self.params3: dict[str, Any] = {}
        self.p2: list[dict[str, Any]] = []
        self.p3: list[dict[str, Any]] = []

    def add1(self, piece: dict[str, Any]) -> None:
        self.p1.append(piece)

    # after pass 1: path loss, shadowing lines, plans of the subsets
    def after1(self) -> None:
        c = self.config
        p1 = self.p1
        self.n_rows = sum(p["n_rows"] for p in p1)
        self.links = set().union(*(p["links"] for p in p1))
        self.n_links = len(self.links)
        self.devices = self.n_links > 1
        self.device_names = self.names.get("_link")
        if self.devices:
            self.warnings.append(f"pooled over {self.n_links} links: one β per link, common η")
        track_list = np.concatenate([p["tracks"] for p in p1])
        order = np.argsort(track_list, kind="stable")
        self.tracks = track_list[order]
        self.order = order

        def per_track(get: Callable[[dict[str, Any]], np.ndarray]) -> np.ndarray:
            return np.concatenate([get(p) for p in p1])[order]

        self.per_track: Callable[[Callable[[dict[str, Any]], np.ndarray]], np.ndarray] = per_track
        pl_sums = _merge_all([p["pl_bins" if c.weights else "pl"] for p in p1])
        self.pl_sums = _merge_all([p["pl"] for p in p1])

        def path_loss() -> PathLossFit:
            return fit_path_loss_sums(
                pl_sums, d0_m=c.d0_m, d_min_m=c.d_min_m, min_decades=c.min_decades,
                weights=c.weights, per_device=self.devices and not c.weights,
                device_names=self.device_names)

        self.pl = _attempt(self.errors, "path_loss", path_loss)
        # dual slope: exact 10/90 % distance percentiles take pass 2
        self.dual_pending = False
        if c.dual_slope and self.devices:
            self.errors["dual_slope"] = (
                f"dual slope is fitted per link, not pooled over {self.n_links} links "
                "with different β (see groups)")
        elif c.dual_slope:
            n = self.pl_sums.n
            try:
                _check_spread_of(n, self.pl_sums.d_lo, self.pl_sums.d_hi, 6,
                                 "dual-slope path loss", self.pl_sums.n_excluded, c.d_min_m)
                hist: dict[int, int] = defaultdict(int)
                for p in p1:
                    for key, count in zip(*p["d_hist"], strict=True):
                        hist[int(key)] += int(count)
                self.d_ranks = _percentile_ranks(n, (10.0, 90.0))
                self.d_keys, self.d_key_first = _keys_for_ranks(hist, self.d_ranks)
                self.dual_pending = True
            except AnalysisError as exc:
                self.errors["dual_slope"] = str(exc)
        # local means and shadowing lines
        self.windows = sorted(set(c.windows_lambda) | {c.xc_window_lambda,
                                                        c.fading_window_lambda})
        self.lines: dict[float, PathLossFit] = {}
        self.shadow_parts: dict[float, dict[str, Any]] = {}
        self.sparse_fading: str | None = None
        self.skipped: dict[str, str] = {}  # windows too sparse: a warning, not a failed fit
        for w in self.windows:
            positions: dict[int, int] = defaultdict(int)
            for p in p1:
                for value, count in p["shadow"][w]["n_positions"].items():
                    positions[int(value)] += int(count)
            median_p = _window_counts(positions, c.min_samples)[0]
            window = (float(w), w * self.plan.lam)
            reason = sparse_window_of(median_p, *window, c, fading=False)
            if w == c.fading_window_lambda:
                self.sparse_fading = reason or sparse_window_of(median_p, *window, c, fading=True)
                if self.sparse_fading and self.sparse_fading != reason:
                    self.warnings.append(self.sparse_fading)
            if reason:
                self.warnings.append(reason)
                self.skipped[f"shadowing[{w:g}λ]"] = reason
            sums = _merge_all([p["shadow"][w]["sums"] for p in p1])
            nw: dict[int, int] = defaultdict(int)
            for p in p1:
                for value, count in p["shadow"][w]["n_window"].items():
                    nw[int(value)] += int(count)
            self.shadow_parts[w] = {"n_window": nw,
                                    "n_cens": sum(p["shadow"][w]["n_cens"] for p in p1),
                                    "per_track": per_track(partial(_shadow_per_track, w))}

            def line(w: float = w, sums: LineSums = sums) -> PathLossFit:
                try:
                    return fit_path_loss_sums(sums, d0_m=c.d0_m, d_min_m=c.d_min_m,
                                              min_decades=0.0, per_device=self.devices,
                                              device_names=self.device_names)
                except AnalysisError as exc:
                    raise AnalysisError(f"shadowing at {w:g}λ: {exc}") from exc

            fit = None if reason else _attempt(self.errors, f"shadowing[{w:g}λ]", line)
            if fit is not None:
                self.lines[w] = fit
        gof_shadow = {}
        self.gof_max = MAX_GOF_SAMPLES if self.target == POOLED else STREAMED_GROUP_GOF_SAMPLES
        for w in self.lines:
            counts = self.shadow_parts[w]["per_track"]
            gof_shadow[w] = _stride_selection(self.tracks, counts, seed=0, max_n=self.gof_max)
        # figure rows: every k-th row of the target
        track_rows = per_track(lambda p: p["track_rows"])
        keep = FIGURE_ROWS if self.target == POOLED else GROUP_FIGURE_ROWS
        step = max(1, -(-self.n_rows // keep))
        figure = _stride_selection(self.tracks, track_rows, step=step)
        # Gudmundson record and subset
        self.gud_plan = self._plan_gudmundson()
        # fading sums, gof
        self._fading_after1()
        antenna_fits: dict[int, PathLossFit] = {}
        self.antenna_sums: dict[int, LineSums] = {}
        for p in p1:
            for a, s in p["antennas"].items():
                self.antenna_sums[a] = self.antenna_sums[a].merge(s) \
                    if a in self.antenna_sums else s
        self.antenna_errors: dict[str, str] = {}
        antenna_names = self.names.get("_antenna", ("all",))
        if antenna_names == ("all",):
            antenna_names = ("unspecified",)
        self.antenna_names = antenna_names
        for a in sorted(self.antenna_sums):
            try:
                antenna_fits[a] = fit_path_loss_sums(
                    self.antenna_sums[a], d0_m=c.d0_m, d_min_m=c.d_min_m,
                    per_device=self.devices, device_names=self.device_names)
            except AnalysisError as exc:
                self.antenna_errors[f"antennas[{antenna_names[a]}]"] = str(exc)
        self.antenna_fits = antenna_fits
        self.params2 = {
            "devices": self.devices, "lines": dict(self.lines), "gof_shadow": gof_shadow,
            "figure": figure, "antenna_fits": antenna_fits, "pl": self.pl,
            "gud": self.gud_plan.get("params") if self.gud_plan else None,
            "d_keys": np.asarray(sorted(self.d_keys), dtype=np.uint64)
            if self.dual_pending else None,
            "fading": self.fading_gof,
        }
        self.has_heading = any(p["has_heading"] for p in p1)
        self.tx: defaultdict[Any, list[float]] = defaultdict(
            lambda: [np.inf, -np.inf, np.inf, -np.inf])
        for p in p1:
            for link, (a, b, cc, dd) in p["tx"].items():
                box = self.tx[link]
                box[0], box[1] = min(box[0], a), max(box[1], b)
                box[2], box[3] = min(box[2], cc), max(box[3], dd)

    def _plan_gudmundson(self) -> dict[str, Any] | None:
        c = self.config
        w = c.xc_window_lambda
        if w not in self.lines:
            reason = self.errors.get(f"shadowing[{w:g}λ]", "no shadowing fit")
            self.gud_error: str | None = f"gudmundson needs the {w:g}λ shadowing: {reason}"
            return None
        self.gud_error = None
        g = [p["gud"] for p in self.p1]
        n_ok = self.per_track(lambda p: p["gud"]["per_track"])
        n_total = int(n_ok.sum())
        if n_total < 10:
            self.gud_error = (f"gudmundson: only {n_total} usable shadowing residuals; need at "
                              "least 10")
            return None
        lo = self.per_track(lambda p: p["gud"]["s_lo"])
        hi = self.per_track(lambda p: p["gud"]["s_hi"])
        seen = hi >= lo
        route_length = float(np.sum(hi[seen] - lo[seen]))
        rx = [p["rx_x"] for p in self.p1 if p["rx_x"] is not None]
        span = max(b for _, b in rx) - min(a for a, _ in rx)
        gap = c.h_max_m or 3.0
        offset = span + 2.0 * gap + 10.0
        xs_lo, xs_hi, ys_lo, ys_hi = [], [], [], []
        boxes: dict[int, list[float]] = {}
        for piece in g:
            for link, (a, b, cc, dd) in piece["extent"].items():
                box = boxes.setdefault(link, [np.inf, -np.inf, np.inf, -np.inf])
                box[0], box[1] = min(box[0], a), max(box[1], b)
                box[2], box[3] = min(box[2], cc), max(box[3], dd)
        for link, (a, b, cc, dd) in boxes.items():
            shift = link * offset
            xs_lo.append(a + shift)
            xs_hi.append(b + shift)
            ys_lo.append(cc)
            ys_hi.append(dd)
        extent = float(math.hypot(max(xs_hi) - min(xs_lo), max(ys_hi) - min(ys_lo)))
        try:
            h_max = gudmundson_h_max(route_length, c.h_max_m, c.bin_m)
        except AnalysisError as exc:
            self.gud_error = str(exc)
            return None
        rng = np.random.default_rng(c.seed)
        note = None
        if n_total > GUD_MAX_SAMPLES:
            n_thin = self.per_track(lambda p: p["gud"]["thin"])
            ranges, note = choose_stretches(int(n_thin.sum()), GUD_MAX_SAMPLES, c.bin_m, h_max,
                                            rng)
            selection: dict[int, Any]
            if ranges is None:
                selection = {int(t): (0, 0, 1) for t in self.tracks}
            else:
                selection = _ranges_selection(self.tracks, n_thin, ranges)
            params = {"mode": "thin", "selection": selection}
        else:
            params = {"mode": "all", "selection": {int(t): (0, 0, 1) for t in self.tracks}}
        return {"params": params, "rng": rng, "n_total": n_total, "route_length": route_length,
                "extent": extent, "h_max": h_max, "note": note, "offset": offset}

    def _fading_after1(self) -> None:
        c = self.config
        f = [p["fading"] for p in self.p1]
        self.fading_n = sum(x["n"] for x in f)
        per_track_ok = self.per_track(lambda p: p["fading"]["per_track"])
        self.fading_gof = _stride_selection(self.tracks, per_track_ok, seed=c.seed,
                                            max_n=self.gof_max) if self.fading_n else None

    def add2(self, piece: dict[str, Any]) -> None:
        self.p2.append(piece)

    # after pass 2: shadowing, Xc, heading, percentiles
    def after2(self) -> None:
        c = self.config
        p2 = self.p2
        self.shadowing_all: dict[float, ShadowingFit] = {}
        # figure frame in target order
        parts = []
        for piece in p2:
            tracks, local, frame = piece["figure"]
            if len(frame):
                frame = frame.copy()
                frame["__t"] = tracks
                frame["__i"] = local
                for w, r in piece["figure_residual"].items():
                    frame[f"__r{w!r}"] = r
                parts.append(frame)
        if parts:
            figure = pd.concat(parts, ignore_index=True).sort_values(["__t", "__i"],
                                                                      kind="stable")
        else:
            figure = pd.DataFrame()
        self.figure = figure.reset_index(drop=True)
        for w, line in self.lines.items():
            moments = np.zeros(3)
            gof = []
            for piece in p2:
                part = piece["shadow"][w]
                moments = _merge3(moments, part["moments"])
                gof.append(part["gof"])
            n, mu, m2 = int(moments[0]), float(moments[1]), float(moments[2])
            s_ml = math.sqrt(m2 / n) if n else math.nan
            loglik = _normal_loglik_from(n, m2, s_ml)
            nw = self.shadow_parts[w]["n_window"]
            median_n, min_n, below = _window_counts(nw, c.min_samples)
            resid = self.figure[f"__r{w!r}"].to_numpy() if len(self.figure) else np.zeros(0)
            sh = _attempt(self.errors, f"shadowing[{w:g}λ]", partial(
                shadowing_from_parts, float(w), w * self.plan.lam, line, n=n, mu=mu, s_ml=s_ml,
                loglik=loglik, r_gof=np.concatenate(gof), median_n=median_n, min_n=min_n,
                below=below, min_samples=c.min_samples,
                n_censored_windows=self.shadow_parts[w]["n_cens"], residual=resid))
            if sh is not None:
                self.shadowing_all[w] = sh
        # Gudmundson
        gud: GudmundsonFit | None = None
        if self.gud_plan is None:
            self.errors["gudmundson"] = self.gud_error or "gudmundson failed"
        else:
            gp = self.gud_plan
            sub = [piece["gud"] for piece in p2 if "gud" in piece]
            cat = {k: np.concatenate([s[k] for s in sub]) for k in ("x", "y", "r", "s", "track",
                                                                    "link", "row")}
            order = np.lexsort((cat["row"], cat["track"]))
            cat = {k: v[order] for k, v in cat.items()}
            x = cat["x"] + cat["link"] * gp["offset"]

            def gudmundson() -> GudmundsonFit:
                return fit_gudmundson_subset(
                    x, cat["y"], cat["r"], cat["s"], cat["track"], rng=gp["rng"],
                    n_total=gp["n_total"], route_length_m=gp["route_length"],
                    extent_m=gp["extent"], h_max_m=gp["h_max"], subset_note=gp["note"],
                    along_route=True, bin_m=c.bin_m, min_pairs=c.min_pairs, rho_min=c.rho_min,
                    window_m=c.xc_window_lambda * self.plan.lam, n_boot=c.xc_boot)

            if c.xc_window_lambda not in self.shadowing_all:
                key = f"shadowing[{c.xc_window_lambda:g}λ]"
                reason = self.errors.get(key) or self.skipped.get(key, "no shadowing fit")
                self.errors["gudmundson"] = (f"gudmundson needs the {c.xc_window_lambda:g}λ "
                                             f"shadowing: {reason}")
            else:
                gud = _attempt(self.errors, "gudmundson", gudmundson)
        if gud is not None:
            moved = max((float(math.hypot(b - a, dd - cc)) for a, b, cc, dd in self.tx.values()),
                        default=0.0)
            if moved > 0.1:
                gud = replace(gud, warnings=gud.warnings + (
                    f"the transmitter moves by up to {moved:.2g} m within a link: Xc assumes a "
                    "fixed TX, so pairs mix different shadowing fields",))
        self.gud = gud
        if self.pl is not None and self.has_heading:
            n_b = sum(piece["heading"][0] for piece in p2 if "heading" in piece)
            s_b = sum(piece["heading"][1] for piece in p2 if "heading" in piece)
            spread = heading_spread_from_bins(np.asarray(n_b), np.asarray(s_b))
            if spread is not None and spread > HEADING_SPREAD_WARN_DB:
                self.warnings.append(
                    f"received power depends on heading: mean residuals of 45° heading bins "
                    f"spread {spread:.1f} dB; fit per heading bin or with the antenna pattern")
        shadowing = [self.shadowing_all[w] for w in self.windows
                     if w in self.shadowing_all and w in c.windows_lambda]
        if gud is not None:
            shadowing = [replace(sh, warnings=sh.warnings + (
                f"Xc/W = {gud.xc_m / sh.window_m:.2f}",)) for sh in shadowing]
        self.shadowing = shadowing
        self.block_m = c.block_m or (max(5.0 * gud.xc_m, 2.0) if gud is not None else 2.0)
        # exact distance percentiles
        self.breaks = self.grid = None
        if self.dual_pending:
            values = np.sort(np.concatenate([piece["d_values"] for piece in p2]))
            lo, hi = _percentiles_from(values, self.d_ranks, self.d_key_first)
            name = "dual-slope path loss"
            if hi <= lo * 1.01:
                self.errors["dual_slope"] = (f"{name}: 10–90 % distance range {lo:.3g}–{hi:.3g} "
                                             "m is too narrow")
                self.dual_pending = False
            else:
                self.breaks = np.geomspace(lo, hi, 80)
                if c.n_boot > 0:
                    self.grid = np.geomspace(lo, hi, 40)
        # fading
        self._fading_after2(p2)
        self.params3 = {"block_m": self.block_m, "pl": self.pl is not None and c.n_boot > 0,
                        "antennas": sorted(self.antenna_fits) if c.n_boot > 0 else [],
                        "breaks": self.breaks, "grid": self.grid,
                        "fading": self.fading_all is not None and c.n_boot > 0}

    def _fading_after2(self, p2: list[dict[str, Any]]) -> None:
        c = self.config
        if self.sparse_fading:
            self.fading, self.fading_all = [], None
            return
        lam = self.plan.lam
        half = lam / 2.0
        f1 = [p["fading"] for p in self.p1]
        n_sections = self.per_track(lambda p: p["fading"]["n_sections"])
        offset = dict(zip(self.tracks.tolist(), (np.cumsum(n_sections) - n_sections).tolist(),
                          strict=True))

        def relabel(text: str) -> str:
            return _SECTION_TOKEN.sub(
                lambda m: str(offset[int(m.group(1))] + int(m.group(2))), text)

        fits: list[tuple[int, FadingFit]] = []
        small = 0
        for piece in f1:
            small += piece["small"]
            for track, k, fit in piece["sections"]:
                if fit is not None:
                    fits.append((offset[track] + k, replace(fit, section=relabel(fit.section))))
            for key, message in piece["errors"].items():
                self.errors[relabel(key)] = relabel(message)
        fits.sort(key=lambda item: item[0])
        self.fading = [fit for _, fit in fits]
        if small:
            self.warnings.append(f"{small} stationary sections shorter than "
                                 f"{c.min_section_samples} samples were not fitted")
        n_ok = self.fading_n
        if not self.fading and n_ok:
            self.errors.setdefault("fading", f"no stationary section holds "
                                   f"{c.min_section_samples} samples")
        lo = self.per_track(lambda p: p["fading"]["s_lo"])
        hi = self.per_track(lambda p: p["fading"]["s_hi"])
        seen = hi >= lo
        route_length = float(np.sum(hi[seen] - lo[seen]))
        n_boot = c.gof_boot if n_ok <= c.gof_boot_max_n else 0
        lr = np.zeros(3)
        pm = np.zeros(3)
        for x in f1:
            lr = _merge3(lr, x["lr"])
            pm = _merge3(pm, x["p"])
        sums = {k: sum(x[k] for x in f1) for k in ("sum_p", "sum_log_p", "sum_p2", "sum_rr",
                                                   "sum_lr")}
        gof = [piece["fading_gof"] for piece in p2 if "fading_gof" in piece]

        def fading_all() -> FadingFit:
            name = "fading (all)"
            n = n_ok
            if n < 5:
                raise AnalysisError(f"{name}: only {n} finite samples; need at least 5")
            delta = math.log(sums["sum_p"] / n) - sums["sum_log_p"] / n
            if not delta > 0:
                raise AnalysisError(f"{name}: all {n} power samples are equal; fading cannot "
                                    "be fitted")
            m = _gamma_shape_scalar(delta)
            omega = sums["sum_p"] / n
            mu, s = float(lr[1]), math.sqrt(lr[2] / n)
            from scipy import special

            ll_n = float(n * (math.log(2.0) + m * math.log(m) - float(special.gammaln(m))
                              - m * math.log(omega)) + (2 * m - 1) * sums["sum_lr"]
                         - m * sums["sum_rr"] / omega)
            ll_l = float(-sums["sum_lr"] - n * math.log(s) - n * 0.5 * math.log(2 * math.pi)
                         - lr[2] / (2 * s * s))
            mu2, mu4 = sums["sum_p"] / n, sums["sum_p2"] / n
            disc = 2.0 * mu2 * mu2 - mu4
            if disc <= 0:
                k_rice, clipped = 0.0, True
            else:
                root = math.sqrt(disc)
                k_rice, clipped = root / (mu2 - root), False
            var = pm[2] / n
            m_inv = float(pm[1]) ** 2 / var if var > 0 else math.inf
            return fading_from_parts(
                section="all", n=n, n_eff=max(min(route_length / half,
                                                  float(sum(x["cells"] for x in f1))), 1.0),
                window_lambda=c.fading_window_lambda, delta=delta, m=m, omega=omega, mu=mu, s=s,
                loglik_nakagami=ll_n, loglik_lognormal=ll_l, r_gof=np.concatenate(gof),
                k_rice=k_rice, k_clipped=clipped, m_inv=m_inv, n_boot=n_boot, seed=c.seed)

        self.fading_all = _attempt(self.errors, "fading_all", fading_all)
        if self.fading_all is not None and n_boot == 0 and c.gof_boot > 0:
            self.warnings.append(f"no bootstrap p-value: {n_ok} samples > {c.gof_boot_max_n}")

    def add3(self, piece: dict[str, Any]) -> None:
        self.p3.append(piece)

    def finish(self, label: dict[str, str]) -> GroupResult:
        c = self.config
        p3 = self.p3
        pl = self.pl
        dual: DualSlopeFit | None = None
        breaks = self.breaks
        if self.dual_pending and breaks is not None:
            sums: Any = sum(piece["dual"] for piece in p3 if "dual" in piece)
            n = self.pl_sums.n
            single = fit_path_loss_sums(self.pl_sums, d0_m=1.0, d_min_m=0.0)
            rss_single = single.sigma_db**2 * (n - 2)
            dual = _attempt(self.errors, "dual_slope",
                            partial(fit_dual_slope_sums, sums, breaks, n, rss_single))
            if dual is not None:
                dual = reselect_dual(dual, self.gud,
                                     self.pl.sigma_db if self.pl is not None else None,
                                     self.errors.get("gudmundson"))
        grid = self.grid
        if dual is not None and dual.selected and c.n_boot > 0 and grid is not None:
            keys, (stats_b, stats_h) = _merge_blocks([piece["dual_blocks"] for piece in p3
                                                      if "dual_blocks" in piece])
            dual = _attempt(self.errors, "dual_slope.ci", partial(
                bootstrap_break_ci_sums, dual, stats_b, stats_h, grid, n_boot=min(c.n_boot, 200),
                seed=c.seed)) or dual
        if pl is not None and c.n_boot > 0:
            keys, stats = _merge_blocks([piece["pl_blocks"] for piece in p3
                                         if "pl_blocks" in piece])
            block_dev = self._block_devices(keys) if pl.beta_by_device_db else None
            pl = _attempt(self.errors, "path_loss.ci", partial(
                bootstrap_path_loss_sums, pl, stats if stats is not None else np.zeros((0, 6)),
                block_dev, block_m=self.block_m, n_boot=c.n_boot, seed=c.seed)) or pl
        antennas: list[AntennaFit] = []
        errors = dict(self.antenna_errors)
        for a in sorted(self.antenna_sums):
            fit = self.antenna_fits.get(a)
            if fit is None:
                continue
            label_a = self.antenna_names[a]
            if c.n_boot > 0:
                keys, stats = _merge_blocks([piece["antenna_blocks"][a] for piece in p3
                                             if a in piece.get("antenna_blocks", {})])
                block_dev = self._block_devices(keys) if fit.beta_by_device_db else None
                try:
                    fit = bootstrap_path_loss_sums(
                        fit, stats if stats is not None else np.zeros((0, 6)), block_dev,
                        block_m=self.block_m, n_boot=c.n_boot, seed=c.seed)
                except AnalysisError as exc:
                    errors[f"antennas[{label_a}]"] = str(exc)
                    continue
            resid = np.concatenate([np.zeros(0)] + [piece["antenna_residual"].get(a, np.zeros(0))
                                                    for piece in self.p2])
            antennas.append(AntennaFit(
                antenna=str(label_a), n=fit.n, sigma_db=fit.sigma_db, beta_db=fit.beta_db,
                eta=fit.eta, sigma_ci_db=fit.ci.get("sigma_db"), ci_method=fit.ci_method,
                warnings=fit.warnings, residual_db=resid))
        self.errors.update(errors)
        frame = self.figure.drop(columns=[c for c in self.figure.columns if c.startswith("__")]) \
            if len(self.figure) else pd.DataFrame()
        return GroupResult(
            label=label, n_rows=int(self.n_rows), path_loss=pl, dual_slope=dual,
            shadowing=tuple(self.shadowing), gudmundson=self.gud, fading=tuple(self.fading),
            fading_all=correct_fading(self.fading_all,
                                      self.shadowing_all.get(c.fading_window_lambda), self.gud,
                                      c, self._fading_blocks(), self.block_m),
            antennas=tuple(antennas), errors=dict(self.errors),
            warnings=tuple(self.warnings), wavelength_m=self.plan.lam, frame=frame,
            names=dict(self.names))

    def _fading_blocks(self) -> np.ndarray | None:
        pieces = [piece["fading_blocks"] for piece in self.p3 if "fading_blocks" in piece]
        if not pieces:
            return None
        _, stats = _merge_blocks(pieces)
        return stats

    def _block_devices(self, keys: np.ndarray) -> np.ndarray:
        links = np.array([link for _, link, _ in self.plan.context.tracks], dtype=np.int64)
        return links[keys[:, 0]] if keys.shape[0] else np.zeros(0, np.int64)


def _merge_all(sums: list[LineSums]) -> LineSums:
    out = LineSums()
    for s in sums:
        out = out.merge(s)
    return out


def _normal_loglik_from(n: int, m2: float, s_ml: float) -> float:
    if not s_ml > 0:
        return math.nan
    return float(-0.5 * (m2 / (s_ml * s_ml)) - n * (math.log(s_ml) + 0.5 * math.log(2 * math.pi)))


def _window_counts(counts: dict[int, int], min_samples: int) -> tuple[float, int, float]:
    """Median and minimum N_W and the fraction below `min_samples`, from N_W value counts."""
    items = sorted(counts.items())
    total = sum(n for _, n in items)
    if not total:
        return math.nan, 0, math.nan
    lo_rank, hi_rank = (total - 1) // 2, total // 2
    lo_v = hi_v = None
    seen = 0
    for value, n in items:
        if lo_v is None and lo_rank < seen + n:
            lo_v = value
        if hi_v is None and hi_rank < seen + n:
            hi_v = value
        seen += n
    below = sum(n for v, n in items if v < min_samples) / total
    return float(np.median([lo_v, hi_v])), int(items[0][0]), float(below)


def _stride_selection(tracks: np.ndarray, counts: np.ndarray, *, seed: int | None = None,
                      step: int | None = None,
                      max_n: int = MAX_GOF_SAMPLES) -> dict[int, tuple[int, int, int]]:
    """Per track, the rule (offset, start, step) picking every `step`-th of the target's rows
    counted in `counts` (per track, in track order): `gof_sample`'s choice (all rows up to
    `max_n`) when `step` is not given, else every `step`-th row from the first."""
    total = int(counts.sum())
    if step is None:
        if total <= max_n:
            step, start = 1, 0
        else:
            step = -(-total // max_n)
            start = int(np.random.default_rng(seed).integers(0, step))
    else:
        start = 0
    offsets = np.cumsum(counts) - counts
    return {int(t): (int(o), start, step) for t, o in zip(tracks.tolist(), offsets.tolist(),
                                                           strict=True)}


def _ranges_selection(tracks: np.ndarray, counts: np.ndarray,
                      ranges: list[tuple[int, int]]) -> dict[int, np.ndarray]:
    """Per track, the local ranks (among its counted rows) that fall in the global ranges."""
    offsets = np.cumsum(counts) - counts
    out: dict[int, list[np.ndarray]] = defaultdict(list)
    for a, b in ranges:
        first = int(np.searchsorted(offsets, a, side="right")) - 1
        for i in range(max(first, 0), len(tracks)):
            lo, hi = int(offsets[i]), int(offsets[i] + counts[i])
            if lo >= b:
                break
            start, stop = max(a, lo), min(b, hi)
            if start < stop:
                out[int(tracks[i])].append(np.arange(start - lo, stop - lo))
    return {t: np.concatenate(v) for t, v in out.items()}


def _percentile_ranks(n: int, qs: Sequence[float]) -> list[tuple[int, int, float]]:
    """For np.percentile (linear): per q the two order statistics and the weight of the upper."""
    out = []
    for q in qs:
        pos = q / 100.0 * (n - 1)
        lo = int(math.floor(pos))
        out.append((lo, min(lo + 1, n - 1), pos - lo))
    return out


def _keys_for_ranks(hist: dict[int, int], ranks: list[tuple[int, int, float]]
                    ) -> tuple[set[int], dict[int, int]]:
    """The high-bit keys (sorted order of the floats) holding the wanted order statistics, and
    the rank of the first value of each such key."""
    keys = sorted(hist)
    want = {r for lo, hi, _ in ranks for r in (lo, hi)}
    chosen: set[int] = set()
    first: dict[int, int] = {}
    seen = 0
    for key in keys:
        n = hist[key]
        if any(seen <= r < seen + n for r in want):
            chosen.add(key)
            first[key] = seen
        seen += n
    return chosen, first


def _percentiles_from(values: np.ndarray, ranks: list[tuple[int, int, float]],
                      first: dict[int, int]) -> tuple[float, ...]:
    """Exact np.percentile values from the sorted values of the chosen keys."""
    keys = _distance_keys(values)
    out = []

    def at(rank: int) -> float:
        for key, start in first.items():
            sel = values[keys == np.uint64(key)]
            if start <= rank < start + sel.size:
                return float(np.sort(sel)[rank - start])
        raise AnalysisError("distance percentile: the order statistic was not collected")

    for lo, hi, frac in ranks:
        a, b = at(lo), at(hi)
        out.append(float(a + (b - a) * frac) if frac else a)
    return tuple(out)
