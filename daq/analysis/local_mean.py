"""Local mean over small-scale fading: a window of W = w·λ metres along the route, linear power."""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pandas as pd

from daq.analysis.errors import AnalysisError

_DB_TO_NEPER = math.log(10.0) / 10.0


def db_to_linear(power_db: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """10^(P/10) as exp(P·ln10/10) (the same to a few ulps, several times faster than a power);
    `out` (may be `power_db` itself) receives it without a new array."""
    out = np.multiply(power_db, _DB_TO_NEPER, out=out)
    return np.exp(out, out=out)


@dataclass(frozen=True)
class LocalMean:
    """Local-mean power (dBm) per sample for one window, with its window size and sample counts."""

    window_lambda: float
    window_m: float
    mean_db: np.ndarray  # local mean per sample, dB (NaN where the sample's power is NaN)
    n_window: np.ndarray  # valid samples in each sample's window, N_W (per row)
    n_censored: np.ndarray  # censored samples inside each window
    average: str
    min_samples: int
    n_positions: np.ndarray | None = None  # distinct route positions among each window's samples

    @cached_property
    def median_positions(self) -> float:
        """Median over samples of the distinct positions in their window (NaN if not counted)."""
        if self.n_positions is None:
            return float("nan")
        return _median_count(self.n_positions[self._finite])

    @cached_property
    def _finite(self) -> np.ndarray:
        return np.isfinite(self.mean_db)

    @cached_property
    def _valid_n(self) -> np.ndarray:
        return self.n_window[self._finite]

    @cached_property
    def median_n(self) -> float:
        return _median_count(self._valid_n)

    @cached_property
    def min_n(self) -> int:
        n = self._valid_n
        return int(n.min()) if n.size else 0

    @cached_property
    def fraction_below_min(self) -> float:
        """Fraction of samples whose window holds fewer than `min_samples` samples."""
        n = self._valid_n
        return float(np.mean(n < self.min_samples)) if n.size else float("nan")


def _median_count(n: np.ndarray) -> float:
    """`np.median` of non-negative integer counts, from their histogram (NaN when empty)."""
    if n.size == 0:
        return float("nan")
    cumulative = np.cumsum(np.bincount(n))
    below, above = np.searchsorted(cumulative, [(n.size - 1) // 2 + 1, n.size // 2 + 1])
    return (float(below) + float(above)) / 2.0


@dataclass(frozen=True)
class _Basis:
    """What every window of one local-mean computation shares: samples sorted by (group, s),
    group bounds, and cumulative sums restarted at each group (so a group's local means do not
    depend on the other groups' samples)."""

    ks: np.ndarray  # route distance, sorted within groups
    order: np.ndarray | None
    valid: np.ndarray
    starts: np.ndarray  # first sorted index of each group
    ends: np.ndarray
    cum_v: np.ndarray
    cum_n: np.ndarray
    cum_c: np.ndarray | None
    cum_p: np.ndarray  # running count of valid samples at a new position (s above the last)
    average: str


CHUNK = 1 << 20  # rows per piece of work where a whole-table temporary is not needed


def _cumulative(values: np.ndarray, gs: np.ndarray, starts: np.ndarray,
                slots: np.ndarray) -> np.ndarray:
    """Per-group running sums with a leading 0 per group (length n + groups); `slots` is each
    sample's index into the result (i + group + 1). Integer sums are exact from one running
    sum (of the index type: a sum of counts never exceeds the row count); float sums restart
    at each group (pandas' compensated cumulative sum)."""
    if values.dtype.kind in "biu":
        running = np.cumsum(values, dtype=slots.dtype)
        before = np.r_[0, running[starts[1:] - 1]].astype(slots.dtype) if starts.size \
            else np.zeros(0, slots.dtype)
        running -= np.repeat(before, np.diff(np.r_[starts, values.size]))
        out = np.zeros(values.size + starts.size, dtype=running.dtype)
        out[slots] = running
        return out
    out = np.zeros(values.size + starts.size)
    # whole groups at a time, about CHUNK rows each: temporaries of a chunk, not of the table
    cut = starts[np.unique(np.searchsorted(starts, np.arange(0, values.size, CHUNK),
                                           side="right") - 1)] if starts.size else starts
    for a, z in zip(cut.tolist(), np.r_[cut[1:], values.size].tolist(), strict=True):
        running = pd.Series(values[a:z]).groupby(gs[a:z], sort=False).cumsum().to_numpy()
        out[slots[a:z]] = running
    return out


def _basis(s: np.ndarray, p: np.ndarray, *, groups: np.ndarray | None, censored: np.ndarray | None,
           average: str, linear: np.ndarray | None) -> _Basis:
    g = np.zeros(s.size, dtype=np.int64) if groups is None else np.asarray(groups, dtype=np.int64)
    c = np.zeros(s.size, dtype=bool) if censored is None else np.asarray(censored, dtype=bool)
    valid = np.isfinite(p) & np.isfinite(s)
    if average == "linear":
        value = db_to_linear(p) if linear is None else np.asarray(linear, dtype=float)
    else:
        value = p
    all_valid = bool(valid.all())
    if not all_valid:
        value = np.where(valid, value, 0.0)
    key = s if all_valid else np.where(np.isfinite(s), s, 0.0)
    # Rows in route order (the pipeline's) need no sort.
    presorted = bool(np.all((g[1:] > g[:-1]) | ((g[1:] == g[:-1]) & (key[1:] >= key[:-1]))))
    order = None if presorted else np.lexsort((key, g))
    take = (lambda a: a) if order is None else (lambda a: a[order])  # noqa: E731
    ks, gs = take(key), take(g)
    starts = np.flatnonzero(np.r_[True, gs[1:] != gs[:-1]]) if gs.size else np.zeros(0, np.int64)
    ends = np.r_[starts[1:], gs.size].astype(np.int64)
    index = _index_dtype(gs.size + starts.size)
    slots = np.repeat(np.arange(starts.size, dtype=index), ends - starts)
    slots += np.arange(1, gs.size + 1, dtype=index)  # i + group + 1
    cum_v = _cumulative(take(value), gs, starts, slots)
    del value
    cum_n = _cumulative(take(valid), gs, starts, slots)
    cum_c = _cumulative(take(c), gs, starts, slots) if bool(c.any()) else None
    cum_p = _cumulative(_new_positions(ks, gs, take(valid)), gs, starts, slots)
    return _Basis(ks, order, valid, starts, ends, cum_v, cum_n, cum_c, cum_p, average)


def _index_dtype(size: int) -> type[np.signedinteger]:
    """int32 for indices and counts up to `size` where they fit (half the memory), else int64."""
    return np.int32 if size < 2**31 - 1 else np.int64


def _new_positions(ks: np.ndarray, gs: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """1 at each valid sample whose route distance exceeds the previous valid sample's of its
    group (or that starts the group), else 0: samples in (group, s) order. Samples at one place
    are all inside a window or all outside, so a window's sum counts its distinct positions."""
    if ks.size == 0:
        return np.zeros(0, bool)
    if valid.all():
        new = np.empty(ks.size, bool)
        new[0] = True
        np.greater(np.diff(ks), 1e-9, out=new[1:])
        new[1:] |= gs[1:] != gs[:-1]
        return new
    idx = np.flatnonzero(valid)
    flags = np.zeros(ks.size, bool)
    if idx.size:
        kv, gv = ks[idx], gs[idx]
        flags[idx] = np.r_[True, (gv[1:] != gv[:-1]) | (kv[1:] - kv[:-1] > 1e-9)]
    return flags


def _window(b: _Basis, window_lambda: float, window_m: float, min_samples: int) -> LocalMean:
    half = window_m / 2.0
    ks = b.ks
    index = b.cum_n.dtype  # indices into the cumulative arrays, of their size
    lo = np.empty(ks.size, dtype=index)
    hi = np.empty(ks.size, dtype=index)
    for g, (a, z) in enumerate(zip(b.starts.tolist(), b.ends.tolist(), strict=True)):
        part = ks[a:z]
        lo[a:z] = np.searchsorted(part, part - half, side="left")
        lo[a:z] += a + g
        hi[a:z] = np.searchsorted(part, part + half, side="right")
        hi[a:z] += a + g
    count_sorted = _counts(b.cum_n, lo, hi)
    positions_sorted = _counts(b.cum_p, lo, hi)
    mean = _window_sums(b.cum_v, lo, hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean /= count_sorted
        mean_db_sorted = np.log10(mean, out=mean) if b.average == "linear" else mean
    if b.average == "linear":
        mean_db_sorted *= 10.0
    n = ks.size
    if b.order is None:
        mean_db, n_window, n_positions = mean_db_sorted, count_sorted, positions_sorted
        n_cens = (_counts(b.cum_c, lo, hi) if b.cum_c is not None
                  else np.zeros(n, dtype=np.int32))
    else:
        mean_db = np.empty(n)
        n_window = np.empty(n, dtype=np.int32)
        n_cens = np.zeros(n, dtype=np.int32)
        mean_db[b.order] = mean_db_sorted
        n_window[b.order] = count_sorted
        n_positions = np.empty(n, dtype=np.int32)
        n_positions[b.order] = positions_sorted
        if b.cum_c is not None:
            n_cens[b.order] = _counts(b.cum_c, lo, hi)
    if not b.valid.all():
        mean_db[~b.valid] = np.nan
    return LocalMean(
        window_lambda=float(window_lambda),
        window_m=float(window_m),
        mean_db=mean_db,
        n_window=n_window,
        n_censored=n_cens,
        average=b.average,
        min_samples=int(min_samples),
        n_positions=n_positions,
    )


def _counts(cum: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Window counts from a cumulative count, as int32 (exact: a window holds < 2³¹ samples)."""
    return _window_sums(cum, lo, hi).astype(np.int32, copy=False)


def _window_sums(cum: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """cum[hi] − cum[lo], the second gather taken a chunk at a time."""
    out = np.take(cum, hi)
    for a in range(0, out.size, CHUNK):
        out[a:a + CHUNK] -= np.take(cum, lo[a:a + CHUNK])
    return out


def _check(s: np.ndarray, p: np.ndarray, window_lambda: float, average: str) -> None:
    if s.shape != p.shape or s.ndim != 1:
        raise AnalysisError("local mean: route distance and power must be 1-D of equal length")
    if not np.isfinite(window_lambda) or window_lambda <= 0:
        raise AnalysisError(f"local mean: window must be > 0 wavelengths, got {window_lambda}")
    if average not in ("linear", "db"):
        raise ValueError(f"average must be 'linear' or 'db', got {average!r}")


def local_mean(
    route_s_m: np.ndarray,
    power_db: np.ndarray,
    *,
    window_lambda: float,
    wavelength_m: float,
    groups: np.ndarray | None = None,
    censored: np.ndarray | None = None,
    average: str = "linear",
    min_samples: int = 10,
    linear: np.ndarray | None = None,
) -> LocalMean:
    """P̄_W(s_i) = 10 log10 mean{10^(P_j/10) : |s_j − s_i| ≤ W/2}, per group (route/link).

    `route_s_m` is the route distance (m) of each sample; `power_db` may hold NaN (lost
    samples: they are not averaged). `average="db"` averages dB values, for comparison only.
    `linear` may pass 10^(P/10) precomputed when several windows share one power array.
    """
    s = np.asarray(route_s_m, dtype=float)
    p = np.asarray(power_db, dtype=float)
    _check(s, p, window_lambda, average)
    window_m = window_lambda * wavelength_m
    basis = _basis(s, p, groups=groups, censored=censored, average=average, linear=linear)
    return _window(basis, window_lambda, window_m, min_samples)


def local_means(
    route_s_m: np.ndarray,
    power_db: np.ndarray,
    *,
    windows_lambda: Sequence[float],
    wavelength_m: float,
    groups: np.ndarray | None = None,
    censored: np.ndarray | None = None,
    average: str = "linear",
    min_samples: int = 10,
    linear: np.ndarray | None = None,
) -> dict[float, LocalMean]:
    """`local_mean` for several windows at once (the sort and cumulative sums are shared)."""
    return dict(iter_local_means(route_s_m, power_db, windows_lambda=windows_lambda,
                                 wavelength_m=wavelength_m, groups=groups, censored=censored,
                                 average=average, min_samples=min_samples, linear=linear))


def iter_local_means(
    route_s_m: np.ndarray,
    power_db: np.ndarray,
    *,
    windows_lambda: Sequence[float],
    wavelength_m: float,
    groups: np.ndarray | None = None,
    censored: np.ndarray | None = None,
    average: str = "linear",
    min_samples: int = 10,
    linear: np.ndarray | None = None,
) -> Iterator[tuple[float, LocalMean]]:
    """`local_means` one window at a time, (window in λ, local mean): a caller that is done
    with a window before the next holds one window's per-row arrays, not all of them."""
    s = np.asarray(route_s_m, dtype=float)
    p = np.asarray(power_db, dtype=float)
    for w in windows_lambda:
        _check(s, p, w, average)
    if not windows_lambda:
        return
    basis = _basis(s, p, groups=groups, censored=censored, average=average, linear=linear)
    del groups, censored, linear  # the basis holds what the windows need
    for w in windows_lambda:
        yield float(w), _window(basis, w, w * wavelength_m, min_samples)
