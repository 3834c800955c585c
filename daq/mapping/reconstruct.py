"""One interface from a measurement table to an obstacle map: `reconstruct(table, grid, method, ...)`.

Steps: average repeated samples per pose pair, build Ψ (exact in-grid lengths, m), remove path loss
(given, or fitted on line-of-sight links) to get ỹ (dB), choose ε = κ·σ0·√(Σ 1/n_m), and solve.
The result holds α (dB/m), a binary map (−1 where the cell is not estimated), the variance map
where the method has one, the coverage map Ψᵀ1 and an `info` dict; it saves as NPZ plus JSON.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import scipy.sparse as sp

from daq.mapping.bcs import bcs_reconstruct
from daq.mapping.fourier import nonideal_samples
from daq.mapping.greedy import greedy_reconstruct
from daq.mapping.grid import Grid
from daq.mapping.metrics import binary_map, display_map, sampling_rate
from daq.mapping.occupancy import IndexSets
from daq.mapping.pathloss_removal import (
    Links,
    PathLoss,
    attenuation_db,
    fit_pathloss,
    links_from_table,
)
from daq.mapping.quality import convergence_warnings, quality_indicators
from daq.mapping.raymodel import ray_matrix
from daq.mapping.tikhonov import tikhonov_discrepancy
from daq.mapping.tv import tv_reconstruct
from daq.mapping.wavelet import bp_eps

METHODS = ("tv", "tv-iso", "bcs", "wavelet", "space-bp", "omp", "romp", "fourier", "tikhonov")
LASER_METHODS = ("tv", "tv-iso", "bcs", "wavelet", "space-bp")


@dataclass
class MapResult:
    """A reconstructed map on `grid`: α in dB/m (ny × nx), binary (int8), variance, coverage (m)."""

    alpha_db_per_m: np.ndarray
    binary: np.ndarray
    grid: Grid
    coverage_m: np.ndarray
    variance: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    def display(self, threshold_db: float = 10.0) -> np.ndarray:
        """α with values more than `threshold_db` below the maximum (and negatives) zeroed."""
        return display_map(self.alpha_db_per_m, threshold_db)

    def save(self, path: str | Path) -> Path:
        """Write `path` (.npz: alpha, binary, variance if any, coverage_m, grid) and `path`.json (info)."""
        path = Path(path)
        arrays: dict[str, np.ndarray] = {
            "alpha": self.alpha_db_per_m,
            "alpha_db_per_m": self.alpha_db_per_m,
            "binary": self.binary,
            "coverage_m": self.coverage_m,
            "resolution_m": np.array(self.grid.cell_m),
            "origin_xy_m": np.array(self.grid.origin_m),
        }
        if self.variance is not None:
            arrays["variance"] = self.variance
        np.savez_compressed(path, allow_pickle=True, **arrays)
        sidecar = path.with_suffix(".json")
        sidecar.write_text(
            json.dumps({"grid": self.grid.to_dict(), "info": _jsonable(self.info)}, indent=2)
        )
        return path


def load_map_result(path: str | Path) -> MapResult:
    """Read a result written by `MapResult.save` (the JSON sidecar is optional)."""
    path = Path(path)
    with np.load(path) as data:
        alpha = data["alpha"]
        res = float(data["resolution_m"]) if "resolution_m" in data else 1.0
        ox, oy = data["origin_xy_m"].tolist() if "origin_xy_m" in data else (0.0, 0.0)
        grid = Grid(alpha.shape[1], alpha.shape[0], res, (ox, oy))
        variance = data["variance"] if "variance" in data else None
        coverage = data["coverage_m"] if "coverage_m" in data else np.zeros_like(alpha)
        binary = data["binary"]
    sidecar = path.with_suffix(".json")
    info = json.loads(sidecar.read_text())["info"] if sidecar.exists() else {}
    return MapResult(alpha, binary, grid, coverage, variance, info)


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


@dataclass
class Problem:
    """ỹ = Ψα + w ready for a solver: Ψ (CSR, m), ỹ (dB), per-row noise σ (dB), ε, and provenance."""

    psi: sp.csr_matrix
    y_db: np.ndarray
    sigma_rows_db: np.ndarray
    eps: float
    links: Links
    pathloss: PathLoss
    sigma0_db: float
    rows: np.ndarray  # link index of each row
    info: dict = field(default_factory=dict)


def prepare(
    table: pd.DataFrame,
    grid: Grid,
    *,
    pathloss: PathLoss | tuple[float, float] | None = None,
    eta: float | None = None,
    sigma0_db: float | None = None,
    kappa: float = 1.0,
    known_free: np.ndarray | None = None,
    source: str = "<table>",
) -> Problem:
    """Measurement table → Ψ, ỹ and ε. Line-of-sight links for the path-loss fit: the `los` column,
    links that miss the grid, or links crossing only laser-known free cells (`known_free`)."""
    links = links_from_table(table, source=source)
    psi_all = ray_matrix(links.tx_xy_m, links.rx_xy_m, grid)
    in_grid = np.diff(psi_all.indptr) > 0
    if known_free is not None:
        kf = np.asarray(known_free, dtype=bool).ravel()
        crosses_unfree = np.asarray(psi_all[:, ~kf].sum(axis=1)).ravel() > 0
    else:
        crosses_unfree = in_grid
    los = links.los | ~crosses_unfree
    info: dict = {
        "links": len(links),
        "samples_lost": links.dropped_lost,
        "los_links": int(los.sum()),
    }
    if pathloss is None:
        if los.sum() < (1 if eta is not None else 3):
            raise ValueError(
                f"{source}: cannot remove path loss: only {int(los.sum())} line-of-sight link(s) "
                "(rows with los=True, links missing the grid, or crossing only laser-free cells); "
                "give the path-loss parameters (--pathloss BETA_DBM ETA) or add line-of-sight links; "
                "a grid larger than the structure's box turns rays that miss it into line-of-sight links"
            )
        pl = fit_pathloss(
            links.distance_m[los],
            links.rssi_dbm[los],
            weights=links.count[los],
            std_db=links.std_db[los],
            eta=eta,
        )
        info["pathloss_source"] = "fit on line-of-sight links" + (
            " (η given)" if eta is not None else ""
        )
    elif isinstance(pathloss, PathLoss):
        pl = pathloss
        info["pathloss_source"] = "given"
    else:
        pl = PathLoss(float(pathloss[0]), float(pathloss[1]))
        info["pathloss_source"] = "given"
    if sigma0_db is None:
        if pl.sigma_db is not None and (
            pl.n_links >= 3
            or (eta is not None and pl.n_links >= 1 and np.any(links.count[los] > 1))
        ):
            sigma0_db = pl.sigma_db
            info["sigma0_source"] = "line-of-sight fit residuals"
        elif np.any(links.count > 1):
            sigma0_db = float(np.sqrt(np.mean(links.std_db[links.count > 1] ** 2)))
            info["sigma0_source"] = "spread of repeated samples"
        else:
            raise ValueError(
                f"{source}: the noise level σ0 is unknown (no line-of-sight fit, no repeated samples): "
                "give it (--sigma-db)"
            )
    rows = np.flatnonzero(in_grid)
    if rows.size == 0:
        raise ValueError(
            f"{source}: no link crosses the grid {grid.to_dict()}: check --origin/--cell-m/--grid"
        )
    y = attenuation_db(links, pl)[rows]
    sigma_rows = float(sigma0_db) / np.sqrt(links.count[rows])
    eps = float(kappa * np.sqrt(np.sum(sigma_rows**2)))
    info.update(
        {
            "beta_dbm": pl.beta_dbm,
            "eta": pl.eta,
            "sigma0_db": float(sigma0_db),
            "rows": int(rows.size),
            "eps": eps,
            "kappa": kappa,
            "sampling_rate": sampling_rate(rows.size, grid.n_cells),
        }
    )
    return Problem(
        sp.csr_matrix(psi_all[rows]), y, sigma_rows, eps, links, pl, float(sigma0_db), rows, info
    )


def _sweep_geometry(tx: np.ndarray, rx: np.ndarray, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    """θ (deg, [0, 180), rounded to 0.1°) and offset t (m) of each ray, from its geometry."""
    d = rx - tx
    theta = np.rad2deg(np.arctan2(-d[:, 0], d[:, 1])) % 180.0
    theta = np.round(theta, 1) % 180.0
    c, s = np.cos(np.deg2rad(theta)), np.sin(np.deg2rad(theta))
    centre = np.array(grid.centre_m)
    t = (tx[:, 0] - centre[0]) * c + (tx[:, 1] - centre[1]) * s
    return theta, t


def solve(
    problem: Problem,
    grid: Grid,
    method: str = "tv",
    *,
    known_free: np.ndarray | None = None,
    known_occupied: np.ndarray | None = None,
    alpha_th: float | None = None,
    seed: int = 0,
    min_rays: int = 3,
    **opts: Any,
) -> MapResult:
    """Solve a prepared problem with one method; see `reconstruct` for the methods and options."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}: choose one of {', '.join(METHODS)}")
    if known_free is not None and method not in LASER_METHODS:
        raise ValueError(
            f"method {method!r} does not take a laser map: use one of {', '.join(LASER_METHODS)}"
        )
    psi, y, eps = problem.psi, problem.y_db, problem.eps
    shape = grid.shape
    variance = None
    not_estimated = np.zeros(grid.n_cells, dtype=bool)
    if method in ("tv", "tv-iso"):
        res = tv_reconstruct(
            psi,
            y,
            shape,
            eps=eps,
            isotropic=method == "tv-iso",
            known_free=known_free,
            seed=seed,
            **opts,
        )
        alpha, info = res.alpha, res.info
    elif method == "wavelet" or method == "space-bp":
        res = bp_eps(
            psi,
            y,
            shape,
            eps,
            domain="haar" if method == "wavelet" else "space",
            known_free=known_free,
            seed=seed,
            **opts,
        )
        alpha, info = res.alpha, res.info
    elif method == "bcs":
        unknown = None if known_free is None else ~np.asarray(known_free, dtype=bool).ravel()
        zeta = opts.pop("zeta_m", None)
        bres = bcs_reconstruct(
            psi,
            y,
            grid,
            zeta_m=None if zeta is None else float(zeta),
            sigma0_init=problem.sigma0_db,
            unknown=unknown,
            prior=str(opts.pop("prior", "scalar")),
            **opts,
        )
        alpha, info, variance = bres.alpha, bres.info, bres.variance
    elif method in ("omp", "romp"):
        domain = str(opts.pop("domain", "haar"))
        res = greedy_reconstruct(
            psi, y, shape, method=method, domain=domain, sigma0=problem.sigma0_db, **opts
        )
        alpha, info = res.alpha, res.info
    elif method == "tikhonov":
        res = tikhonov_discrepancy(psi, y, shape, eps)
        alpha, info = res.alpha, res.info
    else:  # fourier
        if grid.nx != grid.ny:
            raise ValueError(
                f"method 'fourier' needs a square grid, got --grid {grid.nx} {grid.ny}"
            )
        tx, rx = problem.links.tx_xy_m[problem.rows], problem.links.rx_xy_m[problem.rows]
        theta, offset = _sweep_geometry(tx, rx, grid)
        op, data = nonideal_samples(y, offset, theta, grid)
        n_t = np.array([np.sum(theta == a) for a in theta])
        sigma_sample = float(np.sqrt(np.mean(problem.sigma_rows_db**2 * n_t))) / (
            grid.nx * grid.cell_m
        )
        f_eps = float(problem.info["kappa"]) * sigma_sample * np.sqrt(data.size)
        res = tv_reconstruct(op, data, shape, eps=f_eps, seed=seed, **opts)
        alpha, info = res.alpha, res.info
        info.update(
            {
                "method": "fourier-tv",
                "angles": int(np.unique(theta).size),
                "frequencies": op.n_frequencies,
            }
        )
    alpha_img = grid.to_image(np.asarray(alpha, dtype=float))
    coverage = grid.to_image(np.asarray(psi.sum(axis=0)).ravel())
    th = alpha_th if alpha_th is not None else 0.5 * max(float(np.max(alpha_img)), 0.0)
    binary = binary_map(alpha_img, th) if th > 0 else np.zeros(shape, dtype=np.int8)
    not_estimated |= coverage.ravel() == 0
    if known_free is not None:
        kf = np.asarray(known_free, dtype=bool).ravel()
        binary.ravel()[kf] = 0
        not_estimated &= ~kf
    if known_occupied is not None:
        ko = np.asarray(known_occupied, dtype=bool).ravel()
        binary.ravel()[ko] = 1
        not_estimated &= ~ko
    binary.ravel()[not_estimated] = -1
    full_info = dict(problem.info)
    full_info.update(_jsonable(info))
    full_info.update(
        {"method": method, "solver": info.get("method", method), "alpha_th": th, "seed": seed}
    )
    estimated = None if known_free is None else ~np.asarray(known_free, dtype=bool).ravel()
    full_info["quality"] = quality_indicators(
        psi, y, np.asarray(alpha, float), eps, min_rays=min_rays, estimated=estimated
    )
    full_info["warnings"] = convergence_warnings(method, _jsonable(info))
    var_img = grid.to_image(variance) if variance is not None else None
    return MapResult(alpha_img, binary, grid, coverage, var_img, full_info)


def reconstruct(
    table: pd.DataFrame,
    grid: Grid,
    method: str = "tv",
    *,
    pathloss: PathLoss | tuple[float, float] | None = None,
    eta: float | None = None,
    sigma0_db: float | None = None,
    kappa: float = 1.0,
    laser: IndexSets | None = None,
    alpha_th: float | None = None,
    seed: int = 0,
    source: str = "<table>",
    min_rays: int = 3,
    **opts: Any,
) -> MapResult:
    """Reconstruct the decay map α (dB/m) on `grid` from a measurement table.

    `method`: tv (anisotropic TV-ε, default), tv-iso, bcs (posterior mean and variance), wavelet
    (Haar BP-ε), space-bp, omp, romp (Haar domain unless domain="space"), fourier (sweeps through
    the slice theorem, square grids), tikhonov. `pathloss` = (β dBm, η) or fitted on line-of-sight
    links (β alone when `eta` is given); `laser` = `daq.mapping.occupancy.IndexSets` on the same grid (free cells fixed at 0,
    occupied cells estimated, unknown cells reconstructed). `alpha_th` (dB/m) defaults to half the
    maximum estimate.
    """
    known_free = known_occ = None
    if laser is not None:
        known_free = np.asarray(laser.free).ravel()
        known_occ = np.asarray(laser.occupied).ravel()
        if known_free.size != grid.n_cells:
            raise ValueError(f"laser map has {known_free.size} cells, the grid has {grid.n_cells}")
    problem = prepare(
        table,
        grid,
        pathloss=pathloss,
        eta=eta,
        sigma0_db=sigma0_db,
        kappa=kappa,
        known_free=known_free,
        source=source,
    )
    return solve(
        problem,
        grid,
        method,
        known_free=known_free,
        known_occupied=known_occ,
        alpha_th=alpha_th,
        seed=seed,
        min_rays=min_rays,
        **opts,
    )
