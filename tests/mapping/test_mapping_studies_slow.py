"""Opt-in studies (`-m slow`): only the orderings the reference lists as robust, each with a margin."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from daq.mapping.geometry import (
    angle_set,
    coordinated_rays,
    random_pair_rays,
    reference_t_map,
    t64_map,
)
from daq.mapping.grid import Grid
from daq.mapping.metrics import nmse
from daq.mapping.studies import _simulate, _tv, run_study
from daq.mapping.tv import tv_reconstruct
from daq.mapping.wavelet import bp_eps

pytestmark = pytest.mark.slow
SEEDS = (0, 1, 2)


def test_s1_haar_sparser_than_space(tmp_path: Path) -> None:
    table = run_study("sparsity", tmp_path)
    counts = {r["domain"]: r["nonzeros"] for r in table["rows"]}
    assert counts["haar"] < counts["space"] / 2


def test_s6_lemmas(tmp_path: Path) -> None:
    table = run_study("lemmas", tmp_path)
    for row in table["rows"]:
        assert row["error"] == pytest.approx(row["theory"], abs=0.05)
    assert table["rows"][0]["error"] < table["rows"][1]["error"] - 1.0


def test_reference_t_tv_beats_haar_bp_beats_space_bp() -> None:
    # on the dyadically aligned T64 (48 Haar coefficients) Haar BP wins; the studies report that
    truth = reference_t_map()
    grid = Grid(64, 64)
    g, psi, y, eps, _ = _simulate(truth, random_pair_rays(grid, 600, seed=0), 0.01, 1)
    tv = nmse(tv_reconstruct(psi, y, g.shape, eps=eps).alpha, truth.ravel())
    haar = nmse(bp_eps(psi, y, g.shape, eps, domain="haar").alpha, truth.ravel())
    space = nmse(bp_eps(psi, y, g.shape, eps, domain="space").alpha, truth.ravel())
    assert 2 * tv < haar and 1.5 * haar < space


def test_coordinated_eight_angles_beat_random_at_equal_m() -> None:
    truth = t64_map()
    grid = Grid(64, 64)
    coord = coordinated_rays(grid, angle_set(8, (0.0, 90.0)), 64)
    c = np.median([_tv(truth, coord, 0.01, s) for s in SEEDS])
    r = np.median([_tv(truth, random_pair_rays(grid, len(coord), seed=s), 0.01, s) for s in SEEDS])
    assert 3 * c < r


def test_s7_one_angle_random_beats_coordinated() -> None:
    truth = t64_map()
    grid = Grid(64, 64)
    coord = coordinated_rays(grid, np.array([45.0]), 64)  # 1.56 % of the map
    c = np.median([_tv(truth, coord, 0.01, s) for s in SEEDS])
    r = np.median([_tv(truth, random_pair_rays(grid, len(coord), seed=s), 0.01, s) for s in SEEDS])
    assert r < 0.95 * c
