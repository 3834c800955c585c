"""Floor-plan geometry: walls and obstacles with attenuation per metre, and exact line integrals.

A floor plan is a YAML mapping (standalone or under `floor_plan:` in a campaign):

```yaml
name: basement
bounds_m: [0.0, 0.0, 40.0, 20.0]          # xmin, ymin, xmax, ymax
walls:                                      # polylines with a thickness
  - {points: [[0, 5], [20, 5]], thickness_m: 0.2, attenuation_db_per_m: 20.0, material: concrete}
obstacles:                                  # closed polygons
  - {name: column, polygon: [[10, 10], [10.5, 10], [10.5, 10.5], [10, 10.5]],
     attenuation_db_per_m: 30.0}
decay_grid: {origin_m: [0, 0], cell_m: 0.1, file: grid.npy}   # or values: [[...], ...]
```

Each wall segment is the rectangle of width `thickness_m` centred on the segment; at polyline
joints the small corner wedge is counted by both neighbouring rectangles or by neither (at most
thickness²/2 of area). A decay grid is indexed `grid[iy, ix]` (row = y), in dB/m per cell, cell
(ix, iy) covering `[x0 + ix·c, x0 + (ix+1)·c) × [y0 + iy·c, y0 + (iy+1)·c)`; outside it the decay
is 0. All attenuations add. Coordinates are metres; attenuation is dB along the TX–RX segment:
the exact integral of dB/m over the segment (chord lengths through polygons, cell-by-cell
lengths through the grid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from daq.errors import ConfigError
from daq.yamlsafe import YamlError, read_yaml_file


class FloorPlanError(ConfigError, ValueError):
    """A floor plan that cannot be used; the message names the source and the item."""


@dataclass(frozen=True)
class Wall:
    """A polyline wall of `thickness_m`, attenuating `attenuation_db_per_m` inside."""

    points: np.ndarray  # (K, 2) metres
    thickness_m: float
    attenuation_db_per_m: float
    material: str = ""

    def rectangles(self) -> list[np.ndarray]:
        """One (4, 2) rectangle per polyline segment, counter-clockwise."""
        out = []
        for a, b in zip(self.points[:-1], self.points[1:], strict=False):
            d = b - a
            n = np.array([-d[1], d[0]]) / np.hypot(*d) * (self.thickness_m / 2.0)
            out.append(np.array([a - n, b - n, b + n, a + n]))
        return out


@dataclass(frozen=True)
class Obstacle:
    """A closed polygon attenuating `attenuation_db_per_m` inside."""

    name: str
    polygon: np.ndarray  # (K, 2) metres, closing edge implied
    attenuation_db_per_m: float


@dataclass(frozen=True)
class DecayGrid:
    """A grid of decay coefficients in dB/m, `values_db_per_m[iy, ix]`."""

    origin_m: tuple[float, float]
    cell_m: float
    values_db_per_m: np.ndarray


@dataclass
class FloorPlan:
    """Walls, obstacles and an optional decay grid inside `bounds_m` (xmin, ymin, xmax, ymax)."""

    name: str
    bounds_m: tuple[float, float, float, float]
    walls: list[Wall] = field(default_factory=list)
    obstacles: list[Obstacle] = field(default_factory=list)
    decay_grid: DecayGrid | None = None

    # ---- loading -------------------------------------------------------------------------
    @classmethod
    def from_mapping(
        cls, data: dict[str, Any], *, source: str = "<floor plan>", base_dir: str | Path | None = None
    ) -> FloorPlan:
        """Build and validate from a parsed YAML mapping; `base_dir` resolves `decay_grid.file`."""
        if not isinstance(data, dict):
            raise FloorPlanError(f"{source}: floor plan must be a mapping, got {type(data).__name__}")
        if "floor_plan" in data and isinstance(data["floor_plan"], dict):
            data = data["floor_plan"]
        name = str(data.get("name", ""))
        bounds = _floats(data.get("bounds_m"), 4, f"{source}: bounds_m")
        if not (bounds[2] > bounds[0] and bounds[3] > bounds[1]):
            raise FloorPlanError(f"{source}: bounds_m must be [xmin, ymin, xmax, ymax] with max > min")
        walls = []
        for i, w in enumerate(data.get("walls") or []):
            where = f"{source}: walls[{i}]"
            if not isinstance(w, dict):
                raise FloorPlanError(f"{where}: must be a mapping")
            pts = _points(w.get("points"), where + ".points", min_points=2)
            if np.any(np.hypot(*np.diff(pts, axis=0).T) <= 0):
                raise FloorPlanError(f"{where}.points: repeated point (zero-length segment)")
            thick = _positive(w.get("thickness_m"), where + ".thickness_m")
            att = _nonneg(w.get("attenuation_db_per_m"), where + ".attenuation_db_per_m")
            walls.append(Wall(pts, thick, att, str(w.get("material", ""))))
        obstacles = []
        for i, o in enumerate(data.get("obstacles") or []):
            where = f"{source}: obstacles[{i}]"
            if not isinstance(o, dict):
                raise FloorPlanError(f"{where}: must be a mapping")
            poly = _points(o.get("polygon"), where + ".polygon", min_points=3)
            if abs(_signed_area(poly)) <= 0:
                raise FloorPlanError(f"{where}.polygon: zero area")
            att = _nonneg(o.get("attenuation_db_per_m"), where + ".attenuation_db_per_m")
            obstacles.append(Obstacle(str(o.get("name", f"obstacle{i}")), poly, att))
        grid = None
        if data.get("decay_grid") is not None:
            grid = _decay_grid(data["decay_grid"], f"{source}: decay_grid", base_dir)
        unknown = set(data) - {"name", "bounds_m", "walls", "obstacles", "decay_grid"}
        if unknown:
            raise FloorPlanError(f"{source}: unknown floor-plan keys {sorted(unknown)}")
        x0, y0, x1, y1 = bounds
        return cls(name, (x0, y0, x1, y1), walls, obstacles, grid)

    @classmethod
    def from_yaml(cls, path: str | Path) -> FloorPlan:
        """Load a standalone plan or the `floor_plan:` section of a campaign file."""
        path = Path(path)
        try:
            data = read_yaml_file(path, what="floor plan")
        except YamlError as exc:
            raise FloorPlanError(str(exc)) from None
        return cls.from_mapping(data, source=str(path), base_dir=path.parent)

    # ---- geometry ------------------------------------------------------------------------
    def polygons(self) -> list[tuple[np.ndarray, float]]:
        """All attenuating polygons (wall rectangles and obstacles) with their dB/m."""
        out = [(r, w.attenuation_db_per_m) for w in self.walls for r in w.rectangles()]
        out += [(o.polygon, o.attenuation_db_per_m) for o in self.obstacles]
        return [(p, a) for p, a in out if a > 0]

    def _compiled(self) -> list[_Polygon]:
        """The attenuating polygons with their bounding boxes and edge normals, made once per
        set of walls and obstacles (the simulator asks for every sample)."""
        key = (tuple(map(id, self.walls)), tuple(map(id, self.obstacles)))
        cached = self.__dict__.get("_compiled_cache")
        if cached is None or cached[0] != key:
            cached = (key, [_Polygon(p, a) for p, a in self.polygons()])
            self.__dict__["_compiled_cache"] = cached
        return cached[1]

    def attenuation_db(self, tx_xy: np.ndarray, rx_xy: np.ndarray) -> np.ndarray | float:
        """Line integral of attenuation (dB) along each TX–RX segment; inputs (N, 2), or (2,)
        for one segment (then a float)."""
        a, b = np.broadcast_arrays(np.asarray(tx_xy, float), np.asarray(rx_xy, float))
        scalar = a.ndim == 1
        if scalar and a.shape == (2,) and self.decay_grid is None:
            ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
            return sum(p.att * p.chord_one(ax, ay, bx, by) for p in self._compiled())
        a = np.atleast_2d(a)
        b = np.atleast_2d(b)
        if a.shape[-1] != 2:
            raise ValueError(f"positions must have shape (N, 2), got {a.shape}")
        total = np.zeros(len(a))
        for compiled in self._compiled():
            total += compiled.att * chord_length_m(compiled.poly, a, b)
        if self.decay_grid is not None:
            total += grid_line_integral(self.decay_grid, a, b)
        return total[0] if scalar else total

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """True where a point lies inside any wall rectangle or obstacle polygon."""
        p = np.atleast_2d(np.asarray(xy, float))
        inside = np.zeros(len(p), bool)
        for w in self.walls:
            for r in w.rectangles():
                inside |= point_in_polygon(r, p)
        for o in self.obstacles:
            inside |= point_in_polygon(o.polygon, p)
        return inside

    def rasterize(
        self, cell_m: float, origin_m: tuple[float, float] | None = None, shape: tuple[int, int] | None = None
    ) -> np.ndarray:
        """dB/m at cell centres, array `[iy, ix]` of `shape` (ny, nx) from `origin_m` (truth maps)."""
        if cell_m <= 0:
            raise ValueError(f"cell_m must be > 0, got {cell_m}")
        x0, y0 = origin_m if origin_m is not None else self.bounds_m[:2]
        if shape is None:
            shape = (
                int(np.ceil((self.bounds_m[3] - y0) / cell_m)),
                int(np.ceil((self.bounds_m[2] - x0) / cell_m)),
            )
        ny, nx = shape
        xs = x0 + (np.arange(nx) + 0.5) * cell_m
        ys = y0 + (np.arange(ny) + 0.5) * cell_m
        gx, gy = np.meshgrid(xs, ys)
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        out = np.zeros(len(pts))
        for poly, att in self.polygons():
            lo, hi = poly.min(axis=0), poly.max(axis=0)
            box = np.all((pts >= lo) & (pts <= hi), axis=1)
            out[box] += att * point_in_polygon(poly, pts[box])
        if self.decay_grid is not None:
            out += _grid_lookup(self.decay_grid, pts)
        return out.reshape(ny, nx)


class _Polygon:
    """One attenuating polygon prepared for many segment queries."""

    __slots__ = ("poly", "att", "lo", "hi", "convex", "edges")

    def __init__(self, poly: np.ndarray, att: float) -> None:
        self.poly = poly
        self.att = float(att)
        lo, hi = poly.min(axis=0), poly.max(axis=0)
        self.lo = (float(lo[0]), float(lo[1]))
        self.hi = (float(hi[0]), float(hi[1]))
        self.convex = is_convex(poly)
        ccw = poly[::-1] if _signed_area(poly) < 0 else poly
        e = np.roll(ccw, -1, axis=0) - ccw
        # (vertex x, vertex y, outward normal x, outward normal y) per edge, as Python floats
        self.edges = [(float(p[0]), float(p[1]), float(n[1]), float(-n[0]))
                      for p, n in zip(ccw, e, strict=False)]

    def chord_one(self, ax: float, ay: float, bx: float, by: float) -> float:
        """Length (m) of the segment a→b inside the polygon (`chord_length_m` for one segment)."""
        if (max(ax, bx) < self.lo[0] or min(ax, bx) > self.hi[0]
                or max(ay, by) < self.lo[1] or min(ay, by) > self.hi[1]):
            return 0.0
        if not self.convex:
            return float(_chord_parity(self.poly, np.array([[ax, ay]]), np.array([[bx, by]]))[0])
        dx, dy = bx - ax, by - ay
        t_in, t_out = 0.0, 1.0
        for px, py, nx, ny in self.edges:  # Cyrus–Beck, as _clip_convex
            num = (px - ax) * nx + (py - ay) * ny
            den = dx * nx + dy * ny
            if den < 0:
                t_in = max(t_in, num / den)
            elif den > 0:
                t_out = min(t_out, num / den)
            elif num < 0:
                return 0.0
        return max(t_out - t_in, 0.0) * math.hypot(dx, dy)


# ---- pure geometry helpers -----------------------------------------------------------------
def point_in_polygon(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Even-odd rule test of points (N, 2) against a closed polygon (K, 2)."""
    x, y = pts[:, 0:1], pts[:, 1:2]
    xa, ya = poly[:, 0], poly[:, 1]
    xb, yb = np.roll(xa, -1), np.roll(ya, -1)
    straddles = (ya > y) != (yb > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = xa + (y - ya) * (xb - xa) / (yb - ya)
    hits = straddles & (x < x_cross)
    return (np.count_nonzero(hits, axis=1) % 2) == 1


def is_convex(poly: np.ndarray) -> bool:
    """True for a convex polygon (either orientation, collinear vertices allowed)."""
    e = np.roll(poly, -1, axis=0) - poly
    cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    return bool(np.all(cross >= -1e-12) or np.all(cross <= 1e-12))


def chord_length_m(poly: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Length (m) of each segment a→b (N, 2) inside a closed, possibly non-convex polygon.

    Segments whose bounding box misses the polygon's are skipped. Convex polygons are clipped
    with Cyrus–Beck (entry = max, exit = min of the edge-crossing parameters); others sort the
    edge crossings along the segment and toggle inside/outside parity at each, starting from
    whether `a` is inside.
    """
    out = np.zeros(len(a))
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    hit = ((np.maximum(a[:, 0], b[:, 0]) >= lo[0]) & (np.minimum(a[:, 0], b[:, 0]) <= hi[0])
           & (np.maximum(a[:, 1], b[:, 1]) >= lo[1]) & (np.minimum(a[:, 1], b[:, 1]) <= hi[1]))
    if not hit.any():
        return out
    aa, bb = a[hit], b[hit]
    out[hit] = _clip_convex(poly, aa, bb) if is_convex(poly) else _chord_parity(poly, aa, bb)
    return out


def _clip_convex(poly: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if _signed_area(poly) < 0:
        poly = poly[::-1]
    e = np.roll(poly, -1, axis=0) - poly
    normal = np.column_stack([e[:, 1], -e[:, 0]])  # outward for a counter-clockwise polygon
    d = b - a
    t_in = np.zeros(len(a))
    t_out = np.ones(len(a))
    for p, n in zip(poly, normal, strict=False):
        num = (p[0] - a[:, 0]) * n[0] + (p[1] - a[:, 1]) * n[1]  # > 0: a is inside this edge
        den = d[:, 0] * n[0] + d[:, 1] * n[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / den
        entering = den < 0
        exiting = den > 0
        t_in = np.where(entering, np.maximum(t_in, t), t_in)
        t_out = np.where(exiting, np.minimum(t_out, t), t_out)
        t_out = np.where((den == 0) & (num < 0), -1.0, t_out)  # parallel and outside
    return np.maximum(t_out - t_in, 0.0) * np.hypot(d[:, 0], d[:, 1])


def _chord_parity(poly: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = b - a  # (N, 2)
    seg_len = np.hypot(d[:, 0], d[:, 1])
    p = poly
    q = np.roll(poly, -1, axis=0)
    e = q - p  # (E, 2)
    denom = d[:, 0:1] * e[None, :, 1] - d[:, 1:2] * e[None, :, 0]  # (N, E)
    w = p[None, :, :] - a[:, None, :]  # (N, E, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / denom
        u = (w[..., 0] * d[:, None, 1] - w[..., 1] * d[:, None, 0]) / denom
    valid = (denom != 0) & (t > 0) & (t < 1) & (u >= 0) & (u < 1)
    t = np.where(valid, t, 1.0)
    t.sort(axis=1)
    inside0 = point_in_polygon(poly, a)
    bounds = np.concatenate([np.zeros((len(a), 1)), t, np.ones((len(a), 1))], axis=1)
    lengths = np.diff(bounds, axis=1)  # (N, E+1)
    k = np.arange(lengths.shape[1])
    is_in = inside0[:, None] ^ (k[None, :] % 2 == 1)
    return np.sum(lengths * is_in, axis=1) * seg_len


def grid_line_integral(grid: DecayGrid, a: np.ndarray, b: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """Exact ∫ decay dl (dB) of each segment a→b through the grid cells it crosses."""
    vals = grid.values_db_per_m
    ny, nx = vals.shape
    x0, y0 = grid.origin_m
    c = grid.cell_m
    xl = x0 + np.arange(nx + 1) * c
    yl = y0 + np.arange(ny + 1) * c
    out = np.empty(len(a))
    for s in range(0, len(a), chunk):
        aa, bb = a[s : s + chunk], b[s : s + chunk]
        d = bb - aa
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = (xl[None, :] - aa[:, 0:1]) / d[:, 0:1]
            ty = (yl[None, :] - aa[:, 1:2]) / d[:, 1:2]
        ts = np.concatenate([np.zeros((len(aa), 1)), tx, ty, np.ones((len(aa), 1))], axis=1)
        ts = np.where(np.isfinite(ts) & (ts >= 0) & (ts <= 1), ts, 1.0)
        ts.sort(axis=1)
        mid = 0.5 * (ts[:, :-1] + ts[:, 1:])
        mx = aa[:, 0:1] + mid * d[:, 0:1]
        my = aa[:, 1:2] + mid * d[:, 1:2]
        ix = np.floor((mx - x0) / c).astype(np.int64)
        iy = np.floor((my - y0) / c).astype(np.int64)
        ok = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        v = np.where(ok, vals[np.clip(iy, 0, ny - 1), np.clip(ix, 0, nx - 1)], 0.0)
        out[s : s + chunk] = np.sum(v * np.diff(ts, axis=1), axis=1) * np.hypot(d[:, 0], d[:, 1])
    return out


def _grid_lookup(grid: DecayGrid, pts: np.ndarray) -> np.ndarray:
    ny, nx = grid.values_db_per_m.shape
    ix = np.floor((pts[:, 0] - grid.origin_m[0]) / grid.cell_m).astype(np.int64)
    iy = np.floor((pts[:, 1] - grid.origin_m[1]) / grid.cell_m).astype(np.int64)
    ok = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    return np.where(ok, grid.values_db_per_m[np.clip(iy, 0, ny - 1), np.clip(ix, 0, nx - 1)], 0.0)


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _floats(value: Any, n: int, where: str) -> list[float]:
    try:
        out = [float(v) for v in value]
    except (TypeError, ValueError):
        raise FloorPlanError(f"{where}: expected {n} numbers, got {value!r}") from None
    if len(out) != n or not all(np.isfinite(out)):
        raise FloorPlanError(f"{where}: expected {n} finite numbers, got {value!r}")
    return out


def _points(value: Any, where: str, *, min_points: int) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise FloorPlanError(f"{where}: expected a list of [x, y] points, got {value!r}") from None
    if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) < min_points or not np.all(np.isfinite(arr)):
        raise FloorPlanError(f"{where}: expected at least {min_points} finite [x, y] points, got {value!r}")
    return arr


def _positive(value: Any, where: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise FloorPlanError(f"{where}: expected a number, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise FloorPlanError(f"{where}: must be > 0, got {value!r}")
    return v


def _nonneg(value: Any, where: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise FloorPlanError(f"{where}: expected a number, got {value!r}") from None
    if not (np.isfinite(v) and v >= 0):
        raise FloorPlanError(f"{where}: must be >= 0, got {value!r}")
    return v


def _decay_grid(spec: Any, where: str, base_dir: str | Path | None) -> DecayGrid:
    if not isinstance(spec, dict):
        raise FloorPlanError(f"{where}: must be a mapping with origin_m, cell_m and file or values")
    origin = _floats(spec.get("origin_m"), 2, where + ".origin_m")
    cell = _positive(spec.get("cell_m"), where + ".cell_m")
    if "values" in spec:
        try:
            vals = np.asarray(spec["values"], dtype=float)
        except (TypeError, ValueError):
            raise FloorPlanError(f"{where}.values: expected a 2-D list of numbers") from None
    elif "file" in spec:
        path = Path(spec["file"])
        if not path.is_absolute() and base_dir is not None:
            path = Path(base_dir) / path
        try:
            vals = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise FloorPlanError(f"{where}.file: cannot load {path}: {exc}") from exc
    else:
        raise FloorPlanError(f"{where}: needs `file` (a .npy array) or `values`")
    if vals.ndim != 2 or vals.size == 0 or not np.all(np.isfinite(vals)) or np.any(vals < 0):
        raise FloorPlanError(f"{where}: grid must be a non-empty 2-D array of finite dB/m >= 0")
    return DecayGrid((origin[0], origin[1]), cell, vals.astype(float))
