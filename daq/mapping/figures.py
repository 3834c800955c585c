"""Figures of reconstructed maps (matplotlib, Agg): estimate, binary map, coverage, variance."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from types import ModuleType

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from daq.mapping.reconstruct import MapResult


def _axes(n: int, size: float = 3.2) -> tuple[ModuleType, Figure, np.ndarray]:
    """pyplot, a figure and its row of `n` axes, each `size` inches wide."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, n, figsize=(size * n, size * 0.95), squeeze=False)
    return plt, fig, axes[0]


def show(
    ax: Axes,
    image: np.ndarray,
    title: str,
    extent: tuple[float, float, float, float] | None = None,
    cmap: str = "gray_r",
) -> None:
    """Draw a (ny, nx) map with row 0 at the bottom (origin lower left)."""
    ax.imshow(
        image,
        origin="lower",
        cmap=cmap,
        extent=None if extent is None else (extent[0], extent[2], extent[1], extent[3]),
        interpolation="nearest",
    )
    ax.set_title(title, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])


def map_figure(result: MapResult, truth: np.ndarray | None = None,
               robots_xy_m: np.ndarray | None = None) -> Any:
    """A matplotlib Figure of a reconstructed map in metres: α in dB/m (10 dB display) with the
    robots' measurement positions, the binary map, the coverage (m of ray per cell) and, for
    BCS, the posterior variance; each with a colour bar in its unit. For notebooks: restyle or
    save it as you like (`save_map_figure` writes PNG and SVG)."""
    from matplotlib.figure import Figure

    panels: list[tuple[np.ndarray, str, str, str | None]] = []
    if truth is not None:
        panels.append((truth, "truth", "gray_r", "α (dB/m)"))
    panels.append((result.display(), f"{result.info.get('method', '')}: α, 10 dB display",
                   "gray_r", "α (dB/m)"))
    panels.append((np.where(result.binary < 0, np.nan, result.binary).astype(float),
                   "binary (blank: not estimated)", "gray_r", None))
    panels.append((result.coverage_m, "coverage Ψᵀ1", "viridis", "ray length per cell (m)"))
    if result.variance is not None:
        panels.append((result.variance, "posterior variance", "magma", "(dB/m)²"))
    x0, y0, x1, y1 = result.grid.extent_m
    with matplotlib_style():
        fig = Figure(figsize=(4.2 * len(panels), 4.0), layout="constrained")
        axes = fig.subplots(1, len(panels), squeeze=False)[0]
        for k, (ax, (img, title, cmap, unit)) in enumerate(zip(axes, panels, strict=True)):
            im = ax.imshow(img, origin="lower", cmap=cmap, extent=(x0, x1, y0, y1),
                           interpolation="nearest")
            ax.set_title(title)
            ax.set_xlabel("x (m)")
            if k == 0:
                ax.set_ylabel("y (m)")
            if unit is not None:
                fig.colorbar(im, ax=ax, label=unit, shrink=0.85)
            if robots_xy_m is not None and len(robots_xy_m) and "α" in title:
                ax.scatter(robots_xy_m[:, 0], robots_xy_m[:, 1], s=10, c="tab:red",
                           marker="o", label="robot positions", zorder=3)
                ax.set_xlim(min(x0, robots_xy_m[:, 0].min()) - 0.1,
                            max(x1, robots_xy_m[:, 0].max()) + 0.1)
                ax.set_ylim(min(y0, robots_xy_m[:, 1].min()) - 0.1,
                            max(y1, robots_xy_m[:, 1].max()) + 0.1)
                ax.legend(loc="upper right")
    return fig


def save_map_figure(result: MapResult, path: str | Path, truth: np.ndarray | None = None,
                    robots_xy_m: np.ndarray | None = None) -> Path:
    """`map_figure` written to `path` (PNG) and beside it as SVG (same name, .svg)."""
    fig = map_figure(result, truth, robots_xy_m)
    path = Path(path)
    fig.savefig(path, dpi=110)
    fig.savefig(path.with_suffix(".svg"))
    return path


@contextmanager
def matplotlib_style() -> Iterator[None]:
    """The report's font sizes (at least 9 pt) for figures drawn inside."""
    import matplotlib

    with matplotlib.rc_context({"font.size": 10.0, "axes.titlesize": 10.0,
                                "axes.labelsize": 10.0, "xtick.labelsize": 9.0,
                                "ytick.labelsize": 9.0, "legend.fontsize": 9.0,
                                "svg.fonttype": "none"}):
        yield


def save_panels(
    panels: list[tuple[np.ndarray, str]], path: str | Path, *, size: float = 2.4
) -> Path:
    """A row of maps with titles (truth beside reconstructions)."""
    plt, fig, axes = _axes(len(panels), size)
    for ax, (img, title) in zip(axes, panels, strict=False):
        show(ax, img, title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def save_panel_rows(
    rows: list[list[tuple[np.ndarray, str]]], path: str | Path, *, size: float = 2.0
) -> Path:
    """Rows of maps with titles (one structure per row: truth, then reconstructions)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ncol = max(len(r) for r in rows)
    fig, axes = plt.subplots(
        len(rows), ncol, figsize=(size * ncol, size * len(rows)), squeeze=False
    )
    for i, row in enumerate(rows):
        for j in range(ncol):
            ax = axes[i][j]
            if j < len(row):
                show(ax, row[j][0], row[j][1])
            else:
                ax.axis("off")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=70)
    plt.close(fig)
    return path
