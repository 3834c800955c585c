"""Figures of reconstructed maps (matplotlib, Agg): estimate, binary map, coverage, variance."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from daq.mapping.reconstruct import MapResult


def _axes(n: int, size: float = 3.2):  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, n, figsize=(size * n, size * 0.95), squeeze=False)
    return plt, fig, axes[0]


def show(
    ax,
    image: np.ndarray,
    title: str,
    extent: tuple[float, float, float, float] | None = None,
    cmap: str = "gray_r",
) -> None:  # type: ignore[no-untyped-def]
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


def save_map_figure(result: MapResult, path: str | Path, truth: np.ndarray | None = None) -> Path:
    """PNG with the 10 dB display map, the binary map, the coverage and (BCS) the variance."""
    panels: list[tuple[np.ndarray, str, str]] = []
    if truth is not None:
        panels.append((truth, "truth", "gray_r"))
    panels.append(
        (result.display(), f"{result.info.get('method', '')}: α (dB/m), 10 dB display", "gray_r")
    )
    panels.append(
        (
            np.where(result.binary < 0, np.nan, result.binary).astype(float),
            "binary (blank: not estimated)",
            "gray_r",
        )
    )
    panels.append((result.coverage_m, "coverage Ψᵀ1 (m)", "viridis"))
    if result.variance is not None:
        panels.append((result.variance, "posterior variance", "magma"))
    plt, fig, axes = _axes(len(panels))
    for ax, (img, title, cmap) in zip(axes, panels):
        show(ax, img, title, result.grid.extent_m, cmap)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def save_panels(
    panels: list[tuple[np.ndarray, str]], path: str | Path, *, size: float = 2.4
) -> Path:
    """A row of maps with titles (truth beside reconstructions)."""
    plt, fig, axes = _axes(len(panels), size)
    for ax, (img, title) in zip(axes, panels):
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
