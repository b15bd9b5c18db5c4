"""Nav2 cost <-> OccupancyGrid conversion, pinned to values worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from navpatch.services.bridge.convert import cost_to_occupancy, occupancy_to_cost


def test_cost_to_occupancy_table_values():
    costs = np.array([0, 1, 2, 100, 252, 253, 254, 255], dtype=np.uint8)
    # 1..252 -> 1 + 97 * (c - 1) // 251:
    #   c=1: 1 + 0 = 1;  c=2: 1 + 97 // 251 = 1;  c=100: 1 + 9603 // 251 = 1 + 38 = 39
    #   (251 * 38 = 9538 <= 9603 < 9789);  c=252: 1 + 97 * 251 // 251 = 98
    # specials: 0 -> 0, 253 -> 99, 254 -> 100, 255 -> -1
    occ = cost_to_occupancy(costs)
    assert occ.dtype == np.int8
    assert occ.tolist() == [0, 1, 1, 39, 98, 99, 100, -1]


def test_occupancy_to_cost_values():
    occ = np.array([-1, 0, 1, 25, 50, 75, 99, 100], dtype=np.int8)
    # v * 254 / 100 rounded half away from zero (C++ round):
    #   1 -> 2.54 -> 3;  25 -> 63.5 -> 64;  50 -> 127;  75 -> 190.5 -> 191 (not 190: no banker's
    #   rounding);  99 -> 251.46 -> 251;  100 -> 254;  -1 -> 255 unknown
    cost = occupancy_to_cost(occ)
    assert cost.dtype == np.uint8
    assert cost.tolist() == [255, 0, 3, 64, 127, 191, 251, 254]


def test_shapes_are_kept_and_specials_round_trip():
    costs = np.array([[0, 254], [255, 0]], dtype=np.uint8)
    occ = cost_to_occupancy(costs)
    assert occ.shape == (2, 2)
    assert occ.tolist() == [[0, 100], [-1, 0]]
    assert np.array_equal(occupancy_to_cost(occ), costs)


def test_invalid_values_are_rejected():
    with pytest.raises(ValueError, match=r"-1 or 0\.\.100"):
        occupancy_to_cost(np.array([0, 101], dtype=np.int8))
    with pytest.raises(ValueError, match=r"-1 or 0\.\.100"):
        occupancy_to_cost(np.array([-2], dtype=np.int8))
    with pytest.raises(ValueError, match=r"0\.\.255"):
        cost_to_occupancy(np.array([256]))
