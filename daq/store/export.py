"""Journal -> measurement table (one row per RSSI sample), and exports to Parquet/CSV.

A resumed run is exported together with the runs it resumes (found as sibling run directories),
so the table covers the whole campaign. Only events of the attempt that a `step_done` in the same
run confirms are exported: an interrupted step is redone (later in the run, or by the resume)
and must not appear twice.
Rows keep journal order, run by run. `t_s` is seconds since the start of the first run of the
chain (comparable within a run; a resumed run on a sped-up simulator clock may start "earlier").

Two readers give the same table: `journal_table` holds every document in memory (small runs,
interactive use), and `iter_table_batches` streams it in bounded memory (exports, datasets):
one pass over each journal collects what decides which events count (`step_done`,
descriptors, the clock span, the columns and their kinds), a second pass turns the events
into validated batches of rows.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from daq.store.journal import (
    Journal,
    JournalError,
    JournalIndex,
    iter_journal,
    journal_path,
    read_journal,
    read_start,
    summarize_journal,
)
from daq.store.table import (
    OPTIONAL_COLUMNS,
    REQUIRED_COLUMNS,
    column_units,
    validate_measurement_table,
)

RSSI_STREAM = "rssi"
FORMATS = ("parquet", "csv")
BATCH_ROWS = 100_000  # rows per Parquet row group (and per streamed batch)
_BUILD_ROWS = 20_000  # rows converted from Python objects at a time within a batch
_ADDED = ("t_s", "step_id", "run_uid")  # columns the export adds to each event's data


def _ordered_chain(run: str | Path, load: Any) -> list[Any]:
    """`load(run_dir)` for `run` and every run it (transitively) resumes, oldest first.

    Order follows the `resumes` links (a run comes after the runs it resumes), not start times:
    simulated runs keep sped-up clocks whose times do not compare across runs. `load` returns
    an object with `.uid` and `.start`.
    """
    first = load(Path(run))
    runs_root = journal_path(run).parent.parent
    found = {first.uid: first}
    queue = list(first.start.get("resumes", []))
    while queue:
        uid = queue.pop()
        if uid in found:
            continue
        candidate = runs_root / uid
        if not journal_path(candidate).exists():
            raise JournalError(
                f"{journal_path(run)}: resumes run {uid!r}, but {candidate} holds no journal; "
                f"keep resumed runs next to each other"
            )
        journal = load(candidate)
        found[uid] = journal
        queue.extend(journal.start.get("resumes", []))
    ordered: list[Any] = []
    placed: set[str] = set()

    def place(journal: Any) -> None:
        if journal.uid in placed:
            return
        placed.add(journal.uid)
        for uid in journal.start.get("resumes", []):
            place(found[uid])
        ordered.append(journal)

    place(first)
    return ordered


def run_chain(run: str | Path) -> list[Journal]:
    """The journals of `run` and of every run it (transitively) resumes, oldest first."""
    return _ordered_chain(run, read_journal)


@dataclass(frozen=True)
class ChainRun:
    """One journal of a chain, known by its start document only."""

    path: Path
    start: dict[str, Any]

    @property
    def uid(self) -> str:
        return str(self.start["uid"])


def chain_summaries(run: str | Path) -> list[JournalIndex]:
    """Like `run_chain`, each journal streamed into a `JournalIndex` (memory independent of
    its event count): what resuming needs."""
    return _ordered_chain(run, summarize_journal)


def chain_runs(run: str | Path) -> list[ChainRun]:
    """Like `run_chain`, reading only the first line (the start document) of each journal."""
    return _ordered_chain(run, lambda p: ChainRun(journal_path(p), read_start(p)))


def campaign_name(start: dict[str, Any]) -> str:
    """The campaign name of a start document (a name, or a mapping with a `name`)."""
    campaign = start.get("campaign")
    if isinstance(campaign, dict):
        campaign = campaign.get("name")
    return str(campaign) if campaign not in (None, "") else "unnamed"


def _time_base(start: dict[str, Any], t0_s: float, offset_s: float) -> tuple[float, float | None]:
    """(offset, clock origin) placing this run's clock readings on the chain's time axis.

    A run on a virtual clock follows the previous one directly (its pause is not simulated);
    one on a real clock sits where its start's wall time puts it. Journals without clock
    readings use their events' wall times (clock origin None)."""
    clock0 = start.get("clock_s")
    if not isinstance(clock0, (int, float)):
        return 0.0, None
    if start.get("clock") == "virtual":
        return offset_s, float(clock0)
    return float(start["time"]) - t0_s, float(clock0)


def _last_clock_s(documents: Any, clock0: float) -> float:
    last = clock0
    for doc in documents:
        value = doc.get("clock_s")
        if isinstance(value, (int, float)):
            last = max(last, float(value))
    return last


def _event_t_s(event: dict[str, Any], t0_s: float, base: tuple[float, float | None]) -> float:
    offset_s, clock0 = base
    if clock0 is not None and isinstance(event.get("clock_s"), (int, float)):
        return offset_s + float(event["clock_s"]) - clock0
    stamp = event["timestamps"].get("rssi_dbm", event["time"])
    return float(stamp) - t0_s


def _counts(event: dict[str, Any], done: dict[Any, Any], include_partial: bool) -> bool:
    """Whether an RSSI event belongs in the table (its step's confirmed attempt)."""
    step_id = event.get("step_id")
    if include_partial or step_id is None:
        return True
    if step_id not in done:
        return False
    # an interrupted attempt, redone later in this run, does not count
    return done[step_id] is None or event.get("attempt", 0) == done[step_id]


def _rows(journal: Journal, t0_s: float, include_partial: bool,
          base: tuple[float, float | None] = (0.0, None)) -> list[dict[str, Any]]:
    # step id -> the attempt that completed it (None: any attempt counts)
    done = {d["step_id"]: d.get("attempt") for d in journal.of_type("step_done")}
    rows = []
    for event in journal.events(RSSI_STREAM):
        if not _counts(event, done, include_partial):
            continue
        row = dict(event["data"])
        row["t_s"] = _event_t_s(event, t0_s, base)
        row["step_id"] = event.get("step_id")
        row["run_uid"] = journal.uid
        rows.append(row)
    return rows


def journal_table(run: str | Path, *, include_partial: bool = False) -> pd.DataFrame:
    """The measurement table of a run directory (with the runs it resumes), unvalidated.

    `include_partial` also keeps events of steps without `step_done` (e.g. to inspect a crash).
    Holds every document in memory; `iter_table_batches` streams the same rows.
    """
    chain = run_chain(run)
    t0_s = float(chain[0].start["time"])
    rows: list[dict[str, Any]] = []
    offset_s = 0.0
    for journal in chain:
        base = _time_base(journal.start, t0_s, offset_s)
        rows.extend(_rows(journal, t0_s, include_partial, base))
        if base[1] is not None:
            offset_s = base[0] + _last_clock_s(journal.documents, base[1]) - base[1]
    if not rows:
        return pd.DataFrame({c: np.array([], dtype=float) for c in REQUIRED_COLUMNS})
    df = pd.DataFrame(rows)
    # JSON null = lost; a journal written before lost packets kept their key may lack it
    df["rssi_dbm"] = (pd.to_numeric(df["rssi_dbm"], errors="coerce") if "rssi_dbm" in df
                      else np.nan)
    return df


# ---- streaming ---------------------------------------------------------------------------------

_MISSING = "missing"  # kind of a key absent from an exported event


_KINDS: dict[type, str] = {type(None): "none", bool: "bool", int: "int", float: "float",
                           str: "str", list: "list", dict: "dict"}


def _kind(value_type: type) -> str:
    return _KINDS.get(value_type, "other")


_EXEMPLAR: dict[str, Any] = {"none": None, "bool": True, "int": 1, "float": 1.5, "str": "a",
                             "list": [1.0], "dict": {"a": 1}, "other": object(),
                             _MISSING: math.nan}


@dataclass
class _Cell:
    """Per (descriptor, step, attempt) of one journal: what its events hold."""

    n_events: int = 0
    first: dict[str, tuple[int, int]] = field(default_factory=dict)  # key -> (event no., position)
    kinds: dict[str, set[str]] = field(default_factory=dict)
    n_with: dict[str, int] = field(default_factory=dict)

    def add(self, number: int, keys: tuple[str, ...], types: tuple[type, ...], count: int) -> None:
        self.n_events += count
        for position, (name, value_type) in enumerate(zip(keys, types, strict=True)):
            if name not in self.first or (number, position) < self.first[name]:
                self.first[name] = (number, position)
            self.kinds.setdefault(name, set()).add(_kind(value_type))
            self.n_with[name] = self.n_with.get(name, 0) + count


@dataclass
class JournalSummary:
    """Pass 1 over one journal of a chain."""

    path: Path
    start: dict[str, Any]
    done: dict[Any, Any]
    rssi_descriptors: set[str]
    units: dict[str, str]
    last_clock_s: float | None
    sha256: str
    n_documents: int
    n_rows: int
    problems: list[str]

    @property
    def uid(self) -> str:
        return str(self.start["uid"])


@dataclass
class TableScan:
    """Pass 1 over a chain: journals, the table's columns in order, their kinds, units, rows."""

    journals: list[JournalSummary]
    columns: list[str]
    kinds: dict[str, set[str]]
    units: dict[str, str]
    n_rows: int
    include_partial: bool

    @property
    def uid(self) -> str:
        return self.journals[-1].uid

    def chain(self) -> list[dict[str, Any]]:
        """Provenance of every journal of the chain, oldest first."""
        return [{"uid": j.uid, "journal": str(j.path), "sha256": j.sha256,
                 "campaign": campaign_name(j.start), "resumes": list(j.start.get("resumes", [])),
                 "version": j.start.get("version") or None, "rows": j.n_rows,
                 "problems": list(j.problems)} for j in self.journals]


def _scan_journal(run: ChainRun, event_base: int, include_partial: bool,
                  cells_out: list[tuple[Any, _Cell]]) -> JournalSummary:
    from daq.store.journal import JournalScan

    digest = hashlib.sha256()
    scan = JournalScan(run.path)
    descriptors: dict[str, dict[str, Any]] = {}
    done: dict[Any, Any] = {}
    # events grouped by (descriptor, step, attempt, data keys, value types): a handful per run
    shapes: dict[tuple[Any, ...], list[int]] = {}
    clock0 = run.start.get("clock_s")
    last = float(clock0) if isinstance(clock0, (int, float)) else None
    number = event_base
    start: dict[str, Any] = run.start
    for doc in iter_journal(run.path, scan=scan, digest=digest):
        kind = doc["type"]
        clock = doc.get("clock_s")
        if last is not None and isinstance(clock, (int, float)):
            last = max(last, float(clock))
        if kind == "event":
            number += 1
            data = doc["data"]
            shape = (doc["descriptor"], doc.get("step_id"), doc.get("attempt", 0), tuple(data),
                     tuple(map(type, data.values())))
            seen = shapes.get(shape)
            if seen is None:
                shapes[shape] = [number, 1]
            else:
                seen[1] += 1
        elif kind == "step_done":
            done[doc["step_id"]] = doc.get("attempt")
        elif kind == "descriptor":
            descriptors[doc["uid"]] = doc
        elif kind == "start":
            start = doc
    cells: dict[tuple[Any, Any, Any], _Cell] = {}
    for (desc, step_id, attempt, keys, types), (first_number, count) in shapes.items():
        cell = cells.setdefault((desc, step_id, attempt), _Cell())
        cell.add(first_number, keys, types, count)
    rssi = {u for u, d in descriptors.items() if d["name"] == RSSI_STREAM}
    units: dict[str, str] = {}
    for uid in sorted(rssi):
        for name, spec in descriptors[uid]["data_keys"].items():
            units.setdefault(name, str(spec.get("units", "")))
    n_rows = 0
    for (desc, step_id, attempt), cell in cells.items():
        if desc not in rssi:
            continue
        probe = {"step_id": step_id, "attempt": attempt}
        if _counts(probe, done, include_partial):
            n_rows += cell.n_events
            cells_out.append((step_id, cell))
    return JournalSummary(path=run.path, start=start, done=done, rssi_descriptors=rssi,
                          units=units, last_clock_s=last, sha256=digest.hexdigest(),
                          n_documents=scan.n_documents, n_rows=n_rows, problems=scan.problems)


def scan_table(run: str | Path, *, include_partial: bool = False) -> TableScan:
    """Pass 1 of the streaming export: everything but the rows themselves (bounded memory)."""
    journals: list[JournalSummary] = []
    cells: list[tuple[Any, _Cell]] = []
    for index, chain_run in enumerate(chain_runs(run)):
        # event numbers grow along the chain, so that first appearances order globally
        journals.append(_scan_journal(chain_run, index * 10**15, include_partial, cells))
    first: dict[str, tuple[int, int]] = {}
    kinds: dict[str, set[str]] = {}
    n_with: dict[str, int] = {}
    n_rows = 0
    step_ids = {step for step, _ in cells}
    for _, cell in cells:
        n_rows += cell.n_events
        for name, at in cell.first.items():
            if name not in first or at < first[name]:
                first[name] = at
            kinds.setdefault(name, set()).update(cell.kinds[name])
            n_with[name] = n_with.get(name, 0) + cell.n_with[name]
    for name, count in n_with.items():
        if count < n_rows:
            kinds[name].add(_MISSING)
    columns: list[str] = []
    if n_rows:
        # As a frame built from the row dicts: the first row's keys (its data, then the added
        # columns), then every other key where it first appears.
        order = sorted(first, key=lambda k: first[k])
        first_event = first[order[0]][0]
        columns = [k for k in order if first[k][0] == first_event]
        columns += [c for c in _ADDED if c not in columns]
        columns += [k for k in order if first[k][0] != first_event and k not in columns]
        kinds["t_s"] = {"float"}
        kinds["run_uid"] = {"str"}
        kinds["step_id"] = {_kind(type(step)) for step in step_ids}
        if "rssi_dbm" not in columns:  # every packet lost, in a journal without their key
            columns.append("rssi_dbm")
            kinds["rssi_dbm"] = {_MISSING}
    else:
        columns = list(REQUIRED_COLUMNS)
    units = column_units(columns, {k: v for j in reversed(journals) for k, v in j.units.items()})
    return TableScan(journals=journals, columns=columns, kinds=kinds, units=units,
                     n_rows=n_rows, include_partial=include_partial)


def _target_dtypes(scan: TableScan) -> dict[str, Any]:
    """The dtype of each column as a frame built from all the row dicts would infer it."""
    out: dict[str, Any] = {}
    for name in scan.columns:
        kinds = scan.kinds.get(name, {"float"})
        rows = [{name: _EXEMPLAR[k]} for k in sorted(kinds) if k != _MISSING]
        probe = pd.DataFrame(rows + ([{}] if _MISSING in kinds else []), columns=[name])
        out[name] = probe[name].dtype
    return out


def table_schema(scan: TableScan) -> Any:
    """The Arrow schema of the exported table (as pandas would write the whole validated table
    at once), so that every streamed batch is written with the same types."""
    import pyarrow as pa

    dtypes = _target_dtypes(scan)
    rows = max((len(scan.kinds.get(c, ())) for c in scan.columns), default=1) or 1
    columns: dict[str, list[Any]] = {}
    for name in scan.columns:
        if name in REQUIRED_COLUMNS or name in OPTIONAL_COLUMNS or name == "t_s":
            exemplar = "a" if OPTIONAL_COLUMNS.get(name) == "str" else 1.0
            columns[name] = [exemplar] * rows
        else:
            kinds = sorted(k for k in scan.kinds.get(name, {"float"}))
            values = [_EXEMPLAR[k] for k in kinds]
            columns[name] = (values * rows)[:rows]
    probe = _frame(columns, scan.columns, dtypes)
    return pa.Schema.from_pandas(validate_measurement_table(probe), preserve_index=False)


def _frame(columns: dict[str, list[Any]], order: list[str], dtypes: dict[str, Any]) -> pd.DataFrame:
    data = {}
    for name in order:
        values = columns[name]
        try:
            data[name] = pd.Series(values, dtype=dtypes[name]) if not pd.api.types.is_object_dtype(dtypes[name]) \
                else pd.Series(values, dtype=object)
        except (TypeError, ValueError):
            data[name] = pd.Series(values, dtype=object)
    df = pd.DataFrame(data)
    if "rssi_dbm" in df:
        df["rssi_dbm"] = pd.to_numeric(df["rssi_dbm"], errors="coerce")  # JSON null = lost
    return df


def iter_table_batches(run: str | Path, *, batch_rows: int = BATCH_ROWS,
                       include_partial: bool = False,
                       scan: TableScan | None = None) -> Iterator[pd.DataFrame]:
    """The validated measurement table of `run` (with its resume chain) in batches of at most
    `batch_rows` rows, reading each journal line by line: memory stays bounded by a batch.

    Concatenated, the batches equal `validate_measurement_table(journal_table(run))`: the same
    rows, columns, order and dtypes. An empty run yields one empty batch.
    """
    if batch_rows < 1:
        raise ValueError(f"batch_rows must be >= 1, got {batch_rows}")
    scan = scan if scan is not None else scan_table(run, include_partial=include_partial)
    source = str(journal_path(run))
    if scan.n_rows == 0:
        yield validate_measurement_table(
            pd.DataFrame({c: np.array([], dtype=float) for c in REQUIRED_COLUMNS}), source=source)
        return
    dtypes = _target_dtypes(scan)
    order = scan.columns
    build = min(batch_rows, _BUILD_ROWS)
    t0_s = float(scan.journals[0].start["time"])
    offset_s = 0.0
    pending: list[pd.DataFrame] = []
    n_pending = 0
    emitted = 0
    columns: dict[str, list[Any]] = {name: [] for name in order}
    n_columns = 0

    def flush_columns() -> None:
        nonlocal n_columns, n_pending
        if not n_columns:
            return
        df = _frame(columns, order, dtypes)
        df.index = pd.RangeIndex(emitted + n_pending, emitted + n_pending + len(df))
        pending.append(validate_measurement_table(df, source=source))
        n_pending += len(df)
        for values in columns.values():
            values.clear()
        n_columns = 0

    def take_batch() -> pd.DataFrame:
        nonlocal n_pending, emitted
        batch = pending[0] if len(pending) == 1 else pd.concat(pending, ignore_index=True)
        batch.index = pd.RangeIndex(len(batch))
        pending.clear()
        emitted += n_pending
        n_pending = 0
        return batch

    added_here = {"t_s", "step_id", "run_uid"}
    for summary in scan.journals:
        base = _time_base(summary.start, t0_s, offset_s)
        uid = summary.uid
        for doc in iter_journal(summary.path):
            if doc["type"] != "event" or doc["descriptor"] not in summary.rssi_descriptors:
                continue
            if not _counts(doc, summary.done, scan.include_partial):
                continue
            data = doc["data"]
            row_added = {"t_s": _event_t_s(doc, t0_s, base), "step_id": doc.get("step_id"),
                         "run_uid": uid}
            for name in order:
                if name in added_here:
                    columns[name].append(row_added[name])
                else:
                    columns[name].append(data.get(name, math.nan))
            n_columns += 1
            if n_columns >= build:
                flush_columns()
                if n_pending >= batch_rows:
                    yield take_batch()
        if base[1] is not None and summary.last_clock_s is not None:
            offset_s = base[0] + summary.last_clock_s - base[1]
    flush_columns()
    if n_pending:
        yield take_batch()


def export_run(run: str | Path, out: str | Path, *, fmt: str | None = None) -> int:
    """Write the measurement table of `run` to `out` (`parquet` or `csv`); returns the row count.

    Streams the journal (bounded memory); Parquet gets one row group per `BATCH_ROWS` rows and
    the column units in its schema metadata. The file is written to a temporary sibling and
    renamed, so a reader never sees half a file.
    """
    out = Path(out)
    if fmt is None:
        fmt = out.suffix.lower().lstrip(".") or "parquet"
        fmt = "parquet" if fmt == "pq" else fmt
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; use one of {FORMATS}")
    wanted = {"parquet": (".parquet", ".pq"), "csv": (".csv",)}[fmt]
    if out.suffix.lower() not in wanted:
        raise ValueError(f"{out}: a {fmt} export must end in {' or '.join(wanted)}")
    scan = scan_table(run)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    rows = 0
    try:
        if fmt == "csv":
            with tmp.open("w", newline="") as stream:
                for k, batch in enumerate(iter_table_batches(run, scan=scan)):
                    batch.to_csv(stream, index=False, header=k == 0)
                    rows += len(batch)
        else:
            from daq.store.table import TableWriter

            with TableWriter(tmp, table_schema(scan), units=scan.units) as writer:
                for batch in iter_table_batches(run, scan=scan):
                    writer.write(batch)
                rows = writer.rows
        tmp.replace(out)
    finally:
        if tmp.exists():
            tmp.unlink()
    return rows
