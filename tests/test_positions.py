"""The shared motion argument check: shapes, NaN/inf, fps, one motion or several; messages name who and what."""

from __future__ import annotations

import numpy as np
import pytest

from kinetext.io.positions import check_motions, check_positions


def test_good_positions_come_back_as_float64_without_a_copy():
    p = np.zeros((4, 21, 3))
    assert check_positions(p, 12.5, "x") is p
    q = check_positions(np.ones((2, 21, 3), np.float32), 30, "x")
    assert q.dtype == np.float64 and q.shape == (2, 21, 3)


@pytest.mark.parametrize(
    ("positions", "fps", "message"),
    [
        (np.zeros((0, 21, 3)), 12.5, r"BVH export: positions must be \(frames>0, 21, 3\), got \(0, 21, 3\)"),
        (np.zeros((3, 20, 3)), 12.5, r"must be \(frames>0, 21, 3\), got \(3, 20, 3\)"),
        (np.zeros((21, 3)), 12.5, r"got \(21, 3\)"),
        (np.full((2, 21, 3), np.inf), 12.5, "BVH export: NaN or inf in positions"),
        (np.zeros((2, 21, 3)), 0.0, "BVH export: fps must be positive, got 0.0"),
        (np.zeros((2, 21, 3)), float("inf"), "fps must be positive, got inf"),
        (np.zeros((2, 21, 3)), float("nan"), "fps must be positive, got nan"),
    ],
)
def test_bad_input_is_one_clear_error(positions, fps, message):
    with pytest.raises(ValueError, match=message):
        check_positions(positions, fps, "BVH export")


def test_check_motions_takes_one_array_or_several():
    a, b = np.zeros((3, 21, 3)), np.ones((5, 21, 3), np.float32)
    one = check_motions(a, 10, "render")
    assert len(one) == 1 and one[0] is a
    two = check_motions([a, b], 10, "render")
    assert [m.shape[0] for m in two] == [3, 5] and all(m.dtype == np.float64 for m in two)
    with pytest.raises(ValueError, match="render: no motion given"):
        check_motions([], 10, "render")
    b[2, 4, 1] = np.nan
    with pytest.raises(ValueError, match="render: NaN or inf in motion 1"):
        check_motions([a, b], 10, "render")
