"""Antenna comparison: spread of received power about the path-loss curve per antenna setup (dB)."""

from __future__ import annotations

from collections.abc import Sequence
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
    antenna_codes: np.ndarray,
    antenna_names: Sequence[str],
    *,
    blocks: np.ndarray | None = None,
    block_m: float = 2.0,
    d0_m: float = 1.0,
    d_min_m: float = 1.0,
    n_boot: int = 1000,
    seed: int = 0,
    devices: np.ndarray | None = None,
    device_names: Sequence[str] | None = None,
) -> tuple[list[AntennaFit], dict[str, str]]:
    """One path-loss fit per antenna setup (`antenna_codes` index `antenna_names`).

    Returns the fits and, per setup that could not be fitted, the reason.
    """
    d = np.asarray(distance_m, dtype=float)
    p = np.asarray(power_db, dtype=float)
    codes = np.asarray(antenna_codes, dtype=np.int64)
    if not (d.shape == p.shape == codes.shape):
        raise AnalysisError("antennas: distance, power and antenna labels must have equal length")
    fits: list[AntennaFit] = []
    errors: dict[str, str] = {}
    one = bool(codes.size) and bool(np.all(codes == codes[0]))
    for k, label in enumerate(antenna_names):
        if one:  # a single setup: its rows are all rows, in order
            if k != codes[0]:
                continue
            dk, pk = d, p
            devk = None if devices is None else np.asarray(devices)
            sel = None
        else:
            sel = np.flatnonzero(codes == k)  # rows of setup k, in row order
            if sel.size == 0:
                continue
            dk, pk = d[sel], p[sel]
            devk = None if devices is None else np.asarray(devices)[sel]
        try:
            fit = fit_path_loss(dk, pk, d0_m=d0_m, d_min_m=d_min_m, devices=devk,
                                device_names=device_names)
            if blocks is not None and n_boot > 0:
                bk = np.asarray(blocks) if sel is None else np.asarray(blocks)[sel]
                fit = bootstrap_path_loss(fit, dk, pk, bk, block_m=block_m,
                                          n_boot=n_boot, seed=seed, devices=devk)
        except AnalysisError as exc:
            errors[f"antennas[{label}]"] = str(exc)
            continue
        ok = np.isfinite(dk) & np.isfinite(pk) & (dk >= d_min_m) & (dk > 0)
        if not ok.all():
            dk, pk, devk = dk[ok], pk[ok], None if devk is None else devk[ok]
        ci = fit.ci.get("sigma_db")
        fits.append(
            AntennaFit(
                antenna=str(label),
                n=fit.n,
                sigma_db=fit.sigma_db,
                beta_db=fit.beta_db,
                eta=fit.eta,
                sigma_ci_db=ci,
                ci_method=fit.ci_method,
                warnings=fit.warnings,
                residual_db=pk - fit.predict_db(dk, devk),
            )
        )
    return fits, errors
