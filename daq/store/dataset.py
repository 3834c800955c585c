"""Measurement datasets: many runs' tables in one hive-partitioned Parquet directory.

Layout: `DIR/campaign=<name>/run=<uid>/part-NNNNN.parquet`, one partition per exported run (the
last run of a resume chain, holding the rows of the whole chain). Files hold the columns of
`daq export` (the partition keys `campaign` and `run` live in the paths); their schema metadata
(`daq.store.table.METADATA_KEY`) holds the units per column and the provenance: run uid,
campaign, package version, source journal, the resume chain with each journal's SHA-256.

Export streams the journal (bounded memory, row groups of `BATCH_ROWS`) into a hidden sibling
directory, then swaps it in: re-exporting a run replaces its partition, and exporting a run that
resumes others removes their partitions (their rows are in the new one), so no row appears twice.
Readers (pyarrow, dask) skip the hidden directories. One exporter at a time per dataset.
"""

from __future__ import annotations

import shutil
import uuid
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote, unquote

import numpy as np
import pandas as pd

from daq.errors import DataError
from daq.store.export import BATCH_ROWS, campaign_name, iter_table_batches, scan_table, table_schema
from daq.store.table import (
    TableWriter,
    table_metadata,
    validate_measurement_table,
)

PARTITION_KEYS = ("campaign", "run")
ROWS_PER_FILE = 1_000_000  # a new part file after this many rows
SCHEMA_VERSION = 1


class DatasetError(DataError, ValueError):
    """A dataset directory is malformed, or an export would duplicate rows."""


@dataclass(frozen=True)
class Partition:
    """One run's partition of a dataset."""

    campaign: str
    run: str
    path: Path
    files: tuple[Path, ...]
    metadata: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def provenance(self) -> dict[str, Any]:
        return dict(self.metadata.get("provenance", {}))

    @property
    def chain_uids(self) -> list[str]:
        return [str(r["uid"]) for r in self.provenance.get("chain", [])] or [self.run]


def _segment(key: str, value: str) -> str:
    return f"{key}={quote(value, safe='')}"


def partition_path(root: str | Path, campaign: str, run: str) -> Path:
    """Where the partition of `run` (of `campaign`) lives under dataset `root`."""
    return Path(root) / _segment("campaign", campaign) / _segment("run", run)


def _value(segment: str, key: str) -> str | None:
    prefix = f"{key}="
    return unquote(segment[len(prefix):]) if segment.startswith(prefix) else None


def is_dataset(path: str | Path) -> bool:
    """True for a directory holding `campaign=*/run=*` partitions."""
    path = Path(path)
    return path.is_dir() and any(path.glob("campaign=*/run=*/*.parquet"))


def list_partitions(root: str | Path, *, with_metadata: bool = True) -> list[Partition]:
    """The partitions of a dataset, sorted by campaign and run (hidden directories skipped)."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: no such dataset directory")
    out = []
    for campaign_dir in sorted(root.glob("campaign=*")):
        campaign = _value(campaign_dir.name, "campaign")
        if campaign is None or not campaign_dir.is_dir():
            continue
        for run_dir in sorted(campaign_dir.glob("run=*")):
            run = _value(run_dir.name, "run")
            files = tuple(sorted(run_dir.glob("*.parquet")))
            if run is None or not files:
                continue
            meta = table_metadata(files[0]) if with_metadata else {}
            out.append(Partition(campaign, run, run_dir, files, meta))
    return out


@dataclass(frozen=True)
class DatasetExport:
    """What `export_dataset` (or a `PartitionWriter`) wrote."""

    path: Path
    campaign: str
    run: str
    rows: int
    files: int
    replaced: tuple[str, ...]  # runs whose partitions were removed (re-export, resumed runs)


class PartitionWriter:
    """Write one run's partition batch by batch into a hidden directory; `close` swaps it in,
    replacing the partitions of `replaces` (and of `run` itself). A writer left by an exception
    (`abort`, or leaving the `with` block by one) leaves the dataset as it was.

    `schema` is the Arrow schema of every batch (e.g. `pa.Schema.from_pandas` of a validated
    table); `units` per column; `provenance` goes into every file's metadata.
    """

    def __init__(self, root: str | Path, campaign: str, run: str, schema: Any, *,
                 units: dict[str, str], provenance: dict[str, Any],
                 replaces: Sequence[str] = (), rows_per_file: int = ROWS_PER_FILE) -> None:
        self.root = Path(root)
        self.campaign, self.run = campaign, run
        self.schema, self.units, self.provenance = schema, dict(units), dict(provenance)
        self.rows_per_file = rows_per_file
        self.root.mkdir(parents=True, exist_ok=True)
        replaced = {run, *replaces}
        self._superseded = [p for p in list_partitions(self.root, with_metadata=False)
                            if p.run in replaced]
        self.target = partition_path(self.root, campaign, run)
        self.target.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.target.parent / f".{self.target.name}.tmp-{uuid.uuid4().hex[:8]}"
        self._tmp.mkdir()
        self._writer: TableWriter | None = None
        self._in_file = 0
        self.files = 0
        self.rows = 0

    def write(self, batch: pd.DataFrame) -> None:
        """Append a validated batch (one row group)."""
        if self._writer is None or self._in_file >= self.rows_per_file:
            if self._writer is not None:
                self._writer.close()
            self._writer = TableWriter(self._tmp / f"part-{self.files:05d}.parquet", self.schema,
                                       units=self.units,
                                       metadata={"provenance": self.provenance})
            self.files += 1
            self._in_file = 0
        self._writer.write(batch)
        self._in_file += len(batch)
        self.rows += len(batch)

    def close(self) -> DatasetExport:
        """Finish the files and swap the partition in."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        old = []
        for part in self._superseded:
            moved = part.path.parent / f".{part.path.name}.old-{uuid.uuid4().hex[:8]}"
            part.path.rename(moved)
            old.append(moved)
        self._tmp.rename(self.target)
        for moved in old:
            shutil.rmtree(moved, ignore_errors=True)
        return DatasetExport(path=self.target, campaign=self.campaign, run=self.run,
                             rows=self.rows, files=self.files,
                             replaced=tuple(p.run for p in self._superseded))

    def abort(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self) -> PartitionWriter:
        return self

    def __exit__(self, kind: object, *exc: object) -> None:
        if kind is not None:
            self.abort()


def export_dataset(run: str | Path, root: str | Path, *, batch_rows: int = BATCH_ROWS,
                   rows_per_file: int = ROWS_PER_FILE) -> DatasetExport:
    """Append the measurement table of `run` (with its resume chain) to the dataset at `root`.

    The rows and columns are those of `daq export`; the journal is streamed in bounded memory.
    """
    from daq import __version__

    root = Path(root)
    scan = scan_table(run)
    head = scan.journals[-1]
    campaign = campaign_name(head.start)
    uid = head.uid
    chain = scan.chain()
    chain_uids = [r["uid"] for r in chain]
    if root.exists():
        for part in list_partitions(root):
            if part.run != uid and uid in part.chain_uids:
                raise DatasetError(
                    f"run {uid} is already in {root} as part of run {part.run}'s partition "
                    f"(that run resumes it); export {part.run} again instead"
                )
    provenance = {
        "run_uid": uid,
        "campaign": campaign,
        "package_version": __version__,
        "source_journal": str(head.path.resolve()),
        "resumes": chain_uids[:-1],
        "chain": chain,
        "rows": scan.n_rows,
        "schema_version": SCHEMA_VERSION,
    }
    writer = PartitionWriter(root, campaign, uid, table_schema(scan), units=scan.units,
                             provenance=provenance, replaces=chain_uids,
                             rows_per_file=rows_per_file)
    with writer:
        for batch in iter_table_batches(run, batch_rows=batch_rows, scan=scan):
            writer.write(batch)
        return writer.close()


def write_partition(root: str | Path, campaign: str, run: str, table: pd.DataFrame, *,
                    provenance: dict[str, Any] | None = None,
                    batch_rows: int = BATCH_ROWS) -> DatasetExport:
    """Add a measurement table from elsewhere (validated here) as the partition of `run`."""
    import pyarrow as pa

    from daq import __version__
    from daq.store.table import column_units

    df = validate_measurement_table(table.drop(columns=[c for c in PARTITION_KEYS
                                                        if c in table.columns]),
                                    source=f"{campaign}/{run}")
    schema = pa.Schema.from_pandas(df.iloc[:0], preserve_index=False)
    prov = {"run_uid": run, "campaign": campaign, "package_version": __version__,
            "rows": len(df), "schema_version": SCHEMA_VERSION, **(provenance or {})}
    writer = PartitionWriter(root, campaign, run, schema, units=column_units(list(df.columns)),
                             provenance=prov)
    with writer:
        for start in range(0, max(len(df), 1), batch_rows):
            writer.write(df.iloc[start:start + batch_rows])
        return writer.close()


def dataset_schema(root: str | Path, partitions: Sequence[Partition] | None = None) -> Any:
    """The Arrow schema of all partitions together (file columns, then `campaign`, `run`)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = list_partitions(root, with_metadata=False) if partitions is None else partitions
    if not parts:
        raise DatasetError(f"{root}: no partitions (campaign=*/run=*/*.parquet)")
    schemas = []
    seen: set[Any] = set()
    for part in parts:
        for path in part.files:
            schema = pq.read_schema(path).remove_metadata()
            key = schema.to_string()
            if key not in seen:
                seen.add(key)
                schemas.append(schema)
    try:
        unified = pa.unify_schemas(schemas, promote_options="permissive")
    except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise DatasetError(f"{root}: partitions disagree on column types: {exc}") from exc
    fields = [f for f in unified if f.name not in PARTITION_KEYS]
    return pa.schema(fields + [pa.field(k, pa.string()) for k in PARTITION_KEYS])


def hive_partitioning() -> Any:
    """The dataset's partitioning for pyarrow and dask: string keys, URI-decoded values."""
    import pyarrow as pa
    import pyarrow.dataset as ds

    return ds.partitioning(pa.schema([(k, pa.string()) for k in PARTITION_KEYS]), flavor="hive")


def read_dataset(root: str | Path, *, columns: Sequence[str] | None = None,
                 validate: bool = True) -> pd.DataFrame:
    """All rows of a dataset as one measurement table (campaign, run columns included), in
    partition order. For data that fit in memory; `daq analyze DATASET` reads out of core."""
    import pyarrow.dataset as ds

    parts = list_partitions(root, with_metadata=False)
    schema = dataset_schema(root, parts)
    files = [str(f) for part in parts for f in part.files]
    dataset = ds.dataset(files, format="parquet", partitioning=hive_partitioning(),
                         partition_base_dir=str(root), schema=schema)
    table = dataset.to_table(columns=list(columns) if columns is not None else None)
    df = table.to_pandas()
    return validate_measurement_table(df, source=str(root)) if validate else df


def label_counts(root: str | Path, columns: Sequence[str], *,
                 partitions: Sequence[Partition] | None = None, count_column: str | None = None,
                 client: Any = None) -> tuple[pd.DataFrame, pd.Series]:
    """Rows per distinct combination of `columns` (those the dataset has; missing values kept
    as a value of their own), and the value counts of `count_column`, reading only those
    columns with dask.dataframe: on `client`'s cluster, or here when None. A tree reduction:
    the results are small."""
    import dask.dataframe as dd
    from dask.base import compute

    parts = list_partitions(root, with_metadata=False) if partitions is None else partitions
    schema = dataset_schema(root, parts)
    present = [c for c in dict.fromkeys(columns) if c in schema.names]
    extra = [count_column] if count_column in schema.names and count_column not in present \
        else []
    files = [str(f) for part in parts for f in part.files]
    ddf = dd.read_parquet(files, columns=present + extra, split_row_groups=False,
                          dataset={"partitioning": hive_partitioning(),
                                   "partition_base_dir": str(root), "schema": schema})
    wanted = [ddf.groupby(present, dropna=False, observed=True).size(split_out=1)]
    if count_column in schema.names:
        wanted.append(ddf[count_column].value_counts())
    found = client.compute(wanted, sync=True) if client is not None else \
        compute(*wanted, scheduler="sync")  # type: ignore[no-untyped-call]
    counts = found[0].reset_index(name="_rows")
    values = found[1] if len(found) > 1 else pd.Series(dtype="int64")
    return counts, values


def read_rows(files: Sequence[str | Path], columns: Sequence[str], *, campaign: str, run: str,
              routes: Sequence[str] | None = None) -> pd.DataFrame:
    """The rows of one partition's files (in file order), only `columns` (those missing from the
    files come as NaN), with the partition keys as columns; `routes` keeps the row groups and
    rows of those routes only (pushed down to the Parquet reader)."""
    import pyarrow.dataset as ds

    dataset = ds.dataset([str(f) for f in files], format="parquet")
    present = [c for c in columns if c in dataset.schema.names and c not in PARTITION_KEYS]
    where = ds.field("route").isin(list(routes)) if routes is not None else None
    df = dataset.to_table(columns=present, filter=where).to_pandas()
    for c in columns:
        if c not in df.columns and c not in PARTITION_KEYS:
            df[c] = np.nan
    df["campaign"] = campaign
    df["run"] = run
    return df
