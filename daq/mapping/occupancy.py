"""Laser occupancy grids with known poses (log-odds), ROS map_server maps (PGM + YAML), CARMEN logs.

Log-odds ϑ_k = ln(p/(1−p)), prior ½ (ϑ_0 = 0); per scan ϑ_k += l_inv(k) − ϑ_0 for the cells in the
scan's footprint (S. Thrun, W. Burgard, D. Fox, Probabilistic Robotics, ch. 9, Table 9.2). Inverse
sensor model, by the distance of the cell centre along the beam: before r − t_o/2 l_free =
ln(0.4/0.6); within ±t_o/2 of the end point l_occ = ln(0.7/0.3) if r < r_max; nothing beyond. Beams are traced with the same
Siddon tracer and grid as Ψ. Index sets: I_f (ϑ ≤ −ϑ_th), I_o (ϑ ≥ ϑ_th), I_u (the rest).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from daq.mapping.grid import Grid
from daq.mapping.raymodel import ray_matrix

L_FREE = float(np.log(0.4 / 0.6))
L_OCC = float(np.log(0.7 / 0.3))
THETA_TH = float(np.log(3.0))


@dataclass
class IndexSets:
    """Laser knowledge per cell (bool vectors of length n_cells, partitioning the cells)."""

    free: np.ndarray
    occupied: np.ndarray
    unknown: np.ndarray

    @property
    def n_unknown(self) -> int:
        return int(self.unknown.sum())


@dataclass
class OccupancyGrid:
    """Log-odds occupancy on `grid` (vector order k = iy·nx + ix)."""

    grid: Grid
    log_odds: np.ndarray = field(default_factory=lambda: np.zeros(0))
    clamp: tuple[float, float] | None = (-2.0, 3.5)

    def __post_init__(self) -> None:
        if self.log_odds.size == 0:
            self.log_odds = np.zeros(self.grid.n_cells)

    def inverse_sensor(
        self,
        pose_xy_m: np.ndarray,
        heading_rad: float,
        ranges_m: np.ndarray,
        angles_rad: np.ndarray,
        *,
        r_max_m: float,
        t_o_m: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(cells, l_inv) of one scan: each footprint cell once (occupied wins over free).

        A crossed cell whose centre lies nearer than r − t_o/2 is free; one whose centre is within
        ±t_o/2 of the end point is occupied (only if r < r_max); the end-point cell is occupied.
        """
        t_o = self.grid.cell_m if t_o_m is None else float(t_o_m)
        r = np.asarray(ranges_m, dtype=float)
        ang = heading_rad + np.asarray(angles_rad, dtype=float)
        valid = np.isfinite(r) & (r > 0)
        r, ang = r[valid], ang[valid]
        hit = r < r_max_m
        reach = np.where(hit, r + t_o / 2.0, r_max_m)
        u = np.column_stack([np.cos(ang), np.sin(ang)])
        pose = np.asarray(pose_xy_m, float)
        p0 = np.broadcast_to(pose, u.shape)
        traced = ray_matrix(p0, p0 + reach[:, None] * u, self.grid)
        beam = np.repeat(np.arange(r.size), np.diff(traced.indptr))
        cells = traced.indices.astype(np.int64)
        centre_dist = np.linalg.norm(self.grid.cell_centres_m()[cells] - pose, axis=1)
        free_mask = np.where(hit[beam], centre_dist < r[beam] - t_o / 2.0, centre_dist <= r_max_m)
        occ_mask = hit[beam] & (np.abs(centre_dist - r[beam]) <= t_o / 2.0)
        occ_cells = np.unique(cells[occ_mask])
        if hit.any():
            ends = self.grid.cell_of(pose + r[hit][:, None] * u[hit])
            occ_cells = np.union1d(occ_cells, ends[ends >= 0])
        free_cells = np.setdiff1d(np.unique(cells[free_mask]), occ_cells)
        out_cells = np.concatenate([free_cells, occ_cells]).astype(np.int64)
        values = np.concatenate([np.full(free_cells.size, L_FREE), np.full(occ_cells.size, L_OCC)])
        return out_cells, values

    def update(
        self,
        pose_xy_m: np.ndarray,
        heading_rad: float,
        ranges_m: np.ndarray,
        angles_rad: np.ndarray,
        *,
        r_max_m: float,
        t_o_m: float | None = None,
    ) -> None:
        """ϑ ← ϑ + l_inv − ϑ_0 on the scan footprint; cells outside it are unchanged."""
        cells, values = self.inverse_sensor(
            pose_xy_m, heading_rad, ranges_m, angles_rad, r_max_m=r_max_m, t_o_m=t_o_m
        )
        self.log_odds[cells] += values
        if self.clamp is not None:
            self.log_odds[cells] = np.clip(self.log_odds[cells], *self.clamp)

    def probability(self) -> np.ndarray:
        """p(x_k = 1) = 1/(1 + e^{−ϑ_k})."""
        return 1.0 / (1.0 + np.exp(-self.log_odds))

    def index_sets(
        self, theta_th: float = THETA_TH, theta_th_free: float | None = None
    ) -> IndexSets:
        return index_sets(self.log_odds, theta_th, theta_th_free)


def index_sets(
    log_odds: np.ndarray, theta_th: float = THETA_TH, theta_th_free: float | None = None
) -> IndexSets:
    """I_f = {ϑ ≤ −ϑ_th,f}, I_o = {ϑ ≥ ϑ_th}, I_u = the rest (a partition)."""
    lo = np.asarray(log_odds, dtype=float).ravel()
    th_free = theta_th if theta_th_free is None else theta_th_free
    free = lo <= -th_free
    occ = (lo >= theta_th) & ~free
    return IndexSets(free, occ, ~free & ~occ)


def logit(p: np.ndarray) -> np.ndarray:
    """Log-odds of probabilities clipped to [0.001, 0.999]."""
    q = np.clip(np.asarray(p, dtype=float), 0.001, 0.999)
    return np.log(q / (1.0 - q))


# ---- ROS map_server maps --------------------------------------------------------------------


def read_pgm(path: str | Path) -> np.ndarray:
    """A binary (P5) or ASCII (P2) PGM image as a uint8/uint16 array, row 0 at the top."""
    data = Path(path).read_bytes()
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if data[pos : pos + 1] == b"#":
            pos = data.index(b"\n", pos) + 1
            continue
        start = pos
        while pos < len(data) and not data[pos : pos + 1].isspace():
            pos += 1
        tokens.append(data[start:pos])
    magic, width, height, maxval = tokens[0], int(tokens[1]), int(tokens[2]), int(tokens[3])
    if magic == b"P5":
        dtype = np.uint8 if maxval < 256 else np.dtype(">u2")
        pixels = np.frombuffer(data, dtype=dtype, count=width * height, offset=pos + 1)
    elif magic == b"P2":
        pixels = np.array(data[pos:].split()[: width * height], dtype=np.int64)
    else:
        raise ValueError(f"{path}: not a PGM image (magic {magic!r}, expected P5 or P2)")
    if pixels.size != width * height:
        raise ValueError(f"{path}: PGM holds {pixels.size} pixels, header says {width}×{height}")
    return pixels.reshape(height, width).astype(np.uint16 if maxval > 255 else np.uint8)


def write_pgm(path: str | Path, image: np.ndarray) -> None:
    """Binary PGM (P5, 8-bit), row 0 at the top."""
    img = np.asarray(image, dtype=np.uint8)
    header = f"P5\n{img.shape[1]} {img.shape[0]}\n255\n".encode()
    Path(path).write_bytes(header + img.tobytes())


@dataclass
class OccupancyMap:
    """A map_server map: occupancy probability per cell (NaN unknown) on `grid`, plus thresholds."""

    grid: Grid
    probability: np.ndarray  # (ny, nx), row 0 at the smallest y; NaN = unknown
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196

    def index_sets(self) -> IndexSets:
        p = self.probability.ravel()
        known = np.isfinite(p)
        free = known & (p < self.free_thresh)
        occ = known & (p > self.occupied_thresh)
        return IndexSets(free, occ, ~free & ~occ)

    def log_odds(self) -> np.ndarray:
        p = self.probability.ravel()
        return np.where(np.isfinite(p), logit(np.nan_to_num(p, nan=0.5)), 0.0)


def read_map_yaml(path: str | Path) -> OccupancyMap:
    """Load a map_server YAML + image (trinary semantics; image row 0 is the top, so it is flipped)."""
    path = Path(path)
    meta = yaml.safe_load(path.read_text())
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise ValueError(f"{path}: map YAML lacks '{key}'")
    image = read_pgm(path.parent / meta["image"]).astype(float)
    maxval = 255.0 if image.max(initial=0) <= 255 else 65535.0
    negate = int(meta.get("negate", 0))
    p = image / maxval if negate else (maxval - image) / maxval
    occ_t = float(meta.get("occupied_thresh", 0.65))
    free_t = float(meta.get("free_thresh", 0.196))
    # map_server writes unknown as 205 (p ≈ 0.196..0.65 band): keep it as an in-between probability
    prob = np.flipud(p)
    origin = meta["origin"]
    if len(origin) >= 3 and abs(float(origin[2])) > 1e-9:
        raise ValueError(f"{path}: rotated maps (origin yaw {origin[2]}) are not supported")
    grid = Grid(
        prob.shape[1],
        prob.shape[0],
        float(meta["resolution"]),
        (float(origin[0]), float(origin[1])),
    )
    return OccupancyMap(grid, prob, occ_t, free_t)


def write_map_yaml(path: str | Path, occupancy: OccupancyMap) -> None:
    """Write YAML + PGM (map_server conventions: 0 occupied, 254 free, 205 unknown, row 0 at the top)."""
    path = Path(path)
    p = occupancy.probability
    img = np.full(p.shape, 205, dtype=np.uint8)
    known = np.isfinite(p)
    img[known] = np.clip(np.round(255.0 * (1.0 - p[known])), 0, 254).astype(np.uint8)
    image_name = path.with_suffix(".pgm").name
    write_pgm(path.parent / image_name, np.flipud(img))
    meta = {
        "image": image_name,
        "resolution": occupancy.grid.cell_m,
        "origin": [occupancy.grid.origin_m[0], occupancy.grid.origin_m[1], 0.0],
        "negate": 0,
        "occupied_thresh": occupancy.occupied_thresh,
        "free_thresh": occupancy.free_thresh,
    }
    path.write_text(yaml.safe_dump(meta, sort_keys=False))


def occupancy_grid_message(occupancy: OccupancyMap) -> np.ndarray:
    """`nav_msgs/OccupancyGrid` data (int8, row-major from the lower left, −1 unknown, 0–100)."""
    sets = occupancy.index_sets()
    p = np.nan_to_num(occupancy.probability.ravel(), nan=0.5)
    data = np.round(100 * p).astype(np.int8)
    data[sets.unknown & ~np.isfinite(occupancy.probability.ravel())] = -1
    return data


def index_sets_from_message(
    data: np.ndarray, *, occupied_thresh: int = 65, free_thresh: int = 20
) -> IndexSets:
    """Index sets from OccupancyGrid data: −1 is unknown."""
    d = np.asarray(data, dtype=np.int16).ravel()
    known = d >= 0
    free = known & (d < free_thresh)
    occ = known & (d > occupied_thresh)
    return IndexSets(free, occ, ~free & ~occ)


def resample_conservative(fine: IndexSets, fine_grid: Grid, coarse_grid: Grid) -> IndexSets:
    """Coarse cell free only if all its sub-cells are free, occupied if any is occupied, else unknown.

    Sub-cells are assigned by their centres; coarse cells with no sub-cell are unknown.
    """
    k = coarse_grid.cell_of(fine_grid.cell_centres_m())
    inside = k >= 0
    n = coarse_grid.n_cells
    total = np.bincount(k[inside], minlength=n)
    n_free = np.bincount(k[inside], weights=fine.free[inside].astype(float), minlength=n)
    n_occ = np.bincount(k[inside], weights=fine.occupied[inside].astype(float), minlength=n)
    occ = n_occ > 0
    free = (total > 0) & (n_free == total) & ~occ
    return IndexSets(free, occ, ~free & ~occ)


def index_sets_from_map_file(path: str | Path, grid: Grid) -> IndexSets:
    """Index sets on `grid` from a map_server YAML: the same grid, or a finer one resampled."""
    occ = read_map_yaml(path)
    sets = occ.index_sets()
    if occ.grid == grid:
        return sets
    if occ.grid.cell_m > grid.cell_m + 1e-12:
        raise ValueError(
            f"{path}: laser map cells ({occ.grid.cell_m} m) are coarser than the RF grid ({grid.cell_m} m)"
        )
    return resample_conservative(sets, occ.grid, grid)


# ---- CARMEN logs ----------------------------------------------------------------------------


@dataclass
class LaserScan:
    """One scan: robot pose (m, rad), ranges (m) and beam angles (rad, robot frame)."""

    x_m: float
    y_m: float
    theta_rad: float
    ranges_m: np.ndarray
    angles_rad: np.ndarray
    max_range_m: float | None
    timestamp_s: float | None


@dataclass
class CarmenLog:
    scans: list[LaserScan] = field(default_factory=list)
    odometry: list[tuple[float, float, float, float, float, float]] = field(default_factory=list)
    params: dict[str, str] = field(default_factory=dict)
    skipped_lines: int = 0


def flaser_angles(
    n: int, *, start_rad: float = -np.pi / 2, step_rad: float | None = None
) -> np.ndarray:
    """FLASER beam angles: by default a 180° field from −90° in steps of 180°/n (1° for 180 beams)."""
    step = np.pi / n if step_rad is None else step_rad
    return start_rad + step * np.arange(n)


def read_carmen(
    path: str | Path, *, flaser_start_rad: float = -np.pi / 2, flaser_step_rad: float | None = None
) -> CarmenLog:
    """Parse FLASER, ROBOTLASER1, ODOM and PARAM lines (others are counted as skipped)."""
    log = CarmenLog()
    for lineno, line in enumerate(Path(path).read_text(errors="replace").splitlines(), 1):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        try:
            tag = parts[0]
            if tag == "FLASER":
                n = int(parts[1])
                r = np.array(parts[2 : 2 + n], dtype=float)
                x, y, th = (float(v) for v in parts[2 + n : 5 + n])
                ts = float(parts[8 + n]) if len(parts) > 8 + n else None
                log.scans.append(
                    LaserScan(
                        x,
                        y,
                        th,
                        r,
                        flaser_angles(n, start_rad=flaser_start_rad, step_rad=flaser_step_rad),
                        None,
                        ts,
                    )
                )
            elif tag == "ROBOTLASER1":
                start, fov, res, max_range = (float(v) for v in parts[2:6])
                n = int(parts[8])
                r = np.array(parts[9 : 9 + n], dtype=float)
                k = 9 + n
                n_rem = int(parts[k])
                k += 1 + n_rem
                laser_pose = [float(v) for v in parts[k : k + 3]]
                ts = float(parts[k + 11]) if len(parts) > k + 11 else None
                angles = start + res * np.arange(n)
                log.scans.append(
                    LaserScan(laser_pose[0], laser_pose[1], laser_pose[2], r, angles, max_range, ts)
                )
                _ = fov
            elif tag == "ODOM":
                log.odometry.append(tuple(float(v) for v in parts[1:7]))  # type: ignore[arg-type]
            elif tag == "PARAM":
                log.params[parts[1]] = " ".join(parts[2:])
            else:
                log.skipped_lines += 1
        except (IndexError, ValueError) as exc:
            raise ValueError(f"{path}:{lineno}: malformed {parts[0]} line: {exc}") from exc
    return log


def occupancy_from_scans(
    grid: Grid,
    scans: list[LaserScan],
    *,
    r_max_m: float,
    fov_rad: tuple[float, float] | None = None,
    t_o_m: float | None = None,
) -> OccupancyGrid:
    """Occupancy grid mapping with known poses; `fov_rad` keeps beams within (min, max) angles."""
    occ = OccupancyGrid(grid)
    for scan in scans:
        keep = np.ones(scan.ranges_m.size, dtype=bool)
        if fov_rad is not None:
            keep = (scan.angles_rad >= fov_rad[0]) & (scan.angles_rad <= fov_rad[1])
        occ.update(
            np.array([scan.x_m, scan.y_m]),
            scan.theta_rad,
            scan.ranges_m[keep],
            scan.angles_rad[keep],
            r_max_m=scan.max_range_m or r_max_m,
            t_o_m=t_o_m,
        )
    return occ
