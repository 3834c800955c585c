"""What a reconstruction can say about itself without the truth: convergence, fit, coverage, rate.

- Convergence: a solver that stopped before its own criterion (TV's certified gap, BCS's evidence
  searches or EM tolerance, the greedy methods' noise level, CG) gives a warning naming why.
- Fit: ‖Ψα̂ − ỹ‖ against the noise radius ε (dB). Far above 1: σ0 or the path loss is off, or the
  solver stopped early; far below 1 for a least-squares method: it fits noise.
- Coverage: cells crossed by fewer than k rays are poorly determined whatever the method.
- Sampling rate M/N (and M/n_u with a laser map).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from daq.errors import DataError


class NotConvergedError(DataError, RuntimeError):
    """A solver stopped before its convergence criterion (raised by `--strict`)."""


def convergence_warnings(method: str, info: dict) -> list[str]:
    """One line per reason to distrust the solver's stop; empty when it converged."""
    out: list[str] = []
    if info.get("converged", True) is False:
        its = info.get("iterations")
        detail = []
        if info.get("relative_gap") is not None:
            detail.append(
                f"relative gap {100 * info['relative_gap']:.3g} % > {100 * info['gap_tol']:.3g} %"
            )
        if info.get("stopped"):
            detail.append(str(info["stopped"]))
        if its is not None:
            detail.append(f"after {its} iterations")
        out.append(f"{method} did not converge" + (f": {', '.join(detail)}" if detail else ""))
    if info.get("feasible") is False:
        out.append(
            f"{method}: the result is outside the noise ball (residual "
            f"{info.get('residual_over_eps', float('nan')):.4g} ε)"
        )
    if info.get("infeasible"):
        out.append(f"{method}: no map within the bounds fits the data to within ε")
    return out


def quality_indicators(
    psi: sp.spmatrix,
    y: np.ndarray,
    alpha: np.ndarray,
    eps: float,
    *,
    min_rays: int = 3,
    estimated: np.ndarray | None = None,
) -> dict:
    """Residual vs ε, coverage (cells with fewer than `min_rays` rays) and M/N, plus hints.

    `estimated` (bool mask) limits the coverage count to the cells the method estimates (for
    example, not the cells a laser map knows to be free).
    """
    if min_rays < 1:
        raise ValueError(f"min_rays must be ≥ 1, got {min_rays}")
    psi = sp.csr_matrix(psi)
    m, n = psi.shape
    residual = float(np.linalg.norm(psi @ np.asarray(alpha, float).ravel() - y))
    rays_per_cell = np.asarray((psi != 0).sum(axis=0)).ravel()
    mask = np.ones(n, dtype=bool) if estimated is None else np.asarray(estimated, bool).ravel()
    n_est = int(mask.sum())
    below = int(np.sum(rays_per_cell[mask] < min_rays))
    uncrossed = int(np.sum(rays_per_cell[mask] == 0))
    ratio = residual / eps if eps > 0 else float("inf")
    out = {
        "residual_db": residual,
        "eps_db": float(eps),
        "residual_over_eps": ratio,
        "min_rays": int(min_rays),
        "cells_below_min_rays": below,
        "fraction_below_min_rays": below / max(n_est, 1),
        "uncrossed_cells": uncrossed,
        "median_rays_per_cell": float(np.median(rays_per_cell[mask])) if n_est else 0.0,
        "sampling_rate": m / n,
    }
    if n_est != n:
        out["sampling_rate_unknown"] = m / max(n_est, 1)
    hints = []
    if ratio > 1.05:
        hints.append(
            f"residual {ratio:.3g} ε: check σ0 and the path loss, or let the solver run longer"
        )
    elif ratio < 0.7:
        hints.append(f"residual {ratio:.3g} ε: the map fits part of the noise (σ0 too large?)")
    if below:
        hints.append(
            f"{below} of {n_est} cells ({100 * below / max(n_est, 1):.3g} %) are crossed by fewer "
            f"than {min_rays} rays: their values are poorly determined; measure links through them"
        )
    out["hints"] = hints
    return out
