"""Optimality certificates for the PDHG ℓ1 problems: a dual lower bound and an exact noise-ball fit.

Problem (TV-ε / BP-ε):  P* = min ‖Rα‖₁  s.t. ‖Ψα − y‖ ≤ ε, lo ≤ α ≤ hi.
For any u with ‖u‖∞ ≤ 1 (per-cell discs for isotropic TV) and any w, weak duality gives

    P* ≥ d(u, w) = −⟨w, y⟩ − ε‖w‖ + Σ_k min_{lo_k ≤ α_k ≤ hi_k} (Rᵀu + Ψᵀw)_k·α_k.

TV-λ (P = ½‖Ψα − y‖² + λ‖Rα‖₁, ‖u‖∞ ≤ λ) has −⟨w, y⟩ − ½‖w‖² in place of the first two terms.
The minimum is −∞ where hi = ∞, so the box is replaced by one that keeps an optimum: with Ψ ≥ 0 and
lo ≥ 0, every feasible α has α_k·Σ_S ψ_mk ≤ Σ_S y_m + √|S|·ρ for any set S of rows crossing cell k
(ρ = ε, or ‖y‖ for TV-λ, whose optimum is no worse than α = 0), and clipping the cells no ray crosses at the largest of
those bounds changes Ψα not at all and ‖Rα‖₁ not upwards (R = differences). The PDHG dual iterates
give u and w, so the gap P(α) − d is a certificate at no extra operator cost.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

Vector = np.ndarray


def certified_upper_bounds(
    psi: object, y: Vector, radius: float, lo: Vector, hi: Vector, *, differences: bool
) -> Vector | None:
    """Per-cell upper bounds that keep an optimum, or None when no finite certificate exists.

    Needs a sparse Ψ with non-negative entries and lo ≥ 0 (ray lengths and attenuation); cells no
    ray crosses get the largest bound only when R is a difference operator (`differences`).
    """
    if np.all(np.isfinite(hi)):
        return hi
    if not sp.issparse(psi) or np.any(lo < 0) or not np.all(np.isfinite(lo)):
        return None
    csc = sp.csc_matrix(psi)
    if csc.nnz and csc.data.min() < 0:
        return None
    n = csc.shape[1]
    cols = np.repeat(np.arange(n), np.diff(csc.indptr))
    keep = csc.data > 0
    cols, data, rows_y = cols[keep], csc.data[keep], y[csc.indices[keep]]
    # for any set S of rows through cell k: α_k·Σ_S ψ_mk ≤ Σ_S (y_m + r_m) ≤ Σ_S y_m + √|S|·ρ;
    # take S among the prefixes of the rows sorted by y_m/ψ_mk, the best of them per cell
    order = np.lexsort((rows_y / data, cols))
    c_sorted, p_sorted, y_sorted = cols[order], data[order], rows_y[order]
    starts = (np.flatnonzero(np.r_[True, c_sorted[1:] != c_sorted[:-1]]) if c_sorted.size
              else np.zeros(0, np.intp))
    bound = np.full(n, np.inf)
    if len(starts):
        p_cum, y_cum = np.cumsum(p_sorted), np.cumsum(y_sorted)
        group = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, c_sorted.size]))
        base = starts[group]
        p_in = np.maximum(p_cum - np.r_[0.0, p_cum][base], p_sorted)  # ≥ its last term
        y_in = y_cum - np.r_[0.0, y_cum][base]
        count = np.arange(c_sorted.size) - base + 1
        per_prefix = (y_in + np.sqrt(count) * radius) / p_in
        bound[c_sorted[starts]] = np.minimum.reduceat(per_prefix, starts)
    crossed = np.isfinite(bound)
    if not crossed.all():
        if not differences or not crossed.any():
            return None
        bound[~crossed] = max(float(bound[crossed].max()), float(lo.max()))
    return np.minimum(hi, np.maximum(bound, lo))


def dual_value(
    v: Vector, w: Vector, y: Vector, lo: Vector, hi_cert: Vector, *, eps: float | None
) -> float:
    """d(u, w) for v = Rᵀu + Ψᵀw: TV-ε when `eps` is given, else TV-λ."""
    box = np.where(v >= 0.0, v * lo, v * hi_cert)
    head = -float(w @ y) - (
        eps * float(np.linalg.norm(w)) if eps is not None else 0.5 * float(w @ w)
    )
    return head + float(box.sum())


def best_dual_value(
    reg_t_u: Vector,
    psi_t_w: Vector,
    w: Vector,
    y: Vector,
    lo: Vector,
    hi_cert: Vector,
    *,
    eps: float | None,
    iterations: int = 30,
) -> float:
    """max over s > 0 of d(u, s·w) (concave in s), by golden section on ln s in [−ln 4, ln 4].

    PDHG's w is right in direction long before it is right in length: rescaling it tightens
    the bound at O(n) per trial.
    """

    def d_of(ln_s: float) -> float:
        s = float(np.exp(ln_s))
        return dual_value(reg_t_u + s * psi_t_w, s * w, y, lo, hi_cert, eps=eps)

    g = 0.5 * (np.sqrt(5.0) - 1.0)
    a, b = -np.log(4.0), np.log(4.0)
    x1, x2 = b - g * (b - a), a + g * (b - a)
    f1, f2 = d_of(x1), d_of(x2)
    for _ in range(iterations):
        if f1 < f2:
            a, x1, f1 = x1, x2, f2
            x2 = a + g * (b - a)
            f2 = d_of(x2)
        else:
            b, x2, f2 = x2, x1, f1
            x1 = b - g * (b - a)
            f1 = d_of(x1)
    return max(f1, f2, d_of(0.0))


def onto_ball(
    alpha: Vector,
    fwd: Callable[[Vector], Vector],
    adj: Callable[[Vector], Vector],
    y: Vector,
    eps: float,
    lo: Vector,
    hi: Vector,
    psi_norm: float,
    *,
    max_iter: int = 500,
) -> tuple[Vector, bool]:
    """A point of the box with ‖Ψα − y‖ ≤ ε close to `alpha`, and whether one was found.

    Projected gradient on ½‖Ψα − y‖² from `alpha` finds a point α_f inside the ball; the result is
    the point of the segment [alpha, α_f] where the residual equals ε (a quadratic in the step),
    so it stays in the box, and ‖R·‖₁ grows by at most that fraction of the way to α_f.
    """
    r0 = fwd(alpha) - y
    if float(np.linalg.norm(r0)) <= eps:
        return alpha, True
    step = 1.0 / psi_norm**2
    inner = eps * (1.0 - 1e-3)
    x, x_prev, t_k = alpha.copy(), alpha.copy(), 1.0
    found = None
    for _ in range(max_iter):
        t_next = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * t_k * t_k))
        z = x + ((t_k - 1.0) / t_next) * (x - x_prev)
        x_prev = x
        x = np.clip(z - step * adj(fwd(z) - y), lo, hi)
        t_k = t_next
        if float(np.linalg.norm(fwd(x) - y)) <= inner:
            found = x
            break
    if found is None:
        return alpha, False
    d = (fwd(found) - y) - r0
    a2, b1, c0 = float(d @ d), 2.0 * float(r0 @ d), float(r0 @ r0) - eps * eps
    # f(t) = a2·t² + b1·t + c0 has f(0) > 0 > f(1): its smaller root lies in (0, 1)
    disc = np.sqrt(max(b1 * b1 - 4.0 * a2 * c0, 0.0))
    t = float(np.clip(2.0 * c0 / max(disc - b1, 1e-300), 0.0, 1.0))
    for _ in range(60):  # rounding can leave the residual a few ulps above ε
        out = np.clip(alpha + t * (found - alpha), lo, hi)
        if float(np.linalg.norm(fwd(out) - y)) <= eps:
            return out, True
        t = t + (1.0 - t) * 1e-6 if t < 1.0 else 1.0
    return found, True
