"""The catalog: an SQLite (WAL) index of the runs and steps under a runs folder.

The journals are the source of truth; the catalog is a cache that `refresh()` brings up to date
(re-indexing any journal whose size or mtime changed) and `rebuild()` recreates from scratch.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from daq.store.journal import (
    JOURNAL_NAME,
    Journal,
    JournalError,
    JournalIndex,
    summarize_journal,
)

CATALOG_NAME = "catalog.sqlite"
SEARCH_DEPTH = 3  # folder levels below the root searched for run directories

_SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    uid TEXT PRIMARY KEY,
    path TEXT NOT NULL,
    campaign TEXT NOT NULL,
    plan_kind TEXT,
    start_time_s REAL NOT NULL,
    stop_time_s REAL,
    exit_status TEXT,
    reason TEXT,
    steps_planned INTEGER,
    steps_done INTEGER NOT NULL,
    n_events INTEGER NOT NULL,
    n_rssi INTEGER NOT NULL,
    resumes TEXT NOT NULL,
    torn_tail INTEGER NOT NULL,
    journal_size INTEGER NOT NULL,
    journal_mtime_ns INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS steps (
    run_uid TEXT NOT NULL REFERENCES runs(uid) ON DELETE CASCADE,
    step_id TEXT NOT NULL,
    done_time_s REAL NOT NULL,
    n_events INTEGER NOT NULL,
    PRIMARY KEY (run_uid, step_id)
);
CREATE INDEX IF NOT EXISTS steps_by_id ON steps(step_id);
"""


@dataclass(frozen=True)
class RunRecord:
    """One catalogued run (times in Unix seconds)."""

    uid: str
    path: str
    campaign: str
    plan_kind: str | None
    start_time_s: float
    stop_time_s: float | None
    exit_status: str | None
    reason: str | None
    steps_planned: int | None
    steps_done: int
    n_events: int
    n_rssi: int
    resumes: list[str]
    torn_tail: bool

    @property
    def complete(self) -> bool:
        return self.exit_status is not None

    def to_dict(self) -> dict[str, Any]:
        out = dict(self.__dict__)
        out["complete"] = self.complete
        return out


class Catalog:
    """The index of `runs_root/*/journal.jsonl`, stored in `runs_root/catalog.sqlite`."""

    def __init__(self, runs_root: str | Path) -> None:
        self.root = Path(runs_root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.path = self.root / CATALOG_NAME
        self._db = sqlite3.connect(self.path, timeout=10.0)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA foreign_keys=ON")
        self._db.executescript(_SCHEMA)
        self._db.commit()

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> Catalog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def index_journal(self, journal: Journal | JournalIndex) -> None:
        """Insert or replace one run and its steps."""
        if not isinstance(journal, JournalIndex):
            journal = summarize_journal(journal.path)
        start = journal.start
        stop = journal.stop
        stat = journal.path.stat()
        n_rssi = journal.n_rssi
        per_step = journal.n_events_by_step
        with self._db:
            self._db.execute("DELETE FROM steps WHERE run_uid = ?", (journal.uid,))
            self._db.execute(
                "INSERT OR REPLACE INTO runs VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (
                    journal.uid, str(journal.path.parent), start.get("campaign", ""),
                    start.get("plan", {}).get("kind"), float(start["time"]),
                    stop["time"] if stop else None, stop["exit_status"] if stop else None,
                    stop["reason"] if stop else None,
                    len(start.get("step_ids", [])) or None,
                    len(journal.done_step_ids()), journal.n_events, n_rssi,
                    json.dumps(start.get("resumes", [])), int(journal.torn_tail is not None),
                    stat.st_size, stat.st_mtime_ns,
                ),
            )
            self._db.executemany(
                "INSERT OR REPLACE INTO steps VALUES (?,?,?,?)",
                [(journal.uid, d["step_id"], float(d["time"]),
                  int(d.get("n_events", per_step.get(d["step_id"], 0))))
                 for d in journal.of_type("step_done")],
            )

    def _journals(self) -> Iterator[Path]:
        """Journals of runs directly under the root or in folders below it, up to
        `SEARCH_DEPTH` levels (e.g. `runs/demo/runs/<uid>/` that `daq demo` writes)."""
        found: list[Path] = []
        for depth in range(1, SEARCH_DEPTH + 1):
            found += self.root.glob("/".join(["*"] * depth) + f"/{JOURNAL_NAME}")
        return iter(sorted(found))

    def refresh(self) -> list[str]:
        """Index new or changed journals and forget vanished ones; returns problems found."""
        problems: list[str] = []
        known = {row[0]: (row[1], row[2], row[3]) for row in self._db.execute(
            "SELECT uid, path, journal_size, journal_mtime_ns FROM runs")}
        by_path = {path: (uid, size, mtime) for uid, (path, size, mtime) in known.items()}
        present = set()
        for path in self._journals():
            present.add(str(path.parent))
            stat = path.stat()
            cached = by_path.get(str(path.parent))
            if cached and cached[1] == stat.st_size and cached[2] == stat.st_mtime_ns:
                continue
            try:
                journal = summarize_journal(path)
            except JournalError as exc:
                problems.append(str(exc))
                continue
            problems.extend(journal.problems)
            self.index_journal(journal)
        with self._db:
            for uid, (path, _, _) in known.items():
                if path not in present:
                    self._db.execute("DELETE FROM runs WHERE uid = ?", (uid,))
        return problems

    def rebuild(self) -> list[str]:
        """Drop everything and index every journal again; returns problems found."""
        with self._db:
            self._db.execute("DELETE FROM steps")
            self._db.execute("DELETE FROM runs")
        return self.refresh()

    def runs(self) -> list[RunRecord]:
        rows = self._db.execute(
            "SELECT uid, path, campaign, plan_kind, start_time_s, stop_time_s, exit_status, "
            "reason, steps_planned, steps_done, n_events, n_rssi, resumes, torn_tail "
            "FROM runs ORDER BY start_time_s").fetchall()
        return [_record(row) for row in rows]

    def find(self, run: str) -> RunRecord:
        """A run by uid, unique uid prefix, or run directory path."""
        path = Path(run)
        if (path / JOURNAL_NAME).exists():
            stat = (path / JOURNAL_NAME).stat()
            row = self._db.execute(
                "SELECT uid FROM runs WHERE path = ? AND journal_size = ? AND journal_mtime_ns = ?",
                (str(path), stat.st_size, stat.st_mtime_ns)).fetchone()
            if row is not None:  # indexed as it is now: no second pass over the journal
                run = row[0]
            else:
                journal = summarize_journal(path)
                self.index_journal(journal)
                run = journal.uid
        matches = [r for r in self.runs() if r.uid == run] or [
            r for r in self.runs() if r.uid.startswith(run)]
        if not matches:
            raise LookupError(f"no run {run!r} in {self.root}; `daq runs list --root {self.root}`")
        if len(matches) > 1:
            raise LookupError(f"run {run!r} is ambiguous in {self.root}: "
                              f"{[m.uid for m in matches]}")
        return matches[0]

    def steps(self, uid: str) -> list[tuple[str, float, int]]:
        """(step_id, done_time_s, n_events) of one run, in completion order."""
        return [(r[0], r[1], r[2]) for r in self._db.execute(
            "SELECT step_id, done_time_s, n_events FROM steps WHERE run_uid = ? "
            "ORDER BY done_time_s", (uid,))]

    def runs_with_step(self, step_id: str) -> list[str]:
        return [r[0] for r in self._db.execute(
            "SELECT run_uid FROM steps WHERE step_id = ?", (step_id,))]


def _record(row: tuple[Any, ...]) -> RunRecord:
    return RunRecord(
        uid=row[0], path=row[1], campaign=row[2], plan_kind=row[3], start_time_s=row[4],
        stop_time_s=row[5], exit_status=row[6], reason=row[7], steps_planned=row[8],
        steps_done=row[9], n_events=row[10], n_rssi=row[11], resumes=json.loads(row[12]),
        torn_tail=bool(row[13]),
    )
