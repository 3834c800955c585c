"""Shadowing: residual of the local mean about a path-loss line refitted on it, σ_dB per window."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import special, stats

from daq.analysis.errors import AnalysisError
from daq.analysis.fit_quality import gof_sample, ks_distance, mse_cdf, nmse_pdf
from daq.analysis.local_mean import LocalMean
from daq.analysis.pathloss import PathLossFit, fit_path_loss


@dataclass(frozen=True)
class ShadowingFit:
    """σ_W (dB) of the local-mean residuals of one window, the refitted line, the normal fit."""

    window_lambda: float
    window_m: float
    sigma_db: float
    beta_db: float
    eta: float
    n: int
    median_n_window: float
    min_n_window: int
    fraction_below_min_samples: float
    min_samples: int
    n_censored_windows: int
    mean_db: float
    ks_normal: float
    nmse_pdf_normal: float
    mse_cdf_normal: float
    loglik_normal: float
    gof_n: int = 0  # samples behind KS/NMSE/MSE (a seeded subset of very large samples)
    warnings: tuple[str, ...] = ()
    residual_db: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False, compare=False)

    def to_dict(self) -> dict[str, object]:
        return {
            "window_lambda": self.window_lambda,
            "window_m": self.window_m,
            "sigma_db": self.sigma_db,
            "beta_db": self.beta_db,
            "eta": self.eta,
            "n": self.n,
            "median_n_window": self.median_n_window,
            "min_n_window": self.min_n_window,
            "fraction_below_min_samples": self.fraction_below_min_samples,
            "min_samples": self.min_samples,
            "n_censored_windows": self.n_censored_windows,
            "mean_db": self.mean_db,
            "ks_normal": self.ks_normal,
            "nmse_pdf_normal": self.nmse_pdf_normal,
            "mse_cdf_normal": self.mse_cdf_normal,
            "loglik_normal": self.loglik_normal,
            "gof_n": self.gof_n,
            "warnings": list(self.warnings),
        }


def _normal_loglik(r: np.ndarray, mu: float, sigma: float) -> float:
    if not sigma > 0:
        return math.nan
    z = np.subtract(r, mu)
    z /= sigma  # in place: one temporary of the residuals' size
    return float(-0.5 * float(np.einsum("i,i->", z, z)) - r.size * (math.log(sigma) + 0.5 * math.log(2 * math.pi)))


def fit_shadowing(
    distance_m: np.ndarray,
    local: LocalMean,
    *,
    d0_m: float = 1.0,
    d_min_m: float = 1.0,
    devices: np.ndarray | None = None,
    device_names: Sequence[str] | None = None,
) -> ShadowingFit:
    """σ_W = std(P̄_W − PL_fit,W(d), ddof = 2) with the path loss refitted on the local means (dB).

    The residual per sample (NaN where unusable) is kept in `residual_db` for Gudmundson.
    `devices` gives each device its own β (see `fit_path_loss`).
    """
    d = np.asarray(distance_m, dtype=float)
    if d.shape != local.mean_db.shape:
        raise AnalysisError("shadowing: distance and local mean must have the same length")
    try:
        line = fit_path_loss(d, local.mean_db, d0_m=d0_m, d_min_m=d_min_m, min_decades=0.0,
                             devices=devices, device_names=device_names)
    except AnalysisError as exc:
        raise AnalysisError(f"shadowing at {local.window_lambda:g}λ: {exc}") from exc
    usable = np.isfinite(d) & np.isfinite(local.mean_db) & (d > 0) & (d >= d_min_m)
    if usable.all():
        residual = line.predict_db(d, devices)
        np.subtract(local.mean_db, residual, out=residual)
        r = residual
        n_cens = int(np.count_nonzero(local.n_censored))
    else:
        residual = line.predict_db(np.where(d > 0, d, 1.0), devices)
        np.subtract(local.mean_db, residual, out=residual)  # in place: no second array
        np.copyto(residual, np.nan, where=~usable)
        r = residual[usable]
        n_cens = int(np.count_nonzero(local.n_censored[usable] > 0))
    mu = float(np.mean(r))
    s_ml = float(np.std(r))
    return shadowing_from_parts(
        local.window_lambda, local.window_m, line, n=int(r.size), mu=mu, s_ml=s_ml,
        loglik=_normal_loglik(r, mu, s_ml), r_gof=gof_sample(r), median_n=local.median_n,
        min_n=local.min_n, below=local.fraction_below_min, min_samples=local.min_samples,
        n_censored_windows=n_cens, residual=residual)


def shadowing_from_parts(
    window_lambda: float, window_m: float, line: PathLossFit, *, n: int, mu: float, s_ml: float,
    loglik: float, r_gof: np.ndarray, median_n: float, min_n: int, below: float,
    min_samples: int, n_censored_windows: int, residual: np.ndarray,
) -> ShadowingFit:
    """The shadowing fit of one window from its pieces: the line refitted on the local means,
    the residuals' count, mean, ML std and normal log-likelihood, the (sub)sample behind KS,
    NMSE and MSE, and the window sample counts (N_W median, minimum, fraction below
    `min_samples`, windows holding censored samples)."""
    r_sorted = np.sort(r_gof)
    cdf = special.ndtr((r_sorted - mu) / s_ml)
    warnings: list[str] = []
    if below > 0:
        warnings.append(
            f"{below:.0%} of windows at {window_lambda:g}λ hold fewer than "
            f"{min_samples} samples (median N_W {median_n:g})"
        )
    if n_censored_windows:
        warnings.append(
            f"{n_censored_windows} windows contain censored samples: their local mean is "
            "biased high"
        )
    return ShadowingFit(
        window_lambda=window_lambda,
        window_m=window_m,
        sigma_db=line.sigma_db,
        beta_db=line.beta_db,
        eta=line.eta,
        n=int(n),
        median_n_window=median_n,
        min_n_window=min_n,
        fraction_below_min_samples=below,
        min_samples=min_samples,
        n_censored_windows=n_censored_windows,
        mean_db=mu,
        ks_normal=float(ks_distance(r_sorted, cdf)),
        nmse_pdf_normal=nmse_pdf(r_gof, lambda x: stats.norm.pdf(x, mu, s_ml)),
        gof_n=int(r_gof.size),
        mse_cdf_normal=mse_cdf(r_sorted, cdf),
        loglik_normal=loglik,
        warnings=tuple(warnings),
        residual_db=residual,
    )
