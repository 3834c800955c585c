"""Distance-dependent path loss: OLS, censored (Tobit) ML, dual slope, route-block bootstrap CIs.

Model (dB): P = β − 10 η log10(d/d0) + residual, d0 = 1 m; β in the device's RSSI scale (dBm),
d the 3-D TX–RX distance in metres, η dimensionless, σ in dB.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from scipy import optimize, stats

from daq.analysis.errors import AnalysisError

LOG_DISTANCE_BIN_DECADES = 0.1
ETA_PLAUSIBLE = (0.5, 8.0)  # a dual slope outside this range is fitting scatter, not a break


@dataclass(frozen=True)
class DualSlopeFit:
    """Continuous two-slope fit: η1 up to the break distance d_b (m), η2 beyond it."""

    beta_db: float
    eta1: float
    eta2: float
    break_m: float
    sigma_db: float
    bic: float
    bic_single: float
    selected: bool
    break_ci_m: tuple[float, float] | None = None
    note: str | None = None
    n: int | None = None  # samples behind the fit
    rss_db2: float | None = None  # residual sums of squares (dB²): dual, single slope
    rss_single_db2: float | None = None
    n_eff: float | None = None  # effective samples behind the selection (None: n, independent)
    criterion: str = "BIC on n samples (independent residuals assumed)"
    plausible: bool = True

    @property
    def selection_note(self) -> str:
        return f"{self.criterion}; {'selected' if self.selected else 'not selected'}"


def select_dual_slope(fit: DualSlopeFit, n_eff: float | None, *, how: str = "",
                      bic_margin: float = 10.0) -> DualSlopeFit:
    """The dual-slope selection redone with a BIC on `n_eff` effective samples (spatially
    correlated residuals carry less information than their count):
    BIC = n_eff ln(RSS/n) + k ln n_eff, k = 3 single / 5 dual; selected if it drops by more than
    `bic_margin` and both slopes are plausible. `n_eff` None: not selected (unknown)."""
    if fit.n is None or fit.rss_db2 is None or fit.rss_single_db2 is None:
        return fit
    n = fit.n
    if n_eff is None or not math.isfinite(n_eff) or n_eff <= 1:
        return replace(fit, selected=False, n_eff=None,
                       criterion="not selected: effective sample size unknown (no Xc)")
    ne = float(min(n_eff, n))
    bic_single = ne * math.log(fit.rss_single_db2 / n) + 3 * math.log(ne)
    bic_dual = ne * math.log(fit.rss_db2 / n) + 5 * math.log(ne)
    return replace(fit, bic=bic_dual, bic_single=bic_single, n_eff=ne,
                   selected=bool(bic_single - bic_dual > bic_margin) and fit.plausible,
                   criterion=f"BIC on n_eff = {ne:.0f} effective samples{how} "
                             f"(margin {bic_margin:g})")


@dataclass(frozen=True)
class PathLossFit:
    """A path-loss fit, the parameters that produced it, its uncertainties and warnings."""

    beta_db: float
    eta: float
    sigma_db: float
    d0_m: float
    n: int
    n_excluded: int
    d_min_m: float
    d_range_m: tuple[float, float]
    method: str  # "ols" or "tobit"
    weights: str | None
    se_ols: dict[str, float]  # naive OLS standard errors: residuals assumed independent
    n_censored: int = 0
    sensitivity_dbm: float | None = None
    sigma_ols_db: float | None = None  # σ of the uncensored-only OLS, for comparison
    ci: dict[str, tuple[float, float]] = field(default_factory=dict)
    ci_method: str = "none"
    block_m: float | None = None
    n_blocks: int | None = None
    dual: DualSlopeFit | None = None
    beta_by_device_db: dict[str, float] | None = None  # one β per device, common η
    device_index: dict[str, int] | None = field(default=None, repr=False)
    warnings: tuple[str, ...] = ()

    def predict_db(
        self, distance_m: np.ndarray | float, devices: np.ndarray | None = None
    ) -> np.ndarray:
        """Mean received power (dB) of the single-slope line at `distance_m`; with per-device
        β, `devices` (the integer codes the fit was given) selects each sample's β."""
        d = np.asarray(distance_m, dtype=float)
        slope = 10.0 * self.eta * np.log10(d / self.d0_m)
        if devices is None or not self.beta_by_device_db or not self.device_index:
            return self.beta_db - slope
        table = np.full(max(self.device_index.values()) + 1, self.beta_db)
        for name, code in self.device_index.items():
            table[code] = self.beta_by_device_db[name]
        codes = np.clip(np.asarray(devices, dtype=np.int64), 0, table.size - 1)
        return table[codes] - slope

    def to_dict(self) -> dict[str, object]:
        out = asdict(self)
        out.pop("device_index", None)
        out["ci"] = {k: list(v) for k, v in self.ci.items()}
        if "beta_db" in out["ci"]:
            out["ci"]["beta_dbm"] = out["ci"]["beta_db"]
        out["beta_dbm"] = self.beta_db  # dBm; `beta_db` is kept one release (deprecated)
        out["d_range_m"] = list(self.d_range_m)
        out["warnings"] = list(self.warnings)
        return out


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """Σ a·b of two long vectors without BLAS, whose threads spin on after a call and cost
    more CPU time than they save on one pass over memory."""
    return float(np.einsum("i,i->", a, b))


def log_distance(distance_m: np.ndarray, d0_m: float = 1.0) -> np.ndarray:
    """Regressor x = −10 log10(d/d0), so that P = β + η x."""
    return -10.0 * np.log10(np.asarray(distance_m, dtype=float) / d0_m)


def _prepare(
    distance_m: np.ndarray, power_db: np.ndarray, d_min_m: float, name: str
) -> tuple[np.ndarray, np.ndarray, int]:
    d = np.asarray(distance_m, dtype=float)
    p = np.asarray(power_db, dtype=float)
    if d.shape != p.shape or d.ndim != 1:
        raise AnalysisError(f"{name}: distance and power must be 1-D arrays of the same length")
    ok = np.isfinite(d) & np.isfinite(p) & (d > 0)
    keep = ok & (d >= d_min_m)
    if keep.all():
        return d, p, 0
    return d[keep], p[keep], int(np.count_nonzero(ok & (d < d_min_m)))


def _keep_mask(distance_m: np.ndarray, power_db: np.ndarray, d_min_m: float) -> np.ndarray:
    d = np.asarray(distance_m, dtype=float)
    p = np.asarray(power_db, dtype=float)
    return np.isfinite(d) & np.isfinite(p) & (d > 0) & (d >= d_min_m)


def _check_spread(d: np.ndarray, n_min: int, name: str, n_excluded: int, d_min_m: float) -> None:
    lo, hi = (float(d.min()), float(d.max())) if d.size else (math.nan, math.nan)
    _check_spread_of(int(d.size), lo, hi, n_min, name, n_excluded, d_min_m)


def _check_spread_of(n: int, d_lo: float, d_hi: float, n_min: int, name: str, n_excluded: int,
                     d_min_m: float) -> None:
    if n < n_min:
        raise AnalysisError(
            f"{name}: only {n} usable samples (finite power and position, d >= {d_min_m} m; "
            f"{n_excluded} closer samples excluded); at least {n_min} are needed"
        )
    if d_hi <= d_lo * (1 + 1e-9):
        raise AnalysisError(
            f"{name}: all {n} samples are at a single distance ({d_lo:.3g} m); "
            "the exponent η needs samples at two or more distances"
        )


def _range_warnings(d: np.ndarray, min_decades: float) -> list[str]:
    return _range_warnings_of(float(d.min()), float(d.max()), min_decades)


def _range_warnings_of(d_lo: float, d_hi: float, min_decades: float) -> list[str]:
    decades = float(np.log10(d_hi / d_lo))
    if decades < min_decades:
        return [
            f"narrow distance range: {d_lo:.3g}–{d_hi:.3g} m spans {decades:.2f} decades "
            f"(< {min_decades}); η is poorly determined"
        ]
    return []


def _bin_weights(d: np.ndarray) -> np.ndarray:
    bins = np.floor(np.log10(d) / LOG_DISTANCE_BIN_DECADES).astype(np.int64)
    _, inverse, counts = np.unique(bins, return_inverse=True, return_counts=True)
    w = 1.0 / counts[inverse]
    return w * (d.size / w.sum())


def fit_path_loss(
    distance_m: np.ndarray,
    power_db: np.ndarray,
    *,
    d0_m: float = 1.0,
    d_min_m: float = 1.0,
    min_decades: float = 0.7,
    weights: str | None = None,
    devices: np.ndarray | None = None,
    device_names: Sequence[str] | None = None,
) -> PathLossFit:
    """OLS of power (dB) on −10 log10(d/d0); σ = residual std with ddof = 2.

    `weights="log_distance_bins"` gives each 0.1-decade distance bin equal total weight.
    Samples closer than `d_min_m` (m) are excluded and counted. With `devices` (integer code
    per sample, labels in `device_names`) and more than one device, each device gets its own
    β (RSSI scales differ) and η is common; `beta_db` is then their sample-weighted mean.
    """
    name = "path loss"
    dev_kept = None
    if devices is not None:
        dev_kept = np.asarray(devices, dtype=np.int64)[_keep_mask(distance_m, power_db, d_min_m)]
    d, p, n_excluded = _prepare(distance_m, power_db, d_min_m, name)
    _check_spread(d, 3, name, n_excluded, d_min_m)
    if weights not in (None, "log_distance_bins"):
        raise ValueError(f"weights must be None or 'log_distance_bins', got {weights!r}")
    if dev_kept is not None and np.unique(dev_kept).size > 1:
        if weights:
            raise ValueError("weights are not supported together with per-device β")
        return _fit_devices(d, p, dev_kept, device_names, d0_m, d_min_m, n_excluded, min_decades)
    x = log_distance(d, d0_m)
    n = d.size
    if weights:
        w = _bin_weights(d)
        sw, swx, swy = w.sum(), w @ x, w @ p
        swxx, swxy = (w * x) @ x, (w * x) @ p
    else:
        w = None
        sw, swx, swy, swxx, swxy = float(n), x.sum(), p.sum(), _dot(x, x), _dot(x, p)
    xtwx = np.array([[sw, swx], [swx, swxx]])
    coef = np.linalg.solve(xtwx, np.array([swy, swxy]))
    resid = p - coef[0] - coef[1] * x
    rss = _dot(resid, resid) if w is None else float(w @ (resid * resid))
    sigma = math.sqrt(rss / (n - 2))
    cov = np.linalg.inv(xtwx) * sigma**2
    warnings = _range_warnings(d, min_decades)
    warnings.append("OLS standard errors assume independent residuals (too small for shadowing)")
    return PathLossFit(
        beta_db=float(coef[0]),
        eta=float(coef[1]),
        sigma_db=sigma,
        d0_m=d0_m,
        n=n,
        n_excluded=n_excluded,
        d_min_m=d_min_m,
        d_range_m=(float(d.min()), float(d.max())),
        method="ols",
        weights=weights,
        se_ols={"beta_db": float(math.sqrt(cov[0, 0])), "eta": float(math.sqrt(cov[1, 1]))},
        sigma_ols_db=sigma,
        warnings=tuple(warnings),
    )


def _fit_devices(
    d: np.ndarray,
    p: np.ndarray,
    dev: np.ndarray,
    names: Sequence[str] | None,
    d0_m: float,
    d_min_m: float,
    n_excluded: int,
    min_decades: float,
) -> PathLossFit:
    """Common η with one intercept per device (within-device least squares)."""
    x = log_distance(d, d0_m)
    k = int(dev.max()) + 1
    n_k = np.bincount(dev, minlength=k).astype(float)
    used = n_k > 0
    sx, sy = np.bincount(dev, x, k), np.bincount(dev, p, k)
    sxx, sxy = np.bincount(dev, x * x, k), np.bincount(dev, x * p, k)
    nk = np.where(used, n_k, 1.0)
    within_xx = float(np.sum(sxx - sx * sx / nk))
    if not within_xx > 0:
        raise AnalysisError("path loss: every device sees a single distance; η is not determined")
    eta = float(np.sum(sxy - sx * sy / nk)) / within_xx
    beta_k = (sy - eta * sx) / nk
    resid = p - beta_k[dev] - eta * x
    n, n_dev = d.size, int(used.sum())
    if n <= n_dev + 1:
        raise AnalysisError(f"path loss: {n} samples for {n_dev} device intercepts and η")
    sigma = math.sqrt(_dot(resid, resid) / (n - n_dev - 1))
    labels = list(names) if names is not None else [str(i) for i in range(k)]
    by_device = {labels[i]: float(beta_k[i]) for i in np.flatnonzero(used)}
    warnings = _range_warnings(d, min_decades)
    warnings.append("OLS standard errors assume independent residuals (too small for shadowing)")
    return PathLossFit(
        beta_db=float(np.sum(beta_k[used] * n_k[used]) / n),
        eta=eta,
        sigma_db=sigma,
        d0_m=d0_m,
        n=n,
        n_excluded=n_excluded,
        d_min_m=d_min_m,
        d_range_m=(float(d.min()), float(d.max())),
        method="ols",
        weights=None,
        se_ols={"eta": sigma / math.sqrt(within_xx),
                "beta_db": sigma * math.sqrt(1.0 / n + (float(x.mean()) ** 2) / within_xx)},
        sigma_ols_db=sigma,
        beta_by_device_db=by_device,
        device_index={labels[i]: int(i) for i in np.flatnonzero(used)},
        warnings=tuple(warnings),
    )


@dataclass
class LineSums:
    """Sufficient statistics of a line fit P = β + η x, x = −10 log10(d/d0), per label (a device,
    or a 0.1-decade distance bin): counts, means and centred second moments, which merge exactly
    across pieces of the data (Chan, Golub & LeVeque), plus the distance range and the count of
    samples excluded as closer than d_min."""

    moments: dict[int, np.ndarray] = field(default_factory=dict)  # label -> [n, x̄, ȳ, Cxx, Cxy, Cyy]
    d_lo: float = math.inf
    d_hi: float = -math.inf
    n_excluded: int = 0

    @classmethod
    def of(cls, distance_m: np.ndarray, power_db: np.ndarray, labels: np.ndarray | None, *,
           d0_m: float = 1.0, d_min_m: float = 1.0) -> LineSums:
        """The sums of the samples a fit would use (finite, d > 0, d ≥ d_min)."""
        d = np.asarray(distance_m, dtype=float)
        y = np.asarray(power_db, dtype=float)
        ok = np.isfinite(d) & np.isfinite(y) & (d > 0)
        keep = ok & (d >= d_min_m)
        out = cls(n_excluded=int(np.count_nonzero(ok & (d < d_min_m))))
        if not keep.any():
            return out
        d, y = d[keep], y[keep]
        x = log_distance(d, d0_m)
        lab = np.zeros(d.size, np.int64) if labels is None else \
            np.asarray(labels, dtype=np.int64)[keep]
        out.d_lo, out.d_hi = float(d.min()), float(d.max())
        if lab[0] == lab[-1] and bool(np.all(lab == lab[0])):
            mx, my = float(x.mean()), float(y.mean())
            dx, dy = x - mx, y - my
            out.moments[int(lab[0])] = np.array(
                [float(d.size), mx, my, float(dx @ dx), float(dx @ dy), float(dy @ dy)])
            return out
        order = np.argsort(lab, kind="stable")
        lab_s = lab[order]
        bounds = np.flatnonzero(np.r_[True, lab_s[1:] != lab_s[:-1], True])
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            sel = order[a:b]
            xs, ys = x[sel], y[sel]
            mx, my = float(xs.mean()), float(ys.mean())
            dx, dy = xs - mx, ys - my
            out.moments[int(lab_s[a])] = np.array(
                [float(b - a), mx, my, float(dx @ dx), float(dx @ dy), float(dy @ dy)])
        return out

    def merge(self, other: LineSums) -> LineSums:
        moments = dict(self.moments)
        for label, m in other.moments.items():
            moments[label] = _merge_moments(moments[label], m) if label in moments else m
        return LineSums(moments, min(self.d_lo, other.d_lo), max(self.d_hi, other.d_hi),
                        self.n_excluded + other.n_excluded)

    @property
    def n(self) -> int:
        return int(sum(m[0] for m in self.moments.values()))

    def total(self) -> np.ndarray:
        """The moments of all labels together."""
        out = None
        for label in sorted(self.moments):
            out = self.moments[label] if out is None else _merge_moments(out, self.moments[label])
        return np.zeros(6) if out is None else out


def _merge_moments(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    na, nb = a[0], b[0]
    n = na + nb
    dx, dy = b[1] - a[1], b[2] - a[2]
    f = na * nb / n
    return np.array([n, a[1] + dx * nb / n, a[2] + dy * nb / n, a[3] + b[3] + dx * dx * f,
                     a[4] + b[4] + dx * dy * f, a[5] + b[5] + dy * dy * f])


def distance_bins(distance_m: np.ndarray) -> np.ndarray:
    """The 0.1-decade bin of each distance, as `weights="log_distance_bins"` weighs them."""
    return np.floor(np.log10(distance_m) / LOG_DISTANCE_BIN_DECADES).astype(np.int64)


def fit_path_loss_sums(
    sums: LineSums,
    *,
    d0_m: float = 1.0,
    d_min_m: float = 1.0,
    min_decades: float = 0.7,
    weights: str | None = None,
    per_device: bool = False,
    device_names: Sequence[str] | None = None,
) -> PathLossFit:
    """`fit_path_loss` from `LineSums`: labelled by device (`per_device`: one β per device that
    has samples, common η), or by `distance_bins` (`weights="log_distance_bins"`), else one
    label. Same estimates as the fit on the samples, up to rounding."""
    name = "path loss"
    n = sums.n
    _check_spread_of(n, sums.d_lo, sums.d_hi, 3, name, sums.n_excluded, d_min_m)
    if weights not in (None, "log_distance_bins"):
        raise ValueError(f"weights must be None or 'log_distance_bins', got {weights!r}")
    warnings = _range_warnings_of(sums.d_lo, sums.d_hi, min_decades)
    warnings.append("OLS standard errors assume independent residuals (too small for shadowing)")
    common: dict[str, Any] = dict(d0_m=d0_m, n=n, n_excluded=sums.n_excluded, d_min_m=d_min_m,
                  d_range_m=(sums.d_lo, sums.d_hi), method="ols")
    if per_device and len(sums.moments) > 1:
        if weights:
            raise ValueError("weights are not supported together with per-device β")
        labels = sorted(sums.moments)
        m = np.array([sums.moments[k] for k in labels])
        within_xx = float(np.sum(m[:, 3]))
        if not within_xx > 0:
            raise AnalysisError("path loss: every device sees a single distance; η is not "
                                "determined")
        eta = float(np.sum(m[:, 4])) / within_xx
        beta_k = m[:, 2] - eta * m[:, 1]
        n_dev = len(labels)
        if n <= n_dev + 1:
            raise AnalysisError(f"path loss: {n} samples for {n_dev} device intercepts and η")
        rss = float(np.sum(m[:, 5] - 2 * eta * m[:, 4] + eta * eta * m[:, 3]))
        sigma = math.sqrt(max(rss, 0.0) / (n - n_dev - 1))
        names = list(device_names) if device_names is not None else \
            [str(i) for i in range(max(labels) + 1)]
        x_mean = float(np.sum(m[:, 0] * m[:, 1]) / n)
        return PathLossFit(
            beta_db=float(np.sum(beta_k * m[:, 0]) / n), eta=eta, sigma_db=sigma, weights=None,
            se_ols={"eta": sigma / math.sqrt(within_xx),
                    "beta_db": sigma * math.sqrt(1.0 / n + x_mean**2 / within_xx)},
            sigma_ols_db=sigma,
            beta_by_device_db={names[k]: float(b) for k, b in zip(labels, beta_k, strict=True)},
            device_index={names[k]: int(k) for k in labels}, warnings=tuple(warnings), **common,
        )
    if weights:
        labels = sorted(sums.moments)
        m = np.array([sums.moments[k] for k in labels])
        w = (1.0 / m[:, 0]) * (n / len(labels))  # per sample of each bin
        sw = float(np.sum(w * m[:, 0]))
        swx, swy = float(np.sum(w * m[:, 0] * m[:, 1])), float(np.sum(w * m[:, 0] * m[:, 2]))
        swxx = float(np.sum(w * (m[:, 3] + m[:, 0] * m[:, 1] ** 2)))
        swxy = float(np.sum(w * (m[:, 4] + m[:, 0] * m[:, 1] * m[:, 2])))
        xtwx = np.array([[sw, swx], [swx, swxx]])
        beta, eta = np.linalg.solve(xtwx, np.array([swy, swxy]))
        offset = m[:, 2] - beta - eta * m[:, 1]
        rss = float(np.sum(w * (m[:, 5] + m[:, 0] * offset**2 - 2 * eta * m[:, 4]
                                + eta * eta * m[:, 3])))
    else:
        t = sums.total()
        eta = t[4] / t[3] if t[3] > 0 else math.nan
        beta = t[2] - eta * t[1]
        sw, swx, swxx = float(n), n * t[1], t[3] + n * t[1] ** 2
        xtwx = np.array([[sw, swx], [swx, swxx]])
        rss = float(t[5] - eta * t[4])
    sigma = math.sqrt(max(rss, 0.0) / (n - 2))
    cov = np.linalg.inv(xtwx) * sigma**2
    return PathLossFit(
        beta_db=float(beta), eta=float(eta), sigma_db=sigma, weights=weights,
        se_ols={"beta_db": float(math.sqrt(cov[0, 0])), "eta": float(math.sqrt(cov[1, 1]))},
        sigma_ols_db=sigma, warnings=tuple(warnings), **common,
    )


def _tobit_negloglik(
    theta: np.ndarray, x_u: np.ndarray, p_u: np.ndarray, x_c: np.ndarray, limit_c: np.ndarray
) -> tuple[float, np.ndarray]:
    beta, eta, log_sigma = theta
    sigma = math.exp(log_sigma)
    z = (p_u - beta - eta * x_u) / sigma
    c = (limit_c - beta - eta * x_c) / sigma
    log_cdf = stats.norm.logcdf(c)
    ll = -0.5 * np.sum(z * z) - x_u.size * (log_sigma + 0.5 * math.log(2 * math.pi))
    ll += np.sum(log_cdf)
    mills = np.exp(stats.norm.logpdf(c) - log_cdf)  # φ(c)/Φ(c)
    d_mu_u = z / sigma
    d_mu_c = -mills / sigma
    grad = np.array(
        [
            np.sum(d_mu_u) + np.sum(d_mu_c),
            np.sum(d_mu_u * x_u) + np.sum(d_mu_c * x_c),
            np.sum(z * z - 1.0) + np.sum(-mills * c),
        ]
    )
    return -float(ll), -grad


def fit_path_loss_tobit(
    distance_m: np.ndarray,
    power_db: np.ndarray,
    censored: np.ndarray,
    sensitivity_dbm: float | np.ndarray,
    *,
    d0_m: float = 1.0,
    d_min_m: float = 1.0,
    min_decades: float = 0.7,
) -> PathLossFit:
    """Left-censored Gaussian ML path loss (Tobit): censored samples contribute Φ((P_sens−μ)/σ).

    `censored` marks samples at or below the receiver floor `sensitivity_dbm` (dBm; scalar or
    per sample); their `power_db` is ignored. σ is the ML estimate (divisor n).
    """
    name = "path loss (tobit)"
    d_all = np.asarray(distance_m, dtype=float)
    p_all = np.asarray(power_db, dtype=float)
    cens = np.asarray(censored, dtype=bool)
    limit = np.broadcast_to(np.asarray(sensitivity_dbm, dtype=float), d_all.shape)
    if not (d_all.shape == p_all.shape == cens.shape):
        raise AnalysisError(f"{name}: distance, power and censored must have the same length")
    good_d = np.isfinite(d_all) & (d_all > 0)
    n_excluded = int(np.count_nonzero(good_d & (d_all < d_min_m)))
    good_d &= d_all >= d_min_m
    unc = good_d & ~cens & np.isfinite(p_all)
    cen = good_d & cens & np.isfinite(limit)
    n_u, n_c = int(np.count_nonzero(unc)), int(np.count_nonzero(cen))
    if n_u == 0 and n_c > 0:
        raise AnalysisError(
            f"{name}: all {n_c} samples are censored (at or below {np.nanmax(limit):.1f} dBm); "
            "the censored likelihood has no finite maximum without uncensored samples"
        )
    ols = fit_path_loss(d_all[unc], p_all[unc], d0_m=d0_m, d_min_m=d_min_m, min_decades=0.0)
    x_u, p_u = log_distance(d_all[unc], d0_m), p_all[unc]
    x_c, l_c = log_distance(d_all[cen], d0_m), limit[cen]
    start = np.array([ols.beta_db, ols.eta, math.log(max(ols.sigma_db, 1e-3))])
    res = optimize.minimize(
        _tobit_negloglik,
        start,
        args=(x_u, p_u, x_c, l_c),
        jac=True,
        method="L-BFGS-B",
        options={"ftol": 1e-15, "gtol": 1e-9, "maxiter": 500},
    )
    if not np.all(np.isfinite(res.x)):
        raise AnalysisError(f"{name}: the optimiser did not converge ({res.message})")
    beta, eta, log_sigma = (float(v) for v in res.x)
    d_used = d_all[unc | cen]
    warnings = _range_warnings(d_used, min_decades)
    if not res.success:
        warnings.append(f"tobit optimiser reports: {res.message}")
    return PathLossFit(
        beta_db=beta,
        eta=eta,
        sigma_db=math.exp(log_sigma),
        d0_m=d0_m,
        n=n_u + n_c,
        n_excluded=n_excluded,
        d_min_m=d_min_m,
        d_range_m=(float(d_used.min()), float(d_used.max())),
        method="tobit",
        weights=None,
        se_ols=ols.se_ols,
        n_censored=n_c,
        sensitivity_dbm=float(np.nanmax(limit)) if n_c else None,
        sigma_ols_db=ols.sigma_db,
        warnings=tuple(warnings),
    )


def _dual_design(x_log10: np.ndarray, break_m: float) -> np.ndarray:
    hinge = np.maximum(0.0, x_log10 - math.log10(break_m))
    return np.column_stack([np.ones_like(x_log10), -10.0 * x_log10, -10.0 * hinge])


def fit_dual_slope(
    distance_m: np.ndarray,
    power_db: np.ndarray,
    *,
    d_min_m: float = 1.0,
    n_grid: int = 80,
    bic_margin: float = 10.0,
) -> DualSlopeFit:
    """Continuous piecewise-linear path loss in log10 d with break d_b on a log grid (10–90 % of d).

    Selected over a single slope only if the BIC drops by more than `bic_margin` and both
    slopes are physically plausible (`ETA_PLAUSIBLE`).
    """
    name = "dual-slope path loss"
    d, p, n_excluded = _prepare(distance_m, power_db, d_min_m, name)
    _check_spread(d, 6, name, n_excluded, d_min_m)
    lo, hi = np.percentile(d, [10, 90])
    if hi <= lo * 1.01:
        raise AnalysisError(f"{name}: 10–90 % distance range {lo:.3g}–{hi:.3g} m is too narrow")
    lg = np.log10(d)
    n = d.size
    single = fit_path_loss(d, p, d0_m=1.0, d_min_m=0.0)
    rss_single = single.sigma_db**2 * (n - 2)
    breaks = np.geomspace(lo, hi, n_grid)
    sums = dual_slope_sums(lg, p, breaks)
    return fit_dual_slope_sums(sums, breaks, n, rss_single, bic_margin=bic_margin)


def dual_slope_sums(lg: np.ndarray, p: np.ndarray, breaks: np.ndarray) -> np.ndarray:
    """Sums behind every candidate break of a dual-slope fit, additive over pieces of the data:
    row j holds [count, Σ lg, Σ P, Σ lg², Σ lg·P] over the samples between candidate j−1 and j
    (lg = log10 d), and row `breaks.size + 1` holds [Σ P², 0, 0, 0, 0]."""
    edges = np.log10(breaks)
    interval = np.searchsorted(edges, lg, side="left")  # number of candidates below lg
    size = breaks.size + 1
    out = np.zeros((size + 1, 5))
    out[:size, 0] = np.bincount(interval, minlength=size)
    for k, v in enumerate((lg, p, lg * lg, lg * p), start=1):
        out[:size, k] = np.bincount(interval, v, size)
    out[size, 0] = _dot(p, p)
    return out


def fit_dual_slope_sums(sums: np.ndarray, breaks: np.ndarray, n: int, rss_single: float, *,
                        bic_margin: float = 10.0) -> DualSlopeFit:
    """`fit_dual_slope` from `dual_slope_sums` (summed over the data) on the same `breaks`, with
    `rss_single` the residual sum of squares of the single-slope OLS on the same samples."""
    name = "dual-slope path loss"
    n_grid = breaks.size
    edges = np.log10(breaks)
    # Normal equations for every candidate break from sums over the samples beyond it (the
    # hinge column max(0, lg − lb) is zero before the break): the bins between consecutive
    # candidates, accumulated from the far end.

    def tail(k: int) -> np.ndarray:
        return np.cumsum(sums[:n_grid + 1, k][::-1])[::-1]  # [j] = Σ over interval ≥ j

    t1, tx, ty, txx, txy = (tail(k) for k in range(5))
    sx, sy, sxx, sxy, syy = tx[0], ty[0], txx[0], txy[0], float(sums[n_grid + 1, 0])
    best: tuple[float, float, np.ndarray] | None = None
    for j, break_m in enumerate(breaks):
        lb = float(edges[j])
        k = j + 1  # samples with lg > lb
        # Sums of h = lg − lb over the tail, h², h·lg, h·y.
        sh = tx[k] - lb * t1[k]
        shh = txx[k] - 2 * lb * tx[k] + lb * lb * t1[k]
        shx = txx[k] - lb * tx[k]
        shy = txy[k] - lb * ty[k]
        # Columns [1, −10 lg, −10 h].
        xtx = np.array([
            [n, -10 * sx, -10 * sh],
            [-10 * sx, 100 * sxx, 100 * shx],
            [-10 * sh, 100 * shx, 100 * shh],
        ])
        xty = np.array([sy, -10 * sxy, -10 * shy])
        try:
            coef = np.linalg.solve(xtx, xty)
        except np.linalg.LinAlgError:
            continue
        rss = float(syy - 2 * coef @ xty + coef @ xtx @ coef)
        if best is None or rss < best[0]:
            best = (rss, float(break_m), coef)
    if best is None:
        raise AnalysisError(f"{name}: no break distance gives a solvable fit")
    rss, break_m, coef = best
    eta1, eta2 = float(coef[1]), float(coef[1] + coef[2])
    plausible = ETA_PLAUSIBLE[0] <= min(eta1, eta2) and max(eta1, eta2) <= ETA_PLAUSIBLE[1]
    bic_single = n * math.log(rss_single / n) + 3 * math.log(n)
    bic_dual = n * math.log(rss / n) + 5 * math.log(n)
    return DualSlopeFit(
        beta_db=float(coef[0]),
        eta1=float(coef[1]),
        eta2=float(coef[1] + coef[2]),
        break_m=break_m,
        sigma_db=math.sqrt(rss / (n - 4)),
        bic=bic_dual,
        bic_single=bic_single,
        selected=bool(bic_single - bic_dual > bic_margin) and plausible,
        n=int(n),
        rss_db2=float(rss),
        rss_single_db2=float(rss_single),
        plausible=bool(plausible),
        note=None if plausible else (
            f"not selected: slopes η1 = {eta1:.2f}, η2 = {eta2:.2f} outside "
            f"[{ETA_PLAUSIBLE[0]:g}, {ETA_PLAUSIBLE[1]:g}] (a fit to the scatter, not a break)"
        ),
    )


def bootstrap_break_ci(
    fit: DualSlopeFit,
    distance_m: np.ndarray,
    power_db: np.ndarray,
    blocks: np.ndarray,
    *,
    d_min_m: float = 1.0,
    n_boot: int = 200,
    seed: int = 0,
    n_grid: int = 40,
    level: float = 0.95,
) -> DualSlopeFit:
    """Route-block bootstrap percentile CI of the break distance d_b (m) of a dual-slope fit.

    Per (block, candidate break) sufficient statistics make each resample a batch of 3×3
    solves; the grid spans the 10–90 % distance range of the data.
    """
    d = np.asarray(distance_m, dtype=float)
    p = np.asarray(power_db, dtype=float)
    keep = _keep_mask(d, p, d_min_m)
    b = np.asarray(blocks, dtype=np.int64)
    if not keep.all():
        d, p, b = d[keep], p[keep], b[keep]
    b = _compact(b)
    n_blocks = int(b.max()) + 1 if b.size else 0
    if n_blocks < 5:
        return fit
    d_lo, d_hi = np.percentile(d, [10, 90])
    grid = np.geomspace(float(d_lo), float(d_hi), n_grid)
    stats_b, stats_h = break_block_sums(d, p, b, n_blocks, grid)
    return bootstrap_break_ci_sums(fit, stats_b, stats_h, grid, n_boot=n_boot, seed=seed,
                                   level=level)


def break_block_sums(d: np.ndarray, p: np.ndarray, blocks: np.ndarray, n_blocks: int,
                     grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per route block: [n, Σu, ΣP, Σu², ΣuP, ΣP²] with u = −10 log10 d (blocks × 6), and per
    (block, candidate break) the hinge sums [Σh, Σh², Σhu, ΣhP] (blocks × grid × 4).

    With a = lg − t_g > 0 (lg = log10 d, t_g = log10 of break g) the hinge is h = −10 a, so its
    sums follow from tail sums of [1, lg, lg², lg·P, P] over the samples beyond each break: one
    pass over the samples for every candidate at once."""
    b = blocks
    lg = np.log10(d)
    u = -10.0 * lg
    base = [np.bincount(b, minlength=n_blocks).astype(float), np.bincount(b, u, n_blocks),
            np.bincount(b, p, n_blocks), np.bincount(b, u * u, n_blocks),
            np.bincount(b, u * p, n_blocks), np.bincount(b, p * p, n_blocks)]
    stats_b = np.stack(base, axis=1)  # (blocks, 6)
    t = np.log10(np.asarray(grid, dtype=float))
    g = t.size
    beyond = np.searchsorted(t, lg, side="left")  # candidates strictly below each sample's lg
    key = np.asarray(b, np.int64) * (g + 1) + beyond
    size = n_blocks * (g + 1)

    def tail(weights: np.ndarray | None) -> np.ndarray:
        cells = np.bincount(key, weights, size).reshape(n_blocks, g + 1).astype(float)
        # column j: samples beyond candidates 0..j−1; break g sees columns g+1..G
        return np.cumsum(cells[:, ::-1], axis=1)[:, ::-1][:, 1:]

    n_t, s_lg, s_lg2 = tail(None), tail(lg), tail(lg * lg)
    s_lgp, s_p = tail(lg * p), tail(p)
    stats_h = np.stack([
        -10.0 * (s_lg - t * n_t),
        100.0 * (s_lg2 - 2.0 * t * s_lg + t * t * n_t),
        100.0 * (s_lg2 - t * s_lg),
        -10.0 * (s_lgp - t * s_p),
    ], axis=2)  # (blocks, grid, 4)
    return stats_b, stats_h


def bootstrap_break_ci_sums(fit: DualSlopeFit, stats_b: np.ndarray, stats_h: np.ndarray,
                            grid: np.ndarray, *, n_boot: int = 200, seed: int = 0,
                            level: float = 0.95) -> DualSlopeFit:
    """`bootstrap_break_ci` from `break_block_sums` (blocks in route order)."""
    n_blocks = stats_b.shape[0]
    if n_blocks < 5:
        return fit
    rng = np.random.default_rng(seed)
    counts = np.zeros((n_boot, n_blocks))
    draws = rng.integers(0, n_blocks, size=(n_boot, n_blocks))
    np.add.at(counts, (np.repeat(np.arange(n_boot), n_blocks), draws.ravel()), 1.0)
    n_, su, sy, suu, suy, syy = (counts @ stats_b).T  # (boot,)
    sh, shh, shu, shy = np.moveaxis(np.einsum("rb,bgk->rgk", counts, stats_h), 2, 0)
    g = grid.size
    xtx = np.empty((n_boot, g, 3, 3))
    xtx[..., 0, 0] = n_[:, None]
    xtx[..., 0, 1] = xtx[..., 1, 0] = su[:, None]
    xtx[..., 0, 2] = xtx[..., 2, 0] = sh
    xtx[..., 1, 1] = suu[:, None]
    xtx[..., 1, 2] = xtx[..., 2, 1] = shu
    xtx[..., 2, 2] = shh
    xty = np.stack([np.broadcast_to(sy[:, None], sh.shape), np.broadcast_to(suy[:, None],
                                                                              sh.shape), shy],
                   axis=-1)
    xtx = xtx + 1e-9 * np.eye(3)  # no hinge samples beyond a break: keep the system solvable
    coef = np.linalg.solve(xtx, xty[..., None])[..., 0]
    rss = syy[:, None] - np.einsum("rgk,rgk->rg", coef, xty)
    best = grid[np.argmin(rss, axis=1)]
    alpha = 100 * (1.0 - level) / 2.0
    lo, hi = np.percentile(best, [alpha, 100 - alpha])
    return replace(fit, break_ci_m=(float(lo), float(hi)))


def route_blocks(route_codes: np.ndarray, route_s_m: np.ndarray, block_m: float) -> np.ndarray:
    """Block index per sample: contiguous stretches of `block_m` metres along each route."""
    if block_m <= 0:
        raise ValueError(f"block length must be > 0 m, got {block_m}")
    k = np.floor(np.asarray(route_s_m, dtype=float) / block_m).astype(np.int64)
    codes = np.asarray(route_codes, dtype=np.int64)
    if k.size == 0:
        return k
    k = k - k.min()
    codes = codes - codes.min()
    return _compact(codes * (int(k.max()) + 1) + k)


def _compact(labels: np.ndarray) -> np.ndarray:
    """Relabel non-negative integer labels to 0..k−1 in order (O(n) for a moderate range)."""
    labels = np.asarray(labels, dtype=np.int64)
    if labels.size == 0:
        return labels
    if labels.min() >= 0 and labels.max() < 4 * labels.size + 1024:
        present = np.bincount(labels) > 0
        return (np.cumsum(present) - 1)[labels]
    _, inverse = np.unique(labels, return_inverse=True)
    return inverse.ravel()


def bootstrap_path_loss(
    fit: PathLossFit,
    distance_m: np.ndarray,
    power_db: np.ndarray,
    blocks: np.ndarray,
    *,
    block_m: float,
    n_boot: int = 1000,
    seed: int = 0,
    level: float = 0.95,
    devices: np.ndarray | None = None,
) -> PathLossFit:
    """Route-block bootstrap percentile CIs of β, η, σ for an OLS fit (blocks resampled whole).

    Uses per-block sufficient statistics, so each resample costs O(blocks), not O(samples).
    For a fit with per-device β, pass the same `devices` codes: each resample is refitted
    with one intercept per device and a common η.
    """
    d = np.asarray(distance_m, dtype=float)
    p = np.asarray(power_db, dtype=float)
    b = np.asarray(blocks, dtype=np.int64)
    keep = np.isfinite(d) & np.isfinite(p) & (d > 0) & (d >= fit.d_min_m)
    per_device = devices is not None and bool(fit.beta_by_device_db)
    dev = np.asarray(devices, dtype=np.int64)[keep] if per_device else None
    if not keep.all():
        d, p, b = d[keep], p[keep], b[keep]
    if dev is not None:
        b = b * (int(dev.max()) + 1) + dev  # a block never spans two devices
    b = _compact(b)
    n_blocks = int(b.max()) + 1 if b.size else 0
    if n_blocks < 5:
        return replace(
            fit,
            warnings=fit.warnings
            + (f"only {n_blocks} route blocks of {block_m:g} m: no bootstrap CI, OLS only",),
        )
    x = log_distance(d, fit.d0_m)
    stats_per_block = line_block_sums(x, p, b, n_blocks)
    block_dev = None
    if dev is not None:
        block_dev = np.zeros(n_blocks, dtype=np.int64)
        block_dev[b] = dev
    return bootstrap_path_loss_sums(fit, stats_per_block, block_dev, block_m=block_m,
                                    n_boot=n_boot, seed=seed, level=level)


def line_block_sums(x: np.ndarray, p: np.ndarray, blocks: np.ndarray, n_blocks: int) -> np.ndarray:
    """Per block: [n, Σx, ΣP, Σx², ΣxP, ΣP²] (blocks × 6), the bootstrap's sufficient statistics."""
    return np.stack(
        [
            np.bincount(blocks, minlength=n_blocks).astype(float),
            np.bincount(blocks, x, n_blocks),
            np.bincount(blocks, p, n_blocks),
            np.bincount(blocks, x * x, n_blocks),
            np.bincount(blocks, x * p, n_blocks),
            np.bincount(blocks, p * p, n_blocks),
        ],
        axis=1,
    )


_RESAMPLE_CELLS = 20_000_000  # resamples × blocks drawn at a time (bounded memory)


def bootstrap_path_loss_sums(
    fit: PathLossFit,
    stats_per_block: np.ndarray,
    block_dev: np.ndarray | None,
    *,
    block_m: float,
    n_boot: int = 1000,
    seed: int = 0,
    level: float = 0.95,
) -> PathLossFit:
    """`bootstrap_path_loss` from `line_block_sums` (blocks in route order, a block within one
    device; `block_dev` the device code of each block for per-device β, else None). Resamples are
    drawn in chunks, so memory stays bounded for any number of blocks."""
    n_blocks = int(stats_per_block.shape[0])
    if n_blocks < 5:
        return replace(
            fit,
            warnings=fit.warnings
            + (f"only {n_blocks} route blocks of {block_m:g} m: no bootstrap CI, OLS only",),
        )
    rng = np.random.default_rng(seed)
    rows = max(1, _RESAMPLE_CELLS // n_blocks)
    parts = []
    for first in range(0, n_boot, rows):
        k = min(rows, n_boot - first)
        draws = rng.integers(0, n_blocks, size=(k, n_blocks))
        counts = np.zeros((k, n_blocks))
        np.add.at(counts, (np.repeat(np.arange(k), n_blocks), draws.ravel()), 1.0)
        if block_dev is not None:
            parts.append(_resampled_devices(counts, stats_per_block, block_dev))
        else:
            parts.append(_resampled_single(counts @ stats_per_block))
    beta, eta, sigma, ok = (np.concatenate([part[i] for part in parts]) for i in range(4))
    alpha = (1.0 - level) / 2.0
    q = [100 * alpha, 100 * (1 - alpha)]
    ci = {
        "beta_db": tuple(float(v) for v in np.percentile(beta[ok], q)),
        "eta": tuple(float(v) for v in np.percentile(eta[ok], q)),
        "sigma_db": tuple(float(v) for v in np.percentile(sigma[ok], q)),
    }
    return replace(
        fit,
        ci=ci,  # type: ignore[arg-type]
        ci_method=f"route-block bootstrap, {n_boot} resamples, {level:.0%} percentile"
        + (", one β per device" if block_dev is not None else ""),
        block_m=float(block_m),
        n_blocks=n_blocks,
        warnings=tuple(w for w in fit.warnings if not w.startswith("OLS standard errors")),
    )


def _resampled_single(
    sums: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    n_, sx, sy, sxx, sxy, syy = sums.T
    det = n_ * sxx - sx * sx
    ok = (det > 1e-9 * np.maximum(n_ * sxx, 1.0)) & (n_ > 2)
    eta = (n_ * sxy - sx * sy) / np.where(ok, det, 1.0)
    beta = (sy - eta * sx) / np.where(ok, n_, 1.0)
    rss = syy - 2 * beta * sy - 2 * eta * sxy + beta**2 * n_ + 2 * beta * eta * sx + eta**2 * sxx
    sigma = np.sqrt(np.maximum(rss, 0.0) / np.where(ok, n_ - 2, 1.0))
    return beta, eta, sigma, ok


def _resampled_devices(
    counts: np.ndarray, stats_per_block: np.ndarray, block_dev: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Within-device least squares on every resample: common η, one β per device."""
    n_dev = int(block_dev.max()) + 1
    sums = np.stack([counts[:, block_dev == j] @ stats_per_block[block_dev == j]
                     for j in range(n_dev)], axis=1)  # (n_boot, devices, 6)
    n_, sx, sy, sxx, sxy, syy = np.moveaxis(sums, 2, 0)
    present = n_ > 0
    nk = np.where(present, n_, 1.0)
    wxx = np.sum(np.where(present, sxx - sx * sx / nk, 0.0), axis=1)
    wxy = np.sum(np.where(present, sxy - sx * sy / nk, 0.0), axis=1)
    total = n_.sum(axis=1)
    used = present.sum(axis=1)
    ok = (wxx > 0) & (total > used + 1)
    eta = wxy / np.where(ok, wxx, 1.0)
    beta_k = (sy - eta[:, None] * sx) / nk
    e = eta[:, None]
    rss = np.sum(np.where(present, syy - 2 * beta_k * sy - 2 * e * sxy + beta_k**2 * n_
                          + 2 * beta_k * e * sx + e**2 * sxx, 0.0), axis=1)
    beta = np.sum(np.where(present, beta_k * n_, 0.0), axis=1) / np.where(ok, total, 1.0)
    sigma = np.sqrt(np.maximum(rss, 0.0) / np.where(ok, total - used - 1, 1.0))
    return beta, eta, sigma, ok
