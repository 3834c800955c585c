"""Quality indicators without the truth, non-convergence warnings, and `--strict`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import scipy.sparse as sp
from click.testing import CliRunner

from daq.cli import main
from daq.mapping.geometry import random_pair_rays
from daq.mapping.grid import Grid
from daq.mapping.quality import convergence_warnings, quality_indicators
from daq.mapping.reconstruct import prepare

from .helpers import l_wall_phantom
from .test_mapping_reconstruct import sweep_table

GRID = Grid(24, 24, 0.125, (1.0, 1.0))


def test_indicators_count_cells_below_k_rays_and_compare_the_residual_with_eps() -> None:
    # three rays over a 2×2 grid: cell 0 crossed by all three, 1 by two, 2 by one, 3 by none
    psi = sp.csr_matrix(
        np.array([[1.0, 1.0, 0.5, 0.0], [1.0, 0.5, 0.0, 0.0], [0.2, 0.0, 0.0, 0.0]])
    )
    alpha = np.array([1.0, 2.0, 0.0, 0.0])
    y = psi @ alpha + np.array([0.3, -0.4, 0.0])
    q = quality_indicators(psi, y, alpha, eps=1.0, min_rays=2)
    assert q["cells_below_min_rays"] == 2 and q["uncrossed_cells"] == 1
    assert q["residual_db"] == pytest.approx(0.5) and q["residual_over_eps"] == pytest.approx(0.5)
    assert q["sampling_rate"] == pytest.approx(3 / 4)
    assert any("fewer than 2 rays" in h for h in q["hints"])
    laser = quality_indicators(psi, y, alpha, 1.0, min_rays=2, estimated=np.array([1, 1, 0, 0]))
    assert laser["cells_below_min_rays"] == 0 and laser["sampling_rate_unknown"] == 1.5
    with pytest.raises(ValueError, match="min_rays"):
        quality_indicators(psi, y, alpha, 1.0, min_rays=0)


def test_warnings_name_why_a_solver_stopped() -> None:
    assert convergence_warnings("tv", {"converged": True, "feasible": True}) == []
    lines = convergence_warnings(
        "tv", {"converged": False, "relative_gap": 0.02, "gap_tol": 1e-3, "iterations": 25}
    )
    assert len(lines) == 1 and "2 % > 0.1 %" in lines[0] and "25 iterations" in lines[0]
    assert (
        "outside the noise ball"
        in convergence_warnings(
            "tv", {"converged": True, "feasible": False, "residual_over_eps": 1.2}
        )[0]
    )


@pytest.fixture
def table_csv(tmp_path: Path) -> tuple[Path, pd.DataFrame]:
    truth = l_wall_phantom(24, 61)
    rays = random_pair_rays(GRID, 260, seed=61)
    table = sweep_table(GRID, truth, rays, seed=61)
    path = tmp_path / "links.csv"
    table.to_csv(path, index=False)
    return path, table


def run_cli(path: Path, out: Path, *extra: str):  # type: ignore[no-untyped-def]
    args = ["map", "reconstruct", str(path), "--grid", "24", "24", "--cell-m", "0.125"]
    args += ["--origin", "1", "1", "--out", str(out), *extra]
    return CliRunner().invoke(main, args)


def test_cli_prints_quality_indicators(
    table_csv: tuple[Path, pd.DataFrame], tmp_path: Path
) -> None:
    path, table = table_csv
    result = run_cli(path, tmp_path / "map.npz", "--min-rays", "4")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    q = summary["quality"]
    assert summary["converged"] is True and summary["warnings"] == []
    assert q["residual_over_eps"] <= 1.0 and q["min_rays"] == 4
    problem = prepare(table, GRID)
    rays_per_cell = np.asarray((problem.psi != 0).sum(axis=0)).ravel()
    assert q["cells_below_min_rays"] == int(np.sum(rays_per_cell < 4))
    assert q["sampling_rate"] == pytest.approx(problem.psi.shape[0] / GRID.n_cells)
    assert "warning" not in result.stderr


def test_unconverged_solver_warns_records_and_fails_under_strict(
    table_csv: tuple[Path, pd.DataFrame], tmp_path: Path
) -> None:
    path, _ = table_csv
    out = tmp_path / "short.npz"
    result = run_cli(path, out, "--max-iter", "25")
    assert result.exit_code == 0, result.output
    assert "warning: tv did not converge" in result.stderr
    recorded = json.loads(out.with_suffix(".json").read_text())["info"]
    assert recorded["converged"] is False and recorded["warnings"]
    strict = run_cli(path, tmp_path / "strict.npz", "--max-iter", "25", "--strict")
    assert strict.exit_code == 1
    assert "did not converge" in strict.stderr and "--strict" in strict.stderr
    assert (tmp_path / "strict.npz").exists()
    ok = run_cli(path, tmp_path / "ok.npz", "--strict")
    assert ok.exit_code == 0, ok.output
    bad = run_cli(path, tmp_path / "x.npz", "--method", "tikhonov", "--max-iter", "5")
    assert bad.exit_code == 2 and "--max-iter applies to" in bad.output
