"""Measurement geometries for studies: coordinated parallel-line sweeps, random perimeter pairs, maps.

Angles follow the Radon convention: the ray (θ, t) is the line u·cosθ + v·sinθ = t, (u, v) measured
from the map centre, ray direction (−sinθ, cosθ). θ = 90° gives horizontal rays (one per row),
θ = 0° vertical rays (one per column). TX and RX sit on the ray ±L/2 from its foot point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from daq.mapping.grid import Grid


@dataclass(frozen=True)
class Rays:
    """A set of TX–RX segments (metres), with the sweep angle and offset of each when it has one."""

    tx_xy_m: np.ndarray
    rx_xy_m: np.ndarray
    theta_deg: np.ndarray
    offset_m: np.ndarray

    def __len__(self) -> int:
        return int(self.tx_xy_m.shape[0])

    def take(self, index: np.ndarray | slice) -> Rays:
        return Rays(
            self.tx_xy_m[index], self.rx_xy_m[index], self.theta_deg[index], self.offset_m[index]
        )

    @staticmethod
    def concat(parts: list[Rays]) -> Rays:
        return Rays(
            *(
                np.concatenate([getattr(p, f) for p in parts])
                for f in ("tx_xy_m", "rx_xy_m", "theta_deg", "offset_m")
            )
        )


def sweep_rays(
    grid: Grid,
    theta_deg: float,
    n_t: int,
    *,
    spacing_m: float | None = None,
    centre_offset_m: float = 0.0,
    random_shift: bool = False,
    seed: int = 0,
) -> Rays:
    """One coordinated sweep at θ: `n_t` parallel rays t_j = t_c + (j − (n_t−1)/2)·Δt across the grid.

    Default spacing: the grid's projected width divided by n_t, so the sweep covers the whole map.
    `random_shift` adds one uniform offset in [0, Δt) to all rays of the angle.
    """
    if n_t < 1:
        raise ValueError(f"a sweep needs at least one ray, got n_t={n_t}")
    theta = np.deg2rad(theta_deg)
    c, s = np.cos(theta), np.sin(theta)
    width = grid.nx * grid.cell_m * abs(c) + grid.ny * grid.cell_m * abs(s)
    dt = width / n_t if spacing_m is None else float(spacing_m)
    t = centre_offset_m + (np.arange(n_t) - (n_t - 1) / 2.0) * dt
    if random_shift:
        t = t + np.random.default_rng(seed).uniform(0.0, dt) - dt / 2.0
    half = np.hypot(grid.nx, grid.ny) * grid.cell_m  # ±L/2 well outside the map
    cx, cy = grid.centre_m
    foot = np.column_stack([cx + t * c, cy + t * s])
    direction = np.array([-s, c])
    tx = foot - half * direction
    rx = foot + half * direction
    return Rays(tx, rx, np.full(n_t, float(theta_deg)), t)


def uniform_angles(k: int) -> np.ndarray:
    """K uniform angles θ_k = k·180°/K in degrees."""
    return np.arange(k) * 180.0 / k


def angle_set(k: int, jump_angles_deg: tuple[float, ...] = ()) -> np.ndarray:
    """K angles: the jump angles first, then greedily the angle farthest (mod 180°) from those chosen."""
    chosen = [float(a) % 180.0 for a in jump_angles_deg][:k]
    if not chosen and k > 0:
        chosen = [0.0]
    candidates = np.arange(0.0, 180.0, 1.0)
    while len(chosen) < k:
        diff = np.abs(candidates[:, None] - np.array(chosen)[None, :]) % 180.0
        dist = np.minimum(diff, 180.0 - diff).min(axis=1)
        chosen.append(float(candidates[int(np.argmax(dist))]))
    return np.array(chosen)


def coordinated_rays(
    grid: Grid, angles_deg: np.ndarray, n_t: int, *, random_shift: bool = False, seed: int = 0
) -> Rays:
    """Coordinated sweeps at several angles, `n_t` rays each."""
    parts = [
        sweep_rays(grid, float(a), n_t, random_shift=random_shift, seed=seed + i)
        for i, a in enumerate(np.atleast_1d(angles_deg))
    ]
    return Rays.concat(parts)


def perimeter_points(
    grid: Grid, n_points: int, *, margin_m: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """`n_points` evenly spaced on the square around the grid: (xy_m (n, 2), side index 0..3)."""
    xmin, ymin, xmax, ymax = grid.extent_m
    xmin, ymin, xmax, ymax = xmin - margin_m, ymin - margin_m, xmax + margin_m, ymax + margin_m
    w, hgt = xmax - xmin, ymax - ymin
    s = (np.arange(n_points) + 0.5) * (2 * (w + hgt)) / n_points
    return _perimeter_at(s, xmin, ymin, w, hgt)


def _perimeter_at(
    s: np.ndarray, xmin: float, ymin: float, w: float, hgt: float
) -> tuple[np.ndarray, np.ndarray]:
    side = np.select([s < w, s < w + hgt, s < 2 * w + hgt], [0, 1, 2], 3)
    x = np.select(
        [side == 0, side == 1, side == 2], [xmin + s, xmin + w, xmin + w - (s - w - hgt)], xmin
    )
    y = np.select(
        [side == 0, side == 1, side == 2],
        [ymin, ymin + (s - w), ymin + hgt],
        ymin + hgt - (s - 2 * w - hgt),
    )
    return np.column_stack([x, y]), side


def random_pair_rays(
    grid: Grid,
    m: int,
    *,
    seed: int,
    margin_m: float = 0.0,
    blocked: list[tuple[float, float]] | None = None,
) -> Rays:
    """`m` random pairs uniform on the perimeter path; same-side pairs rejected.

    `blocked` lists perimeter arc-length intervals (metres from the lower-left corner, counter-
    clockwise) where no robot can stand: the constrained variant of the reference.
    """
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = grid.extent_m
    xmin, ymin, xmax, ymax = xmin - margin_m, ymin - margin_m, xmax + margin_m, ymax + margin_m
    w, hgt = xmax - xmin, ymax - ymin
    total = 2 * (w + hgt)
    tx, rx = [], []
    need = m
    while need > 0:
        s = rng.uniform(0.0, total, size=(max(2 * need, 16), 2))
        ok = np.ones(s.shape[0], dtype=bool)
        for lo, hi in blocked or []:
            ok &= ~(((s >= lo) & (s < hi)).any(axis=1))
        a, side_a = _perimeter_at(s[:, 0], xmin, ymin, w, hgt)
        b, side_b = _perimeter_at(s[:, 1], xmin, ymin, w, hgt)
        ok &= side_a != side_b
        tx.append(a[ok][:need])
        rx.append(b[ok][:need])
        need -= int(min(ok.sum(), need))
    txa, rxa = np.concatenate(tx), np.concatenate(rx)
    return Rays(txa, rxa, np.full(m, np.nan), np.full(m, np.nan))


def t64_map() -> np.ndarray:
    """The reference T map "T64": 64×64, bar rows 12–15 × columns 10–49, stem rows 16–52 × columns 28–31."""
    alpha = np.zeros((64, 64))
    alpha[12:16, 10:50] = 1.0
    alpha[16:53, 28:32] = 1.0
    return alpha


def reference_t_map() -> np.ndarray:
    """The wider 64×64 T of the reference benchmark: bar rows 10–17 × columns 12–51, stem rows 18–53 × 28–35."""
    alpha = np.zeros((64, 64))
    alpha[10:18, 12:52] = 1.0
    alpha[18:54, 28:36] = 1.0
    return alpha


def t_column_map(n: int = 32) -> np.ndarray:
    """A T-shaped column scaled to an n×n grid (value 1 inside)."""
    alpha = np.zeros((n, n))
    f = n / 64.0
    alpha[int(12 * f) : int(16 * f), int(10 * f) : int(50 * f)] = 1.0
    alpha[int(16 * f) : int(53 * f), int(28 * f) : int(32 * f)] = 1.0
    return alpha


def occluded_column_map(
    n: int = 32, *, wall_cells: int = 1, column_frac: float = 0.2
) -> np.ndarray:
    """A room (outer walls `wall_cells` thick) with a square column in the middle: the occluded column."""
    alpha = np.zeros((n, n))
    b = max(1, n // 16)
    alpha[b : b + wall_cells, b : n - b] = 1.0
    alpha[n - b - wall_cells : n - b, b : n - b] = 1.0
    alpha[b : n - b, b : b + wall_cells] = 1.0
    alpha[b : n - b, n - b - wall_cells : n - b] = 1.0
    half = max(1, round(column_frac * n / 2))
    c = n // 2
    alpha[c - half : c + half, c - half : c + half] = 1.0
    return alpha


def blocked_column_map(n: int = 32) -> np.ndarray:
    """A solid rectangular column (blocked column) off-centre on an n×n grid."""
    alpha = np.zeros((n, n))
    alpha[int(0.3 * n) : int(0.7 * n), int(0.35 * n) : int(0.6 * n)] = 1.0
    return alpha
