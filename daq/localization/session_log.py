"""A calibration session on disk: every measurement saved as it is taken, so that a session
stopped by a crash, a lost link or the operator resumes where it stopped.

The log is JSON lines beside the calibration file (`<dir>/<robot>.session.jsonl`): a header
(robot, procedures, their parameters, truth source), then one line per measurement run
(procedure, run key, the run's values) and one per finished procedure (the calibration it left
and its summary). Each line is flushed and fsynced before the procedure goes on. A torn last
line (a crash mid-write) is ignored. A finished session is renamed `.session.done.jsonl`.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from daq.errors import ConfigError

SUFFIX = ".session.jsonl"
DONE_SUFFIX = ".session.done.jsonl"


class SessionLogError(ConfigError, ValueError):
    """A session log that cannot be started or resumed as asked; the message names the file."""


def session_path(calibration_file: str | Path) -> Path:
    """The session log that belongs to `calibration_file` (`rx1.yaml` -> `rx1.session.jsonl`)."""
    p = Path(calibration_file)
    return p.with_name(p.stem + SUFFIX)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "item") and callable(value.item):  # numpy scalars
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


class SessionLog:
    """Measurements of one calibration session, appended and fsynced one line at a time."""

    def __init__(self, path: Path, header: dict[str, Any], runs: dict[tuple[str, str], Any],
                 done: dict[str, dict[str, Any]]) -> None:
        self.path = path
        self.header = header
        self.runs = runs  # (procedure, run key) -> the run's values
        self.done = done  # procedure -> {"calibration": mapping, "summary": mapping}
        self.resumed_runs = 0

    # -- opening -----------------------------------------------------------------------------
    @classmethod
    def start(cls, path: str | Path, header: dict[str, Any]) -> SessionLog:
        """A new session; refuses to overwrite an unfinished one."""
        p = Path(path)
        if p.exists():
            raise SessionLogError(
                f"{p}: an unfinished calibration session is saved here ({cls._count(p)} "
                f"measurements): continue it with --resume, or delete the file to start again")
        p.parent.mkdir(parents=True, exist_ok=True)
        log = cls(p, dict(header), {}, {})
        log._append({"type": "session", **header})
        return log

    @classmethod
    def resume(cls, path: str | Path, header: dict[str, Any]) -> SessionLog:
        """The saved session at `path`; its header must match `header` (same robot, procedures
        and parameters), else the measurements would not belong together."""
        p = Path(path)
        if not p.exists():
            raise SessionLogError(f"{p}: no unfinished calibration session to resume")
        lines = cls._read(p)
        if not lines or lines[0].get("type") != "session":
            raise SessionLogError(f"{p}: not a calibration session log (no header line)")
        saved = {k: v for k, v in lines[0].items() if k != "type"}
        want = _jsonable(header)
        if saved != want:
            diff = sorted(k for k in set(saved) | set(want) if saved.get(k) != want.get(k))
            raise SessionLogError(
                f"{p}: the saved session differs in {', '.join(diff)} (saved "
                f"{ {k: saved.get(k) for k in diff} }, asked { {k: want.get(k) for k in diff} }); "
                f"resume with the same command, or delete the file to start again")
        runs: dict[tuple[str, str], Any] = {}
        done: dict[str, dict[str, Any]] = {}
        for rec in lines[1:]:
            if rec.get("type") == "run":
                runs[(rec["procedure"], rec["key"])] = rec["run"]
            elif rec.get("type") == "done":
                done[rec["procedure"]] = {"calibration": rec["calibration"],
                                          "summary": rec.get("summary", {})}
        return cls(p, saved, runs, done)

    @staticmethod
    def _read(path: Path) -> list[dict[str, Any]]:
        out = []
        text = path.read_text(encoding="utf-8", errors="replace")
        lines = text.split("\n")
        for i, line in enumerate(lines):
            if not line.strip():
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError as exc:
                if i >= len(lines) - 2:  # the torn tail of a crash mid-write
                    break
                raise SessionLogError(f"{path}:{i + 1}: not a JSON line ({exc.msg})") from None
        return out

    @classmethod
    def _count(cls, path: Path) -> int:
        try:
            return sum(1 for r in cls._read(path) if r.get("type") == "run")
        except SessionLogError:
            return 0

    # -- recording ---------------------------------------------------------------------------
    def _append(self, record: dict[str, Any]) -> None:
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(json.dumps(_jsonable(record), separators=(",", ":")) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def measured(self, procedure: str, key: str, measure: Callable[[], Any]) -> tuple[Any, bool]:
        """The run `key` of `procedure`: from the log when it was taken before (True), else
        `measure()` saved before it is returned (False)."""
        if (procedure, key) in self.runs:
            self.resumed_runs += 1
            return self.runs[(procedure, key)], True
        run = measure()
        self._append({"type": "run", "procedure": procedure, "key": key, "run": run})
        self.runs[(procedure, key)] = _jsonable(run)
        return run, False

    def procedure_done(self, procedure: str, calibration: dict[str, Any],
                       summary: dict[str, Any]) -> None:
        self._append({"type": "done", "procedure": procedure, "calibration": calibration,
                      "summary": summary})
        self.done[procedure] = {"calibration": _jsonable(calibration),
                                "summary": _jsonable(summary)}

    def finish(self) -> Path:
        """The session ended with its calibration written: keep the log as `.session.done.jsonl`."""
        target = self.path.with_name(self.path.name.removesuffix(SUFFIX) + DONE_SUFFIX)
        os.replace(self.path, target)
        return target
