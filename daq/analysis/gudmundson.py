"""Gudmundson decorrelation distance Xc (m) of shadowing from its empirical autocovariance.

Pairs are separated by planar Euclidean distance h (m), never by route arc length; lag 0
(the same sample, or repeated positions while standing) is excluded because fading residue
and noise add a white nugget there. Default estimate: a line with free intercept fitted to
ln ρ(h) over the first contiguous bins with ρ > `rho_min` (Xc = −1/slope).
"""

from __future__ import annotations

import math
import warnings as warnings_module
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from daq.analysis.errors import AnalysisError

MAX_FINE_BLOCKS = 300
PAIR_CHUNK = 512
# Lags are binned as floor(h/bin + LAG_TOLERANCE): grid lags such as 0.6 m computed from
# different coordinates (0.5999999…, 0.6000000…1) fall in one bin, not in two.
LAG_TOLERANCE = 1e-6
SAME_PLACE_M = 1e-9  # separations below this are lag 0 (repeated positions)


@dataclass(frozen=True)
class GudmundsonFit:
    """Xc by log-fit (default) and exponential least squares, the binning and the bin values."""

    xc_m: float  # log-fit
    ci: tuple[float, float] | None
    ci_method: str
    xc_exp_ls_m: float | None
    xc_e1_crossing_m: float | None  # diagnostic only: biased low by the nugget
    intercept_rho: float  # exp(intercept) of the log-fit: 1 − nugget fraction
    amplitude_exp_ls: float | None
    bin_m: float
    h_max_m: float
    min_pairs: int
    rho_min: float
    n_samples: int
    n_pairs: int
    n_bins_fitted: int
    variance_db2: float
    route_length_m: float
    extent_m: float
    window_m: float | None
    block_m: float | None
    n_boot_failed: int = 0  # bootstrap resamples whose fit failed and were skipped
    h_m: np.ndarray = field(repr=False, compare=False, default_factory=lambda: np.empty(0))
    rho: np.ndarray = field(repr=False, compare=False, default_factory=lambda: np.empty(0))
    pairs: np.ndarray = field(repr=False, compare=False, default_factory=lambda: np.empty(0))
    warnings: tuple[str, ...] = ()

    @property
    def warning(self) -> str | None:
        return "; ".join(self.warnings) if self.warnings else None

    def to_dict(self) -> dict[str, object]:
        return {
            "xc_m": self.xc_m,
            "ci": list(self.ci) if self.ci else None,
            "ci_method": self.ci_method,
            "warning": self.warning,
            "xc_exp_ls_m": self.xc_exp_ls_m,
            "xc_e1_crossing_m": self.xc_e1_crossing_m,
            "intercept_rho": self.intercept_rho,
            "amplitude_exp_ls": self.amplitude_exp_ls,
            "bin_m": self.bin_m,
            "h_max_m": self.h_max_m,
            "min_pairs": self.min_pairs,
            "rho_min": self.rho_min,
            "n_samples": self.n_samples,
            "n_pairs": self.n_pairs,
            "n_bins_fitted": self.n_bins_fitted,
            "variance_db2": self.variance_db2,
            "route_length_m": self.route_length_m,
            "extent_m": self.extent_m,
            "l_over_xc": self.route_length_m / self.xc_m if self.xc_m > 0 else None,
            "xc_over_window": (self.xc_m / self.window_m) if self.window_m else None,
            "block_m": self.block_m,
            "n_boot_failed": self.n_boot_failed,
            "bins": {
                "h_m": self.h_m.tolist(),
                "rho": self.rho.tolist(),
                "pairs": self.pairs.astype(int).tolist(),
            },
            "warnings": list(self.warnings),
        }


def total_route_length_m(route_s_m: np.ndarray, codes: np.ndarray) -> float:
    """Sum over routes of the route distance covered (m): Σ (max s − min s) per route code."""
    if route_s_m.size == 0:
        return 0.0
    codes = np.asarray(codes, dtype=np.int64)
    if codes.size > 1 and bool(np.all(codes[1:] >= codes[:-1])):  # route order: one run a code
        starts = np.flatnonzero(np.r_[True, codes[1:] != codes[:-1]])
        s = np.asarray(route_s_m, dtype=float)
        return float(np.sum(np.maximum.reduceat(s, starts) - np.minimum.reduceat(s, starts)))
    if codes.min() >= 0 and codes.max() < codes.size + 1024:
        inverse = codes
    else:
        _, inverse = np.unique(codes, return_inverse=True)
    k = int(inverse.max()) + 1
    hi = np.full(k, -np.inf)
    lo = np.full(k, np.inf)
    np.maximum.at(hi, inverse, route_s_m)
    np.minimum.at(lo, inverse, route_s_m)
    seen = hi >= lo
    return float(np.sum(hi[seen] - lo[seen]))


def thinned(s: np.ndarray, codes: np.ndarray, bin_m: float) -> np.ndarray:
    """Mask of the samples kept when thinning to ≥ bin/2 along each route: the first sample of
    each bin/2 cell of route distance (samples in route order: by code, then s)."""
    if not s.size:
        return np.zeros(0, bool)
    cell = np.divide(s, bin_m / 2.0)
    np.floor(cell, out=cell)  # whole numbers as floats: equal exactly when the cells are
    keep = np.empty(s.size, bool)
    keep[0] = True
    np.not_equal(cell[1:], cell[:-1], out=keep[1:])
    keep[1:] |= codes[1:] != codes[:-1]
    return keep


def choose_stretches(n_thin: int, max_samples: int, bin_m: float, h_max_m: float,
                     rng: np.random.Generator) -> tuple[list[tuple[int, int]] | None, str]:
    """Which of `n_thin` thinned samples (route order) enter the pair sums: None for all of
    them, else seeded random contiguous stretches [a, b) of ≥ 4·h_max of route each."""
    note = f"thinned to ≥ {bin_m / 2:g} m along the route"
    if n_thin <= max_samples:
        return None, note
    stretch = max(100, int(math.ceil(4.0 * h_max_m / (bin_m / 2.0))))
    n_stretches = max(1, n_thin // stretch)
    want = max(1, max_samples // stretch)
    chosen = np.sort(rng.choice(n_stretches, size=min(want, n_stretches), replace=False))
    ranges = [(int(k) * stretch, min((int(k) + 1) * stretch, n_thin)) for k in chosen]
    return ranges, f"{note}, {chosen.size} seeded random stretches of {stretch} samples"


def _subsample(
    s: np.ndarray,
    codes: np.ndarray,
    max_samples: int,
    bin_m: float,
    h_max_m: float,
    rng: np.random.Generator,
    along_route: bool,
) -> tuple[np.ndarray, str]:
    """Indices of a subset that keeps short separations: thin to ≥ bin/2 along each route, then
    take seeded random contiguous stretches (each ≥ 4·h_max of route) up to `max_samples`."""
    if not along_route:
        pick = np.sort(rng.choice(s.size, size=max_samples, replace=False))
        return pick, "a seeded random subset"
    if np.all((codes[1:] > codes[:-1]) | ((codes[1:] == codes[:-1]) & (s[1:] >= s[:-1]))):
        thin = np.flatnonzero(thinned(s, codes, bin_m))  # in route order, as the pipeline has it
    else:
        order = np.lexsort((s, codes))
        thin = order[thinned(s[order], codes[order], bin_m)]
    ranges, note = choose_stretches(thin.size, max_samples, bin_m, h_max_m, rng)
    if ranges is None:
        return np.sort(thin), note
    pick = np.concatenate([thin[a:b] for a, b in ranges])
    return np.sort(pick), note


def _pair_sums(
    x: np.ndarray,
    y: np.ndarray,
    r: np.ndarray,
    block: np.ndarray,
    n_blocks: int,
    bin_m: float,
    h_max_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per (block i, block j, bin): Σ r_i r_j, pair count, Σ h over pairs 0 < h ≤ h_max."""
    n_bins = int(math.ceil(h_max_m / bin_m - 1e-9))
    order = np.argsort(x, kind="stable")
    x, y, r, block = x[order], y[order], r[order], block[order]
    size = n_blocks * n_blocks * n_bins
    prod = np.zeros(size)
    count = np.zeros(size)
    h_sum = np.zeros(n_bins)
    for start in range(0, x.size, PAIR_CHUNK):
        stop = min(start + PAIR_CHUNK, x.size)
        j_hi = int(np.searchsorted(x, x[stop - 1] + h_max_m, side="right"))
        dx = x[start:j_hi][None, :] - x[start:stop, None]
        dy = y[start:j_hi][None, :] - y[start:stop, None]
        h = np.sqrt(dx * dx + dy * dy)
        later = np.arange(start, j_hi)[None, :] > np.arange(start, stop)[:, None]
        ii, jj = np.nonzero(later & (h > SAME_PLACE_M) & (h <= h_max_m * (1 + LAG_TOLERANCE)))
        hv = h[ii, jj]
        bins = np.minimum(np.floor(hv / bin_m + LAG_TOLERANCE).astype(np.int64), n_bins - 1)
        gi, gj = ii + start, jj + start
        index = (block[gi] * n_blocks + block[gj]) * n_bins + bins
        prod += np.bincount(index, r[gi] * r[gj], size)
        count += np.bincount(index, minlength=size)
        h_sum += np.bincount(bins, hv, n_bins)
    shape = (n_blocks, n_blocks, n_bins)
    return prod.reshape(shape), count.reshape(shape), h_sum


def _log_fit(
    h: np.ndarray, rho: np.ndarray, pairs: np.ndarray, min_pairs: int, rho_min: float
) -> tuple[float, float, int]:
    """Xc (m) and exp(intercept) from ln ρ over the first contiguous bins with ρ > rho_min."""
    use = np.flatnonzero((pairs >= min_pairs) & (h > 0))
    chosen: list[int] = []
    for k in use:
        if not rho[k] > rho_min:
            break
        chosen.append(int(k))
    if len(chosen) < 2:
        return math.nan, math.nan, len(chosen)
    hx = h[chosen]
    if not float(np.ptp(hx)) > 0:  # one lag in two bins: no slope
        return math.nan, math.nan, len(chosen)
    # Closed-form line fit (no polyfit conditioning warnings); exp guarded against overflow.
    hc = hx - hx.mean()
    ly = np.log(rho[chosen])
    slope = float(hc @ (ly - ly.mean()) / (hc @ hc))
    intercept = float(ly.mean() - slope * hx.mean())
    if not (slope < 0 and math.isfinite(intercept) and intercept < 50.0):
        return math.nan, math.nan, len(chosen)
    return float(-1.0 / slope), float(math.exp(intercept)), len(chosen)


def fit_gudmundson(
    x_m: np.ndarray,
    y_m: np.ndarray,
    residual_db: np.ndarray,
    *,
    route_s_m: np.ndarray | None = None,
    route_codes: np.ndarray | None = None,
    bin_m: float = 0.1,
    h_max_m: float | None = None,
    min_pairs: int = 100,
    rho_min: float = 0.3,
    window_m: float | None = None,
    n_boot: int = 200,
    block_m: float | None = None,
    max_samples: int = 12000,
    seed: int = 0,
) -> GudmundsonFit:
    """Fit Xc (m) to shadowing residuals (dB) at planar positions (m).

    `h_max_m` defaults to min(L/2, 3 m) with L the route length (from `route_s_m`, else the
    largest extent). The CI resamples route blocks of `block_m` (default max(5·Xc, 2 m)) with
    replacement, weighting each block pair by the product of its draw counts. At most
    `max_samples` samples (a seeded random subset) enter the pair sums.
    """
    name = "gudmundson"
    x = np.asarray(x_m, dtype=float)
    y = np.asarray(y_m, dtype=float)
    r = np.asarray(residual_db, dtype=float)
    s = np.zeros_like(x) if route_s_m is None else np.asarray(route_s_m, dtype=float)
    codes = np.zeros(x.size, np.int64) if route_codes is None else np.asarray(route_codes)
    ok = np.isfinite(x)
    for a in (y, r, s):
        ok &= np.isfinite(a)
    # Only route distance and codes are needed for every usable row; x, y and r only at the
    # rows that enter the pair sums.
    usable = None if ok.all() else np.flatnonzero(ok)
    if usable is not None:
        s, codes = s[usable], codes[usable]
    n_total = s.size
    if n_total < 10:
        raise AnalysisError(f"{name}: only {n_total} usable shadowing residuals; need at least 10")
    extent = float(math.hypot(_ptp(x, ok), _ptp(y, ok)))
    if route_s_m is not None:
        route_length = total_route_length_m(s, codes)
    else:
        route_length = extent
    h_max_m = gudmundson_h_max(route_length, h_max_m, bin_m)
    rng = np.random.default_rng(seed)
    subset_note = None
    if n_total > max_samples:
        pick, subset_note = _subsample(s, codes, max_samples, bin_m, h_max_m, rng,
                                       route_s_m is not None)
        s, codes = s[pick], codes[pick]
        rows = pick if usable is None else usable[pick]
        x, y, r = x[rows], y[rows], r[rows]
    elif usable is not None:
        x, y, r = x[usable], y[usable], r[usable]
    return fit_gudmundson_subset(
        x, y, r, s, codes, rng=rng, n_total=n_total, route_length_m=route_length,
        extent_m=extent, h_max_m=h_max_m, subset_note=subset_note,
        along_route=route_s_m is not None, bin_m=bin_m, min_pairs=min_pairs, rho_min=rho_min,
        window_m=window_m, n_boot=n_boot, block_m=block_m)


def _ptp(values: np.ndarray, ok: np.ndarray) -> float:
    """Range of `values` over the rows where `ok` holds (without a copy of them)."""
    high = np.max(values, where=ok, initial=-np.inf)
    low = np.min(values, where=ok, initial=np.inf)
    return float(high - low)


def gudmundson_h_max(route_length_m: float, h_max_m: float | None, bin_m: float) -> float:
    """The maximum lag: `h_max_m`, by default min(L/2, 3 m); it must exceed the bin width."""
    if h_max_m is None:
        h_max_m = min(route_length_m / 2.0, 3.0)
    if not h_max_m > bin_m:
        raise AnalysisError(
            f"gudmundson: maximum lag {h_max_m:.3g} m is not above the bin width {bin_m:g} m "
            f"(route length {route_length_m:.3g} m is too short)"
        )
    return float(h_max_m)


def fit_gudmundson_subset(
    x: np.ndarray, y: np.ndarray, r: np.ndarray, s: np.ndarray, codes: np.ndarray, *,
    rng: np.random.Generator, n_total: int, route_length_m: float, extent_m: float,
    h_max_m: float, subset_note: str | None, along_route: bool, bin_m: float = 0.1,
    min_pairs: int = 100, rho_min: float = 0.3, window_m: float | None = None,
    n_boot: int = 200, block_m: float | None = None,
) -> GudmundsonFit:
    """`fit_gudmundson` once the samples entering the pair sums are chosen (all usable ones, or
    the thinned stretches), with `rng` in the state the choice left it, and the record's size
    (`n_total` usable samples, route length and extent) measured on all of them."""
    name = "gudmundson"
    route_length, extent = route_length_m, extent_m
    r = r - r.mean()
    covered = total_route_length_m(s, codes) if along_route else extent
    fine_m = max(1.0, covered / MAX_FINE_BLOCKS) if along_route else None
    if fine_m is not None:
        key = np.column_stack([codes.astype(np.int64), np.floor(s / fine_m).astype(np.int64)])
        _, fine = np.unique(key, axis=0, return_inverse=True)
        fine = fine.ravel()
    else:
        fine = np.zeros(r.size, dtype=np.int64)
    n_fine = int(fine.max()) + 1
    prod, count, h_sum = _pair_sums(x, y, r, fine, n_fine, bin_m, h_max_m)
    pairs = count.sum(axis=(0, 1))
    total = prod.sum(axis=(0, 1))
    variance = float(np.mean(r * r))
    if variance <= 0:
        raise AnalysisError(f"{name}: shadowing residuals have zero variance")
    with np.errstate(invalid="ignore", divide="ignore"):
        h_mean = np.where(pairs > 0, h_sum / np.maximum(pairs, 1), np.nan)
        rho = total / np.maximum(pairs, 1) / variance
    enough = pairs >= min_pairs
    if np.count_nonzero(enough) < 2:
        raise AnalysisError(
            f"{name}: fewer than 2 separation bins of {bin_m:g} m up to {h_max_m:.3g} m hold "
            f"{min_pairs} pairs ({int(pairs.sum())} pairs from {r.size} samples)"
        )
    xc, intercept, n_fit = _log_fit(h_mean, rho, pairs, min_pairs, rho_min)
    spacing = float(np.nanmin(h_mean[pairs > 0])) if (pairs > 0).any() else math.nan
    if not math.isfinite(xc):
        if window_m and spacing >= window_m:
            raise AnalysisError(
                f"{name}: grid spacing {spacing:.3g} m ≥ window {window_m:.3g} m: the smallest "
                f"lag holds {n_fit} bin(s) with ρ > {rho_min}; Xc is not resolved by this grid")
        if spacing > 2 * bin_m:
            raise AnalysisError(
                f"{name}: grid spacing {spacing:.3g} m: only {n_fit} lag bin(s) with ρ > "
                f"{rho_min} and ≥ {min_pairs} pairs; Xc is not resolved by this grid")
        raise AnalysisError(
            f"{name}: the autocorrelation does not decay over bins with ρ > {rho_min} "
            f"({n_fit} usable bins); shadowing looks uncorrelated at {bin_m:g} m bins"
        )
    xc_ls, amp = _exp_ls(h_mean[enough], rho[enough], pairs[enough], xc, h_max_m)
    xc_e1 = _e1_crossing(h_mean[enough], rho[enough])
    warnings: list[str] = []
    if route_length < 50 * xc:
        warnings.append(
            f"route too short for Xc: L = {route_length:.3g} m is {route_length / xc:.1f}·Xc "
            "(< 50·Xc); finite-record bias makes Xc low"
        )
    elif extent < route_length / 5 and extent < 50 * xc:
        # A route that keeps revisiting a small area samples one patch of shadowing field.
        warnings.append(
            f"record too small for Xc: the route covers an area {extent:.3g} m across "
            f"({extent / xc:.1f}·Xc < 50·Xc) however long it is; finite-record bias makes Xc low"
        )
    if window_m and spacing >= window_m:
        warnings.append(f"grid spacing {spacing:.3g} m ≥ window {window_m:.3g} m: each local "
                        "mean holds one position")
    if window_m and xc / window_m < 1:
        warnings.append(
            f"Xc/W = {xc / window_m:.2f} < 1: Xc is not separable from the {window_m:.3g} m "
            "local-mean window"
        )
    if subset_note:
        warnings.append(f"pair sums use {r.size} of {n_total} samples: {subset_note}")
    ci: tuple[float, float] | None = None
    ci_method = "none"
    used_block: float | None = None
    n_failed = 0
    if n_boot > 0 and fine_m is not None:
        used_block = max(5.0 * xc, 2.0) if block_m is None else float(block_m)
        ci, n_coarse, n_failed = _bootstrap(
            prod, count, h_sum, fine, codes, s, r, fine_m, used_block, n_boot, rng,
            min_pairs, rho_min,
        )
        if ci is None and n_coarse < 5:
            warnings.append(f"only {n_coarse} route blocks of {used_block:.3g} m: no Xc CI")
        elif ci is None:
            warnings.append(f"no Xc CI: the fit failed on {n_failed} of {n_boot} route-block "
                            "resamples (the point estimate stands)")
        else:
            ci_method = (f"route-block bootstrap, {n_boot} resamples, B = {used_block:.3g} m"
                         + (f", {n_failed} failed resamples skipped" if n_failed else ""))
    return GudmundsonFit(
        xc_m=xc,
        ci=ci,
        ci_method=ci_method,
        xc_exp_ls_m=xc_ls,
        xc_e1_crossing_m=xc_e1,
        intercept_rho=intercept,
        amplitude_exp_ls=amp,
        bin_m=bin_m,
        h_max_m=float(h_max_m),
        min_pairs=min_pairs,
        rho_min=rho_min,
        n_samples=int(r.size),
        n_pairs=int(pairs.sum()),
        n_bins_fitted=n_fit,
        variance_db2=variance,
        route_length_m=route_length,
        extent_m=extent,
        window_m=window_m,
        block_m=used_block,
        n_boot_failed=n_failed,
        h_m=h_mean,
        rho=rho,
        pairs=pairs,
        warnings=tuple(warnings),
    )


def _exp_ls(
    h: np.ndarray, rho: np.ndarray, pairs: np.ndarray, xc0: float, h_max_m: float
) -> tuple[float | None, float | None]:
    """A·exp(−h/Xc) by least squares weighted by pair count; None if it does not converge."""
    try:
        with warnings_module.catch_warnings():
            warnings_module.simplefilter("ignore", optimize.OptimizeWarning)
            popt, _ = optimize.curve_fit(
                lambda hh, a, xc: a * np.exp(-hh / xc),
                h,
                rho,
                p0=(max(min(float(rho[0]), 1.5), 0.05), min(xc0, 50 * h_max_m)),
                sigma=1.0 / np.sqrt(pairs),
                bounds=([0.0, 1e-3], [2.0, 100.0 * h_max_m]),
                maxfev=5000,
            )
    except (RuntimeError, ValueError):
        return None, None
    return float(popt[1]), float(popt[0])


def _e1_crossing(h: np.ndarray, rho: np.ndarray) -> float | None:
    below = np.flatnonzero(rho < math.exp(-1.0))
    if below.size == 0 or below[0] == 0:
        return None
    k = int(below[0])
    h0, h1, r0, r1 = h[k - 1], h[k], rho[k - 1], rho[k]
    return float(h0 + (math.exp(-1.0) - r0) * (h1 - h0) / (r1 - r0))


def _bootstrap(
    prod: np.ndarray,
    count: np.ndarray,
    h_sum: np.ndarray,
    fine: np.ndarray,
    codes: np.ndarray,
    s: np.ndarray,
    r: np.ndarray,
    fine_m: float,
    block_m: float,
    n_boot: int,
    rng: np.random.Generator,
    min_pairs: int,
    rho_min: float,
) -> tuple[tuple[float, float] | None, int, int]:
    """Percentile CI of Xc over route-block resamples, the number of coarse blocks, and the
    number of resamples whose fit failed (skipped)."""
    n_fine = prod.shape[0]
    # Map each fine block to the coarse block of length block_m along its route.
    fine_route = np.zeros(n_fine, dtype=np.int64)
    fine_pos = np.zeros(n_fine)
    fine_route[fine] = codes
    fine_pos[fine] = np.floor(s / fine_m) * fine_m
    key = np.column_stack([fine_route, np.floor(fine_pos / block_m + 1e-9).astype(np.int64)])
    _, coarse = np.unique(key, axis=0, return_inverse=True)
    coarse = coarse.ravel()
    n_coarse = int(coarse.max()) + 1
    if n_coarse < 5:
        return None, n_coarse, 0
    prod_c = np.zeros((n_coarse, n_coarse, prod.shape[2]))
    count_c = np.zeros_like(prod_c)
    np.add.at(prod_c, (coarse[:, None], coarse[None, :]), prod)
    np.add.at(count_c, (coarse[:, None], coarse[None, :]), count)
    sample_block = coarse[fine]
    r2 = np.bincount(sample_block, r * r, n_coarse)
    nb = np.bincount(sample_block, minlength=n_coarse).astype(float)
    h_mean = h_sum / np.maximum(count.sum(axis=(0, 1)), 1)
    draws = rng.integers(0, n_coarse, size=(n_boot, n_coarse))
    c = np.zeros((n_boot, n_coarse))
    np.add.at(c, (np.repeat(np.arange(n_boot), n_coarse), draws.ravel()), 1.0)
    total = np.einsum("ra,rb,abk->rk", c, c, prod_c, optimize=True)
    pairs = np.einsum("ra,rb,abk->rk", c, c, count_c, optimize=True)
    variance = (c @ r2) / (c @ nb)
    estimates = []
    for k in range(n_boot):
        try:
            with np.errstate(all="ignore"):
                rho = total[k] / np.maximum(pairs[k], 1) / variance[k]
                xc, _, _ = _log_fit(h_mean, rho, pairs[k], min_pairs, rho_min)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError):
            continue  # a failed resample is skipped and counted
        if math.isfinite(xc):
            estimates.append(xc)
    failed = n_boot - len(estimates)
    if len(estimates) < n_boot // 2:
        return None, n_coarse, failed
    lo, hi = np.percentile(estimates, [2.5, 97.5])
    return (float(lo), float(hi)), n_coarse, failed
