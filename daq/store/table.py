"""The measurement table: one row per RSSI sample, the interface between acquisition and analysis.

Required columns (SI units in the names): `t_s` (seconds), `rx_x_m`, `rx_y_m`, `tx_x_m`, `tx_y_m`
(metres, floor-plan frame) and `rssi_dbm` (dBm; NaN = packet lost / no signal field; a value below
`RSSI_FLOOR_DBM` is a "not heard" sentinel). Optional
columns have fixed dtypes (`OPTIONAL_COLUMNS`); any other column is kept as it is.

Files: `.csv`, `.parquet` (also `.pq`); a run directory / `journal.jsonl` is converted to rows
by `daq.store.export` (`daq.store.load.read_measurement_table` reads either). A Parquet file
written here carries the units of its columns in its schema metadata (`COLUMN_UNITS`, or the
units the run's descriptors give).

`campaign` and `run` name the campaign and the exported run (the last of a resume chain) a row
comes from; a dataset (`daq.store.dataset`) holds them as its partition keys. Rows of one route
in different runs are different tracks for the analysis.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from daq.errors import DataError
from daq.store import schema

# All three from the one column schema (`daq.store.schema`).
REQUIRED_COLUMNS: tuple[str, ...] = schema.required_columns()
OPTIONAL_COLUMNS: dict[str, str] = schema.optional_dtypes()
# Units of the columns this module knows ("" = dimensionless or a label).
COLUMN_UNITS: dict[str, str] = schema.column_units()
# Schema-metadata key of the JSON document with units (and, in datasets, provenance).
METADATA_KEY = b"daq"

# Columns that must be finite in every row (a sample without a time or position is unusable).
_FINITE_COLUMNS = schema.finite_columns()
# Received power below this is not physical: such a value is a "not heard" sentinel (public
# datasets ship −100, −200, −255, −999), kept in the table and never fitted as power by the
# analysis (`daq.analysis.sentinels`).
RSSI_FLOOR_DBM = -150.0
# Accepted values: sentinels down to the lower bound; anything outside is a unit or parsing
# mistake (centi-dBm, mW).
RSSI_RANGE_DBM = (-1000.0, 60.0)

_CSV_SUFFIXES = {".csv"}
_PARQUET_SUFFIXES = {".parquet", ".pq"}


class TableError(DataError, ValueError):
    """A measurement table is malformed; the message names the source and the column/row."""


def _first_bad_row(df: pd.DataFrame, mask: np.ndarray) -> tuple[object, object]:
    position = int(np.flatnonzero(mask)[0])
    return df.index[position], position


def _to_numeric(df: pd.DataFrame, column: str, source: str) -> pd.Series:
    raw = df[column]
    values = pd.to_numeric(raw, errors="coerce")
    # A value that was present but did not parse (not a blank cell) is an error, not a NaN.
    bad = values.isna().to_numpy() & raw.notna().to_numpy()
    if raw.dtype == object or pd.api.types.is_string_dtype(raw.dtype):
        blank = raw.astype("str").str.strip().isin(["", "nan", "NaN", "None"]).to_numpy()
        bad &= ~blank
    if bad.any():
        label, position = _first_bad_row(df, bad)
        raise TableError(
            f"{source}: column {column!r} must be numeric; row {position} (index {label!r}) "
            f"holds {raw.iloc[position]!r}"
        )
    return values.astype("float64")


def validate_measurement_table(df: pd.DataFrame, *, source: str = "<table>") -> pd.DataFrame:
    """Check and normalise a measurement table; returns a new frame with canonical dtypes.

    Required columns come first in their canonical order, then the optional ones present, then
    any extra columns unchanged. Raises `TableError` naming `source` and the offending
    column/row; the input frame is never modified.
    """
    if not isinstance(df, pd.DataFrame):
        raise TableError(f"{source}: expected a pandas DataFrame, got {type(df).__name__}")
    duplicated = sorted({c for c in df.columns if list(df.columns).count(c) > 1}, key=str)
    if duplicated:
        raise TableError(f"{source}: duplicate column(s) {duplicated}")
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise TableError(
            f"{source}: missing required column(s) {missing}; a measurement table needs "
            f"{list(REQUIRED_COLUMNS)} (units in the names: seconds, metres, dBm)"
        )
    out: dict[str, pd.Series] = {}
    for column in REQUIRED_COLUMNS:
        values = _to_numeric(df, column, source)
        if column in _FINITE_COLUMNS:
            bad = ~np.isfinite(values.to_numpy())
            if bad.any():
                label, position = _first_bad_row(df, bad)
                raise TableError(
                    f"{source}: column {column!r} must be finite in every row; row {position} "
                    f"(index {label!r}) holds {df[column].iloc[position]!r}"
                )
        else:
            array = values.to_numpy()
            lo, hi = RSSI_RANGE_DBM
            bad = np.isinf(array) | (np.isfinite(array) & ((array < lo) | (array > hi)))
            if bad.any():
                label, position = _first_bad_row(df, bad)
                raise TableError(
                    f"{source}: column 'rssi_dbm' row {position} (index {label!r}) holds "
                    f"{df[column].iloc[position]!r}, outside the plausible range {lo}..{hi} dBm "
                    f"(is it in dBm? use NaN for a lost packet)"
                )
        out[column] = values
    for column, dtype in OPTIONAL_COLUMNS.items():
        if column not in df.columns:
            continue
        if dtype == "str":
            raw = df[column]
            text = raw.astype("str")
            out[column] = text.where(raw.notna(), np.nan).astype("str")
        elif dtype == "Int64":
            values = _to_numeric(df, column, source)
            array = values.to_numpy()
            bad = ~np.isnan(array) & ~(np.isfinite(array) & (array == np.round(array)))
            if bad.any():
                label, position = _first_bad_row(df, bad)
                raise TableError(
                    f"{source}: column {column!r} must hold integers; row {position} "
                    f"(index {label!r}) holds {df[column].iloc[position]!r}"
                )
            out[column] = values.astype("Int64")
        else:
            out[column] = _to_numeric(df, column, source)
    for column in df.columns:
        if column not in out:
            out[column] = df[column]
    result = pd.DataFrame(out)
    result.index = pd.RangeIndex(len(result))
    return result


def column_units(columns: list[str] | tuple[str, ...],
                 known: Mapping[str, str] | None = None) -> dict[str, str]:
    """Units of `columns`: from `known` (e.g. a descriptor's data keys) first, then
    `COLUMN_UNITS`, else from the name's suffix (`_m`, `_s`, `_deg`, `_dbm`, `_mhz`), else ""."""
    suffixes = {"_m": "m", "_s": "s", "_deg": "deg", "_dbm": "dBm", "_db": "dB", "_mhz": "MHz",
                "_v": "V"}
    out: dict[str, str] = {}
    for column in columns:
        if known is not None and column in known:
            out[column] = str(known[column])
        elif column in COLUMN_UNITS:
            out[column] = COLUMN_UNITS[column]
        else:
            out[column] = next((u for s, u in suffixes.items() if column.endswith(s)), "")
    return out


class TableWriter:
    """Write a measurement table to Parquet batch by batch: one row group per `write`, every
    batch cast to one schema, units per column in the field metadata and in the schema
    metadata under `METADATA_KEY` (with any `metadata` given, e.g. provenance)."""

    def __init__(self, path: str | Path, schema: Any, *, units: Mapping[str, str],
                 metadata: Mapping[str, Any] | None = None) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        fields = [f.with_metadata({**(f.metadata or {}), b"units": units.get(f.name, "")})
                  for f in schema]
        document = {"units": {f.name: units.get(f.name, "") for f in schema}, **(metadata or {})}
        meta = dict(schema.metadata or {})
        meta[METADATA_KEY] = json.dumps(document, sort_keys=True).encode()
        self.schema = pa.schema(fields, metadata=meta)
        self.path = Path(path)
        self.rows = 0
        self._writer = pq.ParquetWriter(self.path, self.schema)

    def write(self, batch: pd.DataFrame) -> None:
        import pyarrow as pa

        table = pa.Table.from_pandas(batch, schema=self.schema, preserve_index=False)
        self._writer.write_table(table, row_group_size=max(len(batch), 1))
        self.rows += len(batch)

    def close(self) -> None:
        self._writer.close()

    def __enter__(self) -> TableWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def table_metadata(path: str | Path) -> dict[str, Any]:
    """The `METADATA_KEY` document of a Parquet file (units, provenance); {} if it has none."""
    import pyarrow.parquet as pq

    meta = pq.read_schema(path).metadata or {}
    raw = meta.get(METADATA_KEY)
    return json.loads(raw) if raw else {}


def _suffix(path: Path) -> str:
    return path.suffix.lower()


def read_table_file(path: str | Path) -> pd.DataFrame:
    """Read and validate a measurement table file (`.csv`, `.parquet`); a run directory is read
    by `daq.store.load.read_measurement_table`."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such measurement table or run directory")
    if path.is_dir() or path.name.endswith(".jsonl"):
        raise TableError(f"{path}: a run directory or journal, not a table file: read it with "
                         "daq.store.load.read_measurement_table")
    suffix = _suffix(path)
    try:
        if suffix in _CSV_SUFFIXES:
            df = pd.read_csv(path)
        elif suffix in _PARQUET_SUFFIXES:
            df = pd.read_parquet(path)
        else:
            raise TableError(
                f"{path}: unknown table format {suffix or '(no extension)'!r}; "
                f"use .csv, .parquet or a run directory"
            )
    except (pd.errors.ParserError, pd.errors.EmptyDataError, OSError, ValueError) as exc:
        if isinstance(exc, TableError):
            raise
        raise TableError(f"{path}: cannot read as a measurement table: {exc}") from exc
    return validate_measurement_table(df, source=str(path))


def write_measurement_table(df: pd.DataFrame, path: str | Path) -> None:
    """Validate `df` and write it to `path` by extension (`.csv` or `.parquet`/`.pq`).

    The file is written to a temporary sibling and renamed, so a reader never sees half a file.
    """
    path = Path(path)
    suffix = _suffix(path)
    if suffix not in _CSV_SUFFIXES | _PARQUET_SUFFIXES:
        raise TableError(
            f"{path}: unknown table format {suffix or '(no extension)'!r}; use .csv or .parquet"
        )
    table = validate_measurement_table(df, source=str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        if suffix in _CSV_SUFFIXES:
            table.to_csv(tmp, index=False)
        else:
            table.to_parquet(tmp, index=False)
        tmp.replace(path)
    finally:
        if tmp.exists():
            tmp.unlink()
