"""Spatially correlated small-scale fading with a Nakagami-m envelope.

Two generators of the underlying complex Gaussian g (E|g|² = 1), then one marginal transform.

`filtered_route_gain` (batch tables, default): along each route's travelled distance s, white
complex Gaussian noise on a grid of λ/16 is filtered in the frequency domain with the Clarke/Jakes
spectrum S(f) = 1/(π f_m √(1 − (f/f_m)²)), f_m = 1/λ cycles per metre, integrated exactly over
each frequency bin ((1/π)·arcsin), so the grid correlation is J0(2π Δs/λ) up to the bin
resolution (Young & Beaulieu, IEEE Trans. Commun. 48(7), 2000, use the same IDFT idea). g is
exactly Gaussian and is interpolated linearly at the sample distances (renormalised to unit
variance); standing still (Δs = 0) repeats the same fading.

`SosFading` (streaming, e.g. the simulated sensor): a sum of sinusoids (SoS) model of
isotropic 2-D scattering (Clarke; Patzold, "Mobile
Radio Channels", 2nd ed., ch. 5), evaluated as a field over positions, so that revisiting a
place gives the same fading and a robot standing still sees none:

    g(q_rx, q_tx) = N^(−1/2) Σ_n exp(j (k u_n·q_rx + k v_n·q_tx + φ_n)),   k = 2π/λ,

with unit vectors u_n, v_n at stratified random angles and uniform phases φ_n. Its correlation
over an RX displacement Δ is J0(k|Δ|) (first zero 0.38λ), and |g|² is close to Exp(1) for
N ≥ 32. The power p = |g|² is then mapped through its exponential CDF onto Gamma(m, 1/m),
p_m = Q⁻¹(m, e^{−p})/m with Q the regularised upper incomplete gamma function, which gives a
Nakagami-m envelope √p_m with E[p_m] = 1 while keeping the spatial decorrelation (the
transform is monotone). m = 1 leaves Rayleigh fading unchanged. The transform is tabulated in
log–log on 8192 points (relative error < 2e-4 against scipy's `gammainccinv`, tested) and
extrapolated below the table with its exact small-p asymptote p_m = (Γ(m+1) p)^(1/m)/m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
from scipy.special import gammainccinv, gammaln, j0

SPEED_OF_LIGHT_M_S = 299_792_458.0


@dataclass(frozen=True)
class SosFading:
    """One realisation of the fading field for one link; call `power_db` at positions."""

    wavelength_m: float
    nakagami_m: float
    u: np.ndarray  # (N, 2) RX wave directions
    v: np.ndarray  # (N, 2) TX wave directions
    phase: np.ndarray  # (N,)

    @classmethod
    def create(cls, carrier_mhz: float, nakagami_m: float, rng: np.random.Generator,
               sinusoids: int = 32) -> SosFading:
        if nakagami_m < 0.5:
            raise ValueError(f"Nakagami m must be >= 0.5, got {nakagami_m}")
        if sinusoids < 8:
            raise ValueError(f"need at least 8 sinusoids for a Gaussian-like field, got {sinusoids}")
        n = np.arange(sinusoids)
        a_rx = 2 * np.pi * (n + rng.random(sinusoids)) / sinusoids
        a_tx = rng.permutation(2 * np.pi * (n + rng.random(sinusoids)) / sinusoids)
        return cls(
            SPEED_OF_LIGHT_M_S / (carrier_mhz * 1e6),
            float(nakagami_m),
            np.column_stack([np.cos(a_rx), np.sin(a_rx)]),
            np.column_stack([np.cos(a_tx), np.sin(a_tx)]),
            rng.uniform(0, 2 * np.pi, sinusoids),
        )

    def gain_power(self, rx_xy: np.ndarray, tx_xy: np.ndarray, chunk: int = 65536) -> np.ndarray:
        """Linear fading power gain (mean 1) at each (RX, TX) position pair (N, 2)."""
        rx = np.atleast_2d(np.asarray(rx_xy, float))
        tx = np.broadcast_to(np.atleast_2d(np.asarray(tx_xy, float)), rx.shape)
        k = 2 * np.pi / self.wavelength_m
        out = np.empty(len(rx))
        norm = 1.0 / len(self.phase)
        for s in range(0, len(rx), chunk):
            ph = k * (rx[s:s + chunk] @ self.u.T + tx[s:s + chunk] @ self.v.T) + self.phase
            re = np.cos(ph).sum(axis=1)
            im = np.sin(ph).sum(axis=1)
            out[s:s + chunk] = (re * re + im * im) * norm
        return nakagami_transform(out, self.nakagami_m)

    def gain_power_at(self, rx_x: float, rx_y: float, tx_x: float, tx_y: float) -> float:
        """`gain_power` for one position pair (the streaming fast path)."""
        k = 2 * np.pi / self.wavelength_m
        ph = k * (self.u[:, 0] * rx_x + self.u[:, 1] * rx_y + self.v[:, 0] * tx_x + self.v[:, 1] * tx_y)
        ph += self.phase
        re = float(np.cos(ph).sum())
        im = float(np.sin(ph).sum())
        p = (re * re + im * im) / len(self.phase)
        if self.nakagami_m == 1.0:
            return p
        return float(nakagami_transform(np.array([p]), self.nakagami_m)[0])

    def power_db(self, rx_xy: np.ndarray, tx_xy: np.ndarray) -> np.ndarray:
        """Fading in dB (mean of the linear power is 0 dB)."""
        return 10.0 * np.log10(np.maximum(self.gain_power(rx_xy, tx_xy), 1e-12))


_TABLE_LOG_P = np.linspace(np.log(1e-10), np.log(60.0), 8192)
_TABLES: dict[float, np.ndarray] = {}


def _table(m: float) -> np.ndarray:
    if m not in _TABLES:
        p = np.exp(_TABLE_LOG_P)
        _TABLES[m] = np.log(gammainccinv(m, np.exp(-p)) / m)
    return _TABLES[m]


def nakagami_transform(power: np.ndarray, nakagami_m: float) -> np.ndarray:
    """Map Exp(1) powers onto Gamma(m, 1/m) powers, monotonically (quantile to quantile)."""
    p = np.asarray(power, float)
    if nakagami_m == 1.0:
        return p
    m = float(nakagami_m)
    logp = np.log(np.maximum(p, 1e-300))
    out = np.interp(logp, _TABLE_LOG_P, _table(m))
    low = logp < _TABLE_LOG_P[0]
    if np.any(low):
        out[low] = (gammaln(m + 1) + logp[low]) / m - np.log(m)
    high = logp > _TABLE_LOG_P[-1]
    if np.any(high):
        out[high] = np.log(gammainccinv(m, np.exp(-p[high])) / m)
    return np.exp(out)


GRID_PER_WAVELENGTH = 16
_MAX_GRID = 1 << 22


def filtered_route_gain(s_m: np.ndarray, wavelength_m: float, nakagami_m: float,
                        rng: np.random.Generator) -> np.ndarray:
    """Linear fading power gain (mean 1) at non-decreasing route distances `s_m` (m)."""
    s = np.asarray(s_m, float)
    if len(s) == 0:
        return np.empty(0)
    if np.any(np.diff(s) < 0):
        raise ValueError("route distance must be non-decreasing")
    step = wavelength_m / GRID_PER_WAVELENGTH
    g = np.empty(len(s), complex)
    seg_len = (_MAX_GRID - 64) * step
    start = 0
    while start < len(s):
        stop = int(np.searchsorted(s, s[start] + seg_len, side="right"))
        rel = s[start:stop] - s[start]
        m_grid = int(np.ceil(rel[-1] / step * 1.1)) + 64
        m_grid = scipy.fft.next_fast_len(m_grid)
        grid = _jakes_grid(m_grid, step, wavelength_m, rng)
        pos = rel / step
        i0 = np.minimum(np.floor(pos).astype(np.int64), m_grid - 2)
        t = pos - i0
        # Renormalise: a linear interpolation of unit-variance samples with correlation ρ has
        # variance (1−t)² + t² + 2t(1−t)ρ; dividing by its root keeps g exactly CN(0, 1).
        rho = float(j0(2 * np.pi * step / wavelength_m))
        scale = np.sqrt((1 - t) ** 2 + t**2 + 2 * t * (1 - t) * rho)
        g[start:stop] = (grid[i0] * (1 - t) + grid[i0 + 1] * t) / scale
        start = stop
    return nakagami_transform(g.real**2 + g.imag**2, nakagami_m)


def _jakes_grid(n: int, step_m: float, wavelength_m: float, rng: np.random.Generator) -> np.ndarray:
    """n complex Gaussian samples (E|g|² = 1) spaced `step_m` with J0(2πΔ/λ) correlation."""
    df = 1.0 / (n * step_m)
    fm = 1.0 / wavelength_m
    kmax = min(int(np.ceil(fm / df)) + 1, n // 2 - 1)
    k = np.arange(-kmax, kmax + 1)
    lo = np.clip((k - 0.5) * df / fm, -1, 1)
    hi = np.clip((k + 0.5) * df / fm, -1, 1)
    power = (np.arcsin(hi) - np.arcsin(lo)) / np.pi
    z = (rng.standard_normal(len(k)) + 1j * rng.standard_normal(len(k))) * np.sqrt(0.5)
    spec = np.zeros(n, complex)
    spec[k % n] = np.sqrt(power) * z
    return scipy.fft.ifft(spec, overwrite_x=True) * n
