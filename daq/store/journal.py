"""The run journal: append-only JSON Lines, one document per line, the source of truth of a run.

Durability policy: every document is flushed to the OS as it is written; the file is fsynced at
every checkpoint, whenever unsynced data is older than `fsync_interval_s` (2 s; a background
thread covers quiet periods) and at close. A reader tolerates one torn last line (a crash
mid-write) and a corrupt line in the middle (a disk or copy fault): it drops them and reports
each with its line number. A journal whose first line is not a start document is an error.

`summarize_journal` streams a journal into a `JournalIndex` (start, stop, descriptors, steps
done, event counts, each robot's last pose): what the catalog, `daq runs show` and resume need,
in memory that depends on the number of steps, not on the number of events.
"""

from __future__ import annotations

import errno
import io
import json
import math
import os
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import orjson

from daq.errors import DataError
from daq.store.documents import DocumentError, check_document

JOURNAL_NAME = "journal.jsonl"
_OPTIONS = orjson.OPT_APPEND_NEWLINE
FSYNC_INTERVAL_S = 2.0


class JournalError(DataError, RuntimeError):
    """The journal cannot be written or read."""


class JournalDiskFull(JournalError):
    """The disk (or quota) is full: nothing more can be recorded."""


def journal_path(run: str | Path) -> Path:
    """The journal file of a run directory (or the path itself if it is a journal file)."""
    run = Path(run)
    return run / JOURNAL_NAME if run.is_dir() or not run.suffix else run


def _fsync(stream: IO[bytes]) -> None:
    try:
        descriptor = stream.fileno()
    except (io.UnsupportedOperation, AttributeError):  # an in-memory stream: nothing to sync
        return
    os.fsync(descriptor)


def encode_line(doc: Mapping[str, Any]) -> bytes:
    """One document as a compact JSON line (UTF-8, newline-terminated). NaN or infinity is an
    error: documents hold null for a missing value (`documents._json_value`), never NaN."""
    try:
        line = orjson.dumps(doc, option=_OPTIONS)
    except TypeError as exc:  # orjson.JSONEncodeError: a value JSON cannot hold
        raise JournalError(f"document not writable as JSON: {exc}") from exc
    if b"null" in line and _has_nan(doc):  # orjson writes NaN as null: look only then
        raise JournalError("document holds NaN or infinity: write null for a missing value")
    return line


def _has_nan(value: Any) -> bool:
    """True when a float in `value` (nested dicts and lists) is NaN or infinite."""
    if isinstance(value, float):
        return not math.isfinite(value)
    if isinstance(value, Mapping):
        return any(_has_nan(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return any(_has_nan(v) for v in value)
    return False


class JournalWriter:
    """Append documents to a journal file with the fsync policy above. Thread-safe."""

    def __init__(
        self,
        path: str | Path,
        *,
        fsync_interval_s: float = FSYNC_INTERVAL_S,
        stream: IO[bytes] | None = None,
    ) -> None:
        self.path = Path(path)
        self.fsync_interval_s = float(fsync_interval_s)
        self._lock = threading.Lock()
        try:
            if stream is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[bytes] = stream if stream is not None else open(self.path, "ab")
        except OSError as exc:
            raise self._error("open", exc) from exc
        self._dirty_since: float | None = None
        self._closed = False
        self.documents_written = 0
        self.fsyncs = 0
        self._stop_timer = threading.Event()
        self._timer = threading.Thread(target=self._fsync_loop, name="journal-fsync", daemon=True)
        self._timer.start()

    def _error(self, action: str, exc: OSError) -> JournalError:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
            return JournalDiskFull(
                f"disk full while trying to {action} the journal {self.path}: {exc.strerror}; "
                f"free some space, then `daq campaign resume {self.path.parent}`"
            )
        return JournalError(f"cannot {action} the journal {self.path}: {exc}")

    def write(self, doc: Mapping[str, Any]) -> None:
        """Append one document and flush it; fsync if unsynced data is older than the interval."""
        line = encode_line(doc)
        with self._lock:
            if self._closed:
                raise JournalError(f"journal {self.path} is closed")
            try:
                self._file.write(line)
                self._file.flush()
            except OSError as exc:
                raise self._error("write to", exc) from exc
            self.documents_written += 1
            now = time.monotonic()
            if self._dirty_since is None:
                self._dirty_since = now
            elif now - self._dirty_since >= self.fsync_interval_s:
                self._fsync_locked()

    def checkpoint(self) -> None:
        """Flush and fsync now (after a step's events, before its `step_done`)."""
        with self._lock:
            if not self._closed:
                self._fsync_locked()

    def _fsync_locked(self) -> None:
        try:
            self._file.flush()
            _fsync(self._file)
        except OSError as exc:
            raise self._error("fsync", exc) from exc
        self.fsyncs += 1
        self._dirty_since = None

    def _fsync_loop(self) -> None:
        while not self._stop_timer.wait(min(0.5, self.fsync_interval_s / 2)):
            with self._lock:
                if self._closed:
                    return
                if (self._dirty_since is not None
                        and time.monotonic() - self._dirty_since >= self.fsync_interval_s):
                    try:
                        self._fsync_locked()
                    except JournalError:
                        return  # the next write() reports it

    def close(self) -> None:
        """Fsync and close; safe to call twice. Raises `JournalError` if the final sync fails."""
        self._stop_timer.set()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._file.flush()
                _fsync(self._file)
            except OSError as exc:
                raise self._error("close", exc) from exc
            finally:
                try:
                    self._file.close()
                except OSError:
                    pass

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> JournalWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class Journal:
    """What a journal holds: its documents, and the torn last line dropped (if any)."""

    path: Path
    documents: list[dict[str, Any]]
    torn_tail: str | None = None
    problems: list[str] = field(default_factory=list)

    @property
    def start(self) -> dict[str, Any]:
        return self.documents[0]

    @property
    def stop(self) -> dict[str, Any] | None:
        last = self.documents[-1]
        return last if last["type"] == "stop" else None

    @property
    def complete(self) -> bool:
        """A run is complete iff its journal ends with a stop document."""
        return self.stop is not None

    @property
    def uid(self) -> str:
        return str(self.start["uid"])

    def of_type(self, kind: str) -> Iterator[dict[str, Any]]:
        return (d for d in self.documents if d["type"] == kind)

    def done_step_ids(self) -> list[str]:
        return [str(d["step_id"]) for d in self.of_type("step_done")]

    def descriptors(self) -> dict[str, dict[str, Any]]:
        """Descriptor uid -> descriptor."""
        return {d["uid"]: d for d in self.of_type("descriptor")}

    def events(self, stream: str) -> Iterator[dict[str, Any]]:
        wanted = {u for u, d in self.descriptors().items() if d["name"] == stream}
        return (d for d in self.of_type("event") if d["descriptor"] in wanted)


@dataclass
class JournalScan:
    """What a streaming read of a journal found besides its documents (filled as it goes)."""

    path: Path
    torn_tail: str | None = None
    problems: list[str] = field(default_factory=list)
    n_documents: int = 0
    skipped_lines: list[int] = field(default_factory=list)


def iter_journal(path: str | Path, *, scan: JournalScan | None = None,
                 digest: Any = None) -> Iterator[dict[str, Any]]:
    """The documents of a journal (file or run directory), read one line at a time.

    Same tolerance as `read_journal`: a torn last line, and any unreadable line after the
    start document, is dropped and reported in `scan` (`problems`, `skipped_lines`). `digest`
    (a `hashlib` object) is updated with every byte read, so one pass also checksums the file.
    """
    path = journal_path(path)
    scan = scan if scan is not None else JournalScan(path)
    try:
        stream = path.open("rb")
    except FileNotFoundError:
        raise JournalError(f"{path}: no journal here (is it a run directory?)") from None
    except OSError as exc:
        raise JournalError(f"{path}: cannot read the journal: {exc}") from exc
    with stream:
        try:
            line = stream.readline()
            number = 0
            while line:
                following = stream.readline()
                number += 1
                if digest is not None:
                    digest.update(line)
                is_last = not following
                ended_cleanly = line.endswith(b"\n")
                body = line[:-1] if ended_cleanly else line
                try:
                    doc = json.loads(body)
                    check_document(doc, where=f"{path}:{number}")
                except (ValueError, DocumentError) as exc:
                    if is_last:
                        scan.torn_tail = body.decode(errors="replace")
                        scan.problems.append(
                            f"{path}:{number}: dropped a torn last line ({len(body)} bytes)")
                        break
                    if scan.n_documents == 0:
                        raise JournalError(f"{path}:{number}: unreadable journal line: {exc}") from exc
                    scan.skipped_lines.append(number)
                    scan.problems.append(f"{path}:{number}: skipped an unreadable line "
                                         f"({len(body)} bytes): {str(exc)[:120]}")
                    line = following
                    continue
                if is_last and not ended_cleanly:
                    scan.problems.append(
                        f"{path}:{number}: last line lacks its newline (kept; it parses)")
                if scan.n_documents == 0 and doc["type"] != "start":
                    raise JournalError(f"{path}:1: a journal must begin with a start document, "
                                       f"found {doc['type']!r}")
                scan.n_documents += 1
                yield doc
                line = following
        except OSError as exc:
            raise JournalError(f"{path}: cannot read the journal: {exc}") from exc
    if scan.n_documents == 0:
        raise JournalError(f"{path}: the journal holds no document")


def read_start(path: str | Path) -> dict[str, Any]:
    """The start document of a journal (its first line), without reading the rest."""
    for doc in iter_journal(path):
        return doc
    raise JournalError(f"{journal_path(path)}: the journal holds no document")  # pragma: no cover


def read_journal(path: str | Path) -> Journal:
    """Read a journal (file or run directory), dropping and reporting one torn last line."""
    path = journal_path(path)
    scan = JournalScan(path)
    documents = list(iter_journal(path, scan=scan))
    return Journal(path=path, documents=documents, torn_tail=scan.torn_tail,
                   problems=scan.problems)


POSE_STREAM = "pose"
RSSI_STREAM = "rssi"


@dataclass
class JournalIndex:
    """A journal read in one streaming pass, keeping only what does not grow with its events."""

    path: Path
    start: dict[str, Any]
    stop: dict[str, Any] | None
    descriptor_docs: dict[str, dict[str, Any]]
    step_done_docs: list[dict[str, Any]]
    n_events: int
    n_events_by_stream: dict[str, int]
    n_events_by_step: dict[str, int]
    last_poses: dict[str, tuple[float, float, float]]
    torn_tail: str | None = None
    problems: list[str] = field(default_factory=list)
    skipped_lines: list[int] = field(default_factory=list)

    @property
    def uid(self) -> str:
        return str(self.start["uid"])

    @property
    def complete(self) -> bool:
        return self.stop is not None

    @property
    def n_rssi(self) -> int:
        return self.n_events_by_stream.get(RSSI_STREAM, 0)

    def done_step_ids(self) -> list[str]:
        return [str(d["step_id"]) for d in self.step_done_docs]

    def descriptors(self) -> dict[str, dict[str, Any]]:
        return dict(self.descriptor_docs)

    def of_type(self, kind: str) -> Iterator[dict[str, Any]]:
        """Documents of `kind` the summary keeps (start, stop, descriptor, step_done)."""
        if kind == "start":
            return iter([self.start])
        if kind == "stop":
            return iter([self.stop] if self.stop else [])
        if kind == "descriptor":
            return iter(self.descriptor_docs.values())
        if kind == "step_done":
            return iter(self.step_done_docs)
        raise JournalError(f"a journal summary keeps no {kind!r} documents; read the journal")


def summarize_journal(path: str | Path) -> JournalIndex:
    """Stream a journal (file or run directory) into a `JournalIndex`."""
    path = journal_path(path)
    scan = JournalScan(path)
    start: dict[str, Any] | None = None
    last: dict[str, Any] | None = None
    descriptors: dict[str, dict[str, Any]] = {}
    stream_of: dict[str, str] = {}
    steps_done: list[dict[str, Any]] = []
    by_stream: dict[str, int] = {}
    by_step: dict[str, int] = {}
    poses: dict[str, tuple[float, float, float]] = {}
    n_events = 0
    for doc in iter_journal(path, scan=scan):
        kind = doc["type"]
        last = doc
        if start is None:
            start = doc
        elif kind == "descriptor":
            descriptors[doc["uid"]] = doc
            stream_of[doc["uid"]] = doc.get("name", "")
        elif kind == "event":
            n_events += 1
            stream = stream_of.get(doc.get("descriptor", ""), "")
            by_stream[stream] = by_stream.get(stream, 0) + 1
            step = doc.get("step_id")
            if step is not None:
                by_step[str(step)] = by_step.get(str(step), 0) + 1
            if stream == POSE_STREAM:
                _note_pose(poses, doc.get("data") or {})
        elif kind == "step_done":
            steps_done.append(doc)
    assert start is not None and last is not None  # iter_journal raises on an empty journal
    return JournalIndex(
        path=path, start=start, stop=last if last["type"] == "stop" else None,
        descriptor_docs=descriptors, step_done_docs=steps_done, n_events=n_events,
        n_events_by_stream=by_stream, n_events_by_step=by_step, last_poses=poses,
        torn_tail=scan.torn_tail, problems=scan.problems, skipped_lines=scan.skipped_lines)


def _note_pose(poses: dict[str, tuple[float, float, float]], data: Mapping[str, Any]) -> None:
    import math

    values = [data.get(k) for k in ("x_m", "y_m", "heading_deg")]
    if isinstance(data.get("robot"), str) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
        poses[data["robot"]] = (float(values[0]), float(values[1]), float(values[2]))  # type: ignore[arg-type]
