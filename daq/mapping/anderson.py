"""Type-II Anderson acceleration of a fixed-point iteration s ↦ T(s), with a restart safeguard.

With residuals f_k = W·(T(s_k) − s_k) (W a diagonal metric), the next point is
T(s_k) − ΔT·γ with γ = argmin ‖f_k − ΔF·γ‖ over the last `memory` differences (D. G. Anderson,
J. ACM 12, 1965; H. F. Walker, P. Ni, SIAM J. Numer. Anal. 49, 2011). The safeguard forgets the
history whenever an extrapolated point has a larger residual than the point it came from, which
leaves the plain iteration (and its convergence guarantee) as the fallback, as SCS does for its
operator splitting (B. O'Donoghue, ACM TOMS 47, 2021).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


class AndersonAcceleration:
    """Extrapolates a fixed-point iteration of vectors of `size` from its last `memory` steps."""

    def __init__(
        self,
        size: int,
        memory: int,
        *,
        weights: np.ndarray | None = None,
        regularization: float = 1e-10,
        project: Callable[[np.ndarray], None] | None = None,
    ) -> None:
        if memory < 1:
            raise ValueError(f"memory must be ≥ 1, got {memory}")
        self.memory = memory
        self.weights = weights
        self.regularization = regularization
        self.project = project
        # the history in single precision: half the memory traffic, and an extrapolation only
        # needs a few digits (the safeguard catches a poor one)
        self._df = np.zeros((memory, size), dtype=np.float32)
        self._dt = np.zeros((memory, size), dtype=np.float32)
        self._gram = np.zeros((memory, memory))  # ΔFᵀΔF, one row and column renewed per step
        self._count = 0
        self._head = 0
        self._f_prev: np.ndarray | None = None
        self._t_prev: np.ndarray | None = None
        self._f_prev_norm = np.inf
        self._extrapolated = False
        self.restarts = 0
        self.extrapolations = 0

    def reset(self) -> None:
        """Forget the history (the next step is a plain one)."""
        self._count = 0
        self._head = 0
        self._f_prev = None
        self._f_prev_norm = np.inf
        self._extrapolated = False

    def step(self, s: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The next point from the present one `s` and its image `t` = T(s)."""
        f = t - s
        if self.weights is not None:
            f *= self.weights
        f_norm = float(np.linalg.norm(f))
        if self._extrapolated and f_norm > self._f_prev_norm:
            self.restarts += 1
            self.reset()
        if self._f_prev is not None and self._t_prev is not None:
            h = self._head
            np.subtract(f, self._f_prev, out=self._df[h])
            np.subtract(t, self._t_prev, out=self._dt[h])
            self._count = min(self._count + 1, self.memory)
            row = (self._df[: self._count] @ self._df[h]).astype(float)
            self._gram[h, : self._count] = row
            self._gram[: self._count, h] = row
            self._head = (h + 1) % self.memory
        if self._t_prev is None:
            self._t_prev = t.copy()
        else:
            self._t_prev[:] = t
        self._f_prev, self._f_prev_norm = f, f_norm
        self._extrapolated = False
        if self._count == 0:
            return t
        k = self._count
        df, dt = self._df[:k], self._dt[:k]
        gram = self._gram[:k, :k].copy()
        gram[np.diag_indices(k)] += self.regularization * float(np.trace(gram)) + 1e-300
        try:
            gamma = np.linalg.solve(gram, (df @ f.astype(np.float32)).astype(float))
        except np.linalg.LinAlgError:
            self.reset()
            return t
        if not np.all(np.isfinite(gamma)):
            self.reset()
            return t
        out = t - gamma.astype(np.float32) @ dt
        if self.project is not None:
            self.project(out)
        self._extrapolated = True
        self.extrapolations += 1
        return out
