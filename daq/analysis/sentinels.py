"""Sentinels for "not heard" in an RSSI column (dBm): values that stand for a scan without the
transmitter, not for a received power, and must never be fitted as power.

Three sources, each counted: values the user names (`--not-heard-dbm`), values below the
physical floor (`floor_dbm`, −150 dBm by default), and an implausible spike at the table's
minimum: a value far below every other one, or one occurring far more often than the values just
above it (a receiver that reports a fixed number instead of nothing).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

SPIKE_MIN_COUNT = 5
SPIKE_MIN_FRACTION = 0.005
SPIKE_GAP_DB = 10.0  # a minimum this far below the next value is not the tail of a distribution
SPIKE_NEIGHBOUR_DB = 3.0
SPIKE_RATIO = 2.0  # times the mean count per distinct value within SPIKE_NEIGHBOUR_DB above


@dataclass(frozen=True)
class NotHeard:
    """Which samples are "not heard" sentinels and why (counts per reason; values in dBm)."""

    mask: np.ndarray = field(repr=False)
    n_named: int
    n_below_floor: int
    n_spike: int
    spike_dbm: float | None
    floor_dbm: float
    named_dbm: tuple[float, ...]

    @property
    def n(self) -> int:
        return int(np.count_nonzero(self.mask))

    def to_dict(self) -> dict[str, object]:
        return {"n_not_heard": self.n, "n_named": self.n_named, "n_below_floor": self.n_below_floor,
                "n_spike_at_minimum": self.n_spike, "spike_dbm": self.spike_dbm,
                "floor_dbm": self.floor_dbm, "not_heard_dbm": list(self.named_dbm)}

    def warning(self) -> str | None:
        return not_heard_warning(self.to_dict())


def not_heard_warning(report: dict[str, object]) -> str | None:
    """The one-line warning for a `NotHeard.to_dict()` report; None when nothing was found."""
    n = int(report["n_not_heard"])  # type: ignore[call-overload]
    if not n:
        return None
    parts = []
    if report["n_named"]:
        named = report["not_heard_dbm"]
        parts.append(f"{report['n_named']} equal to --not-heard-dbm "
                     + ", ".join(f"{v:g}" for v in named))  # type: ignore[attr-defined]
    if report["n_below_floor"]:
        parts.append(f"{report['n_below_floor']} below the physical floor "
                     f"{report['floor_dbm']:g} dBm")
    if report["n_spike_at_minimum"]:
        parts.append(f"{report['n_spike_at_minimum']} at an implausible spike at the table "
                     f"minimum {report['spike_dbm']:g} dBm")
    return (f"{n} RSSI values are 'not heard' sentinels, not power (" + "; ".join(parts)
            + "): treated as lost samples (censored with tobit)")


def merge_not_heard(reports: Sequence[dict[str, object]]) -> dict[str, object]:
    """Reports of pieces of one table summed (a spike is judged within each piece)."""
    if not reports:
        return not_heard(np.zeros(0)).to_dict()
    out = dict(reports[0])
    for key in ("n_not_heard", "n_named", "n_below_floor", "n_spike_at_minimum"):
        out[key] = int(sum(int(r[key]) for r in reports))  # type: ignore[call-overload]
    spikes = sorted({float(r["spike_dbm"]) for r in reports  # type: ignore[arg-type]
                     if r["spike_dbm"] is not None})
    out["spike_dbm"] = spikes[0] if spikes else None
    return out


def minimum_spike(rssi_dbm: np.ndarray) -> float | None:
    """The table minimum (dBm) when it is an implausible spike, else None (finite values only)."""
    v = np.asarray(rssi_dbm, dtype=float)
    finite = np.isfinite(v)
    if not finite.all():
        v = v[finite]
    if v.size < 2 * SPIKE_MIN_COUNT:
        return None
    lo = float(v.min())
    at_min = np.abs(v - lo) <= 1e-9 * max(1.0, abs(lo))
    c0 = int(np.count_nonzero(at_min))
    if c0 < max(SPIKE_MIN_COUNT, SPIKE_MIN_FRACTION * v.size) or c0 == v.size:
        return None
    others = ~at_min
    if float(np.min(v, where=others, initial=np.inf)) - lo > SPIKE_GAP_DB:
        return lo
    near = v[others & (v <= lo + SPIKE_NEIGHBOUR_DB)]
    if near.size == 0:
        return lo
    per_value = near.size / np.unique(near).size
    return lo if c0 > SPIKE_RATIO * per_value else None


def not_heard(rssi_dbm: np.ndarray, *, named_dbm: Sequence[float] = (), floor_dbm: float = -150.0,
              detect_spike: bool = True) -> NotHeard:
    """The sentinel mask of an RSSI column (dBm): named values, values below `floor_dbm`, and
    (with `detect_spike`) a spike at the minimum of what remains."""
    v = np.asarray(rssi_dbm, dtype=float)
    finite = np.isfinite(v)
    named = np.zeros(v.size, bool)
    for value in named_dbm:
        named |= finite & (np.abs(v - float(value)) <= 1e-6)
    below = finite & ~named & (v < floor_dbm)
    mask = named | below
    spike_mask = np.zeros(v.size, bool)
    spike = (minimum_spike(np.where(mask, np.nan, v) if mask.any() else v) if detect_spike
             else None)
    if spike is not None:
        spike_mask = finite & ~mask & (np.abs(v - spike) <= 1e-9 * max(1.0, abs(spike)))
        mask = mask | spike_mask
    return NotHeard(mask=mask, n_named=int(named.sum()), n_below_floor=int(below.sum()),
                    n_spike=int(spike_mask.sum()), spike_dbm=spike, floor_dbm=float(floor_dbm),
                    named_dbm=tuple(float(x) for x in named_dbm))
