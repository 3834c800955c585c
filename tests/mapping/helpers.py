"""Shared builders for the mapping tests: simulated problems y = Ψα + noise on small grids."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from daq.mapping.geometry import Rays, random_pair_rays
from daq.mapping.grid import Grid
from daq.mapping.raymodel import ray_matrix


def simulate(
    truth: np.ndarray, rays: Rays, grid: Grid, *, noise_frac: float, seed: int
) -> tuple[sp.csr_matrix, np.ndarray, float]:
    """(Ψ, ỹ, ε) with Gaussian noise σ = noise_frac·rms(Ψα) and ε = σ·√M."""
    psi = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid)
    clean = psi @ truth.ravel()
    sigma = noise_frac * float(np.sqrt(np.mean(clean**2)))
    y = clean + sigma * np.random.default_rng(seed).standard_normal(clean.size)
    return psi, y, sigma * np.sqrt(clean.size)


def random_problem(
    truth: np.ndarray, m: int, *, noise_frac: float = 0.01, seed: int = 0
) -> tuple[Grid, sp.csr_matrix, np.ndarray, float]:
    grid = Grid(truth.shape[1], truth.shape[0])
    psi, y, eps = simulate(
        truth, random_pair_rays(grid, m, seed=seed), grid, noise_frac=noise_frac, seed=seed + 1000
    )
    return grid, psi, y, eps


def l_wall_phantom(n: int, seed: int) -> np.ndarray:
    """An n×n map with an L-shaped wall and a square pillar at seeded places (α in dB/m, 3–8)."""
    rng = np.random.default_rng(seed)
    alpha = np.zeros((n, n))
    t = int(rng.integers(2, 4))  # wall thickness, cells
    r0, c0 = (int(v) for v in rng.integers(n // 8, n // 3, size=2))
    arm_r, arm_c = (int(v) for v in rng.integers(n // 2, n - n // 8 - max(r0, c0), size=2))
    value = float(rng.uniform(3.0, 8.0))
    alpha[r0 : r0 + arm_r, c0 : c0 + t] = value
    alpha[r0 : r0 + t, c0 : c0 + arm_c] = value
    p = int(rng.integers(3, 5))
    pr, pc = (int(v) for v in rng.integers(n // 2, n - p - 1, size=2))
    alpha[pr : pr + p, pc : pc + p] = value
    return alpha
