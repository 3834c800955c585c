"""Analog rate gyro of the Pioneer (GYROpac counts): rate conversion, bias at rest, per-direction
scale, Allan deviation and the bias-against-temperature fit.

Conventions (docs/guide/calibration.md#gyro-conventions): counts c are 10-bit ADC values, ≈ 512 at
rest; counts above the bias are clockwise, so rate = −(c − b̂)·(5/1023)·(300/2.5)·k °/s with k =
GyroScaler, which makes counter-clockwise positive. ARIA integrates every reading with a fixed 25 ms
step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from daq.errors import DataError

GYRO_SCALER_NOMINAL = 1.626
"""ARIA's GyroScaler for the P3-AT (`params/p3at.p`)."""
DEG_S_PER_COUNT_PER_SCALER = (5.0 / 1023.0) * (300.0 / 2.5)
"""°/s of one count for GyroScaler 1.0 (ARIA `ArAnalogGyro::handleGyroPacket`)."""
GYRO_SAMPLE_PERIOD_S = 0.025
"""ARIA's fixed integration step: 40 Hz, four readings per 100 ms SIP."""
GYRO_RATE_HZ = 1.0 / GYRO_SAMPLE_PERIOD_S
GYRO_CENTRE_COUNTS = 512.0
DEADBAND_COUNTS = 2.0
"""At rest, |c − b̂| below this reads as zero rate (ARIA)."""


class GyroError(DataError, ValueError):
    """Gyro data that cannot give the requested estimate."""


def counts_to_rate_deg_s(
    counts: float | np.ndarray,
    bias_counts: float,
    scaler_ccw: float = GYRO_SCALER_NOMINAL,
    scaler_cw: float | None = None,
) -> float | np.ndarray:
    """Rate in °/s (CCW positive) of raw counts, with a separate scaler per turn direction.

    `scaler_cw` defaults to `scaler_ccw` (one GyroScaler, as ARIA has it).
    """
    k_cw = scaler_ccw if scaler_cw is None else scaler_cw
    delta = -(np.asarray(counts, dtype=float) - bias_counts)
    k = np.where(delta >= 0.0, scaler_ccw, k_cw)
    rate = delta * DEG_S_PER_COUNT_PER_SCALER * k
    return float(rate) if np.ndim(rate) == 0 else rate


def apply_deadband(counts: float, bias_counts: float, at_rest: bool) -> float:
    """`counts` unchanged, or `bias_counts` when at rest and within the 2-count deadband."""
    if at_rest and abs(counts - bias_counts) < DEADBAND_COUNTS:
        return bias_counts
    return counts


class AtRestBiasEstimator:
    """ARIA's bias estimate: a running mean of counts while the robot is still.

    A reading counts only while |v| < 1 mm/s and |ω| < 1 °/s and it lies within 0.5 % of the running
    mean (else the mean restarts from it); an estimate is `ready` after more than `min_duration_s`
    and more than `min_readings` readings. Times in seconds.
    """

    def __init__(
        self,
        *,
        max_velocity_mm_s: float = 1.0,
        max_rot_velocity_deg_s: float = 1.0,
        tolerance_fraction: float = 0.005,
        min_duration_s: float = 1.0,
        min_readings: int = 25,
    ) -> None:
        self.max_velocity_mm_s = max_velocity_mm_s
        self.max_rot_velocity_deg_s = max_rot_velocity_deg_s
        self.tolerance_fraction = tolerance_fraction
        self.min_duration_s = min_duration_s
        self.min_readings = min_readings
        self.restart()

    def restart(self) -> None:
        """Forget the readings collected so far (the robot moved)."""
        self._sum = 0.0
        self._sum_sq = 0.0
        self._n = 0
        self._t0: float | None = None
        self._t_last: float | None = None
        self._temp_sum = 0.0

    def add(
        self,
        counts: float,
        t_s: float,
        velocity_mm_s: float,
        rot_velocity_deg_s: float,
        temperature_raw: float | None = None,
    ) -> None:
        """Offer one reading taken at `t_s` while the robot moved at the given velocities."""
        if abs(velocity_mm_s) >= self.max_velocity_mm_s or abs(rot_velocity_deg_s) >= self.max_rot_velocity_deg_s:
            self.restart()
            return
        if self._n > 0:
            mean = self._sum / self._n
            if abs(counts - mean) > self.tolerance_fraction * abs(mean):
                self.restart()
        if self._t0 is None:
            self._t0 = t_s
        self._t_last = t_s
        self._sum += counts
        self._sum_sq += counts * counts
        self._n += 1
        self._temp_sum += 0.0 if temperature_raw is None else float(temperature_raw)

    @property
    def n_readings(self) -> int:
        return self._n

    @property
    def duration_s(self) -> float:
        if self._t0 is None or self._t_last is None:
            return 0.0
        return self._t_last - self._t0

    @property
    def ready(self) -> bool:
        return self._n > self.min_readings and self.duration_s > self.min_duration_s

    @property
    def bias_counts(self) -> float:
        """Running mean in counts; raises GyroError before any reading."""
        if self._n == 0:
            raise GyroError("no at-rest gyro readings collected yet")
        return self._sum / self._n

    @property
    def bias_std_error_counts(self) -> float:
        """Standard error of the mean (white-noise assumption), counts."""
        if self._n < 2:
            return math.inf
        mean = self._sum / self._n
        var = max(self._sum_sq / self._n - mean * mean, 0.0) * self._n / (self._n - 1)
        return math.sqrt(var / self._n)

    @property
    def mean_temperature_raw(self) -> float:
        return self._temp_sum / self._n if self._n else math.nan


@dataclass(frozen=True)
class BiasEstimate:
    """Gyro bias from a rest: mean counts, standard error, histogram width, mean temperature."""

    bias_counts: float
    std_error_counts: float
    std_counts: float
    n_readings: int
    temperature_raw: float

    @property
    def dithered(self) -> bool:
        """True when the at-rest noise is wide enough (≥ 0.5 count rms) for a sub-count mean."""
        return self.std_counts >= 0.5


def estimate_bias(counts: Sequence[float] | np.ndarray, temperatures_raw: Sequence[float] | None = None) -> BiasEstimate:
    """Bias at rest as the mean of the counts (docs/guide/calibration.md#gyro-bias-at-rest)."""
    c = np.asarray(counts, dtype=float)
    if c.size < 2:
        raise GyroError(f"need at least 2 at-rest gyro readings for a bias, got {c.size}")
    std = float(c.std(ddof=1))
    temp = float(np.mean(temperatures_raw)) if temperatures_raw is not None and len(temperatures_raw) else math.nan
    return BiasEstimate(float(c.mean()), std / math.sqrt(c.size), std, int(c.size), temp)


def integrate_counts_deg(
    counts: Sequence[float] | np.ndarray,
    bias_counts: float,
    scaler: float = GYRO_SCALER_NOMINAL,
    dt_s: float = GYRO_SAMPLE_PERIOD_S,
) -> float:
    """Heading change in degrees from counts integrated with ARIA's fixed step."""
    c = np.asarray(counts, dtype=float)
    return float(np.sum(-(c - bias_counts)) * DEG_S_PER_COUNT_PER_SCALER * scaler * dt_s)


def scale_from_turn(theta_true_deg: float, theta_gyro_deg: float, scaler_used: float = GYRO_SCALER_NOMINAL) -> float:
    """Calibrated GyroScaler k̂ = k·θ_true/θ_gyro for one direction
    (docs/guide/calibration.md#gyro-scale-factor)."""
    if abs(theta_gyro_deg) < 90.0 or abs(theta_true_deg) < 90.0:
        raise GyroError(
            f"a gyro scale needs at least a quarter turn: true {theta_true_deg:.1f}°, gyro {theta_gyro_deg:.1f}°"
        )
    if math.copysign(1.0, theta_true_deg) != math.copysign(1.0, theta_gyro_deg):
        raise GyroError(
            f"gyro and true turn have opposite signs ({theta_gyro_deg:.1f}° vs {theta_true_deg:.1f}°): "
            "check the gyro sign convention"
        )
    return scaler_used * theta_true_deg / theta_gyro_deg


# --- Allan deviation -------------------------------------------------------------------------


@dataclass(frozen=True)
class AllanResult:
    """Overlapping Allan deviation of a rate series in °/s: taus in s, adev in °/s."""

    taus_s: np.ndarray
    adev_deg_s: np.ndarray
    adev_err_deg_s: np.ndarray
    n_terms: np.ndarray
    rate_hz: float


def octave_taus(n_samples: int, rate_hz: float) -> np.ndarray:
    """τ = 2^k samples, up to a third of the record (so at least three clusters), seconds."""
    if n_samples < 4:
        raise GyroError(f"an Allan deviation needs at least 4 samples, got {n_samples}")
    max_m = max(n_samples // 3, 1)
    ms = 2 ** np.arange(int(math.floor(math.log2(max_m))) + 1)
    return ms / rate_hz


def overlapping_adev(rate_deg_s: Sequence[float] | np.ndarray, rate_hz: float, taus_s: Sequence[float] | np.ndarray | None = None) -> AllanResult:
    """Overlapping Allan deviation of rate ("frequency") data, as allantools.oadev computes it.

    σ²(τ) = Σ (θ[i+2m] − 2θ[i+m] + θ[i])² / (2 τ² (N − 2m)), θ the integrated angle, τ = m/f_s.
    """
    y = np.asarray(rate_deg_s, dtype=float)
    if not np.all(np.isfinite(y)):
        raise GyroError("the rate series for an Allan deviation contains NaN or inf")
    if rate_hz <= 0:
        raise GyroError(f"rate_hz must be > 0, got {rate_hz}")
    taus = octave_taus(y.size, rate_hz) if taus_s is None else np.asarray(taus_s, dtype=float)
    theta = np.concatenate(([0.0], np.cumsum(y))) / rate_hz
    n = theta.size
    out_t, out_a, out_e, out_n = [], [], [], []
    for tau in taus:
        m = int(round(tau * rate_hz))
        if m < 1 or n - 2 * m < 1:
            continue
        d = theta[2 * m :] - 2.0 * theta[m : n - m] + theta[: n - 2 * m]
        tau_m = m / rate_hz
        var = float(np.sum(d * d)) / (2.0 * tau_m * tau_m * d.size)
        adev = math.sqrt(var)
        out_t.append(tau_m)
        out_a.append(adev)
        out_e.append(adev / math.sqrt(d.size))
        out_n.append(d.size)
    if not out_t:
        raise GyroError("no usable averaging time for this record length")
    return AllanResult(np.array(out_t), np.array(out_a), np.array(out_e), np.array(out_n), rate_hz)


@dataclass(frozen=True)
class NoiseTerms:
    """IEEE 952 terms read off an Allan deviation.

    arw_deg_rt_s: angle random walk N (°/√s, σ at τ = 1 s on the −½ slope; ×60 ⇒ °/√h);
    bias_instability_deg_s: σ_min/0.664; rrw_deg_s_rt_s: rate random walk K (σ·√(3/τ) at the
    largest τ); tau_min_s: where σ is smallest.
    """

    arw_deg_rt_s: float
    bias_instability_deg_s: float
    rrw_deg_s_rt_s: float
    tau_min_s: float

    @property
    def arw_deg_rt_h(self) -> float:
        return self.arw_deg_rt_s * 60.0


def noise_terms(result: AllanResult) -> NoiseTerms:
    """ARW at τ = 1 s (log-interpolated, or extrapolated on the −½ slope), bias instability, RRW."""
    taus, adev = result.taus_s, result.adev_deg_s
    if np.any(np.isclose(taus, 1.0)):
        arw = float(adev[np.argmin(np.abs(taus - 1.0))])
    elif taus[0] > 1.0:
        arw = float(adev[0] * math.sqrt(taus[0]))
    else:
        arw = float(np.exp(np.interp(0.0, np.log(taus), np.log(adev)))) if taus[-1] >= 1.0 else float(adev[-1] * math.sqrt(taus[-1]))
    i_min = int(np.argmin(adev))
    return NoiseTerms(
        arw_deg_rt_s=arw,
        bias_instability_deg_s=float(adev[i_min] / 0.664),
        rrw_deg_s_rt_s=float(adev[-1] * math.sqrt(3.0 / taus[-1])),
        tau_min_s=float(taus[i_min]),
    )


def apparent_arw_deg_rt_s(arw_deg_rt_s: float, lsb_deg_s: float, rate_hz: float) -> float:
    """ARW including quantisation: N_app² = N² + (LSB²/12)/f_s
    (docs/guide/calibration.md#allan-deviation)."""
    return math.sqrt(arw_deg_rt_s**2 + lsb_deg_s**2 / 12.0 / rate_hz)


# --- temperature ---------------------------------------------------------------------------


@dataclass(frozen=True)
class TemperatureFit:
    """bias(T) = bias0 + coeff·(T − T0); counts and raw temperature units of the GYROpac byte."""

    bias0_counts: float
    coeff_counts_per_unit: float
    t0_raw: float
    residual_rms_counts: float
    coeff_std_error: float

    def bias_at(self, temperature_raw: float) -> float:
        return self.bias0_counts + self.coeff_counts_per_unit * (temperature_raw - self.t0_raw)


def fit_bias_temperature(temperatures_raw: Sequence[float], biases_counts: Sequence[float], t0_raw: float | None = None) -> TemperatureFit:
    """Least-squares line of rest biases against temperature
    (docs/guide/calibration.md#temperature)."""
    t = np.asarray(temperatures_raw, dtype=float)
    b = np.asarray(biases_counts, dtype=float)
    if t.shape != b.shape or t.size < 2:
        raise GyroError(f"need ≥ 2 (temperature, bias) pairs of equal length, got {t.size} and {b.size}")
    if np.ptp(t) == 0:
        raise GyroError("all rests were at the same temperature: warm the robot up between rests")
    t0 = float(t.mean()) if t0_raw is None else float(t0_raw)
    a = np.column_stack([np.ones_like(t), t - t0])
    coef, *_ = np.linalg.lstsq(a, b, rcond=None)
    resid = b - a @ coef
    dof = max(t.size - 2, 1)
    s2 = float(resid @ resid) / dof
    cov = s2 * np.linalg.inv(a.T @ a)
    return TemperatureFit(float(coef[0]), float(coef[1]), t0, float(np.sqrt(np.mean(resid**2))), float(np.sqrt(cov[1, 1])))
