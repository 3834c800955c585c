"""Reconstruction quality: NMSE, binary error, sampling rate, and the 10 dB display convention."""

from __future__ import annotations

import numpy as np


def nmse(estimate: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> float:
    """‖α̂ − α‖² / ‖α‖² over the whole map (or over `mask` cells), α̂ used raw."""
    est = np.asarray(estimate, dtype=float)
    tru = np.asarray(truth, dtype=float)
    if est.shape != tru.shape:
        raise ValueError(f"estimate shape {est.shape} differs from truth shape {tru.shape}")
    if mask is not None:
        est, tru = est[mask], tru[mask]
    denom = float(np.sum(tru**2))
    if denom == 0.0:
        raise ValueError("NMSE is undefined for an all-zero truth map")
    return float(np.sum((est - tru) ** 2) / denom)


def binary_map(alpha: np.ndarray, threshold: float) -> np.ndarray:
    """x̂ = [α̂ > α_th] as int8 (1 occupied, 0 free)."""
    return (np.asarray(alpha) > threshold).astype(np.int8)


def binary_error(estimate_binary: np.ndarray, truth_binary: np.ndarray) -> float:
    """Fraction of cells where the binary estimate differs from the truth (cells marked −1 count as wrong)."""
    est = np.asarray(estimate_binary)
    tru = np.asarray(truth_binary)
    if est.shape != tru.shape:
        raise ValueError(f"binary map shape {est.shape} differs from truth shape {tru.shape}")
    return float(np.mean(est != tru))


def sampling_rate(n_measurements: int, n_cells: int) -> float:
    """M / N: measurements per map pixel (or per unknown cell, for M / n_u)."""
    if n_cells <= 0:
        raise ValueError(f"sampling rate needs a positive cell count, got {n_cells}")
    return float(n_measurements) / float(n_cells)


def display_map(alpha: np.ndarray, threshold_db: float = 10.0) -> np.ndarray:
    """Display convention of the reference: cells below max·10^(−threshold_db/10), and negatives, shown as 0.

    For display only; never use it for metrics.
    """
    a = np.array(alpha, dtype=float, copy=True)
    peak = float(np.nanmax(a)) if a.size else 0.0
    if peak <= 0:
        return np.zeros_like(a)
    a[(a < peak * 10.0 ** (-threshold_db / 10.0)) | (a < 0)] = 0.0
    return a
