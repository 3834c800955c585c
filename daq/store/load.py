"""Measurement tables from wherever they are: a table file or a run directory (its journal)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from daq.store.export import journal_table
from daq.store.table import read_table_file, validate_measurement_table

__all__ = ["read_measurement_table"]


def read_measurement_table(path: str | Path) -> pd.DataFrame:
    """Read and validate a measurement table from `.csv`, `.parquet`, or a run directory.

    A run directory (or its `journal.jsonl`) is converted from the journal's documents,
    with the runs it resumes.
    """
    path = Path(path)
    if path.exists() and (path.is_dir() or path.name.endswith(".jsonl")):
        return validate_measurement_table(journal_table(path), source=str(path))
    return read_table_file(path)
