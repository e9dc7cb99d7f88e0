"""The path column's text: float32 points read back bit for bit; a damaged field is named."""

import numpy as np
import pytest

from rfqd_jax.torso_path import decode_path, encode_path, row_path


def test_points_read_back_bit_for_bit():
    rng = np.random.default_rng(0)
    points = np.concatenate([rng.normal(size=(12, 2)), [[1e-9, -3.4e38], [-0.0, 1 / 3]]]).astype(np.float32)
    text = encode_path(points)
    assert text.count(";") == 13 and "," not in text  # one field of a csv row, unquoted
    decoded = decode_path(text)
    assert decoded.dtype == np.float32
    np.testing.assert_array_equal(decoded.view(np.uint32), points.view(np.uint32))
    assert encode_path(np.float32([[0.1, -2.5]])) == "0.1 -2.5"  # the shortest text of each float32


def test_a_row_without_a_path_is_its_straight_segment_and_a_damaged_one_is_named():
    row = {"start_x": 0.5, "start_y": -1.0, "x": 2.0, "y": 0.25}
    np.testing.assert_array_equal(row_path(row), [[0.5, -1.0], [2.0, 0.25]])
    np.testing.assert_array_equal(row_path({**row, "path": ""}), [[0.5, -1.0], [2.0, 0.25]])  # an empty field
    np.testing.assert_array_equal(row_path({**row, "path": "0.5 -1;1 0;2 0.25"}), [[0.5, -1.0], [1.0, 0.0], [2.0, 0.25]])
    for damaged in ("0.5 -1;oops", "0.5 -1;1", "1;2"):
        with pytest.raises(ValueError, match="not a torso path"):
            decode_path(damaged)
