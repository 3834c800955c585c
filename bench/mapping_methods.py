"""Benchmark: do BCS, ROMP/OMP and certified TV earn their place? Prints goals, writes JSON.

1. BCS (scalar prior, evidence): NMSE against the exponential-covariance estimate with oracle
   (δ, σ_α) on a grid, and against Tikhonov, on T64 and the reference T (64², 600 random rays,
   1 % noise) and on independent L-wall phantoms (32² cells of 0.125 m, 400 rays, 0.5 dB noise,
   path loss given). Goals: NMSE ≤ 1.05 × the oracle estimate; the 32² solve in ≤ 5 s.
2. Haar OMP and ROMP on the same T maps: NMSE against the all-zero map (1).
3. TV-ε against CVXPY/Clarabel on 64² (600 rays) and 128² (2,400 rays): the certified stop
   (relative gap ≤ 0.1 %, residual ≤ ε) and the time PDHG needs to reach, at a point inside the
   noise ball, an objective within 0.1 % of CVXPY's. Goal: ≥ 10× less time than CVXPY there.

Each result is verified (convergence, residual ≤ ε, objective agreement) and the run exits 1 if a
check fails (2 with --check when a goal is missed). Prints goal, measured, ratio, wall and CPU
time (medians of --repeats runs for our solvers; CVXPY once) and the load average; writes
bench/results/mapping_methods.json.

Usage: python bench/mapping_methods.py [--quick] [--check] [--repeats 3]
"""

from __future__ import annotations

import sys

import numpy as np
from benchlib import Bench, arguments, timed

from daq.mapping.bcs import bcs_reconstruct
from daq.mapping.geometry import random_pair_rays, reference_t_map, t64_map
from daq.mapping.greedy import greedy_reconstruct
from daq.mapping.grid import Grid
from daq.mapping.metrics import nmse
from daq.mapping.operators import difference_operator
from daq.mapping.raymodel import ray_matrix
from daq.mapping.tikhonov import exp_covariance_estimate, tikhonov_discrepancy
from daq.mapping.tv import tv_reconstruct

GOAL_TV_SPEEDUP = 10.0
GOAL_BCS_RATIO = 1.05
GOAL_BCS_32_S = 5.0
BENCH: Bench | None = None


def check(ok: bool, what: str, detail: str = "") -> None:
    assert BENCH is not None
    BENCH.check(what, ok, detail)


def l_phantom(n: int, seed: int) -> np.ndarray:
    """L-shaped wall and a pillar, 6 dB/m, placed by `seed` (cells of the n×n map)."""
    rng = np.random.default_rng(seed)
    alpha = np.zeros((n, n))
    t = int(rng.integers(3, 5))
    r0, c0 = (int(v) for v in rng.integers(n // 8, n // 4, size=2))
    alpha[r0 : r0 + int(rng.integers(n // 2, 3 * n // 4)), c0 : c0 + t] = 6.0
    alpha[r0 : r0 + t, c0 : c0 + int(rng.integers(n // 2, 3 * n // 4))] = 6.0
    p = int(rng.integers(4, 7))
    pr, pc = (int(v) for v in rng.integers(n // 2, n - p - 1, size=2))
    alpha[pr : pr + p, pc : pc + p] = 6.0
    return alpha


def t_problem(truth: np.ndarray, m: int, seed: int = 0):  # type: ignore[no-untyped-def]
    grid = Grid(truth.shape[1], truth.shape[0])
    rays = random_pair_rays(grid, m, seed=seed)
    psi = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid)
    clean = psi @ truth.ravel()
    sigma = 0.01 * float(np.sqrt(np.mean(clean**2)))
    y = clean + sigma * np.random.default_rng(seed + 1).standard_normal(m)
    return grid, psi, y, sigma


def l_problem(seed: int):  # type: ignore[no-untyped-def]
    truth = l_phantom(32, seed)
    grid = Grid(32, 32, 0.125)
    rays = random_pair_rays(grid, 400, seed=seed)
    psi = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid)
    y = psi @ truth.ravel() + 0.5 * np.random.default_rng(seed + 1).standard_normal(400)
    return truth, grid, psi, y, 0.5


def oracle_exp_cov(psi, y, grid, truth, sigma0) -> float:  # type: ignore[no-untyped-def]
    return min(
        nmse(
            exp_covariance_estimate(
                psi,
                y,
                grid,
                sigma_alpha=f * truth.max(),
                delta_m=d * grid.cell_m,
                sigma0_db=sigma0,
            ).alpha,
            truth.ravel(),
        )
        for d in (1, 2, 4, 8, 16)
        for f in (0.3, 1.0)
    )


def bench_bcs(name: str, truth, grid, psi, y, sigma0, repeats: int = 1) -> dict:  # type: ignore[no-untyped-def]
    res, t = timed(
        lambda: bcs_reconstruct(psi, y, grid, sigma0_init=sigma0, prior="scalar"), repeats
    )
    wall, cpu = t.wall_s, t.cpu_s
    eps = sigma0 * np.sqrt(y.size)
    tik = nmse(tikhonov_discrepancy(psi, y, grid.shape, eps).alpha, truth.ravel())
    oracle = oracle_exp_cov(psi, y, grid, truth, sigma0)
    err = nmse(res.alpha, truth.ravel())
    check(res.converged, f"BCS converged on {name}")
    return {
        "case": f"bcs {name}",
        "nmse": err,
        "oracle_exp_cov_nmse": oracle,
        "tikhonov_nmse": tik,
        "goal_ratio_to_oracle": 1.05,
        "ratio_to_oracle": err / oracle,
        "meets_goal": err <= 1.05 * oracle,
        "converged": res.converged,
        "stopped": res.info["stopped"],
        "evaluations": res.iterations,
        "zeta_m": res.info["zeta_m"],
        "sigma0_est_db": res.sigma0_db,
        "wall_s": wall,
        "cpu_s": cpu,
    }


def bench_bcs_per_cell(name: str, truth, grid, psi, y, sigma0) -> dict:  # type: ignore[no-untyped-def]
    res, t = timed(
        lambda: bcs_reconstruct(
            psi, y, grid, zeta_m=2 * grid.cell_m, sigma0_init=sigma0, prior="per-cell", guard=False
        )
    )
    wall, cpu = t.wall_s, t.cpu_s
    return {
        "case": f"bcs per-cell EM (ζ = 2 cells) {name}",
        "nmse": nmse(res.alpha, truth.ravel()),
        "converged": res.converged,
        "iterations": res.iterations,
        "pruned_cells": res.info["pruned_cells"],
        "sigma0_est_db": res.sigma0_db,
        "wall_s": wall,
        "cpu_s": cpu,
    }


def bench_greedy(name: str, truth, grid, psi, y, sigma0) -> list[dict]:  # type: ignore[no-untyped-def]
    rows = []
    for method in ("omp", "romp"):
        res, t = timed(
            lambda method=method: greedy_reconstruct(
                psi, y, grid.shape, method=method, domain="haar", sigma0=sigma0
            )
        )
        wall, cpu = t.wall_s, t.cpu_s
        err = nmse(res.alpha, truth.ravel())
        check(err < 1.0, f"Haar {method} better than the all-zero map on {name}")
        rows.append(
            {
                "case": f"{method} haar {name}",
                "nmse": err,
                "atoms": res.info["atoms"],
                "converged": res.converged,
                "wall_s": wall,
                "cpu_s": cpu,
            }
        )
    return rows


def cvxpy_tv(psi, y, shape, eps):  # type: ignore[no-untyped-def]
    import cvxpy as cp

    d = difference_operator(shape)
    x = cp.Variable(shape[0] * shape[1])
    prob = cp.Problem(cp.Minimize(cp.norm1(d @ x)), [cp.norm(psi @ x - y, 2) <= eps, x >= 0])
    prob.solve(solver="CLARABEL")
    return float(np.abs(d @ x.value).sum()), np.asarray(x.value)


def bench_tv(name: str, truth, grid, psi, y, sigma, repeats: int) -> dict:  # type: ignore[no-untyped-def]
    eps = sigma * np.sqrt(y.size)
    (obj_ref, ref), t_cv = timed(lambda: cvxpy_tv(psi, y, grid.shape, eps))
    cv_wall, cv_cpu = t_cv.wall_s, t_cv.cpu_s
    cert, t_cert = timed(lambda: tv_reconstruct(psi, y, grid.shape, eps=eps), repeats)
    wall, cpu = t_cert.wall_s, t_cert.cpu_s
    check(cert.converged and cert.residual <= eps, f"TV certified and inside the ball on {name}")
    check(cert.info["dual_bound"] <= obj_ref * (1 + 1e-6), f"TV dual bound ≤ CVXPY optimum, {name}")

    def run(k: int):  # type: ignore[no-untyped-def]
        # gap_tol = 0 never certifies: k iterations, then the point is moved into the ball
        return tv_reconstruct(psi, y, grid.shape, eps=eps, max_iter=k, gap_tol=0.0)

    def within(r) -> bool:  # type: ignore[no-untyped-def]
        return r.residual <= eps and r.objective <= obj_ref * 1.001

    lo, hi = 0, 25
    while not within(run(hi)):
        lo, hi = hi, 2 * hi
    while hi - lo > 25:
        mid = 25 * ((lo + hi) // 50)
        if mid <= lo:
            break
        lo, hi = (lo, mid) if within(run(mid)) else (mid, hi)
    eq, t_eq = timed(lambda: run(hi), repeats)
    eq_wall, eq_cpu = t_eq.wall_s, t_eq.cpu_s
    check(within(eq), f"TV at equal objective inside the ball on {name}",
          f"objective/CVXPY {eq.objective / obj_ref:.5f}, residual/ε {eq.residual / eps:.6f}")
    return {
        "case": f"tv {name}",
        "cvxpy_wall_s": cv_wall,
        "cvxpy_cpu_s": cv_cpu,
        "certified_wall_s": wall,
        "certified_cpu_s": cpu,
        "certified_iterations": cert.iterations,
        "certified_relative_gap": cert.info["relative_gap"],
        "certified_objective_over_cvxpy": cert.objective / obj_ref,
        "certified_residual_over_eps": cert.residual / eps,
        "certified_nmse": nmse(cert.alpha, truth.ravel()),
        "equal_objective_iterations": hi,
        "equal_objective_wall_s": eq_wall,
        "equal_objective_cpu_s": eq_cpu,
        "equal_objective_over_cvxpy": eq.objective / obj_ref,
        "goal_speedup": 10.0,
        "speedup_at_equal_objective_cpu": cv_cpu / eq_cpu,
        "speedup_at_equal_objective_wall": cv_wall / eq_wall,
        "speedup_certified_cpu": cv_cpu / cpu,
        "meets_goal": cv_cpu / eq_cpu >= 10.0,
        "cvxpy_nmse": nmse(ref, truth.ravel()),
    }


def main() -> int:
    global BENCH
    args = arguments(__doc__.splitlines()[0], repeats={"type": int, "default": 3}).parse_args()
    bench = BENCH = Bench("mapping_methods", args)
    rows: list[dict] = []
    t_maps = {"T64/600": t64_map(), "reference T/600": reference_t_map()}
    for name, truth in t_maps.items():
        grid, psi, y, sigma = t_problem(truth, 600)
        rows.append(bench_bcs(name, truth, grid, psi, y, sigma))
        rows.extend(bench_greedy(name, truth, grid, psi, y, sigma))
    for seed in (1, 2, 3):
        truth, grid, psi, y, sigma0 = l_problem(seed)
        row = bench_bcs(f"L-wall 32² seed {seed}", truth, grid, psi, y, sigma0)
        row["goal_s"] = GOAL_BCS_32_S
        rows.append(row)
        if seed == 1 and not args.quick:
            rows.append(bench_bcs_per_cell(f"L-wall 32² seed {seed}", truth, grid, psi, y, sigma0))
    grid, psi, y, sigma = t_problem(t64_map(), 600)
    rows.append(bench_tv("64², 600 rays", t64_map(), grid, psi, y, sigma, args.repeats))
    if not args.quick:
        big = np.kron(t64_map(), np.ones((2, 2)))
        grid, psi, y, sigma = t_problem(big, 2400)
        rows.append(bench_tv("128², 2400 rays", big, grid, psi, y, sigma, args.repeats))
    for r in rows:
        items = ", ".join(
            f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
            for k, v in r.items()
            if k != "case"
        )
        print(f"  {r['case']}: {items}")
    for r in rows:
        if "ratio_to_oracle" in r:
            bench.goal(f"{r['case']}: NMSE / oracle exp-cov", r["ratio_to_oracle"], GOAL_BCS_RATIO,
                       "ratio", higher_is_better=False)
        if "goal_s" in r:
            bench.goal(f"{r['case']}: solve time", r["wall_s"], r["goal_s"], "s wall",
                       higher_is_better=False)
        if "speedup_at_equal_objective_cpu" in r:
            bench.goal(f"{r['case']}: vs CVXPY at equal objective",
                       r["speedup_at_equal_objective_cpu"], GOAL_TV_SPEEDUP, "x CPU",
                       higher_is_better=True, peer=f">= {GOAL_TV_SPEEDUP:g}x CVXPY")
    return bench.finish(rows=rows)


if __name__ == "__main__":
    sys.exit(main())
