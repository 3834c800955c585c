"""Mapping benchmarks: Ψ build, PDHG TV against CVXPY (Clarabel), BCS.

Goals (CPU time of this process, medians over repeats): Ψ for 100,000 rays on 256×256 <= 5 s;
TV on 64×64 with 600 rays and on 128×128 with 2,400 rays, stopped on its certificate (gap <=
0.1 %, inside the noise ball), >= 3x less CPU than CVXPY/Clarabel on the same problem (the
>= 10x at equal objective is bench/mapping_methods.py's). Seed 0; random perimeter rays,
T-shaped map, 1 % noise, ε = σ·√M.

Checks of the results: every Ψ equals, on 100 sampled rays not parallel to an axis, the
segment-in-cell lengths of an independent reference (each cell's rectangle clipped against the
segment, Liang–Barsky) to 1e-9 m; TV converges and meets the data constraint (‖Ψα − y‖ ≤ ε
(1 + 1e-3)); against CVXPY at the same problem, its objective is within 1 % of CVXPY's and its
NMSE within 10 % (+ 1e-3) of CVXPY's; without CVXPY (128×128 under --quick) and for BCS the
NMSE against the true map stays below a stated bound (TV 0.05, BCS 0.3). Writes
bench/results/mapping.json; exit 1 on a failed check, 2 with --check on a missed goal.

Usage: python bench/mapping.py [--repeats 3] [--quick] [--check]
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np
from benchlib import Bench, arguments

from daq.mapping.bcs import bcs_reconstruct
from daq.mapping.geometry import random_pair_rays, t_column_map
from daq.mapping.grid import Grid
from daq.mapping.metrics import nmse
from daq.mapping.operators import difference_operator
from daq.mapping.raymodel import ray_matrix
from daq.mapping.tv import tv_reconstruct

NMSE_BOUND = {"tv": 0.05, "bcs": 0.3}


CPU: dict[str, float] = {}


def timed(fn, repeats: int, key: str | None = None) -> tuple[float, object]:  # type: ignore[no-untyped-def]
    """Median wall time (s) and result; the median CPU time of this process goes to CPU[key]."""
    times, cpu, out = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    if key is not None:
        CPU[key] = statistics.median(cpu)
    return statistics.median(times), out


def problem(n: int, m: int, seed: int = 0):  # type: ignore[no-untyped-def]
    grid = Grid(n, n)
    truth = t_column_map(n)
    rays = random_pair_rays(grid, m, seed=seed)
    psi = ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid)
    clean = psi @ truth.ravel()
    sigma = 0.01 * float(np.sqrt(np.mean(clean**2)))
    y = clean + sigma * np.random.default_rng(seed + 1).standard_normal(m)
    return grid, truth, rays, psi, y, sigma * np.sqrt(m), sigma


def clipped_lengths(p0: np.ndarray, p1: np.ndarray, grid: Grid) -> np.ndarray:
    """Reference Ψ row: the length (m) of segment p0–p1 inside every cell (k = iy·nx + ix),
    each cell's rectangle clipped against the segment (Liang–Barsky)."""
    h = grid.cell_m
    x0, y0 = grid.origin_m
    ix, iy = np.meshgrid(np.arange(grid.nx), np.arange(grid.ny))
    lo_x, lo_y = (x0 + ix * h).ravel(), (y0 + iy * h).ravel()
    d = p1 - p0
    t_in, t_out = np.zeros(lo_x.size), np.ones(lo_x.size)
    for axis, lo in ((0, lo_x), (1, lo_y)):
        a, b = (lo - p0[axis]) / d[axis], (lo + h - p0[axis]) / d[axis]
        t_in = np.maximum(t_in, np.minimum(a, b))
        t_out = np.minimum(t_out, np.maximum(a, b))
    return np.maximum(t_out - t_in, 0.0) * float(np.hypot(*d))


def psi_error_m(psi: object, rays: object, grid: Grid, sample: int = 100) -> float:
    """Largest |Ψ − reference| (m) over `sample` rays not parallel to an axis (seeded)."""
    tx, rx = np.asarray(rays.tx_xy_m), np.asarray(rays.rx_xy_m)  # type: ignore[attr-defined]
    axis_parallel = np.any(np.abs(rx - tx) < 1e-9, axis=1)  # only these can run along a line
    pick = np.flatnonzero(~axis_parallel)
    pick = np.random.default_rng(7).choice(pick, size=min(sample, pick.size), replace=False)
    dense = psi[pick].toarray()  # type: ignore[index]
    return max(float(np.max(np.abs(dense[i] - clipped_lengths(tx[k], rx[k], grid))))
               for i, k in enumerate(pick))


def bench_psi(n: int, m: int, repeats: int) -> dict:
    grid = Grid(n, n)
    rays = random_pair_rays(grid, m, seed=0)
    t, psi = timed(lambda: ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid), repeats, "psi")
    return {
        "case": f"psi {n}x{n}, {m} rays",
        "median_s": t,
        "cpu_s": CPU["psi"],
        "nnz": int(psi.nnz),  # type: ignore[attr-defined]
        "mbytes": (psi.data.nbytes + psi.indices.nbytes + psi.indptr.nbytes) / 1e6,  # type: ignore[attr-defined]
        "max_error_vs_reference_m": psi_error_m(psi, rays, grid),
    }


def bench_tv(n: int, m: int, repeats: int, with_cvxpy: bool) -> dict:
    grid, truth, _, psi, y, eps, _ = problem(n, m)
    t, res = timed(lambda: tv_reconstruct(psi, y, grid.shape, eps=eps), repeats, "tv")
    row = {
        "case": f"tv {n}x{n}, {m} rays",
        "median_s": t,
        "cpu_s": CPU["tv"],
        "iterations": res.iterations,
        "converged": res.converged,  # type: ignore[union-attr]
        "nmse": nmse(res.alpha, truth.ravel()),
        "residual_over_eps": res.residual / eps,
    }  # type: ignore[union-attr]
    if with_cvxpy:
        import cvxpy as cp

        d = difference_operator(grid.shape)

        def solve() -> np.ndarray:
            x = cp.Variable(grid.n_cells)
            cp.Problem(
                cp.Minimize(cp.norm1(d @ x)), [cp.norm(psi @ x - y, 2) <= eps, x >= 0]
            ).solve(solver="CLARABEL")
            return np.asarray(x.value)

        tc, ref = timed(solve, 1, "cvxpy")
        obj_ref = float(np.abs(d @ ref).sum())
        row.update(
            {
                "cvxpy_s": tc,
                "cvxpy_cpu_s": CPU["cvxpy"],
                "speedup_vs_cvxpy": tc / t,
                "cpu_speedup_vs_cvxpy": CPU["cvxpy"] / CPU["tv"],
                "relative_difference_to_cvxpy": float(
                    np.linalg.norm(res.alpha - ref) / np.linalg.norm(ref)
                ),  # type: ignore[union-attr]
                "objective_ratio_to_cvxpy": float(res.objective / obj_ref),
                "cvxpy_nmse": nmse(ref, truth.ravel()),
            }
        )  # type: ignore[union-attr]
    return row


def bench_bcs(n: int, m: int, iterations: int) -> dict:
    grid, truth, _, psi, y, _, sigma = problem(n, m)
    t0, c0 = time.perf_counter(), time.process_time()
    res = bcs_reconstruct(
        psi, y, grid, zeta_m=2.0, sigma0_init=sigma, max_iter=iterations, tol=0.0, guard=False
    )
    total, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {
        "case": f"bcs {n}x{n}, {m} rays, {iterations} EM iterations",
        "median_s": total,
        "cpu_s": cpu,
        "per_iteration_s": total / max(res.iterations, 1),
        "form": res.info["form"],
        "dense_s": res.info["s_dense"],
        "nmse": nmse(res.alpha, truth.ravel()),
    }


GOALS = {"psi 256x256, 100000 rays": 5.0}
# TV stops on a certificate (primal-dual gap <= 0.1 %, inside the noise ball): its goal is against
# the solver a user would otherwise call on the same problem; the >= 10x at equal objective is
# bench/mapping_methods.py's
TV_GOAL_VS_CVXPY = 3.0


def main() -> int:
    args = arguments(__doc__, repeats={"type": int, "default": 3}).parse_args()
    bench = Bench("mapping", args)
    rows = [
        bench_psi(64, 600, args.repeats),
        bench_psi(64, 100_000, args.repeats),
        bench_psi(256, 10_000, args.repeats),
        bench_psi(256, 100_000, args.repeats),
        bench_tv(64, 600, args.repeats, with_cvxpy=True),
        bench_tv(128, 2400, args.repeats, with_cvxpy=not args.quick),
        bench_bcs(64, 600, 10),
    ]
    if not args.quick:
        rows.append(bench_bcs(128, 1200, 3))
    for r in rows:
        case = r["case"]
        if case.startswith("psi"):
            bench.check(f"{case}: equals the clipped-rectangle reference",
                        r["max_error_vs_reference_m"] <= 1e-9,
                        f"largest difference {r['max_error_vs_reference_m']:.2e} m")
        elif case.startswith("tv"):
            bench.check(f"{case}: converged within ε", bool(r["converged"])
                        and r["residual_over_eps"] <= 1.0 + 1e-3,
                        f"converged {r['converged']}, ‖Ψα − y‖/ε {r['residual_over_eps']:.4f}")
            if "cvxpy_nmse" in r:
                bench.check(f"{case}: objective within 1 % of CVXPY's",
                            r["objective_ratio_to_cvxpy"] <= 1.01,
                            f"ratio {r['objective_ratio_to_cvxpy']:.4f}")
                bound = 1.1 * r["cvxpy_nmse"] + 1e-3
                bench.check(f"{case}: NMSE {r['nmse']:.4g} within 10 % of CVXPY's "
                            f"{r['cvxpy_nmse']:.4g}", r["nmse"] <= bound)
            else:
                bench.check(f"{case}: NMSE {r['nmse']:.4g} <= {NMSE_BOUND['tv']}",
                            r["nmse"] <= NMSE_BOUND["tv"])
        else:
            bench.check(f"{case}: NMSE {r['nmse']:.4g} <= {NMSE_BOUND['bcs']}",
                        r["nmse"] <= NMSE_BOUND["bcs"])
        notes = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                          for k, v in r.items() if k not in ("case", "median_s", "cpu_s"))
        print(f"  {case}: {r['median_s']:.3f} s wall, {r['cpu_s']:.3f} s CPU; {notes}")
        if case in GOALS:
            bench.goal(case, r["cpu_s"], GOALS[case], "CPU s", higher_is_better=False)
            r["goal_cpu_s"] = GOALS[case]
        if case.startswith("tv") and "cpu_speedup_vs_cvxpy" in r:
            bench.goal(f"{case}: certified, vs CVXPY", r["cpu_speedup_vs_cvxpy"],
                       TV_GOAL_VS_CVXPY, "x CPU", higher_is_better=True,
                       peer=f">= {TV_GOAL_VS_CVXPY:g}x CVXPY")
    return bench.finish(rows=rows)


if __name__ == "__main__":
    sys.exit(main())
