"""Antenna comparison: spread of received power about the path-loss curve per antenna setup (dB)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from daq.analysis.errors import AnalysisError
from daq.analysis.pathloss import bootstrap_path_loss, fit_path_loss


@dataclass(frozen=True)
class AntennaFit:
    """σ (dB) about the path-loss line fitted to one antenna configuration, with its CI."""

    antenna: str
    n: int
    sigma_db: float
    beta_db: float
    eta: float
    sigma_ci_db: tuple[float, float] | None
    ci_method: str
    warnings: tuple[str, ...] = ()
    residual_db: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False, compare=False)

    def to_dict(self) -> dict[str, object]:
        return {
            "antenna": self.antenna,
            "n": self.n,
            "sigma_db": self.sigma_db,
            "beta_db": self.beta_db,
            "eta": self.eta,
            "sigma_ci_db": list(self.sigma_ci_db) if self.sigma_ci_db else None,
            "ci_method": self.ci_method,
            "warnings": list(self.warnings),
        }


def compare_antennas(
    distance_m: np.ndarray,
    power_db: np.ndarray,
    antenna: np.ndarray,
    *,
    blocks: np.ndarray | None = None,
    block_m: float = 2.0,
    d0_m: float = 1.0,
    d_min_m: float = 1.0,
    n_boot: int = 1000,
    seed: int = 0,
) -> tuple[list[AntennaFit], dict[str, str]]:
    """One path-loss fit per antenna label; returns the fits and, per failed label, the reason."""
    d = np.asarray(distance_m, dtype=float)
    p = np.asarray(power_db, dtype=float)
    labels = np.asarray(antenna, dtype=object).astype(str)
    if not (d.shape == p.shape == labels.shape):
        raise AnalysisError("antennas: distance, power and antenna labels must have equal length")
    fits: list[AntennaFit] = []
    errors: dict[str, str] = {}
    for label in sorted(set(labels.tolist())):
        sel = labels == label
        try:
            fit = fit_path_loss(d[sel], p[sel], d0_m=d0_m, d_min_m=d_min_m)
            if blocks is not None and n_boot > 0:
                fit = bootstrap_path_loss(
                    fit, d[sel], p[sel], np.asarray(blocks)[sel],
                    block_m=block_m, n_boot=n_boot, seed=seed,
                )
        except AnalysisError as exc:
            errors[f"antennas[{label}]"] = str(exc)
            continue
        ok = np.isfinite(d[sel]) & np.isfinite(p[sel]) & (d[sel] >= d_min_m) & (d[sel] > 0)
        resid = p[sel][ok] - fit.predict_db(d[sel][ok])
        ci = fit.ci.get("sigma_db")
        fits.append(
            AntennaFit(
                antenna=label,
                n=fit.n,
                sigma_db=fit.sigma_db,
                beta_db=fit.beta_db,
                eta=fit.eta,
                sigma_ci_db=ci,
                ci_method=fit.ci_method,
                warnings=fit.warnings,
                residual_db=resid,
            )
        )
    return fits, errors
