"""Total-variation reconstruction by PDHG (Chambolle–Pock), with bounds and a noise ball.

TV-ε:  min ‖Dα‖₁  s.t. ‖Ψα − ỹ‖₂ ≤ ε, lower ≤ α ≤ upper   (default)
TV-λ:  min ½‖Ψα − ỹ‖² + λ‖Dα‖₁  s.t. the same bounds
Operator K = [Ψ/a; R/b] with a ≥ ‖Ψ‖, b ≥ ‖R‖, τ = σ = 0.99/‖K‖ (A. Chambolle, T. Pock, J. Math.
Imaging Vis. 40, 2011). The same iteration solves basis pursuit with R = W (Haar, b = 1).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.optimize import lsq_linear
from scipy.sparse.linalg import LinearOperator
from threadpoolctl import threadpool_limits

from daq.errors import DataError
from daq.mapping.anderson import AndersonAcceleration
from daq.mapping.certificate import best_dual_value, certified_upper_bounds, onto_ball
from daq.mapping.operators import GridDifferences, as_matrix_pair, bounds_arrays, operator_norm


class InfeasibleError(DataError, ValueError):
    """No α within the bounds fits the data to within ε."""


@dataclass
class SolverResult:
    """A reconstruction: `alpha` (n,) in the units of ỹ per metre, plus how it was obtained."""

    alpha: np.ndarray
    converged: bool
    iterations: int
    residual: float
    eps: float | None
    objective: float
    info: dict = field(default_factory=dict)
    dual: tuple[np.ndarray, np.ndarray] | None = None


def _l1_groups(r: np.ndarray, isotropic: bool) -> float:
    if not isotropic:
        return float(np.abs(r).sum())
    n = r.size // 2
    return float(np.hypot(r[:n], r[n:]).sum())


def _pdhg_l1(
    psi: sp.spmatrix | LinearOperator,
    y: np.ndarray,
    reg: sp.spmatrix | LinearOperator | GridDifferences,
    *,
    reg_norm: float | None = None,
    eps: float | None = None,
    lam: float | None = None,
    lower: float | np.ndarray = 0.0,
    upper: float | np.ndarray | None = None,
    known_free: np.ndarray | None = None,
    isotropic: bool = False,
    max_iter: int = 5000,
    tol: float = 1e-4,
    check_every: int = 25,
    x0: np.ndarray | None = None,
    dual0: tuple[np.ndarray, np.ndarray] | None = None,
    psi_norm: float | None = None,
    seed: int = 0,
    step_ratio: float = 8.0,
    gap_tol: float = 1e-3,
    reg_is_difference: bool = False,
    anderson_memory: int = 5,
    relaxation: float = 1.9,
) -> SolverResult:
    """min ‖Rα‖₁ s.t. ‖Ψα − y‖ ≤ ε (or ½‖Ψα − y‖² + λ‖Rα‖₁), lower ≤ α ≤ upper, by PDHG.

    `isotropic` groups R's rows in halves (R = [R_x; R_y], padded). Warm start with `x0` (and
    `dual0` from a previous result). Checked every `check_every` iterations, it stops on a
    certificate (`daq.mapping.certificate`): a primal-dual gap ≤ `gap_tol` × objective at a point
    moved exactly into the noise ball (residual ≤ ε). Where no finite dual bound exists (an
    operator with negative entries, unbounded cells not under a difference operator) it stops
    when residual/ε ≤ 1.01 and ‖Δα‖/‖α‖ ≤ `tol`. `step_ratio` = √(σ/τ) on the normalised problem
    (the certificate favours a large ratio: the dual bound is what lags). The PDHG steps are
    extrapolated by Anderson acceleration over the last `anderson_memory` steps
    (`daq.mapping.anderson`; 0 turns it off), which takes the iterates to the same optimum in
    about half the steps on 64²–128² maps; the certificate is checked on plain PDHG steps.
    Each step is over-relaxed by `relaxation` ∈ (0, 2) (s + ρ·(T(s) − s), which converges for any
    such ρ; 1.9 saves another ~10 % of the steps).
    """
    if not 0.0 < relaxation < 2.0:
        raise ValueError(f"relaxation must be in (0, 2), got {relaxation}")
    t_start = time.perf_counter()
    y = np.asarray(y, dtype=float).ravel()
    fwd, adj, (m, n) = as_matrix_pair(psi)
    if y.size != m:
        raise ValueError(f"y has {y.size} entries but Ψ has {m} rows")
    if (eps is None) == (lam is None):
        raise ValueError("give exactly one of eps (noise-ball radius, dB) or lam (penalty weight)")
    if eps is not None and eps < 0:
        raise ValueError(f"eps must be ≥ 0, got {eps}")
    rfwd, radj, (n_reg, _) = as_matrix_pair(reg)
    lo, hi = bounds_arrays(n, lower, upper, known_free)
    a = psi_norm if psi_norm is not None else operator_norm(psi, seed=seed)
    a = max(a, 1e-12)
    b = reg_norm if reg_norm is not None else operator_norm(reg, seed=seed + 1)
    b = max(b, 1e-12)
    # ‖K‖ for K = [Ψ/a; R/b] is at most √2, and near 1 for ray matrices under differences
    # (their large singular directions differ): the step from its estimate is ~1.4× longer
    k_norm = min(stacked_norm(fwd, adj, rfwd, radj, a, b, n, seed=seed + 2), np.sqrt(2.0))
    step = 0.99 / max(k_norm, 1e-12)
    tau, sigma = step / step_ratio, step * step_ratio
    t_setup = time.perf_counter() - t_start

    # solve for α/s with s = ‖y‖/(‖Ψ‖·√n), a typical cell value, so that one step ratio suits
    # every problem (PDHG is not scale invariant: the dual of ‖Rα‖₁ is bounded by b)
    ynorm = float(np.linalg.norm(y))
    scale = ynorm / (a * np.sqrt(n)) if ynorm > 0 else 1.0
    y = y / scale
    eps = None if eps is None else eps / scale
    lam = None if lam is None else lam / scale
    lo, hi = lo / scale, hi / scale
    alpha = np.clip(
        np.zeros(n) if x0 is None else np.asarray(x0, dtype=float).ravel() / scale, lo, hi
    )
    z1, z2 = (np.zeros(m), np.zeros(n_reg)) if dual0 is None else (dual0[0].copy(), dual0[1].copy())
    psi_alpha = fwd(alpha)
    reg_alpha = rfwd(alpha)
    c = y / a
    radius = (eps / a) if eps is not None else 0.0
    bound = b * (lam if lam is not None else 1.0)
    half = n_reg // 2
    converged = False
    it = 0
    rel_change = np.inf
    hi_cert = certified_upper_bounds(
        psi,
        y,
        eps if eps is not None else float(np.linalg.norm(y)),
        lo,
        hi,
        differences=reg_is_difference,
    )
    gap = dual = np.nan
    feasible = eps is None

    def project_dual(u: np.ndarray) -> None:
        """z2 onto its feasible set: |z2| ≤ bound, per cell discs when isotropic (in place)."""
        if isotropic:
            shrink = np.maximum(1.0, np.hypot(u[:half], u[half:]) / bound)
            u[:half] /= shrink
            u[half:] /= shrink
        else:
            np.clip(u, -bound, bound, out=u)

    def project(s_: np.ndarray) -> None:
        """An extrapolated state back into the box (α) and the dual set (z2), in place."""
        np.clip(s_[:n], lo, hi, out=s_[:n])
        project_dual(s_[n + m :])

    def primal_of(reg_x: np.ndarray, resid: float) -> float:
        l1 = _l1_groups(reg_x, isotropic)
        return l1 if lam is None else 0.5 * resid**2 + lam * l1

    def dual_bound(u1: np.ndarray, u2: np.ndarray) -> float:
        assert hi_cert is not None
        return best_dual_value(radj(u2) / b, adj(u1) / a, u1 / a, y, lo, hi_cert, eps=eps)

    def certify(
        x: np.ndarray, reg_x: np.ndarray, psi_x: np.ndarray
    ) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray, float, float]:
        """(certified, point, its Ψ and R images, gap, dual bound) at the current iterates."""
        d_val = dual_bound(z1, z2)
        resid = float(np.linalg.norm(psi_x - y))
        p_val = primal_of(reg_x, resid)
        tol_abs = gap_tol * abs(p_val) + 1e-12
        if p_val - d_val > tol_abs:
            return False, x, psi_x, reg_x, p_val - d_val, d_val
        if eps is None or resid <= eps:
            return True, x, psi_x, reg_x, p_val - d_val, d_val
        if resid > (1.0 + gap_tol) * eps:
            return False, x, psi_x, reg_x, p_val - d_val, d_val
        x_in, ok = onto_ball(x, fwd, adj, y, eps, lo, hi, a)
        psi_in, reg_in = fwd(x_in), rfwd(x_in)
        p_in = primal_of(reg_in, float(np.linalg.norm(psi_in - y)))
        good = ok and p_in - d_val <= gap_tol * abs(p_in) + 1e-12
        return good, x_in, psi_in, reg_in, p_in - d_val, d_val

    # one PDHG step maps s = (α, z1, z2) to t; Anderson extrapolates the sequence of steps
    size = n + m + n_reg
    accel = None
    if anderson_memory > 0:
        metric = np.concatenate(
            [np.full(n, np.sqrt(step_ratio)), np.full(m + n_reg, 1.0 / np.sqrt(step_ratio))]
        )
        accel = AndersonAcceleration(size, anderson_memory, weights=metric, project=project)
    state = np.concatenate([alpha, z1, z2])
    t = state.copy()
    for it in range(1, max_iter + 1):
        x, z1_in, z2_in = state[:n], state[n : n + m], state[n + m :]
        t = np.empty(size)
        new, z1, z2 = t[:n], t[n : n + m], t[n + m :]
        np.clip(x - tau * (adj(z1_in) / a + radj(z2_in) / b), lo, hi, out=new)
        bar = 2.0 * new - x
        v = z1_in + (sigma / a) * fwd(bar)
        if eps is not None:
            w = v / sigma - c
            nw = np.linalg.norm(w)
            if nw > radius:
                w *= radius / nw
            np.subtract(v, sigma * (c + w), out=z1)
        else:
            np.divide(v - sigma * c, 1.0 + sigma / a**2, out=z1)
        np.add(z2_in, (sigma / b) * rfwd(bar), out=z2)
        project_dual(z2)
        if it % check_every == 0:
            psi_new, reg_new = fwd(new), rfwd(new)
            norm_new = float(np.linalg.norm(new))
            rel_change = float(np.linalg.norm(new - x)) / max(norm_new, 1e-300)
            if hi_cert is not None:
                done, x_c, psi_c, reg_c, gap, dual = certify(new, reg_new, psi_new)
                if done:
                    alpha, psi_alpha, reg_alpha = x_c, psi_c, reg_c
                    converged = True
                    break
            else:
                fit_ok = True
                if eps is not None:
                    fit_ok = float(np.linalg.norm(psi_new - y)) <= 1.01 * eps + 1e-300
                if fit_ok and (rel_change <= tol or norm_new == 0.0):
                    alpha, psi_alpha, reg_alpha = new, psi_new, reg_new
                    converged = True
                    break
        nxt = t if relaxation == 1.0 else state + relaxation * (t - state)
        state = nxt if accel is None else accel.step(state, nxt)
    z1, z2 = t[n : n + m].copy(), t[n + m :].copy()
    if not converged:
        alpha = t[:n].copy()
        psi_alpha, reg_alpha = fwd(alpha), rfwd(alpha)
    if eps is not None:
        if not converged:
            moved, ok = onto_ball(alpha, fwd, adj, y, eps, lo, hi, a)
            if ok:
                alpha = moved
                psi_alpha, reg_alpha = fwd(alpha), rfwd(alpha)
        feasible = bool(np.linalg.norm(psi_alpha - y) <= eps)
    if hi_cert is not None and not converged:
        dual = dual_bound(z1, z2)
        gap = primal_of(reg_alpha, float(np.linalg.norm(psi_alpha - y))) - dual
    alpha, psi_alpha, reg_alpha, y = alpha * scale, psi_alpha * scale, reg_alpha * scale, y * scale
    eps = None if eps is None else eps * scale
    lam = None if lam is None else lam * scale
    residual = float(np.linalg.norm(psi_alpha - y))
    objective = _l1_groups(reg_alpha, isotropic)
    if lam is not None:
        objective = 0.5 * residual**2 + lam * objective
    info = {
        "iterations": it,
        "converged": converged,
        "residual": residual,
        "eps": eps,
        "lam": lam,
        "residual_over_eps": (residual / eps) if eps else None,
        "relative_change": float(rel_change),
        "certificate": "primal-dual gap" if hi_cert is not None else "relative change",
        "gap": float(gap * scale) if np.isfinite(gap) else None,
        "relative_gap": float(gap / max(abs(objective / scale), 1e-300))
        if np.isfinite(gap)
        else None,
        "dual_bound": float(dual * scale) if np.isfinite(dual) else None,
        "gap_tol": gap_tol,
        "feasible": feasible,
        "psi_norm": a,
        "reg_norm": b,
        "step_ratio": float(np.sqrt(sigma / tau)),
        "operator_norm": float(k_norm),
        "problem_scale": scale,
        "setup_s": t_setup,
        "solve_s": time.perf_counter() - t_start - t_setup,
    }
    return SolverResult(alpha, converged, it, residual, eps, objective, info, (z1, z2))


def stacked_norm(
    fwd: Callable[[np.ndarray], np.ndarray],
    adj: Callable[[np.ndarray], np.ndarray],
    rfwd: Callable[[np.ndarray], np.ndarray],
    radj: Callable[[np.ndarray], np.ndarray],
    a: float,
    b: float,
    n: int,
    *,
    seed: int = 0,
    iterations: int = 40,
) -> float:
    """‖[Ψ/a; R/b]‖₂ by power iteration on ΨᵀΨ/a² + RᵀR/b², times 1.01 (an upper bound in
    practice, as `operator_norm`)."""
    v = np.random.default_rng(seed).standard_normal(n)
    v /= np.linalg.norm(v)
    s = 0.0
    for _ in range(iterations):
        w = adj(fwd(v)) / a**2 + radj(rfwd(v)) / b**2
        s = float(np.linalg.norm(w))
        if s == 0.0:
            return 0.0
        v = w / s
    return 1.01 * float(np.sqrt(s))


def pdhg_l1(*args: Any, **kwargs: Any) -> SolverResult:
    """min ‖Rα‖₁ s.t. ‖Ψα − y‖ ≤ ε (or ½‖Ψα − y‖² + λ‖Rα‖₁), lower ≤ α ≤ upper, by PDHG;
    arguments as `_pdhg_l1`. BLAS runs on one thread: the products are small, and threads that
    wait for each other (or for a busy machine) cost more than they give."""
    with threadpool_limits(limits=1, user_api="blas"):
        return _pdhg_l1(*args, **kwargs)


def bounded_least_squares_residual(
    psi: sp.spmatrix, y: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> float:
    """min ‖Ψα − y‖ over lower ≤ α ≤ upper: the smallest ε for which TV-ε is feasible."""
    res = lsq_linear(
        sp.csr_matrix(psi), y, bounds=(lower, upper), lsmr_tol="auto", tol=1e-12, max_iter=5000
    )
    return float(np.linalg.norm(res.fun))


def tv_reconstruct(
    psi: sp.spmatrix | LinearOperator,
    y: np.ndarray,
    shape: tuple[int, int],
    *,
    eps: float | None = None,
    lam: float | None = None,
    equality: bool = False,
    isotropic: bool = False,
    lower: float | np.ndarray = 0.0,
    upper: float | np.ndarray | None = None,
    known_free: np.ndarray | None = None,
    max_iter: int = 5000,
    tol: float = 1e-4,
    x0: np.ndarray | None = None,
    dual0: tuple[np.ndarray, np.ndarray] | None = None,
    check_feasibility: bool = False,
    seed: int = 0,
    gap_tol: float = 1e-3,
    anderson_memory: int = 5,
    relaxation: float = 1.9,
) -> SolverResult:
    """TV reconstruction on a (ny, nx) map: TV-ε (default), TV-λ (`lam`), or TV-eq (`equality`).

    TV-eq is TV-ε with ε = 1e-6·‖y‖, for noise-free data; an infeasible TV-eq raises
    `InfeasibleError` (it is never silently relaxed). With `check_feasibility`, an unconverged
    TV-ε whose ball is out of reach within the bounds is flagged `info["infeasible"] = True`.
    """
    y = np.asarray(y, dtype=float).ravel()
    if equality:
        eps = 1e-6 * float(np.linalg.norm(y))
        lam = None
    d = GridDifferences(shape)
    n = shape[0] * shape[1]
    result = pdhg_l1(
        psi,
        y,
        d,
        reg_norm=d.norm_bound,
        eps=eps,
        lam=lam,
        lower=lower,
        upper=upper,
        known_free=known_free,
        isotropic=isotropic,
        max_iter=max_iter,
        tol=tol,
        x0=x0,
        dual0=dual0,
        seed=seed,
        gap_tol=gap_tol,
        reg_is_difference=True,
        anderson_memory=anderson_memory,
        relaxation=relaxation,
    )
    result.info["method"] = "tv-eq" if equality else ("tv-lambda" if lam is not None else "tv-eps")
    result.info["isotropic"] = isotropic
    result.info["infeasible"] = False
    if (
        eps is not None
        and (equality or check_feasibility)
        and not result.converged
        and result.residual > 1.01 * eps
    ):
        lo, hi = bounds_arrays(n, lower, upper, known_free)
        best = bounded_least_squares_residual(sp.csr_matrix(psi), y, lo, hi)
        result.info["min_residual_within_bounds"] = best
        if best > eps:
            result.info["infeasible"] = True
            if equality:
                raise InfeasibleError(
                    f"TV-eq is infeasible: no α within the bounds gives Ψα = y (smallest residual "
                    f"{best:.4g} against ε = {eps:.3g}); with noisy data use TV-ε with eps ≈ σ0·√M"
                )
    return result


def discrepancy_bisection(
    solve: Callable[[float, SolverResult | None], SolverResult],
    eps: float,
    *,
    lam_range: tuple[float, float],
    steps: int,
) -> SolverResult:
    """Bisection on log λ for the discrepancy principle: the solution whose ‖Ψα̂ − y‖ is closest
    to ε. `solve(λ, previous)` solves for one λ (`previous` allows a warm start); a larger λ
    gives a larger residual."""
    lo, hi = np.log(lam_range[0]), np.log(lam_range[1])
    best: SolverResult | None = None
    previous: SolverResult | None = None
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        previous = solve(float(np.exp(mid)), previous)
        if best is None or abs(previous.residual - eps) < abs(best.residual - eps):
            best = previous
        if previous.residual > eps:
            hi = mid
        else:
            lo = mid
    assert best is not None
    return best


def tv_discrepancy(
    psi: sp.spmatrix,
    y: np.ndarray,
    shape: tuple[int, int],
    eps: float,
    *,
    lam_range: tuple[float, float] = (1e-4, 1e3),
    steps: int = 12,
    **kwargs: Any,
) -> SolverResult:
    """TV-λ with λ chosen by the discrepancy principle: bisection on log λ until ‖Ψα̂ − y‖ ≈ ε."""

    def solve(lam: float, previous: SolverResult | None) -> SolverResult:
        x0 = None if previous is None else previous.alpha
        return tv_reconstruct(psi, y, shape, lam=lam, x0=x0, **kwargs)

    best = discrepancy_bisection(solve, eps, lam_range=lam_range, steps=steps)
    best.info["method"] = "tv-lambda-discrepancy"
    return best
