"""Mapping benchmarks: Ψ build, PDHG TV against CVXPY (Clarabel), BCS; prints a table, writes JSON.

Targets (reported, never asserted): Ψ for 100,000 rays on 256×256 < 5 s; TV on 64×64 with 600 rays
< 0.5 s; TV on 128×128 with 2,400 rays < 2 s. Medians over repeats; seed 0; random perimeter rays,
T-shaped map, 1 % noise, ε = σ·√M.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from daq.mapping.bcs import bcs_reconstruct
from daq.mapping.geometry import random_pair_rays, t_column_map
from daq.mapping.grid import Grid
from daq.mapping.metrics import nmse
from daq.mapping.operators import difference_operator
from daq.mapping.raymodel import ray_matrix
from daq.mapping.tv import tv_reconstruct

RESULTS = Path(__file__).parent / "results" / "mapping.json"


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


def bench_psi(n: int, m: int, repeats: int) -> dict:
    grid = Grid(n, n)
    rays = random_pair_rays(grid, m, seed=0)
    t, psi = timed(lambda: ray_matrix(rays.tx_xy_m, rays.rx_xy_m, grid), repeats, "psi")
    return {
        "case": f"psi {n}x{n}, {m} rays",
        "median_s": t,
        "cpu_s": CPU["psi"],
        "nnz": int(psi.nnz),
        "mbytes": (psi.data.nbytes + psi.indices.nbytes + psi.indptr.nbytes) / 1e6,
    }  # type: ignore[union-attr]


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="skip the 128×128 CVXPY and BCS cases")
    args = parser.parse_args()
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
    targets = {
        "psi 256x256, 100000 rays": 5.0,
        "tv 64x64, 600 rays": 0.5,
        "tv 128x128, 2400 rays": 2.0,
    }
    print(f"{'case':45s} {'median s':>9s} {'cpu s':>8s} {'target s':>9s}  notes")
    for r in rows:
        target = targets.get(r["case"])
        notes = ", ".join(
            f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
            for k, v in r.items()
            if k not in ("case", "median_s", "cpu_s")
        )
        print(
            f"{r['case']:45s} {r['median_s']:9.3f} {r['cpu_s']:8.3f} {'' if target is None else f'{target:9.1f}':>9s}  {notes}"
        )
        if target is not None:
            r["target_s"] = target
            r["meets_target"] = r["median_s"] < target
            r["meets_target_cpu"] = r["cpu_s"] < target
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"load average during the run: {load:.1f} on {os.cpu_count()} CPUs (cpu_s is this process's CPU time)"
    )
    RESULTS.write_text(
        json.dumps(
            {
                "machine": platform.processor() or platform.machine(),
                "cpus": os.cpu_count(),
                "load_average": load,
                "python": platform.python_version(),
                "rows": rows,
            },
            indent=2,
        )
    )
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
