"""Frequency sampling via the Fourier slice theorem (Gonzalez-Ruiz 2012, Eqs. 3.18–3.20;
docs/references.md#gr).

Ideal sampling: A_f = P_Ω F, F the unitary 2-D DFT of an m×m map, Ω the grid frequencies on K
radial lines (index (kx, ky) = (round(r·cosθ/c), round(r·sinθ/c)) mod m, c = max(|cosθ|, |sinθ|), so
each line has m points). The map is real, so the data hold one (Re, Im) pair per conjugate pair,
scaled by √2 (the DC and Nyquist terms are real, unscaled): A_f is then a partial isometry.
Non-ideal sampling: the Fourier sum of n_t parallel ray sums per angle, scaled by Δ/(m·h²) (1/(m·h)
at Δ = h), at the radial grid frequencies (the discrete slice theorem is exact at 0° and 90°).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.linalg import LinearOperator

from daq.mapping.grid import Grid

_R2 = np.sqrt(2.0)


def radial_frequencies(m: int, angles_deg: np.ndarray) -> np.ndarray:
    """Ω_K as an (n, 2) array of distinct (ky, kx) indices mod m on the radial lines."""
    pts = []
    r = np.arange(-(m // 2), m - m // 2)
    for theta in np.deg2rad(np.atleast_1d(angles_deg)):
        c, s = np.cos(theta), np.sin(theta)
        dom = max(abs(c), abs(s))
        kx = np.round(r * c / dom).astype(np.int64) % m
        ky = np.round(r * s / dom).astype(np.int64) % m
        pts.append(np.column_stack([ky, kx]))
    return np.unique(np.concatenate(pts), axis=0)


def _canonical(points: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """One representative per conjugate pair, and whether it is self-conjugate (real)."""
    neg = (-points) % m
    key = points[:, 0] * m + points[:, 1]
    nkey = neg[:, 0] * m + neg[:, 1]
    rep = np.where((key <= nkey)[:, None], points, neg)
    rep = np.unique(rep, axis=0)
    self_conj = np.all(rep == (-rep) % m, axis=1)
    return rep, self_conj


class FourierSampling(LinearOperator):
    """Real representation of P_Ω F on an m×m map (vector order k = iy·m + ix)."""

    def __init__(self, m: int, points: np.ndarray) -> None:
        self.m = m
        self.rep, self.real_only = _canonical(np.asarray(points, dtype=np.int64), m)
        self.complex_idx = np.flatnonzero(~self.real_only)
        n_out = self.rep.shape[0] + self.complex_idx.size
        super().__init__(dtype=np.float64, shape=(n_out, m * m))

    @property
    def n_frequencies(self) -> int:
        """|Ω| counted with both members of each conjugate pair."""
        return int(self.real_only.sum() + 2 * self.complex_idx.size)

    def pack(self, spectrum: np.ndarray) -> np.ndarray:
        """Data vector from a complex m×m unitary spectrum."""
        vals = spectrum[self.rep[:, 0], self.rep[:, 1]]
        scale = np.where(self.real_only, 1.0, _R2)
        return np.concatenate([vals.real * scale, vals[self.complex_idx].imag * _R2])

    def _matvec(self, x: np.ndarray) -> np.ndarray:
        return self.pack(np.fft.fft2(np.asarray(x, float).reshape(self.m, self.m), norm="ortho"))

    def _rmatvec(self, y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, float).ravel()
        n = self.rep.shape[0]
        z = np.zeros((self.m, self.m), dtype=complex)
        coef = y[:n] * np.where(self.real_only, 1.0, _R2) + 0j
        coef[self.complex_idx] += 1j * _R2 * y[n:]
        np.add.at(z, (self.rep[:, 0], self.rep[:, 1]), coef)
        return np.real(np.fft.ifft2(z, norm="ortho")).ravel()


def projection_spectrum(
    ray_sums: np.ndarray, offsets_m: np.ndarray, theta_deg: float, grid: Grid
) -> tuple[np.ndarray, np.ndarray]:
    """Non-ideal samples of one angle: (points (n, 2) as (ky, kx), complex values, unitary scale).

    `ray_sums` are the parallel ray sums Σℓα (dB) at offsets t_j (m, from the map centre, evenly
    spaced). The projection's Fourier sum Σ_j p_j·e^{−2πiρ(t_j − t_ref)}·Δ/(m·h²) is evaluated at the
    radial line's grid points, at ρ = their frequency projected on the line (cycles/m), so the only
    approximations are the Riemann sum and the rounding across the line (**DECISION**: this
    replaces nearest-point placement of the DFT bins r/(n_t·Δ), which is exact only when
    n_t·Δ = m·h). With Δ = h, n_t = m at 0° or 90° this is the discrete slice theorem, exactly.
    """
    if grid.nx != grid.ny:
        raise ValueError(f"Fourier slice sampling needs a square grid, got {grid.ny}×{grid.nx}")
    m, h = grid.nx, grid.cell_m
    p = np.asarray(ray_sums, float)
    t = np.asarray(offsets_m, float)
    order = np.argsort(t)
    p, t = p[order], t[order]
    dt = float(np.median(np.diff(t))) if p.size > 1 else h
    theta = np.deg2rad(theta_deg)
    c, s = np.cos(theta), np.sin(theta)
    centre = np.array(grid.centre_m)
    c00 = np.array(grid.origin_m) + 0.5 * h
    t_ref = float((c00 - centre) @ np.array([c, s]))
    r = np.arange(-(m // 2), m - m // 2)
    dom = max(abs(c), abs(s))
    kx = np.round(r * c / dom).astype(np.int64)
    ky = np.round(r * s / dom).astype(np.int64)
    rho = (kx * c + ky * s) / (m * h)
    # the projection must span the map, and its sampling must resolve ρ: |ρ|·Δ < ½
    inband = np.abs(rho) * dt < 0.5
    phase = np.exp(-2j * np.pi * np.outer(rho[inband], t - t_ref))
    spec = phase @ p * dt / (m * h * h)  # Riemann sum of the projection: Σ_j p_j·Δ/h ≈ Σ_columns
    pts = np.column_stack([ky[inband] % m, kx[inband] % m])
    return pts, spec


def nonideal_samples(
    ray_sums: np.ndarray, offsets_m: np.ndarray, theta_deg: np.ndarray, grid: Grid
) -> tuple[FourierSampling, np.ndarray]:
    """Operator and data vector from coordinated sweeps (rays grouped by angle), duplicates averaged."""
    m = grid.nx
    acc: dict[tuple[int, int], list[complex]] = {}
    theta_deg = np.asarray(theta_deg, float)
    for angle in np.unique(theta_deg):
        sel = theta_deg == angle
        pts, vals = projection_spectrum(
            np.asarray(ray_sums)[sel], np.asarray(offsets_m)[sel], float(angle), grid
        )
        for (ky, kx), v in zip(pts.tolist(), vals.tolist(), strict=False):
            acc.setdefault((ky, kx), []).append(v)
            acc.setdefault(((-ky) % m, (-kx) % m), []).append(np.conj(v))
    points = np.array(sorted(acc), dtype=np.int64)
    spectrum = np.zeros((m, m), dtype=complex)
    for (ky, kx), vs in acc.items():
        spectrum[ky, kx] = np.mean(vs)
    op = FourierSampling(m, points)
    return op, op.pack(spectrum)
