"""Laser + wireless mapping (Gonzalez-Ruiz 2012, Algorithms 1 and 2; docs/references.md#gr): laser
decisions are final, the rest is RF.

Cells in I_f (laser free) are fixed at α = 0 (x̂ = 0); cells in I_o (laser occupied) keep an
estimated α but x̂ = 1; cells in I_u are reconstructed and thresholded at α_th.
Algorithm 1: BCS on the columns I_o ∪ I_u. Algorithm 2: TV-ε with upper = 0 on I_f (the noise ball
replaces Gonzalez-Ruiz's equality rows [Ψ; Ψ_las]α = [ỹ; 0], which are infeasible with noisy data).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from daq.mapping.bcs import bcs_reconstruct
from daq.mapping.grid import Grid
from daq.mapping.metrics import sampling_rate
from daq.mapping.occupancy import IndexSets
from daq.mapping.tv import tv_reconstruct


@dataclass
class IntegratedResult:
    """α (n,), binary x̂ (n, int8), variance (BCS) and the index sets used."""

    alpha: np.ndarray
    binary: np.ndarray
    sets: IndexSets
    variance: np.ndarray | None = None
    info: dict = field(default_factory=dict)


def _decide(alpha: np.ndarray, sets: IndexSets, alpha_th: float) -> np.ndarray:
    x = (alpha > alpha_th).astype(np.int8)
    x[sets.free] = 0
    x[sets.occupied] = 1
    return x


def integrated_tv(
    psi: sp.spmatrix,
    y: np.ndarray,
    grid: Grid,
    sets: IndexSets,
    *,
    eps: float,
    alpha_th: float,
    **opts: Any,
) -> IntegratedResult:
    """Algorithm 2: TV-ε with α ≥ 0 everywhere and α = 0 on the laser-free cells."""
    res = tv_reconstruct(psi, y, grid.shape, eps=eps, known_free=sets.free, **opts)
    info = dict(res.info)
    info.update(
        {
            "algorithm": 2,
            "rate_m_over_n": sampling_rate(len(y), grid.n_cells),
            "rate_m_over_nu": sampling_rate(len(y), max(sets.n_unknown, 1)),
        }
    )
    return IntegratedResult(res.alpha, _decide(res.alpha, sets, alpha_th), sets, None, info)


def integrated_bcs(
    psi: sp.spmatrix,
    y: np.ndarray,
    grid: Grid,
    sets: IndexSets,
    *,
    zeta_m: float,
    sigma0_init: float,
    alpha_th: float,
    sigma_cell_init: float = 1.0,
    max_iter: int = 150,
    tol: float = 1e-3,
) -> IntegratedResult:
    """Algorithm 1: BCS with EM on the columns I_o ∪ I_u (α_f = 0, zero variance there)."""
    res = bcs_reconstruct(
        psi,
        y,
        grid,
        zeta_m=zeta_m,
        sigma0_init=sigma0_init,
        sigma_cell_init=sigma_cell_init,
        unknown=~sets.free,
        max_iter=max_iter,
        tol=tol,
    )
    info = dict(res.info)
    info.update(
        {
            "algorithm": 1,
            "rate_m_over_n": sampling_rate(len(y), grid.n_cells),
            "rate_m_over_nu": sampling_rate(len(y), max(sets.n_unknown, 1)),
        }
    )
    return IntegratedResult(res.alpha, _decide(res.alpha, sets, alpha_th), sets, res.variance, info)


def laser_view_sets(
    truth_binary: np.ndarray,
    grid: Grid,
    viewpoints_m: np.ndarray,
    *,
    r_max_m: float,
    n_beams: int = 360,
    scans_per_view: int = 3,
    t_o_m: float | None = None,
) -> IndexSets:
    """Index sets a 2-D laser at `viewpoints_m` would give on a binary truth map (simulation).

    Beams stop at the first occupied cell: cells in front are free, the hit cell is occupied,
    everything behind (occluded) stays unknown. For studies of the integrated methods. The hit
    band `t_o_m` defaults to 0.3 cells, which keeps grazing beams from thickening the walls.
    """
    from daq.mapping.occupancy import OccupancyGrid

    occ = OccupancyGrid(grid)
    truth = np.asarray(truth_binary).ravel() > 0
    angles = np.linspace(-np.pi, np.pi, n_beams, endpoint=False)
    step = 0.25 * grid.cell_m
    radii = np.arange(step, r_max_m + step, step)
    for vp in np.atleast_2d(viewpoints_m):
        pts = (
            vp[None, None, :]
            + radii[None, :, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)[:, None, :]
        )
        cells = grid.cell_of(pts.reshape(-1, 2)).reshape(n_beams, radii.size)
        blocked = (cells >= 0) & truth[np.maximum(cells, 0)]
        first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), radii.size)
        ranges = np.where(first < radii.size, radii[np.minimum(first, radii.size - 1)], r_max_m)
        for _ in range(
            scans_per_view
        ):  # 3 scans: 3·l_free < −ln 3, enough evidence to call a cell free
            occ.update(
                vp,
                0.0,
                ranges,
                angles,
                r_max_m=r_max_m,
                t_o_m=0.3 * grid.cell_m if t_o_m is None else t_o_m,
            )
    return occ.index_sets()
