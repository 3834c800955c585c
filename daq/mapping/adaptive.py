"""Adaptive measurement selection (Gonzalez-Ruiz 2012, §5.6, Algorithm 3; docs/references.md#gr):
choose the next TX/RX pair online.

Candidates: pairs of admissible robot positions P (e.g. 256 points on the square around the map),
rows ψ(p1, p2) built once as one CSR matrix, so that scoring every pair is one sparse mat-vec.
Rules: `adhoc` — argmax ψᵀ·exp(−κ·c), c = coverage in cell units (Eq. 5.22; κ = log10 e by
default); `variance` — argmax ψᵀ·diag Σ̂ (Eq. 5.23, BCS only); `random` — the baseline, always run.
Modes: simulate (forward model + noise), pool (reveal a recorded value), live (a callback to the
campaign runner): all three are a `measure(pair_index) -> ỹ` callable.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from daq.mapping.bcs import bcs_reconstruct
from daq.mapping.grid import Grid
from daq.mapping.metrics import nmse
from daq.mapping.raymodel import LOG10_E, ray_matrix
from daq.mapping.tv import tv_reconstruct

RULES = ("random", "adhoc", "variance")


@dataclass
class Candidates:
    """All admissible position pairs (i < j) with their rows of Ψ."""

    positions_m: np.ndarray
    sides: np.ndarray
    first: np.ndarray
    second: np.ndarray
    rows: sp.csr_matrix

    def __len__(self) -> int:
        return int(self.first.size)


def candidate_pairs(
    positions_m: np.ndarray,
    sides: np.ndarray,
    grid: Grid,
    *,
    exclude_same_side: bool = True,
    inward_normals: np.ndarray | None = None,
    max_antenna_turn_deg: float | None = None,
) -> Candidates:
    """Unordered pairs of positions; same-side pairs and pairs the antennas cannot align on are removed.

    `inward_normals` (P, 2) with `max_antenna_turn_deg`: both antennas must turn at most that far
    from their inward normal to face each other.
    """
    p = np.asarray(positions_m, dtype=float)
    i, j = np.triu_indices(p.shape[0], k=1)
    keep = np.ones(i.size, dtype=bool)
    if exclude_same_side:
        keep &= np.asarray(sides)[i] != np.asarray(sides)[j]
    if max_antenna_turn_deg is not None:
        if inward_normals is None:
            raise ValueError("antenna turn limits need the inward normal of each position")
        d = p[j] - p[i]
        u = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        cos_lim = np.cos(np.deg2rad(max_antenna_turn_deg))
        keep &= (np.einsum("ij,ij->i", u, inward_normals[i]) >= cos_lim) & (
            np.einsum("ij,ij->i", -u, inward_normals[j]) >= cos_lim
        )
    i, j = i[keep], j[keep]
    rows = ray_matrix(p[i], p[j], grid)
    return Candidates(p, np.asarray(sides), i, j, rows)


def admissible(
    cands: Candidates,
    *,
    current: tuple[int, int] | None = None,
    d_max_m: float | None = None,
    used: np.ndarray | None = None,
) -> np.ndarray:
    """𝓕_t: pairs reachable within d_max of the robots' current positions, minus exact repeats."""
    ok = np.ones(len(cands), dtype=bool)
    if used is not None:
        ok &= ~used
    if current is not None and d_max_m is not None:
        p = cands.positions_m
        a, b = p[current[0]], p[current[1]]
        d1 = np.linalg.norm(p[cands.first] - a, axis=1)
        d2 = np.linalg.norm(p[cands.second] - b, axis=1)
        d1s = np.linalg.norm(p[cands.second] - a, axis=1)
        d2s = np.linalg.norm(p[cands.first] - b, axis=1)
        ok &= ((d1 <= d_max_m) & (d2 <= d_max_m)) | ((d1s <= d_max_m) & (d2s <= d_max_m))
    return ok


def score_adhoc(
    rows: sp.csr_matrix, coverage_m: np.ndarray, cell_m: float, kappa: float = LOG10_E
) -> np.ndarray:
    """ψᵀ·exp(−κ·c) with c the per-cell coverage in cell units (metres of ray / h)."""
    return np.asarray(rows @ np.exp(-kappa * np.asarray(coverage_m).ravel() / cell_m)).ravel()


def score_variance(rows: sp.csr_matrix, variance: np.ndarray) -> np.ndarray:
    """ψᵀ·diag Σ̂: the rays through the most uncertain cells."""
    return np.asarray(rows @ np.asarray(variance).ravel()).ravel()


def select(
    rule: str,
    cands: Candidates,
    ok: np.ndarray,
    *,
    coverage_m: np.ndarray,
    variance: np.ndarray | None,
    cell_m: float,
    rng: np.random.Generator,
    kappa: float = LOG10_E,
) -> int:
    """Index of the next pair under `rule` among the admissible ones."""
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        raise ValueError("no admissible measurement pair left (all used, or none within d_max)")
    if rule == "random":
        return int(rng.choice(idx))
    if rule == "adhoc":
        score = score_adhoc(cands.rows[idx], coverage_m, cell_m, kappa)
    elif rule == "variance":
        if variance is None:
            raise ValueError("the variance rule needs a posterior variance: use the BCS estimator")
        score = score_variance(cands.rows[idx], variance)
    else:
        raise ValueError(f"unknown rule {rule!r}: choose one of {', '.join(RULES)}")
    return int(idx[int(np.argmax(score))])


def simulated_measure(
    cands: Candidates, truth: np.ndarray, sigma_db: float, seed: int
) -> Callable[[int], float]:
    """`simulate` mode: ỹ = ψᵀα + N(0, σ²)."""
    rng = np.random.default_rng(seed)
    alpha = np.asarray(truth, dtype=float).ravel()

    def measure(k: int) -> float:
        return float((cands.rows[k] @ alpha)[0]) + sigma_db * float(rng.standard_normal())

    return measure


def pool_measure(values_db: np.ndarray) -> Callable[[int], float]:
    """`pool` mode: reveal exactly the recorded ỹ of the chosen pair."""
    values = np.asarray(values_db, dtype=float)

    def measure(k: int) -> float:
        return float(values[k])

    return measure


@dataclass
class AdaptiveRun:
    chosen: list[int]
    y_db: list[float]
    alpha: np.ndarray
    variance: np.ndarray | None
    history: list[dict] = field(default_factory=list)


def adaptive_run(
    grid: Grid,
    cands: Candidates,
    start: np.ndarray,
    n_add: int,
    measure: Callable[[int], float],
    *,
    rule: str = "adhoc",
    estimator: str = "tv",
    sigma0_db: float,
    zeta_m: float | None = None,
    d_max_m: float | None = None,
    truth: np.ndarray | None = None,
    seed: int = 0,
    batch: int = 1,
    record_every: int = 1,
    kappa: float = LOG10_E,
    estimator_opts: dict | None = None,
) -> AdaptiveRun:
    """Algorithm 3: estimate, select from 𝓕_t, measure, append, re-estimate (warm-started)."""
    if rule not in RULES:
        raise ValueError(f"unknown rule {rule!r}: choose one of {', '.join(RULES)}")
    if estimator not in ("tv", "bcs"):
        raise ValueError(f"estimator must be 'tv' or 'bcs', got {estimator!r}")
    if rule == "variance" and estimator != "bcs":
        raise ValueError("the variance rule needs the BCS estimator")
    rng = np.random.default_rng(seed)
    opts = dict(estimator_opts or {})
    chosen = [int(k) for k in start]
    ys = [measure(k) for k in chosen]
    used = np.zeros(len(cands), dtype=bool)
    used[chosen] = True
    zeta = zeta_m if zeta_m is not None else 2.0 * grid.cell_m
    warm: tuple[np.ndarray, tuple[np.ndarray, np.ndarray] | None] | None = None
    history: list[dict] = []

    def estimate() -> tuple[np.ndarray, np.ndarray | None]:
        nonlocal warm
        psi = cands.rows[chosen]
        y = np.array(ys)
        eps = sigma0_db * np.sqrt(len(ys))
        if estimator == "tv":
            x0 = None if warm is None else warm[0]
            res = tv_reconstruct(
                psi, y, grid.shape, eps=max(eps, 1e-9 * np.linalg.norm(y)), x0=x0, **opts
            )
            warm = (res.alpha, None)
            return res.alpha, None
        b = bcs_reconstruct(psi, y, grid, zeta_m=zeta, sigma0_init=sigma0_db, **opts)
        return b.alpha, b.variance

    alpha, variance = estimate()
    steps = 0
    while steps < n_add:
        if truth is not None and steps % record_every == 0:
            history.append(
                {"measurements": len(chosen), "nmse": nmse(alpha, np.asarray(truth).ravel())}
            )
        coverage = np.asarray(cands.rows[chosen].sum(axis=0)).ravel()
        current = (int(cands.first[chosen[-1]]), int(cands.second[chosen[-1]]))
        for _ in range(min(batch, n_add - steps)):
            ok = admissible(cands, current=current, d_max_m=d_max_m, used=used)
            k = select(
                rule,
                cands,
                ok,
                coverage_m=coverage,
                variance=variance,
                cell_m=grid.cell_m,
                rng=rng,
                kappa=kappa,
            )
            used[k] = True
            chosen.append(k)
            ys.append(measure(k))
            coverage = coverage + np.asarray(cands.rows[k].toarray()).ravel()
            steps += 1
        alpha, variance = estimate()
    if truth is not None:
        history.append(
            {"measurements": len(chosen), "nmse": nmse(alpha, np.asarray(truth).ravel())}
        )
    return AdaptiveRun(chosen, ys, alpha, variance, history)
