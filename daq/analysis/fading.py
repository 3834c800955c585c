"""Small-scale fading: Nakagami m (gamma-shape MLE on power), small-sample correction, Rician K,
the lognormal alternative, and their comparison on the normalised envelope r = √p.

p = 10^((P − P̄_W)/10) is power normalised by the local mean (dimensionless). Never calls
`scipy.stats.nakagami.fit` (its free-location fit is unreliable and the fixed one is slow).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np
from scipy import optimize, special, stats

from daq.analysis.errors import AnalysisError
from daq.analysis.fit_quality import (
    density_histogram,
    gof_sample,
    ks_distance,
    mse_cdf,
    nmse_pdf_of,
)

_LN2 = math.log(2.0)
_HALF_LN_2PI = 0.5 * math.log(2.0 * math.pi)


def greenwood_durand(delta: np.ndarray | float) -> np.ndarray:
    """Closed-form gamma-shape estimate from Δ = ln(mean p) − mean(ln p) (Greenwood & Durand 1960,
    as given by Cheng & Beaulieu, IEEE Commun. Lett. 5(3), 2001); within 2e-4 of the MLE."""
    y = np.asarray(delta, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        small = (0.5000876 + 0.1648852 * y - 0.0544274 * y * y) / y
        large = (8.898919 + 9.059950 * y + 0.9775373 * y * y) / (
            y * (17.79728 + 11.968477 * y + y * y)
        )
    return np.where(y <= 0.5772, small, large)


def gamma_shape_from_delta(delta: np.ndarray | float, iterations: int = 4) -> np.ndarray:
    """Exact gamma-shape MLE m solving ln m − ψ(m) = Δ (vectorised Newton in ln m, GD start).

    The Greenwood–Durand start is within 2e-4, so a few Newton steps reach machine precision.
    """
    y = np.asarray(delta, dtype=float)
    if np.any(~(y > 0)):
        raise AnalysisError(
            "nakagami: Δ = ln(mean p) − mean(ln p) must be > 0 (constant power has no finite m)"
        )
    m = greenwood_durand(y)
    for _ in range(iterations):
        g = np.log(m) - special.digamma(m) - y
        dg = 1.0 - m * special.zeta(2.0, m)  # d/d(ln m); ψ1(m) = ζ(2, m)
        m = m * np.exp(-g / dg)
    return m


def _gamma_shape_scalar(delta: float) -> float:
    """Scalar fast path of `gamma_shape_from_delta` (Python floats, stops when converged)."""
    if not delta > 0:
        raise AnalysisError(
            "nakagami: Δ = ln(mean p) − mean(ln p) must be > 0 (constant power has no finite m)"
        )
    y = delta
    if y <= 0.5772:
        m = (0.5000876 + 0.1648852 * y - 0.0544274 * y * y) / y
    else:
        m = (8.898919 + 9.059950 * y + 0.9775373 * y * y) / (y * (17.79728 + 11.968477 * y + y * y))
    for _ in range(6):
        g = math.log(m) - float(special.digamma(m)) - y
        step = g / (1.0 - m * float(special.zeta(2.0, m)))
        m *= math.exp(-step)
        if abs(step) < 1e-13:
            break
    return m


def _delta(p: np.ndarray) -> float:
    n = p.size
    return math.log(float(p.sum()) / n) - float(np.log(p).sum()) / n


def nakagami_mle(power: np.ndarray) -> tuple[float, float]:
    """(m, Ω) by maximum likelihood from power samples p = r² (gamma shape m, scale Ω/m)."""
    p = np.asarray(power, dtype=float)
    if p.size < 2 or not np.all(np.isfinite(p)) or not p.min() > 0:
        p = _check_power(power, "nakagami")
    return _gamma_shape_scalar(_delta(p)), float(p.sum()) / p.size


def nakagami_m_by_section(power: np.ndarray, sections: np.ndarray) -> np.ndarray:
    """Vectorised Nakagami m MLE for every section label 0..k−1 of `sections` (power > 0)."""
    p = np.asarray(power, dtype=float)
    code = np.asarray(sections, dtype=np.int64)
    k = int(code.max()) + 1
    n = np.bincount(code, minlength=k).astype(float)
    mean_p = np.bincount(code, p, k) / n
    mean_log = np.bincount(code, np.log(p), k) / n
    return gamma_shape_from_delta(np.log(mean_p) - mean_log)


def nakagami_m_profile_ci(
    m_hat: float, delta: float, n_eff: float, level: float = 0.95
) -> tuple[float, float] | None:
    """Profile-likelihood CI of the gamma shape m with Ω profiled out, scaled to `n_eff`
    independent samples: {m : 2 n_eff [g(m̂) − g(m)] ≤ χ²₁(level)}, g(m) = m ln m − ln Γ(m)
    − m(1 + Δ). None when n_eff is too small for a two-sided interval."""
    if not (n_eff > 1 and m_hat > 0 and delta > 0):
        return None
    crit = float(stats.chi2.ppf(level, 1)) / (2.0 * n_eff)

    def g(m: float) -> float:
        return m * math.log(m) - float(special.gammaln(m)) - m * (1.0 + delta)

    top = g(m_hat)
    drop = lambda m: top - g(m) - crit  # noqa: E731
    lo_edge = m_hat
    while drop(lo_edge) < 0 and lo_edge > 1e-6:
        lo_edge /= 2.0
    hi_edge = m_hat
    while drop(hi_edge) < 0 and hi_edge < 1e7:
        hi_edge *= 2.0
    if drop(lo_edge) < 0 or drop(hi_edge) < 0:
        return None
    lo = optimize.brentq(drop, lo_edge, m_hat) if lo_edge < m_hat else m_hat
    hi = optimize.brentq(drop, m_hat, hi_edge) if hi_edge > m_hat else m_hat
    return float(lo), float(hi)


def bias_corrected_m(m: float, n_eff: float) -> float:
    """First-order small-sample correction m̂_bc = (n − 3)/n · m̂ + 2/(3n), n effective samples."""
    if n_eff <= 3:
        return math.nan
    return (n_eff - 3.0) / n_eff * m + 2.0 / (3.0 * n_eff)


def rician_k_moment(power: np.ndarray) -> tuple[float, bool]:
    """Rician K by the (2,4) moment estimator (Greenstein et al. 1999); (K, clipped).

    When 2μ2² ≤ μ4 (fading worse than Rayleigh) K is 0 and `clipped` is True.
    """
    p = np.asarray(power, dtype=float)
    mu2 = float(np.mean(p))
    mu4 = float(np.mean(p * p))
    disc = 2.0 * mu2 * mu2 - mu4
    if disc <= 0:
        return 0.0, True
    root = math.sqrt(disc)
    return root / (mu2 - root), False


def moment_m(power: np.ndarray) -> float:
    """Inverse normalised variance m̂_INV = (mean p)² / var(p) (population variance)."""
    p = np.asarray(power, dtype=float)
    var = float(np.var(p))
    return float(np.mean(p)) ** 2 / var if var > 0 else math.inf


def _check_power(power: np.ndarray, name: str, n_min: int = 2) -> np.ndarray:
    p = np.asarray(power, dtype=float)
    p = p[np.isfinite(p)]
    if p.size < n_min:
        raise AnalysisError(f"{name}: only {p.size} finite samples; need at least {n_min}")
    if np.any(p <= 0):
        raise AnalysisError(f"{name}: power samples must be > 0 (normalised linear power)")
    return p


def nakagami_loglik(r: np.ndarray, m: float, omega: float) -> float:
    """Log-likelihood of envelope samples r under Nakagami(m, Ω)."""
    return float(
        np.sum(
            _LN2 + m * math.log(m) - special.gammaln(m) - m * math.log(omega)
            + (2 * m - 1) * np.log(r) - m * r * r / omega
        )
    )


def nakagami_cdf(r: np.ndarray, m: float, omega: float) -> np.ndarray:
    return special.gammainc(m, m * r * r / omega)


def nakagami_pdf(r: np.ndarray, m: float, omega: float) -> np.ndarray:
    return np.exp(
        _LN2 + m * math.log(m) - special.gammaln(m) - m * math.log(omega)
        + (2 * m - 1) * np.log(np.maximum(r, 1e-300)) - m * r * r / omega
    )


def lognormal_fit(r: np.ndarray) -> tuple[float, float]:
    """(μ, s) of ln r by ML, i.e. `lognorm.fit(r, floc=0)` = (s, 0, e^μ) in closed form."""
    lr = np.log(r)
    return float(np.mean(lr)), float(np.std(lr))


def lognormal_pdf(r: np.ndarray, mu: float, s: float) -> np.ndarray:
    lr = np.log(np.maximum(r, 1e-300))
    return np.exp(-lr - math.log(s) - _HALF_LN_2PI - (lr - mu) ** 2 / (2 * s * s))


def lognormal_loglik(r: np.ndarray, mu: float, s: float) -> float:
    lr = np.log(r)
    return float(np.sum(-lr - math.log(s) - _HALF_LN_2PI - (lr - mu) ** 2 / (2 * s * s)))


@dataclass(frozen=True)
class FadingFit:
    """Fading statistics of one stationary section (or all samples of a link)."""

    section: str
    n: int
    n_eff: float
    window_lambda: float | None
    m: float
    m_corrected: float
    m_ci: tuple[float, float] | None  # 95 % profile likelihood with n_eff samples
    m_inv: float
    omega: float
    k_rice: float
    k_clipped: bool
    lognormal_mu: float
    lognormal_sigma_db: float  # 20/ln10 · s: the same for power in dB
    loglik_nakagami: float
    loglik_lognormal: float
    aic_nakagami: float
    aic_lognormal: float
    ks_nakagami: float
    ks_lognormal: float
    nmse_pdf_nakagami: float
    nmse_pdf_lognormal: float
    mse_cdf_nakagami: float
    mse_cdf_lognormal: float
    p_boot_nakagami: float | None
    p_boot_lognormal: float | None
    n_boot: int
    gof_n: int  # samples behind KS/NMSE/MSE (a seeded subset of very large sections)
    start_s_m: float | None = None
    end_s_m: float | None = None
    warnings: tuple[str, ...] = ()
    m_leakage_corrected: float | None = None  # m̂ corrected for window leakage and normalisation
    m_leakage_ci: tuple[float, float] | None = None
    leakage_var_db2: float | None = None  # within-window shadowing variance removed (dB²)
    m_ci_method: str = "profile likelihood of the gamma shape with n_eff samples"

    @property
    def preferred(self) -> str:
        return "nakagami" if self.loglik_nakagami >= self.loglik_lognormal else "lognormal"

    def to_dict(self) -> dict[str, object]:
        out = asdict(self)
        out["warnings"] = list(self.warnings)
        out["m_ci"] = list(self.m_ci) if self.m_ci else None
        out["m_leakage_ci"] = list(self.m_leakage_ci) if self.m_leakage_ci else None
        out["preferred"] = self.preferred
        return out


def fit_fading(
    power: np.ndarray,
    *,
    section: str = "all",
    n_eff: float | None = None,
    window_lambda: float | None = None,
    n_boot: int = 0,
    seed: int = 0,
    start_s_m: float | None = None,
    end_s_m: float | None = None,
) -> FadingFit:
    """Nakagami and lognormal fits to normalised power p (envelope r = √p), with comparison.

    `n_eff` (effective independent samples, default n) drives the small-sample correction.
    `n_boot` > 0 adds parametric-bootstrap p-values of the KS distance for both models.
    """
    name = f"fading ({section})"
    p = np.asarray(power, dtype=float)
    if p.size < 5 or not (np.all(np.isfinite(p)) and p.min() > 0):
        p = _check_power(power, name, n_min=5)
    n = p.size
    lp = np.log(p)
    sum_p, sum_lp = float(p.sum()), float(lp.sum())
    delta = math.log(sum_p / n) - sum_lp / n
    if not delta > 0:
        raise AnalysisError(f"{name}: all {n} power samples are equal; fading cannot be fitted")
    m = _gamma_shape_scalar(delta)
    omega = sum_p / n
    r = np.sqrt(p)
    lr = np.multiply(lp, 0.5, out=lp)  # ln r
    sum_lr = 0.5 * sum_lp
    mu = sum_lr / n
    lr -= mu
    # sums of products without BLAS (its threads cost more CPU than they save here)
    s = math.sqrt(float(np.einsum("i,i->", lr, lr)) / n)  # ML std of ln r (lognormal_fit)
    mu2, mu4 = omega, float(np.einsum("i,i->", p, p)) / n
    disc = 2.0 * mu2 * mu2 - mu4
    k, clipped = (0.0, True) if disc <= 0 else (math.sqrt(disc) / (mu2 - math.sqrt(disc)), False)
    var = float(np.var(p))
    # Both log-likelihoods from sums: Σ ln r, Σ r² = Σ p, and Σ (ln r − μ)² = n s².
    ll_n = (n * (_LN2 + m * math.log(m) - float(special.gammaln(m)) - m * math.log(omega))
            + (2 * m - 1) * sum_lr - m * sum_p / omega)
    ll_l = -sum_lr - n * (math.log(s) + _HALF_LN_2PI) - 0.5 * n if s > 0 else math.nan
    return fading_from_parts(
        section=section, n=n, n_eff=n_eff, window_lambda=window_lambda, delta=delta, m=m,
        omega=omega, mu=mu, s=s, loglik_nakagami=ll_n, loglik_lognormal=ll_l,
        r_gof=gof_sample(r, seed), k_rice=k, k_clipped=clipped,
        m_inv=omega**2 / var if var > 0 else math.inf, n_boot=n_boot, seed=seed,
        start_s_m=start_s_m, end_s_m=end_s_m)


def fading_from_parts(
    *, section: str, n: int, n_eff: float | None, window_lambda: float | None, delta: float,
    m: float, omega: float, mu: float, s: float, loglik_nakagami: float,
    loglik_lognormal: float, r_gof: np.ndarray, k_rice: float, k_clipped: bool, m_inv: float,
    n_boot: int = 0, seed: int = 0, start_s_m: float | None = None,
    end_s_m: float | None = None,
) -> FadingFit:
    """The fading fit from its pieces: n, Δ = ln(mean p) − mean(ln p) and m̂ from it, Ω = mean p,
    the lognormal (μ, s) of r, both log-likelihoods, the envelope (sub)sample behind KS, NMSE
    and MSE, Rician K (moment) and m̂_INV; the bootstrap p-values are drawn here."""
    ll_n, ll_l = loglik_nakagami, loglik_lognormal
    r_sorted = np.sort(r_gof)
    histogram = density_histogram(r_sorted)
    cdf_n = nakagami_cdf(r_sorted, m, omega)
    cdf_l = special.ndtr((np.log(r_sorted) - mu) / s)
    ks_n = float(ks_distance(r_sorted, cdf_n))
    ks_l = float(ks_distance(r_sorted, cdf_l))
    n_eff_v = float(n if n_eff is None else min(n, n_eff))
    warnings: list[str] = []
    if k_clipped:
        warnings.append("Rician K clipped to 0: 2μ2² ≤ μ4 (fading worse than Rayleigh)")
    if m < 1:
        warnings.append(f"m̂ = {m:.2f} < 1: possible non-stationarity (shadowing leaking in)")
    if n_eff_v < 20:
        warnings.append(f"only {n_eff_v:.0f} effective samples: m and K are uncertain")
    p_n = p_l = None
    if n_boot > 0:
        rng = np.random.default_rng(seed)
        p_n = _p_boot_nakagami(n, m, omega, ks_n, n_boot, rng)
        p_l = _p_boot_lognormal(n, mu, s, ks_l, n_boot, rng)
    return FadingFit(
        section=section,
        n=n,
        n_eff=n_eff_v,
        window_lambda=window_lambda,
        m=m,
        m_corrected=bias_corrected_m(m, n_eff_v),
        m_ci=nakagami_m_profile_ci(m, delta, n_eff_v),
        m_inv=m_inv,
        omega=omega,
        k_rice=k_rice,
        k_clipped=k_clipped,
        lognormal_mu=mu,
        lognormal_sigma_db=20.0 / math.log(10.0) * s,
        loglik_nakagami=ll_n,
        loglik_lognormal=ll_l,
        aic_nakagami=4.0 - 2.0 * ll_n,
        aic_lognormal=4.0 - 2.0 * ll_l,
        ks_nakagami=ks_n,
        ks_lognormal=ks_l,
        nmse_pdf_nakagami=nmse_pdf_of(histogram, lambda x: nakagami_pdf(x, m, omega)),
        nmse_pdf_lognormal=nmse_pdf_of(histogram, lambda x: lognormal_pdf(x, mu, s)),
        mse_cdf_nakagami=mse_cdf(r_sorted, cdf_n),
        mse_cdf_lognormal=mse_cdf(r_sorted, cdf_l),
        p_boot_nakagami=p_n,
        p_boot_lognormal=p_l,
        n_boot=int(n_boot),
        gof_n=int(r_gof.size),
        start_s_m=start_s_m,
        end_s_m=end_s_m,
        warnings=tuple(warnings),
    )


DB2_TO_LN2 = (math.log(10.0) / 10.0) ** 2


def window_leakage_var_db2(sigma_db: float, xc_m: float, window_m: float) -> float:
    """Variance (dB²) of exponentially correlated shadowing (σ², Xc) about its running mean over
    a centred window of W metres: σ² (1 − 2c + ρ̄), with c = (2/a)(1 − e^(−a/2)) the mean
    correlation of the centre with the window and ρ̄ = 2(a − 1 + e^(−a))/a² that of two window
    points, a = W/Xc."""
    a = window_m / xc_m
    if not (a > 0 and math.isfinite(a)):
        return math.nan
    c = (2.0 / a) * (1.0 - math.exp(-a / 2.0))
    rho_bar = 2.0 * (a - 1.0 + math.exp(-a)) / (a * a)
    return sigma_db * sigma_db * max(1.0 - 2.0 * c + rho_bar, 0.0)


def leakage_corrected_m(fit: FadingFit, *, sigma_w_db: float, xc_m: float, window_m: float,
                        n_window: float, level: float = 0.95,
                        block_sums: np.ndarray | None = None, block_m: float = 0.0,
                        n_boot: int = 0, seed: int = 0, route_length_m: float = 0.0,
                        xc_ci: tuple[float, float] | None = None) -> FadingFit:
    """m̂ with the two biases of local-mean normalisation removed from Δ = ln m − ψ(m):

    - shadowing left inside the window (lognormal, variance v) adds v/2 in natural-log units;
      v from `window_leakage_var_db2` with σ² = σ_W²/ρ̄ (σ_W of the local means at this window)
      and the fitted Xc;
    - dividing by a mean of N independent fading samples (N = `n_window`) removes about
      1/(2 m N).
    The CI is a route-block bootstrap of Δ (per-block sums from `fading_block_sums`, blocks of
    `block_m`), corrected on every resample: the leakage and the normalisation are correlated
    over a window, which the profile likelihood of the corrected Δ with n_eff (the fallback
    without blocks) does not see."""
    if not (fit.m > 0 and sigma_w_db > 0 and xc_m > 0 and window_m > 0 and n_window > 1):
        return fit
    a = window_m / xc_m
    rho_bar = 2.0 * (a - 1.0 + math.exp(-a)) / (a * a)
    delta_obs = math.log(fit.m) - float(special.digamma(fit.m))
    m = fit.m
    delta = delta_obs
    v_db2 = math.nan
    for _ in range(20):
        # σ_W² holds the fading noise of the local mean too: (10/ln 10)² / (m N) dB².
        noise_db2 = 1.0 / (DB2_TO_LN2 * m * n_window)
        sigma2 = max(sigma_w_db * sigma_w_db - noise_db2, 0.0) / rho_bar
        v_db2 = window_leakage_var_db2(math.sqrt(sigma2), xc_m, window_m)
        delta = delta_obs - 0.5 * v_db2 * DB2_TO_LN2 + 1.0 / (2.0 * m * n_window)
        if not delta > 0:
            return fit
        m_new = _gamma_shape_scalar(delta)
        if abs(m_new - m) < 1e-10 * m:
            m = m_new
            break
        m = m_new
    method = (f"{fit.m_ci_method}; leakage-corrected m̂: Δ less v/2 (v = {v_db2:.2f} dB² of "
              f"shadowing inside {window_m:.3g} m, Xc = {xc_m:.3g} m) plus 1/(2 m N), "
              f"N = {n_window:.0f}")
    ci = nakagami_m_profile_ci(m, delta, fit.n_eff, level)
    if block_sums is not None and n_boot > 0 and block_sums.shape[0] >= 5:
        boot = _block_bootstrap_m(block_sums, v_db2, n_window, m, n_boot, seed, level)
        if boot is not None:
            ci = boot
            method += (f"; its CI: route-block bootstrap of Δ, {block_sums.shape[0]} blocks of "
                       f"{block_m:.3g} m, {n_boot} resamples, percentile")
    if ci is not None and route_length_m > 0:
        # v is estimated too: σ_W² from about n_s = L/(2·Xc) + 1 independent values (relative
        # variance 2/n_s) and Xc (its CI, else the same relative error); widen in quadrature.
        n_s = route_length_m / (2.0 * xc_m) + 1.0
        se_xc = (xc_ci[1] - xc_ci[0]) / 3.92 if xc_ci else xc_m * math.sqrt(2.0 / n_s)
        dv_dxc = (window_leakage_var_db2(math.sqrt(sigma2), xc_m * 1.01, window_m)
                  - window_leakage_var_db2(math.sqrt(sigma2), xc_m * 0.99, window_m)) / (
                      0.02 * xc_m)
        var_v = v_db2 * v_db2 * 2.0 / n_s + (dv_dxc * se_xc) ** 2
        dm_ddelta = 1.0 / (1.0 / m - float(special.polygamma(1, m)))
        sd = abs(dm_ddelta) * 0.5 * DB2_TO_LN2 * math.sqrt(var_v)
        z = float(stats.norm.ppf(0.5 + level / 2.0))
        ci = (m - math.hypot(m - ci[0], z * sd), m + math.hypot(ci[1] - m, z * sd))
        method += (f"; widened for the estimated v (σ_W from n_s = {n_s:.0f}, Xc ± "
                   f"{se_xc:.2g} m): ± {z * sd:.3f}")
    return replace(fit, m_leakage_corrected=m, leakage_var_db2=v_db2, m_leakage_ci=ci,
                   m_ci_method=method)


def fading_block_sums(power: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """Per route block (codes 0..k−1): [n, Σp, Σ ln p] of normalised power, for the m bootstrap."""
    b = np.asarray(blocks, np.int64)
    k = int(b.max()) + 1 if b.size else 0
    p = np.asarray(power, float)
    return np.stack([np.bincount(b, minlength=k).astype(float), np.bincount(b, p, k),
                     np.bincount(b, np.log(p), k)], axis=1)


def _block_bootstrap_m(block_sums: np.ndarray, v_db2: float, n_window: float, m0: float,
                       n_boot: int, seed: int, level: float) -> tuple[float, float] | None:
    """Percentile CI of the leakage-corrected m over route-block resamples of (n, Σp, Σ ln p)."""
    rng = np.random.default_rng(seed)
    nb = block_sums.shape[0]
    counts = np.zeros((n_boot, nb))
    draws = rng.integers(0, nb, size=(n_boot, nb))
    np.add.at(counts, (np.repeat(np.arange(n_boot), nb), draws.ravel()), 1.0)
    n, sp, slp = (counts @ block_sums).T
    with np.errstate(divide="ignore", invalid="ignore"):
        delta_obs = np.log(sp / n) - slp / n
    m = np.full(n_boot, m0)
    good = np.isfinite(delta_obs) & (delta_obs > 0)
    for _ in range(8):
        delta = delta_obs - 0.5 * v_db2 * DB2_TO_LN2 + 1.0 / (2.0 * m * n_window)
        good &= delta > 0
        m = np.where(good, gamma_shape_from_delta(np.where(good, delta, 1.0)), m)
    if np.count_nonzero(good) < n_boot // 2:
        return None
    alpha = 100 * (1.0 - level) / 2.0
    lo, hi = np.percentile(m[good], [alpha, 100 - alpha])
    return float(lo), float(hi)


_BOOT_CHUNK_VALUES = 2_000_000


def _chunks(n: int, n_boot: int) -> list[int]:
    per = max(1, _BOOT_CHUNK_VALUES // max(n, 1))
    return [min(per, n_boot - i) for i in range(0, n_boot, per)]


def _p_boot_nakagami(
    n: int, m: float, omega: float, d_obs: float, n_boot: int, rng: np.random.Generator
) -> float:
    """Parametric bootstrap p of KS D with (m, Ω) refitted on each simulated sample."""
    exceed = 0
    for rows in _chunks(n, n_boot):
        p = rng.gamma(m, omega / m, size=(rows, n))
        mean_p = p.mean(axis=1)
        mb = gamma_shape_from_delta(np.log(mean_p) - np.log(p).mean(axis=1))
        r = np.sort(np.sqrt(p), axis=1)
        cdf = special.gammainc(mb[:, None], mb[:, None] * r * r / mean_p[:, None])
        exceed += int(np.count_nonzero(ks_distance(r, cdf) >= d_obs))
    return (1 + exceed) / (n_boot + 1)


def _p_boot_lognormal(
    n: int, mu: float, s: float, d_obs: float, n_boot: int, rng: np.random.Generator
) -> float:
    exceed = 0
    for rows in _chunks(n, n_boot):
        lr = np.sort(rng.normal(mu, s, size=(rows, n)), axis=1)
        mb, sb = lr.mean(axis=1), lr.std(axis=1)
        cdf = special.ndtr((lr - mb[:, None]) / sb[:, None])
        exceed += int(np.count_nonzero(ks_distance(lr, cdf) >= d_obs))
    return (1 + exceed) / (n_boot + 1)


def stationary_sections(
    heading_deg: np.ndarray | None,
    change_codes: np.ndarray | None = None,
    *,
    max_heading_change_deg: float | None = 15.0,
) -> np.ndarray:
    """Section label per sample (rows in route order): a new section starts where `change_codes`
    (route, antenna, link) changes or the heading departs more than `max_heading_change_deg`
    from the section's first heading."""
    n = 0 if heading_deg is None else len(heading_deg)
    if change_codes is not None:
        n = len(change_codes)
    starts = np.zeros(n, dtype=bool)
    if n:
        starts[0] = True
    if change_codes is not None and n > 1:
        cc = np.asarray(change_codes)
        starts[1:] |= cc[1:] != cc[:-1]
    if heading_deg is not None and max_heading_change_deg is not None and n:
        h = np.array(heading_deg, dtype=float)  # a copy, worked on in place
        finite = np.isfinite(h)
        np.copyto(h, 0.0, where=~finite)
        np.radians(h, out=h)
        if h.size > 1:
            step = np.diff(h)
            jumps = not bool(np.all(np.abs(step, out=step) < math.pi))
            del step
            if jumps:
                _unwrap_in_place(h)  # else unwrap would return it unchanged
        np.degrees(h, out=h)
        np.copyto(h, np.nan, where=~finite)
        del finite
        boundaries = np.flatnonzero(starts).tolist() + [n]
        for a, b in zip(boundaries[:-1], boundaries[1:], strict=True):
            i = a
            while i < b:
                ref = h[i]
                if not np.isfinite(ref):
                    i += 1
                    continue
                j = _first_departure(h, i, b, ref, max_heading_change_deg)
                if j >= b:
                    break
                starts[j] = True
                i = j
    labels = np.cumsum(starts)
    labels -= 1
    return labels


def _unwrap_in_place(rad: np.ndarray) -> None:
    """`np.unwrap(rad)` (period 2π, discontinuity π) into `rad` itself, step for step the same
    arithmetic, with two temporaries of the array's size instead of five."""
    step = np.diff(rad)
    correction = np.add(step, math.pi)
    np.mod(correction, 2.0 * math.pi, out=correction)
    correction -= math.pi
    np.copyto(correction, math.pi, where=(correction == -math.pi) & (step > 0))
    correction -= step
    np.abs(step, out=step)
    np.copyto(correction, 0.0, where=step < math.pi)
    del step
    np.cumsum(correction, out=correction)
    rad[1:] += correction


def _first_departure(h: np.ndarray, i: int, b: int, ref: float, limit: float) -> int:
    step = 1024
    lo = i + 1
    while lo < b:
        hi = min(b, lo + step)
        over = np.flatnonzero(np.abs(h[lo:hi] - ref) > limit)
        if over.size:
            return lo + int(over[0])
        lo = hi
        step *= 2
    return b
