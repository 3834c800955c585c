"""Floor-plan geometry: exact line integrals through walls, polygons and decay grids."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from daq.floorplan import FloorPlan, FloorPlanError, chord_length_m

PLAN = {
    "name": "basement",
    "bounds_m": [0.0, 0.0, 40.0, 20.0],
    "walls": [
        {"points": [[0, 5], [20, 5]], "thickness_m": 0.2, "attenuation_db_per_m": 20.0,
         "material": "concrete"}
    ],
    "obstacles": [
        {"name": "column", "polygon": [[10, 10], [10.5, 10], [10.5, 10.5], [10, 10.5]],
         "attenuation_db_per_m": 30.0}
    ],
}


def test_wall_crossed_perpendicular_gives_thickness_times_rate() -> None:
    plan = FloorPlan.from_mapping(PLAN, source="t")
    att = plan.attenuation_db(np.array([[5.0, 0.0]]), np.array([[5.0, 9.0]]))
    assert att[0] == pytest.approx(0.2 * 20.0)


def test_wall_crossed_obliquely_uses_chord_length() -> None:
    plan = FloorPlan.from_mapping(PLAN, source="t")
    # 45°: chord through a 0.2 m slab is 0.2·√2
    att = plan.attenuation_db(np.array([2.0, 2.0]), np.array([8.0, 8.0]))
    assert att == pytest.approx(0.2 * np.sqrt(2) * 20.0)


def test_obstacle_diagonal_and_endpoint_inside() -> None:
    plan = FloorPlan.from_mapping(PLAN, source="t")
    tx = np.array([[9.0, 9.0], [10.25, 10.25], [11.0, 11.0]])
    rx = np.array([[11.0, 11.0], [12.0, 10.25], [12.0, 12.0]])
    att = plan.attenuation_db(tx, rx)
    assert att[0] == pytest.approx(0.5 * np.sqrt(2) * 30.0)
    assert att[1] == pytest.approx(0.25 * 30.0)  # starts inside, leaves after 0.25 m
    assert att[2] == 0.0


def test_non_convex_polygon_chord() -> None:
    # U shape: two prongs, a horizontal segment through both prongs and the gap
    u = np.array([[0, 0], [3, 0], [3, 3], [2, 3], [2, 1], [1, 1], [1, 3], [0, 3]], float)
    length = chord_length_m(u, np.array([[-1.0, 2.0]]), np.array([[4.0, 2.0]]))
    assert length[0] == pytest.approx(2.0)


def test_decay_grid_integral_matches_cells(tmp_path: Path) -> None:
    grid = np.zeros((4, 4))
    grid[1, 2] = 10.0  # cell x∈[2,3), y∈[1,2)
    np.save(tmp_path / "g.npy", grid)
    data = {"name": "g", "bounds_m": [0, 0, 4, 4],
            "decay_grid": {"origin_m": [0, 0], "cell_m": 1.0, "file": "g.npy"}}
    (tmp_path / "plan.yaml").write_text(yaml.safe_dump(data))
    plan = FloorPlan.from_yaml(tmp_path / "plan.yaml")
    att = plan.attenuation_db(np.array([[0.0, 1.5], [0.0, 0.0]]), np.array([[4.0, 1.5], [4.0, 4.0]]))
    assert att[0] == pytest.approx(10.0)
    assert att[1] == pytest.approx(0.0, abs=1e-9)  # the diagonal only touches a corner of that cell
    r = plan.rasterize(1.0)
    assert r.shape == (4, 4) and r[1, 2] == 10.0 and r.sum() == 10.0


def test_rasterize_and_contains() -> None:
    plan = FloorPlan.from_mapping(PLAN, source="t")
    r = plan.rasterize(0.1, (0.0, 0.0), (200, 400))
    assert r.shape == (200, 400)
    assert r[102, 102] == pytest.approx(30.0)  # inside the column
    assert r[50, 50] == pytest.approx(20.0)  # inside the wall at y = 5.05
    assert plan.contains(np.array([[10.2, 10.2], [1.0, 1.0]])).tolist() == [True, False]


def test_campaign_section_and_errors(tmp_path: Path) -> None:
    (tmp_path / "c.yaml").write_text(yaml.safe_dump({"floor_plan": PLAN}))
    assert FloorPlan.from_yaml(tmp_path / "c.yaml").name == "basement"
    bad = dict(PLAN, walls=[{"points": [[0, 0]], "thickness_m": 0.2, "attenuation_db_per_m": 1}])
    with pytest.raises(FloorPlanError, match=r"walls\[0\]\.points"):
        FloorPlan.from_mapping(bad, source="plan.yaml")
    bad = dict(PLAN, obstacles=[{"polygon": [[0, 0], [1, 0], [1, 1]], "attenuation_db_per_m": -1}])
    with pytest.raises(FloorPlanError, match="attenuation_db_per_m"):
        FloorPlan.from_mapping(bad, source="plan.yaml")
    with pytest.raises(FloorPlanError, match="cannot read"):
        FloorPlan.from_yaml(tmp_path / "missing.yaml")


@settings(max_examples=60, deadline=None)
@given(st.floats(0, 2 * np.pi), st.floats(0.05, 0.95), st.floats(0.05, 0.95))
def test_chord_through_square_matches_brute_force(angle: float, fx: float, fy: float) -> None:
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    centre = np.array([fx, fy])
    a = centre - 3 * np.array([np.cos(angle), np.sin(angle)])
    b = centre + 3 * np.array([np.cos(angle), np.sin(angle)])
    exact = chord_length_m(square, a[None], b[None])[0]
    t = (np.arange(200000) + 0.5) / 200000
    p = a + t[:, None] * (b - a)
    inside = (p[:, 0] >= 0) & (p[:, 0] <= 1) & (p[:, 1] >= 0) & (p[:, 1] <= 1)
    assert exact == pytest.approx(inside.mean() * 6.0, abs=1e-3)


def test_convex_clipping_agrees_with_parity_crossings() -> None:
    from daq.floorplan import _chord_parity, _clip_convex

    rng = np.random.default_rng(0)
    quad = np.array([[0, 0], [2, 0.5], [2.5, 2], [0.5, 2.5]], float)
    a = rng.uniform(-2, 4, (20000, 2))
    b = rng.uniform(-2, 4, (20000, 2))
    ref = _chord_parity(quad, a, b)
    assert (ref > 0).mean() > 0.2
    np.testing.assert_allclose(_clip_convex(quad, a, b), ref, atol=1e-9)
    np.testing.assert_allclose(_clip_convex(quad[::-1].copy(), a, b), ref, atol=1e-9)


def test_rasterized_plan_integrates_like_the_polygons() -> None:
    from daq.floorplan import DecayGrid, grid_line_integral

    plan = FloorPlan.from_mapping(PLAN, source="t")
    cell = 0.02
    grid = DecayGrid((0.0, 0.0), cell, plan.rasterize(cell, (0.0, 0.0), (750, 1000)))
    rng = np.random.default_rng(1)
    a = rng.uniform([0, 0], [20, 15], (200, 2))
    b = rng.uniform([0, 0], [20, 15], (200, 2))
    exact = plan.attenuation_db(a, b)
    approx = grid_line_integral(grid, a, b)
    assert (exact > 0).sum() > 50
    # at most a cell diagonal misassigned at each of the 2 boundary crossings of each polygon
    bound = 2 * (30.0 + 20.0) * cell * np.sqrt(2)
    err = np.abs(exact - approx)
    assert np.max(err) < bound and np.median(err[exact > 0]) < bound / 4
