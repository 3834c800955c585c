"""Gudmundson-correlated log-normal shadowing: exact AR(1) along routes, FFT fields for areas.

Along a route parametrised by travelled distance s (m), the Gaussian process with covariance
σ² exp(−|Δs|/Xc) is Markov, so S_i = ρ_i S_{i−1} + σ √(1−ρ_i²) ε_i with ρ_i = exp(−Δs_i/Xc) is
exact for any spacing (Gudmundson, Electron. Lett. 27(23), 1991). It is evaluated vectorised in
blocks: S_i = P_i (S_0 + Σ_k e_k / P_k) with P_i = exp(−(s_i − s_0)/Xc), each block spanning at
most 30 Xc so that 1/P stays far from overflow.

For areas, a stationary field with covariance σ² exp(−r/Xc) on a regular grid is drawn by
circulant embedding (Dietrich & Newsam, SIAM J. Sci. Comput. 18(4), 1997): the covariance is laid
on a torus at least twice the grid in each direction, its FFT gives the eigenvalues (tiny negative
ones, possible for the 2-D exponential, are clipped to 0 and their share reported), and one
complex FFT of scaled white noise gives two independent fields (real and imaginary parts).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_BLOCK_SPAN_XC = 30.0


def ar1_shadowing_db(
    s_m: np.ndarray, sigma_db: float, xc_m: float, rng: np.random.Generator, start_db: float | None = None
) -> np.ndarray:
    """Shadowing (dB) at non-decreasing route distances `s_m`; `start_db` continues a route."""
    s = np.asarray(s_m, float)
    n = len(s)
    if n == 0:
        return np.empty(0)
    if sigma_db <= 0:
        return np.zeros(n)
    if xc_m <= 0:
        raise ValueError(f"shadowing decorrelation distance must be > 0 m, got {xc_m}")
    ds = np.diff(s)
    if np.any(ds < 0) or not np.all(np.isfinite(s)):
        raise ValueError("route distance must be finite and non-decreasing")
    z = rng.standard_normal(n)
    out = np.empty(n)
    first = sigma_db * z[0] if start_db is None else start_db
    if start_db is not None:
        # continuing: the first sample is one step of the recursion from the previous one (Δs = s[0])
        rho0 = np.exp(-max(s[0], 0.0) / xc_m)
        first = rho0 * start_db + sigma_db * np.sqrt(1 - rho0**2) * z[0]
    rho = np.exp(-ds / xc_m)
    innov = sigma_db * np.sqrt(np.maximum(1.0 - rho**2, 0.0)) * z[1:]
    out[0] = first
    start = 0
    while start < n - 1:
        stop = int(np.searchsorted(s, s[start] + _BLOCK_SPAN_XC * xc_m, side="right"))
        stop = min(max(stop, start + 2), n)
        rel = (s[start + 1 : stop] - s[start]) / xc_m  # ≥ 0, ≤ 30 (or one step beyond)
        p = np.exp(-rel)
        if rel[-1] > 700:  # a single step longer than 700 Xc: decorrelated; restart
            out[start + 1 : stop] = sigma_db * z[start + 1 : stop]
        else:
            acc = out[start] + np.cumsum(innov[start:stop - 1] / p)
            out[start + 1 : stop] = p * acc
        start = stop - 1
    return out


def route_distance_m(*xy: np.ndarray) -> np.ndarray:
    """Cumulative planar path length (m) of one or more moving points (summed), starting at 0."""
    total = None
    for pts in xy:
        p = np.asarray(pts, float)
        step = np.hypot(*np.diff(p, axis=0).T) if len(p) > 1 else np.empty(0)
        cum = np.concatenate([[0.0], np.cumsum(step)])
        total = cum if total is None else total + cum
    assert total is not None
    return total


@dataclass(frozen=True)
class ShadowingField:
    """A shadowing field (dB) on a grid `values_db[iy, ix]` with cell centres at origin + (i+½)·cell."""

    origin_m: tuple[float, float]
    cell_m: float
    values_db: np.ndarray
    clipped_eigen_share: float

    def at(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear interpolation at points (N, 2); outside the grid the edge value is held."""
        p = np.atleast_2d(np.asarray(xy, float))
        ny, nx = self.values_db.shape
        fx = np.clip((p[:, 0] - self.origin_m[0]) / self.cell_m - 0.5, 0, nx - 1)
        fy = np.clip((p[:, 1] - self.origin_m[1]) / self.cell_m - 0.5, 0, ny - 1)
        x0 = np.minimum(np.floor(fx).astype(np.int64), max(nx - 2, 0))
        y0 = np.minimum(np.floor(fy).astype(np.int64), max(ny - 2, 0))
        x1 = np.minimum(x0 + 1, nx - 1)
        y1 = np.minimum(y0 + 1, ny - 1)
        tx, ty = fx - x0, fy - y0
        v = self.values_db
        return ((v[y0, x0] * (1 - tx) + v[y0, x1] * tx) * (1 - ty)
                + (v[y1, x0] * (1 - tx) + v[y1, x1] * tx) * ty)


def gaussian_field_db(
    shape: tuple[int, int], cell_m: float, sigma_db: float, xc_m: float, rng: np.random.Generator,
    origin_m: tuple[float, float] = (0.0, 0.0),
) -> ShadowingField:
    """A (ny, nx) field with covariance σ² exp(−r/Xc), by circulant embedding and one FFT."""
    ny, nx = shape
    if ny < 1 or nx < 1 or cell_m <= 0 or xc_m <= 0:
        raise ValueError(f"bad field request: shape {shape}, cell {cell_m} m, Xc {xc_m} m")
    pad = int(np.ceil(4 * xc_m / cell_m))
    my = _fft_size(2 * max(ny, pad))
    mx = _fft_size(2 * max(nx, pad))
    iy = np.minimum(np.arange(my), my - np.arange(my)) * cell_m
    ix = np.minimum(np.arange(mx), mx - np.arange(mx)) * cell_m
    r = np.hypot(iy[:, None], ix[None, :])
    cov = sigma_db**2 * np.exp(-r / xc_m)
    lam = np.fft.fft2(cov).real
    neg = -lam[lam < 0].sum()
    share = float(neg / max(np.abs(lam).sum(), 1e-300))
    lam = np.maximum(lam, 0.0)
    z = rng.standard_normal((my, mx)) + 1j * rng.standard_normal((my, mx))
    f = np.fft.fft2(np.sqrt(lam / (my * mx)) * z)
    return ShadowingField(origin_m, cell_m, f.real[:ny, :nx].copy(), share)


def _fft_size(n: int) -> int:
    """Smallest 2^a·3^b·5^c ≥ n, for fast FFTs."""
    best = 1 << (n - 1).bit_length()
    a = 1
    while a < best:
        b = a
        while b < best:
            c = b
            while c < n:
                c *= 5
            best = min(best, c)
            b *= 3
        a *= 2
    return best
