"""Type-II maximum likelihood of the exponential-covariance prior: σ_α, σ0 and ζ from the data.

Prior α ~ N(0, σ_α²·S), S_ij = exp(−‖ξ_i − ξ_j‖/ζ), noise N(0, σ0²I). The marginal likelihood of ỹ is
N(0, C) with C = σ_α²·G + σ0²·I and G = ΨSΨᵀ (M × M). With G = U·diag(λ)·Uᵀ and z = Uᵀỹ,

    −ln p(ỹ) = ½ Σ_i z_i²/c_i + ½ Σ_i ln c_i + (M/2)·ln 2π,   c_i = σ_α²·λ_i + σ0²,

so for one ζ every evaluation costs O(M). For a ratio ρ = σ_α²/σ0² the best σ0² is closed-form,
σ0² = (1/M)·Σ z_i²/(ρλ_i + 1), which leaves a 1-D search in ln ρ (bounded Brent) and an outer 1-D
search in ln ζ. Three hyperparameters for M data: unlike one σ_k per cell, the evidence is well
posed, and its maximiser is the Wilson–Patwari estimate with data-chosen σ_α, δ = ζ and σ0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.optimize import minimize_scalar

from daq.mapping.correlation import DENSE_LIMIT_CELLS, ExpCorrelation
from daq.mapping.grid import Grid

LN_2PI = float(np.log(2.0 * np.pi))
RHO_BOUNDS_LN = (-25.0, 35.0)  # ln(σ_α²·mean λ / σ0²): the prior-to-noise ratio searched


@dataclass
class Spectrum:
    """G = ΨSΨᵀ = U·diag(λ)·Uᵀ for one ζ, with PS = ΨS (M × n) kept for the posterior."""

    zeta_m: float
    lam: np.ndarray
    u: np.ndarray
    z: np.ndarray  # Uᵀỹ
    ps: np.ndarray


@dataclass
class EvidenceFit:
    """Hyperparameters that maximise ln p(ỹ), and how the search ended."""

    sigma_alpha: float  # prior standard deviation, units of α
    sigma0: float  # noise standard deviation, units of ỹ
    zeta_m: float
    log_evidence: float
    converged: bool
    evaluations: int
    stopped: str
    at_bound: list[str] = field(default_factory=list)
    zeta_profile: list[tuple[float, float]] = field(default_factory=list)  # (ζ m, ln p)


class EvidenceModel:
    """ỹ = Ψα + w on the cells `cells` of `grid`, for evidence fits over ζ."""

    def __init__(
        self, psi: sp.spmatrix, y: np.ndarray, grid: Grid, cells: np.ndarray | None = None
    ) -> None:
        self.grid = grid
        self.cells = np.arange(grid.n_cells) if cells is None else np.asarray(cells, np.int64)
        self.psi = sp.csr_matrix(psi)[:, self.cells]
        self.y = np.asarray(y, dtype=float).ravel()
        if self.y.size != self.psi.shape[0]:
            raise ValueError(f"ỹ has {self.y.size} entries but Ψ has {self.psi.shape[0]} rows")
        self._distance: np.ndarray | None = None
        if self.cells.size <= DENSE_LIMIT_CELLS:
            xy = grid.cell_centres_m()[self.cells]
            diff = xy[:, None, :] - xy[None, :, :]
            self._distance = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
        self._cache: dict[float, Spectrum] = {}

    def spectrum(self, zeta_m: float) -> Spectrum:
        """Eigen-decomposition of ΨSΨᵀ for correlation length `zeta_m` (cached)."""
        key = float(zeta_m)
        if key in self._cache:
            return self._cache[key]
        if self._distance is not None:
            ps = np.asarray(self.psi @ np.exp(-self._distance / key))
        else:
            ps = ExpCorrelation(self.grid, key, self.cells).sparse_rows_times_s(self.psi)
        g = np.asarray(self.psi @ ps.T)
        lam, u = sla.eigh(0.5 * (g + g.T), driver="evd")
        lam = np.maximum(lam, 0.0)
        spec = Spectrum(key, lam, u, u.T @ self.y, ps)
        if len(self._cache) > 4:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = spec
        return spec


def _neg_log_evidence(spec: Spectrum, sigma_alpha2: float, noise_var: float) -> float:
    c = sigma_alpha2 * spec.lam + noise_var
    m = spec.z.size
    return float(0.5 * np.sum(spec.z**2 / c) + 0.5 * np.sum(np.log(c)) + 0.5 * m * LN_2PI)


def fit_fixed_zeta(
    spec: Spectrum, *, noise_var: float | None, xatol: float = 1e-4, max_iter: int = 200
) -> tuple[float, float, float, bool, int, list[str]]:
    """(σ_α², σ0², −ln p, converged, evaluations, bounds hit) for one ζ.

    `noise_var` None estimates σ0² (profiled out in closed form); a number keeps it fixed
    (σ0 = 0 becomes a jitter of 1e-10·mean λ, the noise-free limit).
    """
    lam_mean = max(float(spec.lam.mean()), 1e-300)
    m = spec.z.size
    if noise_var is None:

        def profile(ln_rho: float) -> tuple[float, float]:
            w = np.exp(ln_rho) * spec.lam / lam_mean + 1.0
            s = max(float(np.sum(spec.z**2 / w)) / m, 1e-300)
            return s * np.exp(ln_rho) / lam_mean, s

    else:
        s_fixed = max(float(noise_var), 1e-10 * float(spec.z @ spec.z) / m)

        def profile(ln_rho: float) -> tuple[float, float]:
            return s_fixed * np.exp(ln_rho) / lam_mean, s_fixed

    def objective(ln_rho: float) -> float:
        return _neg_log_evidence(spec, *profile(ln_rho))

    lo, hi = RHO_BOUNDS_LN
    # a coarse scan first: the profile can have more than one local minimum in ln ρ
    grid_ln = np.linspace(lo, hi, 25)
    values = np.array([objective(v) for v in grid_ln])
    k = int(np.argmin(values))
    a, b = grid_ln[max(k - 1, 0)], grid_ln[min(k + 1, grid_ln.size - 1)]
    res = minimize_scalar(
        objective, bounds=(a, b), method="bounded", options={"xatol": xatol, "maxiter": max_iter}
    )
    ln_rho = float(res.x)
    bounds_hit = []
    if ln_rho <= lo + 10 * xatol:
        bounds_hit.append("prior variance at its lower bound (the data carry no map signal)")
    if ln_rho >= hi - 10 * xatol:
        bounds_hit.append("noise variance at its lower bound (the prior explains all the data)")
    sa2, s = profile(ln_rho)
    return sa2, s, float(res.fun), bool(res.success), int(res.nfev) + grid_ln.size, bounds_hit


def fit_evidence(
    model: EvidenceModel,
    *,
    zeta_m: float | None = None,
    noise_var: float | None = None,
    zeta_range_cells: tuple[float, float] = (0.5, 32.0),
    zeta_xatol: float = 0.05,
    max_iter: int = 40,
) -> EvidenceFit:
    """Maximise ln p(ỹ) over σ_α, σ0 (unless `noise_var` is given) and ζ (unless `zeta_m` is).

    ζ is searched on octaves of the cell size within `zeta_range_cells` (capped at the map
    diagonal), then at the vertex of the parabola in ln ζ through the best octave and its
    neighbours (unless within `zeta_xatol` of it; the evidence is flat there). `max_iter` caps
    each inner 1-D search; `converged` is False when one ran out of iterations.
    """
    h = model.grid.cell_m
    evaluations = 0
    converged = True
    profile: list[tuple[float, float]] = []
    best: dict[float, tuple[float, float, float, list[str]]] = {}

    def evaluate(zeta: float) -> float:
        nonlocal evaluations, converged
        sa2, s, nll, ok, nfev, hit = fit_fixed_zeta(
            model.spectrum(zeta), noise_var=noise_var, max_iter=max_iter
        )
        evaluations += nfev
        converged &= ok
        best[zeta] = (sa2, s, nll, hit)
        profile.append((zeta, -nll))
        return nll

    stopped = "tolerance"
    at_bound: list[str] = []
    if zeta_m is not None:
        if not zeta_m > 0:
            raise ValueError(f"correlation length zeta_m must be > 0 m, got {zeta_m}")
        evaluate(float(zeta_m))
        zeta = float(zeta_m)
    else:
        diag_m = h * float(np.hypot(*model.grid.shape))
        lo_c, hi_c = zeta_range_cells
        if not 0 < lo_c < hi_c:
            raise ValueError(f"zeta_range_cells must be 0 < low < high, got {zeta_range_cells}")
        octaves = h * 2.0 ** np.arange(np.log2(lo_c), np.log2(hi_c) + 1e-9)
        octaves = np.unique(np.minimum(octaves, max(diag_m, h * lo_c)))
        values = [evaluate(float(z)) for z in octaves]
        k = int(np.argmin(values))
        if 0 < k < octaves.size - 1:
            # the vertex of the parabola through the best octave and its neighbours, in ln ζ
            x = np.log(octaves[k - 1 : k + 2])
            f = np.asarray(values[k - 1 : k + 2])
            denom = (x[0] - x[1]) * (x[0] - x[2]) * (x[1] - x[2])
            a2 = (x[2] * (f[1] - f[0]) + x[1] * (f[0] - f[2]) + x[0] * (f[2] - f[1])) / denom
            a1 = (
                x[2] ** 2 * (f[0] - f[1]) + x[1] ** 2 * (f[2] - f[0]) + x[0] ** 2 * (f[1] - f[2])
            ) / denom
            if a2 > 0:
                vertex = float(np.clip(-a1 / (2 * a2), x[0], x[2]))
                if abs(vertex - x[1]) > zeta_xatol:
                    evaluate(float(np.exp(vertex)))
        zeta = min(best, key=lambda zz: best[zz][2])
        if np.isclose(zeta, octaves[-1]) and k == octaves.size - 1:
            at_bound.append(f"ζ at the upper end of its search range ({octaves[-1]:.4g} m)")
        if np.isclose(zeta, octaves[0]) and k == 0:
            at_bound.append(f"ζ at the lower end of its search range ({octaves[0]:.4g} m)")
    sa2, s, nll, hit = best[zeta]
    at_bound.extend(hit)
    if not converged and stopped == "tolerance":
        stopped = "a 1-D evidence search reached its iteration cap"
    return EvidenceFit(
        float(np.sqrt(sa2)),
        float(np.sqrt(s)),
        float(zeta),
        -nll,
        converged,
        evaluations,
        stopped,
        at_bound,
        sorted(profile),
    )


def posterior(model: EvidenceModel, fit: EvidenceFit) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(α̂, diag Σ, ỹ − Ψα̂) on the model's cells at the fitted hyperparameters."""
    spec = model.spectrum(fit.zeta_m)
    sa2, s = fit.sigma_alpha**2, fit.sigma0**2
    c = sa2 * spec.lam + max(s, 1e-10 * max(float(spec.lam.mean()), 1e-300) * sa2)
    w = spec.u @ (spec.z / c)  # C⁻¹ỹ
    mean = sa2 * (spec.ps.T @ w)
    v = spec.u.T @ spec.ps  # (M × n)
    variance = np.maximum(sa2 - sa2 * sa2 * np.einsum("ij,ij->j", v / c[:, None], v), 0.0)
    residual = model.y - model.psi @ mean
    return mean, variance, residual
