"""Run documents (the event-model shape): start, descriptor, event, step_done, stop.

Every document is a plain JSON-able dict with a `type` key. Times (`time`) are wall-clock seconds
since the Unix epoch, taken from the run's `Clock`. Each stream is described once by a
descriptor whose `data_keys` give dtype, shape and units for every key its events carry.
"""

from __future__ import annotations

import datetime as _dt
import math
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from daq.errors import DataError

DOCUMENT_TYPES = ("start", "descriptor", "event", "step_done", "stop")
EXIT_STATUSES = ("success", "abort", "fail")
DTYPES = ("number", "integer", "string", "boolean", "array")

_REQUIRED: dict[str, tuple[str, ...]] = {
    "start": ("uid", "time", "campaign"),
    "descriptor": ("uid", "run_start", "name", "data_keys", "time"),
    "event": ("descriptor", "seq_num", "time", "data", "timestamps"),
    "step_done": ("run_start", "step_id", "time"),
    "stop": ("run_start", "time", "exit_status", "reason"),
}


class DocumentError(DataError, ValueError):
    """A document is malformed (missing key, unknown type, data without units...)."""


@dataclass(frozen=True)
class DataKey:
    """One recorded quantity: JSON dtype, shape ([] = scalar), units ("" = dimensionless)."""

    dtype: str
    units: str
    shape: tuple[int, ...] = ()
    source: str = ""

    def to_dict(self) -> dict[str, Any]:
        if self.dtype not in DTYPES:
            raise DocumentError(f"data key dtype {self.dtype!r} is not one of {DTYPES}")
        return {"dtype": self.dtype, "shape": list(self.shape), "units": self.units,
                "source": self.source}


def new_uid(campaign: str, wall_time_s: float) -> str:
    """A readable, unique run id: `<UTC yyyymmddTHHMMSS>-<campaign>-<6 hex>`."""
    stamp = _dt.datetime.fromtimestamp(wall_time_s, tz=_dt.UTC).strftime("%Y%m%dT%H%M%S")
    safe = "".join(c if c.isalnum() or c in "-_" else "-" for c in campaign)[:40] or "run"
    return f"{stamp}-{safe}-{uuid.uuid4().hex[:6]}"


def start_document(
    *,
    uid: str,
    time_s: float,
    campaign: str,
    campaign_yaml: str = "",
    robots: Mapping[str, Any] | None = None,
    calibration: Mapping[str, Any] | None = None,
    plan: Mapping[str, Any] | None = None,
    step_ids: list[str] | None = None,
    resumes: list[str] | None = None,
    version: str = "",
    notes: str = "",
    **extra: Any,
) -> dict[str, Any]:
    """The first document of a run: what was run, on what, with which calibration."""
    doc: dict[str, Any] = {
        "type": "start",
        "uid": uid,
        "time": float(time_s),
        "campaign": campaign,
        "campaign_yaml": campaign_yaml,
        "robots": dict(robots or {}),
        "calibration": dict(calibration or {}),
        "plan": dict(plan or {}),
        "step_ids": list(step_ids or []),
        "resumes": list(resumes or []),
        "version": version,
        "notes": notes,
    }
    doc.update(extra)
    return doc


def descriptor_document(
    *, run_start: str, name: str, data_keys: Mapping[str, DataKey], time_s: float
) -> dict[str, Any]:
    """Describe stream `name` once: every key with dtype, shape and units."""
    if not data_keys:
        raise DocumentError(f"descriptor for stream {name!r} has no data keys")
    return {
        "type": "descriptor",
        "uid": f"{run_start}/{name}",
        "run_start": run_start,
        "name": name,
        "data_keys": {key: value.to_dict() for key, value in data_keys.items()},
        "time": float(time_s),
    }


def event_document(
    *,
    descriptor: Mapping[str, Any],
    seq_num: int,
    time_s: float,
    data: Mapping[str, Any],
    timestamps: Mapping[str, float] | None = None,
    step_id: str | None = None,
) -> dict[str, Any]:
    """One reading of a stream; `data` keys must all be described by `descriptor`.

    `timestamps` gives per-key reading times (s) for keys read at another time than `time`;
    a key absent from it was read at `time`.
    """
    keys = descriptor["data_keys"]
    if not keys.keys() >= data.keys():
        unknown = [k for k in data if k not in keys]
        raise DocumentError(
            f"event for stream {descriptor['name']!r} has undescribed key(s) {unknown}; "
            f"described: {sorted(keys)}"
        )
    values: dict[str, Any] = {}
    for k, v in data.items():  # the common plain values inline: one event per sample
        kind = type(v)
        if kind is float:
            values[k] = v if v - v == 0.0 else None  # NaN and ±inf -> None
        elif kind is str or kind is int or v is None:
            values[k] = v
        else:
            values[k] = _json_value(v)
    return {
        "type": "event",
        "descriptor": descriptor["uid"],
        "seq_num": int(seq_num),
        "time": float(time_s),
        "data": values,
        "timestamps": dict(timestamps) if timestamps is not None else {},
        "step_id": step_id,
    }


def step_done_document(
    *, run_start: str, step_id: str, time_s: float, n_events: int, **extra: Any
) -> dict[str, Any]:
    """Written after the step's events are flushed and fsynced: the step need not be redone."""
    doc = {"type": "step_done", "run_start": run_start, "step_id": step_id,
           "time": float(time_s), "n_events": int(n_events)}
    doc.update(extra)
    return doc


def stop_document(
    *,
    run_start: str,
    time_s: float,
    exit_status: str,
    reason: str = "",
    num_events: Mapping[str, int] | None = None,
    steps_done: int = 0,
    steps_planned: int = 0,
) -> dict[str, Any]:
    """The last document: how the run ended and what it recorded."""
    if exit_status not in EXIT_STATUSES:
        raise DocumentError(f"exit_status {exit_status!r} is not one of {EXIT_STATUSES}")
    return {
        "type": "stop",
        "run_start": run_start,
        "time": float(time_s),
        "exit_status": exit_status,
        "reason": reason,
        "num_events": dict(num_events or {}),
        "steps_done": int(steps_done),
        "steps_planned": int(steps_planned),
    }


def _json_value(value: Any) -> Any:
    """Numbers as plain floats/ints; NaN/inf become None (JSON has no NaN)."""
    kind = type(value)
    if kind is float:
        return value if math.isfinite(value) else None
    if kind is str or kind is int or value is None or kind is bool:
        return value
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if hasattr(value, "item"):  # numpy scalar
        return _json_value(value.item())
    if isinstance(value, (list, tuple)):
        return [_json_value(v) for v in value]
    return value


def check_document(doc: Any, *, where: str = "document") -> str:
    """Check a document's type and required keys; returns its type."""
    if not isinstance(doc, dict):
        raise DocumentError(f"{where}: expected a JSON object, got {type(doc).__name__}")
    kind = doc.get("type")
    if kind not in _REQUIRED:
        raise DocumentError(f"{where}: unknown document type {kind!r}; expected one of "
                            f"{DOCUMENT_TYPES}")
    missing = [k for k in _REQUIRED[kind] if k not in doc]
    if missing:
        raise DocumentError(f"{where}: {kind} document lacks {missing}")
    if kind == "descriptor":
        for key, spec in doc["data_keys"].items():
            if not isinstance(spec, dict) or "units" not in spec or "dtype" not in spec:
                raise DocumentError(f"{where}: data key {key!r} of stream {doc['name']!r} "
                                    f"needs dtype and units")
    return str(kind)
