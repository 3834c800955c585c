"""UMBmark formulas against the noise-free square model: sign patterns, exactness, two passes, refusal."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).parent))
from squaremodel import square_error, wheel_scales

from daq.localization.umbmark import (
    SquareRun,
    UmbmarkError,
    apply_correction,
    check_first_pass,
    evaluate,
    wheel_split,
)

L_MM = 4000.0
B_MM = 400.0


def runs_for(wheelbase_true: float, wheelbase_odo: float, ratio_true: float, ratio_odo: float = 1.0, side: float = L_MM) -> list[SquareRun]:
    sl, sr = wheel_scales(ratio_true, ratio_odo)
    return [SquareRun(d, *square_error(d, side, wheelbase_true, wheelbase_odo, sl, sr)) for d in ("cw", "ccw")]


def test_pure_wheelbase_error_pattern_x_equal_y_opposite() -> None:
    res = evaluate(runs_for(404.0, B_MM, 1.0), L_MM, B_MM)
    assert res.x_cw_mm == pytest.approx(-122, abs=1.5) and res.x_ccw_mm == pytest.approx(-122, abs=1.5)
    assert res.y_cw_mm == pytest.approx(-128, abs=1.5) and res.y_ccw_mm == pytest.approx(128, abs=1.5)
    assert res.x_cw_mm == pytest.approx(res.x_ccw_mm, rel=1e-6)
    assert res.y_cw_mm == pytest.approx(-res.y_ccw_mm, rel=1e-6)
    assert res.wheel_ratio == pytest.approx(1.0, abs=1e-9)


def test_pure_diameter_error_pattern_x_opposite_y_same_sign() -> None:
    res = evaluate(runs_for(B_MM, B_MM, 1.0046), L_MM, B_MM)
    for got, want in [(res.x_cw_mm, -339), (res.y_cw_mm, -408), (res.x_ccw_mm, 390), (res.y_ccw_mm, -324)]:
        assert got == pytest.approx(want, rel=0.01)
    assert math.copysign(1, res.x_cw_mm) == -math.copysign(1, res.x_ccw_mm)
    assert math.copysign(1, res.y_cw_mm) == math.copysign(1, res.y_ccw_mm)
    assert res.wheel_ratio == pytest.approx(1.0046, abs=1e-4)


@pytest.mark.parametrize("e_b", [0.97, 0.985, 0.995, 1.005, 1.01, 1.02, 1.03])
def test_pure_wheelbase_error_recovered_within_1e3(e_b: float) -> None:
    res = evaluate(runs_for(B_MM * e_b, B_MM, 1.0), L_MM, B_MM)
    assert res.wheelbase_ratio == pytest.approx(e_b, abs=1e-3)


def test_two_passes_converge() -> None:
    ratio_true, b_true = 1.00456, B_MM * 1.01
    first = evaluate(runs_for(b_true, B_MM, ratio_true), L_MM, B_MM)
    check_first_pass(first)
    assert first.e_max_syst_mm == pytest.approx(705, rel=0.02)
    assert first.wheel_ratio == pytest.approx(1.00456, abs=1e-4)
    assert first.wheelbase_ratio == pytest.approx(1.0106, abs=3e-4)
    ratio1, b1 = apply_correction(1.0, B_MM, first)
    second = evaluate(runs_for(b_true, b1, ratio_true, ratio1), L_MM, b1)
    assert second.e_max_syst_mm < 15.0
    ratio2, b2 = apply_correction(ratio1, b1, second)
    third = evaluate(runs_for(b_true, b2, ratio_true, ratio2), L_MM, b2)
    assert third.e_max_syst_mm < 1.0
    assert ratio2 == pytest.approx(ratio_true, abs=1e-5)
    assert b2 / b_true == pytest.approx(1.0, abs=1e-4)


def test_geometric_track_start_is_refused() -> None:
    # odometry at the geometric 400 mm while the effective track is 588 mm (spec §6)
    res = evaluate(runs_for(588.0, 400.0, 1.0), L_MM, 400.0)
    with pytest.raises(UmbmarkError, match="run rotation test first"):
        check_first_pass(res)


def test_non_finite_wheel_ratio_is_refused() -> None:
    res = evaluate([SquareRun("cw", 0.0, -4000.0), SquareRun("ccw", 0.0, -4000.0)], 500.0, 588.0)
    with pytest.raises(UmbmarkError, match="run rotation test first"):
        check_first_pass(res)


def test_bad_runs_are_named() -> None:
    with pytest.raises(UmbmarkError, match="CW and CCW"):
        evaluate([SquareRun("cw", 1.0, 2.0)], L_MM, B_MM)
    with pytest.raises(UmbmarkError, match="direction"):
        SquareRun("left", 1.0, 2.0)
    with pytest.raises(UmbmarkError, match="NaN"):
        evaluate([SquareRun("cw", math.nan, 2.0), SquareRun("ccw", 1.0, 2.0)], L_MM, B_MM)


def test_wheel_split_keeps_the_mean() -> None:
    c_l, c_r = wheel_split(1.02)
    assert (c_l + c_r) / 2 == pytest.approx(1.0)
    assert c_r / c_l == pytest.approx(1.02)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    ratio=st.floats(0.98, 1.02),
    wheelbase_err=st.floats(0.97, 1.03),
    side=st.sampled_from([2000.0, 4000.0]),
)
def test_two_passes_recover_random_truths(ratio: float, wheelbase_err: float, side: float) -> None:
    b0 = 588.0
    b_true = b0 * wheelbase_err
    first = evaluate(runs_for(b_true, b0, ratio, side=side), side, b0)
    check_first_pass(first)
    r1, b1 = apply_correction(1.0, b0, first)
    second = evaluate(runs_for(b_true, b1, ratio, r1, side=side), side, b1)
    r2, b2 = apply_correction(r1, b1, second)
    assert abs(r2 - ratio) <= 1e-3
    assert abs(b2 / b_true - 1.0) <= 3e-3
    final = evaluate(runs_for(b_true, b2, ratio, r2, side=side), side, b2)
    assert final.e_max_syst_mm <= max(0.1 * first.e_max_syst_mm, 1e-6)
    assert final.e_max_syst_mm <= 20.0
