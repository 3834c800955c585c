"""Goodness-of-fit metrics of the shadowing and fading fits (definitions as printed in reports).

- KS D = sup |F̂_n(x) − F(x)| on the sorted sample;
- NMSE_pdf = Σ_b (f̂_b − f(x_b))² / Σ_b f̂_b², f̂_b a density histogram of 40 equal bins over
  [min x, max x], x_b the bin centres;
- MSE_cdf = (1/n) Σ_i (F̂(x_(i)) − F(x_(i)))², F̂(x_(i)) = (i − 0.5)/n.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

NMSE_BINS = 40
NMSE_DEFINITION = "NMSE_pdf: 40 equal bins over [min, max], Σ(f̂−f)²/Σf̂²"
MSE_CDF_DEFINITION = "MSE_cdf: mean over sorted samples of (F̂ − F)², F̂ = (i − 0.5)/n"


def ks_distance(x_sorted: np.ndarray, cdf_values: np.ndarray) -> float:
    """Kolmogorov–Smirnov D of a sorted sample against model CDF values at those points."""
    n = x_sorted.shape[-1]
    i = np.arange(1, n + 1)
    upper = np.max(i / n - cdf_values, axis=-1)
    lower = np.max(cdf_values - (i - 1) / n, axis=-1)
    return np.maximum(upper, lower)  # type: ignore[return-value]


def nmse_pdf(
    x: np.ndarray, pdf: Callable[[np.ndarray], np.ndarray], bins: int = NMSE_BINS
) -> float:
    """Normalised squared error of the model pdf against a density histogram (definition above)."""
    return nmse_pdf_of(density_histogram(x, bins), pdf)


def density_histogram(x: np.ndarray, bins: int = NMSE_BINS
                      ) -> tuple[np.ndarray, np.ndarray] | None:
    """The density histogram behind `nmse_pdf` and its bin centres (None: under 2 distinct
    values), to compare several models with one pass over the sample."""
    x = np.asarray(x, dtype=float)
    if x.size < 2:
        return None
    lo, hi = float(x.min()), float(x.max())
    if hi == lo:
        return None
    hist, edges = np.histogram(x, bins=bins, range=(lo, hi), density=True)
    return hist, 0.5 * (edges[:-1] + edges[1:])


def nmse_pdf_of(histogram: tuple[np.ndarray, np.ndarray] | None,
                pdf: Callable[[np.ndarray], np.ndarray]) -> float:
    """`nmse_pdf` from `density_histogram`."""
    if histogram is None:
        return float("nan")
    hist, centres = histogram
    return float(np.sum((hist - pdf(centres)) ** 2) / np.sum(hist**2))


def mse_cdf(x_sorted: np.ndarray, cdf_values: np.ndarray) -> float:
    """Mean squared CDF error at the sorted samples with plotting positions (i − 0.5)/n."""
    n = x_sorted.size
    empirical = (np.arange(1, n + 1) - 0.5) / n
    return float(np.mean((empirical - cdf_values) ** 2))


MAX_GOF_SAMPLES = 1_000_000


def gof_sample(x: np.ndarray, seed: int = 0, max_n: int = MAX_GOF_SAMPLES) -> np.ndarray:
    """`x` itself, or at most `max_n` of its values for the distance metrics (KS, NMSE,
    MSE_cdf) of very large samples: every k-th value from a seeded random start, which
    spreads the subset evenly along the route. Log-likelihoods always use all of `x`."""
    if x.size <= max_n:
        return x
    step = -(-x.size // max_n)
    start = int(np.random.default_rng(seed).integers(0, step))
    return x[start::step]
