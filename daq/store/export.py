"""Journal -> measurement table (one row per RSSI sample), and exports to Parquet/CSV.

A resumed run is exported together with the runs it resumes (found as sibling run directories),
so the table covers the whole campaign. Only events of the attempt that a `step_done` in the same
run confirms are exported: an interrupted step is redone (later in the run, or by the resume)
and must not appear twice.
Rows keep journal order, run by run. `t_s` is seconds since the start of the first run of the
chain (comparable within a run; a resumed run on a sped-up simulator clock may start "earlier").
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from daq.store.journal import Journal, JournalError, journal_path, read_journal
from daq.store.table import REQUIRED_COLUMNS, write_measurement_table

RSSI_STREAM = "rssi"
FORMATS = ("parquet", "csv")


def run_chain(run: str | Path) -> list[Journal]:
    """The journals of `run` and of every run it (transitively) resumes, oldest first.

    Order follows the `resumes` links (a run comes after the runs it resumes), not start times:
    simulated runs keep sped-up clocks whose times do not compare across runs.
    """
    first = read_journal(run)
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
        journal = read_journal(candidate)
        found[uid] = journal
        queue.extend(journal.start.get("resumes", []))
    ordered: list[Journal] = []
    placed: set[str] = set()

    def place(journal: Journal) -> None:
        if journal.uid in placed:
            return
        placed.add(journal.uid)
        for uid in journal.start.get("resumes", []):
            place(found[uid])
        ordered.append(journal)

    place(first)
    return ordered


def _time_base(journal: Journal, t0_s: float, offset_s: float) -> tuple[float, float | None]:
    """(offset, clock origin) placing this run's clock readings on the chain's time axis.

    A run on a virtual clock follows the previous one directly (its pause is not simulated);
    one on a real clock sits where its start's wall time puts it. Journals without clock
    readings use their events' wall times (clock origin None)."""
    start = journal.start
    clock0 = start.get("clock_s")
    if not isinstance(clock0, (int, float)):
        return 0.0, None
    if start.get("clock") == "virtual":
        return offset_s, float(clock0)
    return float(start["time"]) - t0_s, float(clock0)


def _run_span_s(journal: Journal, clock0: float) -> float:
    """Clock seconds from the run's start to its last reading."""
    last = clock0
    for doc in journal.documents:
        value = doc.get("clock_s")
        if isinstance(value, (int, float)):
            last = max(last, float(value))
    return last - clock0


def _rows(journal: Journal, t0_s: float, include_partial: bool,
          base: tuple[float, float | None] = (0.0, None)) -> list[dict[str, Any]]:
    # step id -> the attempt that completed it (None: any attempt counts)
    done = {d["step_id"]: d.get("attempt") for d in journal.of_type("step_done")}
    rows = []
    for event in journal.events(RSSI_STREAM):
        step_id = event.get("step_id")
        if not include_partial and step_id is not None:
            if step_id not in done:
                continue
            if done[step_id] is not None and event.get("attempt", 0) != done[step_id]:
                continue  # an interrupted attempt, redone later in this run
        row = dict(event["data"])
        offset_s, clock0 = base
        if clock0 is not None and isinstance(event.get("clock_s"), (int, float)):
            row["t_s"] = offset_s + float(event["clock_s"]) - clock0
        else:
            stamp = event["timestamps"].get("rssi_dbm", event["time"])
            row["t_s"] = float(stamp) - t0_s
        row["step_id"] = step_id
        row["run_uid"] = journal.uid
        rows.append(row)
    return rows


def journal_table(run: str | Path, *, include_partial: bool = False) -> pd.DataFrame:
    """The measurement table of a run directory (with the runs it resumes), unvalidated.

    `include_partial` also keeps events of steps without `step_done` (e.g. to inspect a crash).
    """
    chain = run_chain(run)
    t0_s = float(chain[0].start["time"])
    rows: list[dict[str, Any]] = []
    offset_s = 0.0
    for journal in chain:
        base = _time_base(journal, t0_s, offset_s)
        rows.extend(_rows(journal, t0_s, include_partial, base))
        if base[1] is not None:
            offset_s = base[0] + _run_span_s(journal, base[1])
    if not rows:
        return pd.DataFrame({c: np.array([], dtype=float) for c in REQUIRED_COLUMNS})
    df = pd.DataFrame(rows)
    if "rssi_dbm" in df:
        df["rssi_dbm"] = pd.to_numeric(df["rssi_dbm"], errors="coerce")  # JSON null = lost
    return df


def export_run(run: str | Path, out: str | Path, *, fmt: str | None = None) -> int:
    """Write the measurement table of `run` to `out` (`parquet` or `csv`); returns the row count."""
    out = Path(out)
    if fmt is None:
        fmt = out.suffix.lower().lstrip(".") or "parquet"
        fmt = "parquet" if fmt == "pq" else fmt
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; use one of {FORMATS}")
    wanted = {"parquet": (".parquet", ".pq"), "csv": (".csv",)}[fmt]
    if out.suffix.lower() not in wanted:
        raise ValueError(f"{out}: a {fmt} export must end in {' or '.join(wanted)}")
    df = journal_table(run)
    write_measurement_table(df, out)
    return len(df)
