"""Studies reproducing the trade-offs of the reference (Gonzalez-Ruiz 2012, docs/references.md#gr)
on simulated structures (y = Ψα + noise).

Each study is a `Plan`: independent units (one seed × configuration each: a module-level function
of plain arguments, with its randomness drawn only from a seed among them) and a reduce step that
builds the table (parameters, seeds, rows, findings) and the figure from the units' results.
`run_study` runs the units one after another in this process, or as Dask tasks on a
`distributed.Client` (`daq.scale`) with the same rows (a unit runs with a single-threaded BLAS
wherever it runs), and writes NAME.json and NAME.png.
Lengths are in cells (h = 1 m) as in the reference; noise σ = noise_frac·rms(Ψα) unless stated.
Findings are reported whichever way they fall; only the robust orderings are asserted (slow tests).
"""

from __future__ import annotations

import json
import time
import uuid
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

import numpy as np
import scipy.sparse as sp

from daq.mapping.adaptive import adaptive_run, candidate_pairs, simulated_measure
from daq.mapping.bcs import bcs_reconstruct, correlation_length_from_maps
from daq.mapping.fourier import FourierSampling, nonideal_samples, radial_frequencies
from daq.mapping.geometry import (
    Rays,
    angle_set,
    blocked_column_map,
    coordinated_rays,
    occluded_column_map,
    perimeter_points,
    random_pair_rays,
    reference_t_map,
    sweep_rays,
    t64_map,
    t_column_map,
    uniform_angles,
)
from daq.mapping.greedy import greedy_reconstruct
from daq.mapping.grid import Grid
from daq.mapping.integrated import integrated_bcs, integrated_tv, laser_view_sets
from daq.mapping.metrics import binary_error, binary_map, nmse
from daq.mapping.operators import difference_operator
from daq.mapping.raymodel import ray_matrix
from daq.mapping.tikhonov import tikhonov_discrepancy
from daq.mapping.tv import tv_reconstruct
from daq.mapping.wavelet import bp_eps, haar2


def _simulate(
    truth: np.ndarray, rays: Rays, noise_frac: float, seed: int, sigma_abs: float | None = None
) -> tuple[Grid, sp.csr_matrix, np.ndarray, float, float]:
    grid = Grid(truth.shape[1], truth.shape[0])
    psi = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid)
    clean = psi @ truth.ravel()
    sigma = sigma_abs if sigma_abs is not None else noise_frac * float(np.sqrt(np.mean(clean**2)))
    y = clean + sigma * np.random.default_rng(seed).standard_normal(clean.size)
    eps = max(sigma * np.sqrt(clean.size), 1e-6 * float(np.linalg.norm(y)))
    return grid, psi, y, eps, sigma


def _tv(truth: np.ndarray, rays: Rays, noise_frac: float, seed: int) -> float:
    grid, psi, y, eps, _ = _simulate(truth, rays, noise_frac, seed)
    return nmse(tv_reconstruct(psi, y, grid.shape, eps=eps).alpha, truth.ravel())


def _plot_lines(
    path: Path,
    title: str,
    xlabel: str,
    series: dict[str, tuple[list[float], list[float]]],
    *,
    logy: bool = True,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.0, 3.4))
    for name, (x, y) in series.items():
        ax.plot(x, y, marker="o", label=name)
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("NMSE")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _plot_maps(path: Path, panels: list[tuple[np.ndarray, str]]) -> None:
    from daq.mapping.figures import save_panels

    save_panels(panels, path)


# --- units and plans --------------------------------------------------------------------------
#
# A unit is one independent piece of a study (one seed × configuration): a module-level function
# and plain arguments (numbers, strings, tuples), so that a Dask worker can import the function by
# name and unpickle the arguments. A unit draws its randomness only from a seed among its own
# arguments, never from state shared with other units, so it gives the same result in any
# process and in any order: that is what makes a parallel run equal a serial one.

MapSpec = tuple  # (name, *args) of a map in _MAPS: ("T64",), ("t_column", 32), ...
RaySpec = tuple  # ("coordinated", angles_deg, n_t) or ("random", m, seed, blocked)

_MAPS: dict[str, Callable[..., np.ndarray]] = {
    "T64": t64_map,
    "reference T": reference_t_map,
    "t_column": t_column_map,
    "occluded_column": occluded_column_map,
    "blocked_column": blocked_column_map,
}


def _truth(spec: MapSpec) -> np.ndarray:
    name, *args = spec
    return _MAPS[name](*args)


def _square_grid(truth: np.ndarray) -> Grid:
    return Grid(truth.shape[1], truth.shape[0])


def _coordinated(angles_deg: Sequence[float] | np.ndarray, n_t: int) -> RaySpec:
    return ("coordinated", tuple(float(a) for a in np.atleast_1d(angles_deg)), int(n_t))


def _random(m: int, seed: int, blocked: Sequence[tuple[float, float]] | None = None) -> RaySpec:
    spans = None if blocked is None else tuple((float(lo), float(hi)) for lo, hi in blocked)
    return ("random", int(m), int(seed), spans)


def _rays(spec: RaySpec, grid: Grid) -> Rays:
    kind, *args = spec
    if kind == "coordinated":
        angles, n_t = args
        return coordinated_rays(grid, np.array(angles, dtype=float), n_t)
    if kind == "random":
        m, seed, blocked = args
        return random_pair_rays(
            grid, m, seed=seed, blocked=None if blocked is None else list(blocked)
        )
    raise ValueError(f"unknown ray pattern {kind!r}")


@dataclass(frozen=True)
class Unit:
    """One independent piece of a study: `fn(**kwargs)`, `fn` a module-level function, run with
    a single-threaded BLAS wherever it runs."""

    fn: Callable[..., Any]
    kwargs: dict[str, Any] = field(default_factory=dict)

    def __call__(self) -> Any:
        # BLAS single-threaded, as on a Dask worker: a multi-threaded BLAS sums in another order,
        # and results would then depend on the process and the core count, not on the arguments
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="blas"):
            return self.fn(**self.kwargs)


TIMING_FIELDS = frozenset({"elapsed_s", "time_s"})  # the only fields that differ between runs


def without_timing(value: object) -> object:
    """A study's result (rows, findings, table) without its timing fields: what two runs of one
    study with one seed must give alike, serial or parallel."""
    if isinstance(value, dict):
        return {k: without_timing(v) for k, v in value.items() if k not in TIMING_FIELDS}
    if isinstance(value, list):
        return [without_timing(v) for v in value]
    return value


def run_unit(unit: Unit) -> Any:
    """Run one unit: the task that `run_study` hands to Dask."""
    return unit()


K = TypeVar("K", bound=Hashable)


@dataclass(frozen=True)
class Plan(Generic[K]):
    """A study as independent `units` (key → Unit, in a fixed order) and `reduce(results, out)`,
    which builds the table (params, rows, findings) and the figure from the results by key."""

    units: dict[K, Unit]
    reduce: Callable[[dict[K, Any], Path], dict]


def tv_nmse(truth: MapSpec, rays: RaySpec, noise_frac: float, seed: int) -> float:
    """NMSE of TV-ε on map `truth` along `rays`; noise noise_frac·rms(Ψα) drawn from `seed`."""
    t = _truth(truth)
    return _tv(t, _rays(rays, _square_grid(t)), noise_frac, seed)


# --- S1 ---------------------------------------------------------------------------------------


def sparsity_counts() -> dict:
    """Non-zeros of T64 in space, Haar and gradient domains, and of T64 shifted by one cell."""
    t = t64_map()
    support = np.abs(haar2(t)) > 1e-12
    return {
        "space": int(np.count_nonzero(t)),
        "haar": int(np.count_nonzero(support)),
        "gradient": int(np.count_nonzero(np.abs(difference_operator(t.shape) @ t.ravel()) > 1e-12)),
        "shifted": int(np.count_nonzero(np.abs(haar2(np.roll(t, 1, axis=1))) > 1e-12)),
        "haar_support": support,
    }


def study_sparsity(seed: int, quick: bool) -> Plan:
    """S1: sparsity of T64 in space, Haar and gradient domains."""

    def reduce(res: dict, out: Path) -> dict:
        c = res["counts"]
        space, haar, grad = c["space"], c["haar"], c["gradient"]
        rows = [
            {"domain": "space", "nonzeros": space},
            {"domain": "haar", "nonzeros": haar},
            {"domain": "gradient", "nonzeros": grad},
            {"domain": "haar (shifted by one cell)", "nonzeros": c["shifted"]},
        ]
        _plot_maps(
            out / "sparsity.png",
            [(t64_map(), f"T64: {space} cells"), (c["haar_support"], f"Haar support: {haar}")],
        )
        return {
            "rows": rows,
            "findings": {
                "haar_sparser_than_space": haar < space,
                "gradient_smaller_than_space": grad < space,
            },
        }

    return Plan({"counts": Unit(sparsity_counts)}, reduce)


# --- S6 ---------------------------------------------------------------------------------------


def _wall_map(m: int, p: int, k: int) -> np.ndarray:
    truth = np.zeros((m, m))
    truth[k, 5 : 5 + p] = 1.0
    return truth


def lemma_error(m: int, p: int, k: int, theta_deg: float, seed: int) -> tuple[float, np.ndarray]:
    """Squared error of noise-free TV-eq on a wall of p cells in row k of an m×m map, one sweep."""
    truth = _wall_map(m, p, k)
    grid, psi, y, _, _ = _simulate(truth, sweep_rays(Grid(m, m), theta_deg, m), 0.0, seed)
    res = tv_reconstruct(psi, y, grid.shape, equality=True, tol=1e-7, max_iter=20000)
    return float(np.sum((res.alpha - truth.ravel()) ** 2)), res.alpha.reshape(m, m)


def study_lemmas(seed: int, quick: bool) -> Plan:
    """S6: Lemmas 1 and 2, a horizontal wall sampled at 90° and 0°, noise-free."""
    m, p, k = 16, 6, 7
    cases = ((90.0, p - p * p / m), (0.0, p - p / m))

    def reduce(res: dict, out: Path) -> dict:
        rows, maps = [], [(_wall_map(m, p, k), "truth")]
        for theta, theory in cases:
            err, image = res[theta]
            rows.append({"theta_deg": theta, "error": err, "theory": theory})
            maps.append((image, f"θ = {theta:.0f}°: error {err:.2f}"))
        _plot_maps(out / "lemmas.png", maps)
        return {
            "rows": rows,
            "findings": {
                "error_90_below_error_0": rows[0]["error"] < rows[1]["error"],
                "errors_match_theory": all(abs(r["error"] - r["theory"]) < 0.05 for r in rows),
            },
        }

    units = {
        theta: Unit(lemma_error, {"m": m, "p": p, "k": k, "theta_deg": theta, "seed": seed})
        for theta, _ in cases
    }
    return Plan(units, reduce)


# --- methods ----------------------------------------------------------------------------------

METHODS = ("tv", "haar-bp", "space-bp", "tikhonov", "omp-haar", "romp-haar")


def _solve(
    method: str, psi: sp.csr_matrix, y: np.ndarray, grid: Grid, eps: float, sigma: float
) -> np.ndarray:
    if method == "tv":
        return tv_reconstruct(psi, y, grid.shape, eps=eps).alpha
    if method == "haar-bp":
        return bp_eps(psi, y, grid.shape, eps, domain="haar").alpha
    if method == "space-bp":
        return bp_eps(psi, y, grid.shape, eps, domain="space").alpha
    if method == "tikhonov":
        return tikhonov_discrepancy(psi, y, grid.shape, eps).alpha
    if method in ("omp-haar", "romp-haar"):
        greedy = method.split("-")[0]
        return greedy_reconstruct(
            psi, y, grid.shape, method=greedy, domain="haar", sigma0=sigma
        ).alpha
    raise ValueError(f"unknown method {method!r}")


def method_reconstruction(structure: MapSpec, m: int, seed: int, method: str) -> dict:
    """One method on `structure`, `m` random rays (seed), 1 % noise (seed + 1): row and map."""
    truth = _truth(structure)
    grid, psi, y, eps, sigma = _simulate(
        truth, random_pair_rays(Grid(*truth.shape[::-1]), m, seed=seed), 0.01, seed + 1
    )
    t0 = time.perf_counter()
    alpha = _solve(method, psi, y, grid, eps, sigma)
    elapsed = time.perf_counter() - t0
    row = {
        "method": method,
        "nmse": nmse(alpha, truth.ravel()),
        "binary_error": binary_error(binary_map(grid.to_image(alpha), 0.5), truth > 0),
        "time_s": elapsed,
    }
    return {"row": row, "map": grid.to_image(alpha)}


def study_methods(seed: int, quick: bool) -> Plan:
    """T64 and the reference's wider T: TV-ε, Haar BP, space BP, Tikhonov, OMP/ROMP at M = 600 random rays, 1 % noise."""
    structures: dict[str, MapSpec] = (
        {"T64": ("T64",), "reference T": ("reference T",)}
        if not quick
        else {"T32": ("t_column", 32)}
    )
    m = 600 if not quick else 150

    def reduce(res: dict, out: Path) -> dict:
        from daq.mapping.figures import save_panel_rows

        rows, map_rows = [], []
        for label, spec in structures.items():
            panels = [(_truth(spec), "truth")]
            for method in METHODS:
                r = res[(label, method)]
                rows.append(dict(r["row"], structure=label))
                panels.append((r["map"], f"{method}: {r['row']['nmse']:.3g}"))
            map_rows.append(
                [(m_, f"{label} {t}" if i == 0 else t) for i, (m_, t) in enumerate(panels)]
            )
        save_panel_rows(map_rows, out / "methods.png")
        by = {(r["structure"], r["method"]): r["nmse"] for r in rows}
        findings = {}
        for label in structures:
            findings[f"{label}: tv_beats_haar_bp"] = by[(label, "tv")] < by[(label, "haar-bp")]
            findings[f"{label}: haar_bp_beats_space_bp"] = (
                by[(label, "haar-bp")] < by[(label, "space-bp")]
            )
        return {"params": {"m": m, "noise_frac": 0.01}, "rows": rows, "findings": findings}

    units = {
        (label, method): Unit(
            method_reconstruction, {"structure": spec, "m": m, "seed": seed, "method": method}
        )
        for label, spec in structures.items()
        for method in METHODS
    }
    return Plan(units, reduce)


# --- S4/S7 ------------------------------------------------------------------------------------


def study_coordinated_vs_random(seed: int, quick: bool) -> Plan:
    """S4/S7: T64, coordinated sweeps (0°/90° first, then spread angles) vs random pairs at equal M."""
    spec: MapSpec = ("T64",) if not quick else ("t_column", 32)
    n = _truth(spec).shape[0]
    grid = Grid(n, n)
    seeds = [seed, seed + 1, seed + 2] if not quick else [seed]
    ks = (1, 2, 3, 4, 6, 8)
    units: dict[Hashable, Unit] = {}
    ms = {}
    for k in ks:
        angles = angle_set(k, (0.0, 90.0)) if k > 1 else np.array([45.0])
        ms[k] = len(coordinated_rays(grid, angles, n))
        for s in seeds:
            units[("coordinated", k, s)] = Unit(
                tv_nmse,
                {"truth": spec, "rays": _coordinated(angles, n), "noise_frac": 0.01, "seed": s},
            )
        for s in seeds:
            units[("random", k, s)] = Unit(
                tv_nmse,
                {"truth": spec, "rays": _random(ms[k], s), "noise_frac": 0.01, "seed": s},
            )

    def reduce(res: dict, out: Path) -> dict:
        rows = []
        for k in ks:
            m = ms[k]
            rows.append(
                {
                    "angles": k,
                    "m": m,
                    "rate": m / grid.n_cells,
                    "coordinated_nmse": float(
                        np.median([res[("coordinated", k, s)] for s in seeds])
                    ),
                    "random_nmse": float(np.median([res[("random", k, s)] for s in seeds])),
                }
            )
        _plot_lines(
            out / "coordinated_vs_random.png",
            "T column: TV, coordinated vs random",
            "sampling rate M/N",
            {
                "coordinated (0°, 90° first)": (
                    [r["rate"] for r in rows],
                    [r["coordinated_nmse"] for r in rows],
                ),
                "random pairs": ([r["rate"] for r in rows], [r["random_nmse"] for r in rows]),
            },
        )
        one, eight = rows[0], rows[-1]
        return {
            "params": {"grid": [n, n], "noise_frac": 0.01, "seeds": seeds},
            "rows": rows,
            "findings": {
                "one_angle_random_beats_coordinated": one["random_nmse"] < one["coordinated_nmse"],
                "eight_angles_coordinated_beats_random": eight["coordinated_nmse"]
                < eight["random_nmse"],
            },
        }

    return Plan(units, reduce)


# --- S8/S9 ------------------------------------------------------------------------------------


def study_angles(seed: int, quick: bool) -> Plan:
    """S8/S9: fixed M spread over K angles, jump angles (0°, 90°) first vs angle sets avoiding them."""
    spec: MapSpec = ("T64",) if not quick else ("t_column", 32)
    n = _truth(spec).shape[0]
    m_total = 8 * n
    ks = (1, 2, 4, 8, 16, 32) if not quick else (1, 2, 4, 8)
    units: dict[Hashable, Unit] = {}
    for k in ks:
        n_t = max(1, m_total // k)
        with_jumps = angle_set(k, (0.0, 90.0)) if k > 1 else np.array([90.0])
        without = (uniform_angles(k) + 90.0 / max(k, 2) + 11.0) % 180.0
        for label, angles in (("with", with_jumps), ("without", without)):
            units[(k, label)] = Unit(
                tv_nmse,
                {
                    "truth": spec,
                    "rays": _coordinated(angles, n_t),
                    "noise_frac": 0.01,
                    "seed": seed,
                },
            )

    def reduce(res: dict, out: Path) -> dict:
        rows = []
        for k in ks:
            n_t = max(1, m_total // k)
            rows.append(
                {
                    "angles": k,
                    "rays_per_angle": n_t,
                    "m": n_t * k,
                    "with_jumps_nmse": res[(k, "with")],
                    "without_jumps_nmse": res[(k, "without")],
                }
            )
        best = min(rows, key=lambda r: r["with_jumps_nmse"])
        _plot_lines(
            out / "angles.png",
            f"T column: TV at fixed M = {m_total}",
            "number of angles K",
            {
                "jump angles first": (
                    [r["angles"] for r in rows],
                    [r["with_jumps_nmse"] for r in rows],
                ),
                "no jump angles": (
                    [r["angles"] for r in rows],
                    [r["without_jumps_nmse"] for r in rows],
                ),
            },
        )
        return {
            "params": {"grid": [n, n], "m_total": m_total},
            "rows": rows,
            "findings": {
                "best_angle_count": best["angles"],
                "interior_optimum": best["angles"] not in (ks[0], ks[-1]),
                "jump_angles_help_at_best": best["with_jumps_nmse"]
                < next(r for r in rows if r["angles"] == best["angles"])["without_jumps_nmse"],
            },
        }

    return Plan(units, reduce)


# --- S10 --------------------------------------------------------------------------------------

PERIMETER_PATTERNS = (
    ("0/90", (0.0, 90.0)),
    ("45/135", (45.0, 135.0)),
    ("0/90/45/135", (0.0, 90.0, 45.0, 135.0)),
)


def study_perimeter(seed: int, quick: bool) -> Plan:
    """S10: room with an occluded column; coordinated 0/90/45/135 vs random unconstrained/constrained."""
    n = 64 if not quick else 32
    spec: MapSpec = ("occluded_column", n)  # outer walls one cell thick
    grid = Grid(n, n)
    seeds = [seed, seed + 1, seed + 2] if not quick else [seed]
    side = n
    blocked = [
        (0.3 * side, 0.7 * side),
        (2.3 * side, 2.7 * side),
    ]  # parts of the bottom and top sides
    kinds = ("coordinated", "random", "random_constrained")
    cases = []  # (pattern, per_angle, m)
    units: dict[Hashable, Unit] = {}
    for label, angles in PERIMETER_PATTERNS:
        for per_angle in (n // 2, n, 2 * n):
            m = len(coordinated_rays(grid, np.array(angles), per_angle))
            cases.append((label, per_angle, m))
            for kind in kinds:
                for s in seeds:
                    rays = (
                        _coordinated(angles, per_angle)
                        if kind == "coordinated"
                        else _random(m, s, blocked if kind == "random_constrained" else None)
                    )
                    units[(label, per_angle, kind, s)] = Unit(
                        tv_nmse, {"truth": spec, "rays": rays, "noise_frac": 0.01, "seed": s}
                    )

    def reduce(res: dict, out: Path) -> dict:
        rows = []
        for label, per_angle, m in cases:
            row: dict[str, Any] = {"pattern": label, "m": m, "rate": m / grid.n_cells}
            for kind in kinds:
                row[f"{kind}_nmse"] = float(
                    np.median([res[(label, per_angle, kind, s)] for s in seeds])
                )
            rows.append(row)
        low = next(r for r in rows if r["pattern"] == "45/135")
        full = [r for r in rows if r["pattern"] == "0/90/45/135"][-1]
        _plot_lines(
            out / "perimeter.png",
            "occluded column: TV",
            "sampling rate M/N",
            {
                "coordinated 0/90/45/135": (
                    [r["rate"] for r in rows if r["pattern"] == "0/90/45/135"],
                    [r["coordinated_nmse"] for r in rows if r["pattern"] == "0/90/45/135"],
                ),
                "coordinated 45/135": (
                    [r["rate"] for r in rows if r["pattern"] == "45/135"],
                    [r["coordinated_nmse"] for r in rows if r["pattern"] == "45/135"],
                ),
                "random": (
                    [r["rate"] for r in rows if r["pattern"] == "0/90/45/135"],
                    [r["random_nmse"] for r in rows if r["pattern"] == "0/90/45/135"],
                ),
                "random constrained": (
                    [r["rate"] for r in rows if r["pattern"] == "0/90/45/135"],
                    [r["random_constrained_nmse"] for r in rows if r["pattern"] == "0/90/45/135"],
                ),
            },
        )
        return {
            "params": {"grid": [n, n], "blocked_perimeter_m": blocked, "seeds": seeds},
            "rows": rows,
            "findings": {
                "low_rate_45_135_worse_than_random": low["coordinated_nmse"] > low["random_nmse"],
                "coordinated_beats_random_at_top_rate": full["coordinated_nmse"]
                < full["random_nmse"],
                "random_beats_constrained_at_top_rate": full["random_nmse"]
                < full["random_constrained_nmse"],
            },
        }

    return Plan(units, reduce)


# --- S11/S12 ----------------------------------------------------------------------------------


def bcs_vs_tv_nmse(
    n: int,
    rays: RaySpec,
    sigma_abs: float | None,
    noise_seed: int,
    estimator: str,
    zeta_m: float,
    sigma0_init: float,
    max_iter: int,
) -> float:
    """NMSE of TV-ε (`estimator` "tv") or BCS (ζ = zeta_m) on the n×n blocked column."""
    truth = blocked_column_map(n)
    g, psi, y, eps, _ = _simulate(truth, _rays(rays, Grid(n, n)), 0.0, noise_seed, sigma_abs)
    if estimator == "tv":
        alpha = tv_reconstruct(psi, y, g.shape, eps=eps).alpha
    elif estimator == "bcs":
        alpha = bcs_reconstruct(
            psi, y, g, zeta_m=zeta_m, sigma0_init=sigma0_init, max_iter=max_iter
        ).alpha
    else:
        raise ValueError(f"unknown estimator {estimator!r}")
    return nmse(alpha, truth.ravel())


def study_bcs_vs_tv(seed: int, quick: bool) -> Plan:
    """S11/S12: BCS (EM, exponential prior) vs TV, random and coordinated, noise-free and σ0 sweep.

    BCS runs with ζ̂ fitted on example maps and with ζ = 2 cells.
    """
    n = 32 if not quick else 16
    truth = blocked_column_map(n)
    grid = Grid(n, n)
    zeta = float(
        correlation_length_from_maps([truth, t_column_map(n), occluded_column_map(n)], 1.0, 3)
    )
    iters = 150 if not quick else 40
    estimators = {  # column: (estimator, ζ)
        "tv_nmse": ("tv", zeta),
        "bcs_nmse": ("bcs", zeta),
        "bcs_zeta_2_cells_nmse": ("bcs", 2.0),
    }
    cases = []  # (σ0, rays, noise seed)
    for rate in (0.05, 0.10, 0.15, 0.20) if not quick else (0.10, 0.20):
        m = int(rate * grid.n_cells)
        k = 4 if rate < 0.12 else 8
        for pattern in ("random", "coordinated"):
            rays = (
                _random(m, seed)
                if pattern == "random"
                else _coordinated(angle_set(k, (0.0, 90.0)), max(1, m // k))
            )
            cases.append((0.0, pattern, rays, seed))
    m = int(0.15 * grid.n_cells)
    for sigma0 in (0.05, 0.1, 0.2, 0.4) if not quick else (0.1, 0.4):
        for pattern in ("random", "coordinated"):
            rays = (
                _random(m, seed)
                if pattern == "random"
                else _coordinated(angle_set(8, (0.0, 90.0)), m // 8)
            )
            cases.append((sigma0, pattern, rays, seed + 7))
    units: dict[Hashable, Unit] = {}
    for i, (sigma0, _, rays, noise_seed) in enumerate(cases):
        for column, (estimator, z) in estimators.items():
            units[(i, column)] = Unit(
                bcs_vs_tv_nmse,
                {
                    "n": n,
                    "rays": rays,
                    "sigma_abs": sigma0 if sigma0 > 0.0 else None,
                    "noise_seed": noise_seed,
                    "estimator": estimator,
                    "zeta_m": z,
                    "sigma0_init": sigma0,
                    "max_iter": iters,
                },
            )

    def reduce(res: dict, out: Path) -> dict:
        rows = []
        for i, (sigma0, pattern, rays, _) in enumerate(cases):
            row: dict[str, Any] = {
                "sigma0": sigma0,
                "rate": len(_rays(rays, grid)) / grid.n_cells,
                "pattern": pattern,
            }
            rows.append(row | {column: res[(i, column)] for column in estimators})
        free = [r for r in rows if r["sigma0"] == 0.0]
        series = {}
        for pattern in ("random", "coordinated"):
            sel = [r for r in free if r["pattern"] == pattern]
            series[f"TV {pattern}"] = ([r["rate"] for r in sel], [r["tv_nmse"] for r in sel])
            series[f"BCS {pattern}"] = ([r["rate"] for r in sel], [r["bcs_nmse"] for r in sel])
        _plot_lines(
            out / "bcs_vs_tv.png", "blocked column, noise-free", "sampling rate M/N", series
        )
        rnd = [r for r in free if r["pattern"] == "random"]
        return {
            "params": {"grid": [n, n], "zeta_m": zeta, "tau_max": iters},
            "rows": rows,
            "findings": {
                "random_bcs_beats_random_tv_fraction": float(
                    np.mean(
                        [min(r["bcs_nmse"], r["bcs_zeta_2_cells_nmse"]) < r["tv_nmse"] for r in rnd]
                    )
                ),
                "coordinated_tv_beats_random_tv_fraction": float(
                    np.mean(
                        [
                            c["tv_nmse"] < r["tv_nmse"]
                            for c, r in zip([x for x in free if x["pattern"] == "coordinated"], rnd, strict=False)
                        ]
                    )
                ),
            },
        }

    return Plan(units, reduce)


# --- S13 --------------------------------------------------------------------------------------

LASER_METHODS = ("wireless_only_tv", "integrated_tv", "integrated_bcs")


def _laser_case(n: int) -> tuple[np.ndarray, Grid, Any]:
    truth = occluded_column_map(n)
    grid = Grid(n, n)
    c = n / 2
    view = np.array(
        [
            [c, 0.2 * n],
            [0.2 * n, c],
            [0.8 * n, c],
            [c, 0.8 * n],
            [-0.5, c],
            [n + 0.5, c],
            [c, -0.5],
            [c, n + 0.5],
        ]
    )
    return truth, grid, laser_view_sets(truth, grid, view, r_max_m=2.0 * n)


def laser_reconstruction(n: int, frac: float, seed: int, method: str) -> dict:
    """Wireless-only TV, laser + TV or laser + BCS from frac·N random rays (seed), 1 % noise."""
    truth, grid, sets = _laser_case(n)
    m = int(frac * grid.n_cells)
    g, psi, y, eps, sigma = _simulate(truth, random_pair_rays(grid, m, seed=seed), 0.01, seed + 1)
    if method == "wireless_only_tv":
        alpha = tv_reconstruct(psi, y, g.shape, eps=eps).alpha
        return {"nmse": nmse(alpha, truth.ravel()), "map": alpha.reshape(n, n)}
    if method == "integrated_tv":
        res = integrated_tv(psi, y, g, sets, eps=eps, alpha_th=0.5)
    elif method == "integrated_bcs":
        res = integrated_bcs(
            psi, y, g, sets, zeta_m=2.0, sigma0_init=max(sigma, 1e-3), alpha_th=0.5, max_iter=60
        )
    else:
        raise ValueError(f"unknown laser method {method!r}")
    return {
        "nmse": nmse(res.alpha, truth.ravel()),
        "binary_error": binary_error(res.binary.reshape(n, n), truth > 0),
        "map": res.alpha.reshape(n, n),
    }


def study_laser(seed: int, quick: bool) -> Plan:
    """S13: laser map (seen from outside and inside) plus random rays; integrated TV/BCS vs wireless-only."""
    n = 32 if not quick else 24
    fracs = (0.03, 0.06)
    units = {
        (frac, method): Unit(
            laser_reconstruction, {"n": n, "frac": frac, "seed": seed, "method": method}
        )
        for frac in fracs
        for method in LASER_METHODS
    }

    def reduce(res: dict, out: Path) -> dict:
        truth, grid, sets = _laser_case(n)
        rows = []
        maps = [
            (truth, "truth"),
            (
                sets.free.reshape(n, n) * -1.0 + sets.occupied.reshape(n, n),
                "laser: free / occupied",
            ),
        ]
        for frac in fracs:
            m = int(frac * grid.n_cells)
            alone, itv, ibcs = (res[(frac, method)] for method in LASER_METHODS)
            rows.append(
                {
                    "m": m,
                    "rate": frac,
                    "rate_m_over_nu": m / max(sets.n_unknown, 1),
                    "wireless_only_tv_nmse": alone["nmse"],
                    "integrated_tv_nmse": itv["nmse"],
                    "integrated_bcs_nmse": ibcs["nmse"],
                    "integrated_tv_binary_error": itv["binary_error"],
                    "integrated_bcs_binary_error": ibcs["binary_error"],
                }
            )
            if frac == 0.06:
                maps += [
                    (alone["map"], "wireless-only TV"),
                    (itv["map"], "laser + TV"),
                    (ibcs["map"], "laser + BCS"),
                ]
        _plot_maps(out / "laser.png", maps)
        last = rows[-1]
        return {
            "params": {"grid": [n, n], "n_unknown": sets.n_unknown},
            "rows": rows,
            "findings": {
                "integrated_tv_beats_wireless_only": last["integrated_tv_nmse"]
                < last["wireless_only_tv_nmse"],
                "integrated_bcs_beats_integrated_tv": last["integrated_bcs_nmse"]
                < last["integrated_tv_nmse"],
            },
        }

    return Plan(units, reduce)


# --- S14 --------------------------------------------------------------------------------------

ADAPTIVE_RULES = (
    ("random", "tv"),
    ("adhoc", "tv"),
    ("random", "bcs"),
    ("adhoc", "bcs"),
    ("variance", "bcs"),
)


def _adaptive_sizes(grid: Grid) -> tuple[int, int]:
    """Start size (3 % of N, at least 4) and number of added measurements (15 % of N)."""
    return max(4, int(0.03 * grid.n_cells)), int(0.15 * grid.n_cells)


def adaptive_history(n: int, rule: str, estimator: str, seed: int) -> list[dict]:
    """One adaptive extension on the n×n T column (4n perimeter positions), noise-free: its
    history of (measurements, NMSE); the random start and the random rule draw from `seed`."""
    truth = t_column_map(n)
    grid = Grid(n, n)
    pos, sides = perimeter_points(grid, 4 * n)
    cands = candidate_pairs(pos, sides, grid)
    start_m, add = _adaptive_sizes(grid)
    start = np.random.default_rng(seed).choice(len(cands), start_m, replace=False)
    run = adaptive_run(
        grid,
        cands,
        start,
        add,
        simulated_measure(cands, truth, 0.0, seed),
        rule=rule,
        estimator=estimator,
        sigma0_db=1e-3,
        zeta_m=2.0,
        truth=truth,
        seed=seed,
        batch=max(1, add // 8),
        estimator_opts={"max_iter": 40} if estimator == "bcs" else {},
    )
    return run.history


def study_adaptive(seed: int, quick: bool) -> Plan:
    """S14: 3 % random start extended by +15 % with random, ad hoc (TV, BCS) and variance (BCS) rules."""
    n = 24 if not quick else 16
    grid = Grid(n, n)
    start_m, add = _adaptive_sizes(grid)
    seeds = [seed, seed + 1] if not quick else [seed]
    units = {
        (rule, est, s): Unit(adaptive_history, {"n": n, "rule": rule, "estimator": est, "seed": s})
        for rule, est in ADAPTIVE_RULES
        for s in seeds
    }

    def reduce(res: dict, out: Path) -> dict:
        series: dict[str, tuple[list[float], list[float]]] = {}
        rows: list[dict[str, Any]] = []
        for rule, est in ADAPTIVE_RULES:
            first = res[(rule, est, seeds[0])]
            series[f"{rule} ({est})"] = (
                [h["measurements"] / grid.n_cells for h in first],
                [h["nmse"] for h in first],
            )
            rows.append(
                {
                    "rule": rule,
                    "estimator": est,
                    "start_nmse": series[f"{rule} ({est})"][1][0],
                    "final_nmse_median": float(
                        np.median([res[(rule, est, s)][-1]["nmse"] for s in seeds])
                    ),
                }
            )
        _plot_lines(
            out / "adaptive.png",
            "T column: adaptive extension from 3 %",
            "sampling rate M/N",
            series,
        )
        by = {(r["rule"], r["estimator"]): r["final_nmse_median"] for r in rows}
        return {
            "params": {
                "grid": [n, n],
                "positions": 4 * n,
                "start_m": start_m,
                "added": add,
                "seeds": seeds,
            },
            "rows": rows,
            "findings": {
                "variance_beats_random_bcs": by[("variance", "bcs")] < by[("random", "bcs")],
                "adhoc_tv_beats_random_tv": by[("adhoc", "tv")] < by[("random", "tv")],
                "variance_beats_adhoc_bcs": by[("variance", "bcs")] < by[("adhoc", "bcs")],
            },
        }

    return Plan(units, reduce)


# --- S3/S5 ------------------------------------------------------------------------------------


def fourier_ideal(truth: MapSpec, k: int) -> dict:
    """TV from ideal Fourier samples on the radial lines of `k` uniform angles."""
    t = _truth(truth)
    n = t.shape[0]
    grid = Grid(n, n)
    op = FourierSampling(n, radial_frequencies(n, uniform_angles(k)))
    y = op.matvec(t.ravel())
    eps = 1e-3 * np.linalg.norm(y)
    tv = tv_reconstruct(op, y, grid.shape, eps=eps, max_iter=3000).alpha
    return {"rate": op.n_frequencies / grid.n_cells, "ideal_tv_nmse": nmse(tv, t.ravel())}


def fourier_coordinated(truth: MapSpec, k: int, seed: int) -> dict:
    """Noise-free sweeps at `k` angles: TV in space, and TV on their non-ideal Fourier samples."""
    t = _truth(truth)
    n = t.shape[0]
    grid = Grid(n, n)
    rays = coordinated_rays(grid, uniform_angles(k), int(np.ceil(np.sqrt(2) * n)))
    g, psi, ys, eps_s, _ = _simulate(t, rays, 0.0, seed)
    space = tv_reconstruct(psi, ys, g.shape, eps=max(eps_s, 1e-3 * np.linalg.norm(ys))).alpha
    fop, data = nonideal_samples(ys, rays.offset_m, rays.theta_deg, grid)
    nonideal = tv_reconstruct(
        fop, data, grid.shape, eps=0.05 * np.linalg.norm(data), max_iter=3000
    ).alpha
    return {
        "coordinated_space_tv_nmse": nmse(space, t.ravel()),
        "nonideal_fourier_tv_nmse": nmse(nonideal, t.ravel()),
        "coordinated_rate": len(rays) / grid.n_cells,
    }


def study_fourier(seed: int, quick: bool) -> Plan:
    """S3/S5: TV from ideal Fourier samples by angle count, and non-ideal Fourier vs coordinated space."""
    n = 64 if not quick else 32
    spec: MapSpec = ("T64",) if not quick else ("t_column", 32)
    ks = (2, 4, 8, 12) if not quick else (4, 8)
    units: dict[Hashable, Unit] = {}
    for k in ks:
        units[(k, "ideal")] = Unit(fourier_ideal, {"truth": spec, "k": k})
        units[(k, "coordinated")] = Unit(fourier_coordinated, {"truth": spec, "k": k, "seed": seed})

    def reduce(res: dict, out: Path) -> dict:
        rows = [{"angles": k, **res[(k, "ideal")], **res[(k, "coordinated")]} for k in ks]
        _plot_lines(
            out / "fourier.png",
            "T column: Fourier slice sampling",
            "angles K",
            {
                "ideal Fourier, TV": (
                    [r["angles"] for r in rows],
                    [r["ideal_tv_nmse"] for r in rows],
                ),
                "coordinated space, TV": (
                    [r["angles"] for r in rows],
                    [r["coordinated_space_tv_nmse"] for r in rows],
                ),
                "non-ideal Fourier, TV": (
                    [r["angles"] for r in rows],
                    [r["nonideal_fourier_tv_nmse"] for r in rows],
                ),
            },
        )
        return {
            "params": {"grid": [n, n]},
            "rows": rows,
            "findings": {
                "nonideal_close_to_coordinated_space": bool(
                    np.median(
                        [
                            r["nonideal_fourier_tv_nmse"]
                            / max(r["coordinated_space_tv_nmse"], 1e-12)
                            for r in rows
                        ]
                    )
                    < 3.0
                ),
            },
        }

    return Plan(units, reduce)


STUDIES: dict[str, Callable[[int, bool], Plan]] = {
    "sparsity": study_sparsity,
    "lemmas": study_lemmas,
    "methods": study_methods,
    "coordinated_vs_random": study_coordinated_vs_random,
    "angles": study_angles,
    "perimeter": study_perimeter,
    "bcs_vs_tv": study_bcs_vs_tv,
    "laser": study_laser,
    "adaptive": study_adaptive,
    "fourier": study_fourier,
}


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    return value


def run_study(
    name: str,
    out_dir: str | Path,
    *,
    seed: int = 0,
    quick: bool = False,
    client: Any = None,
    progress: bool | None = None,
) -> dict:
    """Run one study; write NAME.json (seed, parameters, rows, findings, time) and NAME.png.

    Without `client` the units run one after another in this process. With a `distributed.Client`
    they run as Dask tasks (`daq.scale.map_tasks`, a progress bar over tasks when `progress`, by
    default on a terminal); the rows are the same, only the timing fields differ. The reduce
    step and the figure always run here.
    """
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}: choose one of {', '.join(STUDIES)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    plan = STUDIES[name](seed, quick)
    keys, units = list(plan.units), list(plan.units.values())
    if client is None:
        results = [unit() for unit in units]
    else:
        from daq.scale import map_tasks

        results = map_tasks(
            client,
            run_unit,
            units,
            progress=progress,
            description=name,
            key_prefix=f"study-{name}-{uuid.uuid4().hex[:8]}",
        )
    table = plan.reduce(dict(zip(keys, results, strict=False)), out)
    table = {
        "study": name,
        "description": (STUDIES[name].__doc__ or "").strip(),
        "seed": seed,
        "quick": quick,
        **table,
        "units": len(units),
        "elapsed_s": time.perf_counter() - t0,
    }
    table = _jsonable(table)
    (out / f"{name}.json").write_text(json.dumps(table, indent=2))
    return table
