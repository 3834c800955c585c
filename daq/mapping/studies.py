"""Studies reproducing the reference's trade-offs on simulated structures (y = Ψα + noise).

Each study returns a table (parameters, seeds, rows, findings) and writes NAME.json and NAME.png.
Lengths are in cells (h = 1 m) as in the reference; noise σ = noise_frac·rms(Ψα) unless stated.
Findings are reported whichever way they fall; only the robust orderings are asserted (slow tests).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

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


def study_sparsity(out: Path, seed: int, quick: bool) -> dict:
    """S1: sparsity of T64 in space, Haar and gradient domains."""
    t = t64_map()
    space = int(np.count_nonzero(t))
    haar = int(np.count_nonzero(np.abs(haar2(t)) > 1e-12))
    grad = int(np.count_nonzero(np.abs(difference_operator(t.shape) @ t.ravel()) > 1e-12))
    shifted = int(np.count_nonzero(np.abs(haar2(np.roll(t, 1, axis=1))) > 1e-12))
    rows = [
        {"domain": "space", "nonzeros": space},
        {"domain": "haar", "nonzeros": haar},
        {"domain": "gradient", "nonzeros": grad},
        {"domain": "haar (shifted by one cell)", "nonzeros": shifted},
    ]
    _plot_maps(
        out / "sparsity.png",
        [(t, f"T64: {space} cells"), (np.abs(haar2(t)) > 1e-12, f"Haar support: {haar}")],
    )
    return {
        "rows": rows,
        "findings": {
            "haar_sparser_than_space": haar < space,
            "gradient_smaller_than_space": grad < space,
        },
    }


def study_lemmas(out: Path, seed: int, quick: bool) -> dict:
    """S6: Lemmas 1 and 2, a horizontal wall sampled at 90° and 0°, noise-free."""
    m, p, k = 16, 6, 7
    truth = np.zeros((m, m))
    truth[k, 5 : 5 + p] = 1.0
    rows, maps = [], [(truth, "truth")]
    for theta, theory in ((90.0, p - p * p / m), (0.0, p - p / m)):
        grid, psi, y, _, _ = _simulate(truth, sweep_rays(Grid(m, m), theta, m), 0.0, seed)
        res = tv_reconstruct(psi, y, grid.shape, equality=True, tol=1e-7, max_iter=20000)
        err = float(np.sum((res.alpha - truth.ravel()) ** 2))
        rows.append({"theta_deg": theta, "error": err, "theory": theory})
        maps.append((res.alpha.reshape(m, m), f"θ = {theta:.0f}°: error {err:.2f}"))
    _plot_maps(out / "lemmas.png", maps)
    return {
        "rows": rows,
        "findings": {
            "error_90_below_error_0": rows[0]["error"] < rows[1]["error"],
            "errors_match_theory": all(abs(r["error"] - r["theory"]) < 0.05 for r in rows),
        },
    }


def study_methods(out: Path, seed: int, quick: bool) -> dict:
    """T64 and the reference's wider T: TV-ε, Haar BP, space BP, Tikhonov, OMP/ROMP at M = 600 random rays, 1 % noise."""
    from daq.mapping.figures import save_panel_rows

    rows, map_rows = [], []
    structures = (
        {"T64": t64_map(), "reference T": reference_t_map()}
        if not quick
        else {"T32": t_column_map(32)}
    )
    for label, truth in structures.items():
        r, mp = _methods_on(truth, 600 if not quick else 150, seed)
        rows += [dict(x, structure=label) for x in r]
        map_rows.append([(m_, f"{label} {t}" if i == 0 else t) for i, (m_, t) in enumerate(mp)])
    save_panel_rows(map_rows, out / "methods.png")
    by = {(r["structure"], r["method"]): r["nmse"] for r in rows}
    findings = {}
    for label in structures:
        findings[f"{label}: tv_beats_haar_bp"] = by[(label, "tv")] < by[(label, "haar-bp")]
        findings[f"{label}: haar_bp_beats_space_bp"] = (
            by[(label, "haar-bp")] < by[(label, "space-bp")]
        )
    return {
        "params": {"m": 600 if not quick else 150, "noise_frac": 0.01},
        "rows": rows,
        "findings": findings,
    }


def _methods_on(
    truth: np.ndarray, m: int, seed: int
) -> tuple[list[dict], list[tuple[np.ndarray, str]]]:
    grid, psi, y, eps, sigma = _simulate(
        truth, random_pair_rays(Grid(*truth.shape[::-1]), m, seed=seed), 0.01, seed + 1
    )
    solvers: dict[str, Callable[[], np.ndarray]] = {
        "tv": lambda: tv_reconstruct(psi, y, grid.shape, eps=eps).alpha,
        "haar-bp": lambda: bp_eps(psi, y, grid.shape, eps, domain="haar").alpha,
        "space-bp": lambda: bp_eps(psi, y, grid.shape, eps, domain="space").alpha,
        "tikhonov": lambda: tikhonov_discrepancy(psi, y, grid.shape, eps).alpha,
        "omp-haar": lambda: (
            greedy_reconstruct(psi, y, grid.shape, method="omp", domain="haar", sigma0=sigma).alpha
        ),
        "romp-haar": lambda: (
            greedy_reconstruct(psi, y, grid.shape, method="romp", domain="haar", sigma0=sigma).alpha
        ),
    }
    rows: list[dict] = []
    maps: list[tuple[np.ndarray, str]] = [(truth, "truth")]
    for name, fn in solvers.items():
        t0 = time.perf_counter()
        alpha = fn()
        rows.append(
            {
                "method": name,
                "nmse": nmse(alpha, truth.ravel()),
                "binary_error": binary_error(binary_map(grid.to_image(alpha), 0.5), truth > 0),
                "time_s": time.perf_counter() - t0,
            }
        )
        maps.append((grid.to_image(alpha), f"{name}: {rows[-1]['nmse']:.3g}"))
    return rows, maps


def study_coordinated_vs_random(out: Path, seed: int, quick: bool) -> dict:
    """S4/S7: T64, coordinated sweeps (0°/90° first, then spread angles) vs random pairs at equal M."""
    truth = t64_map() if not quick else t_column_map(32)
    n = truth.shape[0]
    grid = Grid(n, n)
    seeds = [seed, seed + 1, seed + 2] if not quick else [seed]
    rows = []
    for k in (1, 2, 3, 4, 6, 8):
        angles = angle_set(k, (0.0, 90.0)) if k > 1 else np.array([45.0])
        coord = coordinated_rays(grid, angles, n)
        m = len(coord)
        c = [_tv(truth, coord, 0.01, s) for s in seeds]
        r = [_tv(truth, random_pair_rays(grid, m, seed=s), 0.01, s) for s in seeds]
        rows.append(
            {
                "angles": k,
                "m": m,
                "rate": m / grid.n_cells,
                "coordinated_nmse": float(np.median(c)),
                "random_nmse": float(np.median(r)),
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


def study_angles(out: Path, seed: int, quick: bool) -> dict:
    """S8/S9: fixed M spread over K angles, jump angles (0°, 90°) first vs angle sets avoiding them."""
    truth = t64_map() if not quick else t_column_map(32)
    n = truth.shape[0]
    grid = Grid(n, n)
    m_total = 8 * n
    rows = []
    ks = (1, 2, 4, 8, 16, 32) if not quick else (1, 2, 4, 8)
    for k in ks:
        n_t = max(1, m_total // k)
        with_jumps = angle_set(k, (0.0, 90.0)) if k > 1 else np.array([90.0])
        without = (uniform_angles(k) + 90.0 / max(k, 2) + 11.0) % 180.0
        rows.append(
            {
                "angles": k,
                "rays_per_angle": n_t,
                "m": n_t * k,
                "with_jumps_nmse": _tv(truth, coordinated_rays(grid, with_jumps, n_t), 0.01, seed),
                "without_jumps_nmse": _tv(truth, coordinated_rays(grid, without, n_t), 0.01, seed),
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


def study_perimeter(out: Path, seed: int, quick: bool) -> dict:
    """S10: room with an occluded column; coordinated 0/90/45/135 vs random unconstrained/constrained."""
    n = 64 if not quick else 32
    truth = occluded_column_map(n, wall_cells=1)
    grid = Grid(n, n)
    seeds = [seed, seed + 1, seed + 2] if not quick else [seed]
    side = n
    blocked = [
        (0.3 * side, 0.7 * side),
        (2.3 * side, 2.7 * side),
    ]  # parts of the bottom and top sides
    rows = []
    for label, angles in (
        ("0/90", [0.0, 90.0]),
        ("45/135", [45.0, 135.0]),
        ("0/90/45/135", [0.0, 90.0, 45.0, 135.0]),
    ):
        for per_angle in (n // 2, n, 2 * n):
            rays = coordinated_rays(grid, np.array(angles), per_angle)
            m = len(rays)
            rows.append(
                {
                    "pattern": label,
                    "m": m,
                    "rate": m / grid.n_cells,
                    "coordinated_nmse": float(
                        np.median([_tv(truth, rays, 0.01, s) for s in seeds])
                    ),
                    "random_nmse": float(
                        np.median(
                            [_tv(truth, random_pair_rays(grid, m, seed=s), 0.01, s) for s in seeds]
                        )
                    ),
                    "random_constrained_nmse": float(
                        np.median(
                            [
                                _tv(
                                    truth,
                                    random_pair_rays(grid, m, seed=s, blocked=blocked),
                                    0.01,
                                    s,
                                )
                                for s in seeds
                            ]
                        )
                    ),
                }
            )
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
            "coordinated_beats_random_at_top_rate": full["coordinated_nmse"] < full["random_nmse"],
            "random_beats_constrained_at_top_rate": full["random_nmse"]
            < full["random_constrained_nmse"],
        },
    }


def study_bcs_vs_tv(out: Path, seed: int, quick: bool) -> dict:
    """S11/S12: BCS (EM, exponential prior) vs TV, random and coordinated, noise-free and σ0 sweep.

    BCS runs with ζ̂ fitted on example maps and with ζ = 2 cells.
    """
    n = 32 if not quick else 16
    truth = blocked_column_map(n)
    grid = Grid(n, n)
    zeta = correlation_length_from_maps([truth, t_column_map(n), occluded_column_map(n)], 1.0, 3)
    rows = []
    iters = 150 if not quick else 40
    for rate in (0.05, 0.10, 0.15, 0.20) if not quick else (0.10, 0.20):
        m = int(rate * grid.n_cells)
        k = 4 if rate < 0.12 else 8
        for pattern in ("random", "coordinated"):
            rays = (
                random_pair_rays(grid, m, seed=seed)
                if pattern == "random"
                else coordinated_rays(grid, angle_set(k, (0.0, 90.0)), max(1, m // k))
            )
            g, psi, y, eps, _ = _simulate(truth, rays, 0.0, seed)
            tv = tv_reconstruct(psi, y, g.shape, eps=eps).alpha
            b = bcs_reconstruct(psi, y, g, zeta_m=zeta, sigma0_init=0.0, max_iter=iters).alpha
            b2 = bcs_reconstruct(psi, y, g, zeta_m=2.0, sigma0_init=0.0, max_iter=iters).alpha
            rows.append(
                {
                    "sigma0": 0.0,
                    "rate": len(rays) / grid.n_cells,
                    "pattern": pattern,
                    "tv_nmse": nmse(tv, truth.ravel()),
                    "bcs_nmse": nmse(b, truth.ravel()),
                    "bcs_zeta_2_cells_nmse": nmse(b2, truth.ravel()),
                }
            )
    m = int(0.15 * grid.n_cells)
    for sigma0 in (0.05, 0.1, 0.2, 0.4) if not quick else (0.1, 0.4):
        for pattern in ("random", "coordinated"):
            rays = (
                random_pair_rays(grid, m, seed=seed)
                if pattern == "random"
                else coordinated_rays(grid, angle_set(8, (0.0, 90.0)), m // 8)
            )
            g, psi, y, eps, _ = _simulate(truth, rays, 0.0, seed + 7, sigma_abs=sigma0)
            tv = tv_reconstruct(psi, y, g.shape, eps=eps).alpha
            b = bcs_reconstruct(psi, y, g, zeta_m=zeta, sigma0_init=sigma0, max_iter=iters).alpha
            b2 = bcs_reconstruct(psi, y, g, zeta_m=2.0, sigma0_init=sigma0, max_iter=iters).alpha
            rows.append(
                {
                    "sigma0": sigma0,
                    "rate": len(rays) / grid.n_cells,
                    "pattern": pattern,
                    "tv_nmse": nmse(tv, truth.ravel()),
                    "bcs_nmse": nmse(b, truth.ravel()),
                    "bcs_zeta_2_cells_nmse": nmse(b2, truth.ravel()),
                }
            )
    free = [r for r in rows if r["sigma0"] == 0.0]
    series = {}
    for pattern in ("random", "coordinated"):
        sel = [r for r in free if r["pattern"] == pattern]
        series[f"TV {pattern}"] = ([r["rate"] for r in sel], [r["tv_nmse"] for r in sel])
        series[f"BCS {pattern}"] = ([r["rate"] for r in sel], [r["bcs_nmse"] for r in sel])
    _plot_lines(out / "bcs_vs_tv.png", "blocked column, noise-free", "sampling rate M/N", series)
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
                        for c, r in zip([x for x in free if x["pattern"] == "coordinated"], rnd)
                    ]
                )
            ),
        },
    }


def study_laser(out: Path, seed: int, quick: bool) -> dict:
    """S13: laser map (seen from outside and inside) plus random rays; integrated TV/BCS vs wireless-only."""
    n = 32 if not quick else 24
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
    sets = laser_view_sets(truth, grid, view, r_max_m=2.0 * n)
    rows, maps = (
        [],
        [
            (truth, "truth"),
            (
                sets.free.reshape(n, n) * -1.0 + sets.occupied.reshape(n, n),
                "laser: free / occupied",
            ),
        ],
    )
    for frac in (0.03, 0.06):
        m = int(frac * grid.n_cells)
        g, psi, y, eps, sigma = _simulate(
            truth, random_pair_rays(grid, m, seed=seed), 0.01, seed + 1
        )
        alone = tv_reconstruct(psi, y, g.shape, eps=eps).alpha
        itv = integrated_tv(psi, y, g, sets, eps=eps, alpha_th=0.5)
        ibcs = integrated_bcs(
            psi, y, g, sets, zeta_m=2.0, sigma0_init=max(sigma, 1e-3), alpha_th=0.5, max_iter=60
        )
        rows.append(
            {
                "m": m,
                "rate": frac,
                "rate_m_over_nu": m / max(sets.n_unknown, 1),
                "wireless_only_tv_nmse": nmse(alone, truth.ravel()),
                "integrated_tv_nmse": nmse(itv.alpha, truth.ravel()),
                "integrated_bcs_nmse": nmse(ibcs.alpha, truth.ravel()),
                "integrated_tv_binary_error": binary_error(itv.binary.reshape(n, n), truth > 0),
                "integrated_bcs_binary_error": binary_error(ibcs.binary.reshape(n, n), truth > 0),
            }
        )
        if frac == 0.06:
            maps += [
                (alone.reshape(n, n), "wireless-only TV"),
                (itv.alpha.reshape(n, n), "laser + TV"),
                (ibcs.alpha.reshape(n, n), "laser + BCS"),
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


def study_adaptive(out: Path, seed: int, quick: bool) -> dict:
    """S14: 3 % random start extended by +15 % with random, ad hoc (TV, BCS) and variance (BCS) rules."""
    n = 24 if not quick else 16
    truth = t_column_map(n)
    grid = Grid(n, n)
    pos, sides = perimeter_points(grid, 4 * n)
    cands = candidate_pairs(pos, sides, grid)
    start_m = max(4, int(0.03 * grid.n_cells))
    add = int(0.15 * grid.n_cells)
    seeds = [seed, seed + 1] if not quick else [seed]
    series: dict[str, tuple[list[float], list[float]]] = {}
    rows = []
    for rule, est in (
        ("random", "tv"),
        ("adhoc", "tv"),
        ("random", "bcs"),
        ("adhoc", "bcs"),
        ("variance", "bcs"),
    ):
        finals = []
        for s in seeds:
            start = np.random.default_rng(s).choice(len(cands), start_m, replace=False)
            run = adaptive_run(
                grid,
                cands,
                start,
                add,
                simulated_measure(cands, truth, 0.0, s),
                rule=rule,
                estimator=est,
                sigma0_db=1e-3,
                zeta_m=2.0,
                truth=truth,
                seed=s,
                batch=max(1, add // 8),
                estimator_opts={"max_iter": 40} if est == "bcs" else {},
            )
            finals.append(run.history[-1]["nmse"])
            if s == seeds[0]:
                series[f"{rule} ({est})"] = (
                    [h["measurements"] / grid.n_cells for h in run.history],
                    [h["nmse"] for h in run.history],
                )
        rows.append(
            {
                "rule": rule,
                "estimator": est,
                "start_nmse": series[f"{rule} ({est})"][1][0],
                "final_nmse_median": float(np.median(finals)),
            }
        )
    _plot_lines(
        out / "adaptive.png", "T column: adaptive extension from 3 %", "sampling rate M/N", series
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


def study_fourier(out: Path, seed: int, quick: bool) -> dict:
    """S3/S5: TV from ideal Fourier samples by angle count, and non-ideal Fourier vs coordinated space."""
    n = 64 if not quick else 32
    truth = t64_map() if not quick else t_column_map(32)
    grid = Grid(n, n)
    rows = []
    for k in (2, 4, 8, 12) if not quick else (4, 8):
        op = FourierSampling(n, radial_frequencies(n, uniform_angles(k)))
        y = op.matvec(truth.ravel())
        eps = 1e-3 * np.linalg.norm(y)
        tv = tv_reconstruct(op, y, grid.shape, eps=eps, max_iter=3000).alpha
        rows.append(
            {
                "angles": k,
                "rate": op.n_frequencies / grid.n_cells,
                "ideal_tv_nmse": nmse(tv, truth.ravel()),
            }
        )
        rays = coordinated_rays(grid, uniform_angles(k), int(np.ceil(np.sqrt(2) * n)))
        g, psi, ys, eps_s, _ = _simulate(truth, rays, 0.0, seed)
        space = tv_reconstruct(psi, ys, g.shape, eps=max(eps_s, 1e-3 * np.linalg.norm(ys))).alpha
        fop, data = nonideal_samples(ys, rays.offset_m, rays.theta_deg, grid)
        nonideal = tv_reconstruct(
            fop, data, grid.shape, eps=0.05 * np.linalg.norm(data), max_iter=3000
        ).alpha
        rows[-1].update(
            {
                "coordinated_space_tv_nmse": nmse(space, truth.ravel()),
                "nonideal_fourier_tv_nmse": nmse(nonideal, truth.ravel()),
                "coordinated_rate": len(rays) / grid.n_cells,
            }
        )
    _plot_lines(
        out / "fourier.png",
        "T column: Fourier slice sampling",
        "angles K",
        {
            "ideal Fourier, TV": ([r["angles"] for r in rows], [r["ideal_tv_nmse"] for r in rows]),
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
                        r["nonideal_fourier_tv_nmse"] / max(r["coordinated_space_tv_nmse"], 1e-12)
                        for r in rows
                    ]
                )
                < 3.0
            ),
        },
    }


STUDIES: dict[str, Callable[[Path, int, bool], dict]] = {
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


def _jsonable(value: object) -> object:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    return value


def run_study(name: str, out_dir: str | Path, *, seed: int = 0, quick: bool = False) -> dict:
    """Run one study; write NAME.json (seed, parameters, rows, findings, time) and NAME.png."""
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}: choose one of {', '.join(STUDIES)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    table = STUDIES[name](out, seed, quick)
    table = {
        "study": name,
        "description": (STUDIES[name].__doc__ or "").strip(),
        "seed": seed,
        "quick": quick,
        **table,
        "elapsed_s": time.perf_counter() - t0,
    }
    table = _jsonable(table)  # type: ignore[assignment]
    (out / f"{name}.json").write_text(json.dumps(table, indent=2))
    return table
