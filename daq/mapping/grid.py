"""The reconstruction grid: nx × ny square cells of side `cell_m`, lower-left corner at `origin_m`.

Cell (iy, ix) covers [x0 + ix·h, x0 + (ix+1)·h) × [y0 + iy·h, y0 + (iy+1)·h); the vector index is
k = iy·nx + ix (row-major, row 0 at the smallest y), as in ROS `nav_msgs/OccupancyGrid`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Grid:
    """A 2-D grid of `ny` rows by `nx` columns of square cells `cell_m` metres wide."""

    nx: int
    ny: int
    cell_m: float = 1.0
    origin_m: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if int(self.nx) != self.nx or int(self.ny) != self.ny or self.nx < 1 or self.ny < 1:
            raise ValueError(f"grid needs positive integer nx, ny, got nx={self.nx}, ny={self.ny}")
        if not np.isfinite(self.cell_m) or self.cell_m <= 0:
            raise ValueError(
                f"grid cell size must be a positive number of metres, got {self.cell_m}"
            )
        if len(self.origin_m) != 2 or not np.all(np.isfinite(self.origin_m)):
            raise ValueError(
                f"grid origin must be two finite coordinates in metres, got {self.origin_m}"
            )
        object.__setattr__(self, "nx", int(self.nx))
        object.__setattr__(self, "ny", int(self.ny))
        object.__setattr__(self, "cell_m", float(self.cell_m))
        object.__setattr__(self, "origin_m", (float(self.origin_m[0]), float(self.origin_m[1])))

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx): the shape of a map array on this grid."""
        return (self.ny, self.nx)

    @property
    def n_cells(self) -> int:
        return self.nx * self.ny

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the grid box in metres."""
        x0, y0 = self.origin_m
        return (x0, y0, x0 + self.nx * self.cell_m, y0 + self.ny * self.cell_m)

    @property
    def centre_m(self) -> tuple[float, float]:
        xmin, ymin, xmax, ymax = self.extent_m
        return (0.5 * (xmin + xmax), 0.5 * (ymin + ymax))

    def cell_centres_m(self) -> np.ndarray:
        """(n_cells, 2) array of cell-centre coordinates in metres, in vector order k."""
        x0, y0 = self.origin_m
        ix = np.arange(self.nx)
        iy = np.arange(self.ny)
        xx, yy = np.meshgrid(x0 + (ix + 0.5) * self.cell_m, y0 + (iy + 0.5) * self.cell_m)
        return np.column_stack([xx.ravel(), yy.ravel()])

    def cell_of(self, xy_m: np.ndarray) -> np.ndarray:
        """Vector index k of the cell holding each point (floor rule), −1 outside the grid."""
        xy = np.atleast_2d(np.asarray(xy_m, dtype=float))
        ix = np.floor((xy[:, 0] - self.origin_m[0]) / self.cell_m).astype(np.int64)
        iy = np.floor((xy[:, 1] - self.origin_m[1]) / self.cell_m).astype(np.int64)
        inside = (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)
        return np.where(inside, iy * self.nx + ix, -1)

    def to_image(self, vector: np.ndarray) -> np.ndarray:
        """Reshape a length-n_cells vector into a (ny, nx) map (row 0 at the smallest y)."""
        vector = np.asarray(vector)
        if vector.shape != (self.n_cells,):
            raise ValueError(f"expected a vector of {self.n_cells} cells, got shape {vector.shape}")
        return vector.reshape(self.shape)

    def to_vector(self, image: np.ndarray) -> np.ndarray:
        """Flatten a (ny, nx) map into the vector order k = iy·nx + ix."""
        image = np.asarray(image)
        if image.shape != self.shape:
            raise ValueError(f"expected a map of shape {self.shape} (ny, nx), got {image.shape}")
        return image.reshape(-1)

    def to_dict(self) -> dict[str, object]:
        return {
            "nx": self.nx,
            "ny": self.ny,
            "cell_m": self.cell_m,
            "origin_m": list(self.origin_m),
        }
