"""Nav2 cost values <-> ROS OccupancyGrid values, exactly as Nav2 converts them.

* cost -> occupancy is Nav2's Costmap2DPublisher table: FREE 0 -> 0, INSCRIBED 253 -> 99,
  LETHAL 254 -> 100, UNKNOWN 255 -> -1, and 1..252 -> 1 + 97 * (c - 1) / 251 in integer
  arithmetic, so soft costs land in 1..98 and never collide with the special values.
* occupancy -> cost is what Nav2's costmap filters do with a mask: -1 -> UNKNOWN 255 and
  v -> round(v * 254 / 100) for v in 0..100, rounding half away from zero as C++ ``round`` does.
  Other values are not OccupancyGrid values and are rejected.

Both directions are 256-entry lookup tables built once, applied with ``np.take``.
"""

from __future__ import annotations

import numpy as np

FREE, INSCRIBED, LETHAL, UNKNOWN = 0, 253, 254, 255
OCC_UNKNOWN, OCC_OCCUPIED = -1, 100


def _cost_to_occupancy_table() -> np.ndarray:
    table = np.empty(256, dtype=np.int8)
    c = np.arange(1, 253)
    table[1:253] = 1 + (97 * (c - 1)) // 251
    table[FREE], table[INSCRIBED], table[LETHAL], table[UNKNOWN] = 0, 99, 100, OCC_UNKNOWN
    return table


def _occupancy_to_cost_table() -> np.ndarray:
    """Table indexed by the occupancy byte (int8 viewed as uint8: -1 is byte 255)."""
    table = np.full(256, UNKNOWN, dtype=np.uint8)
    v = np.arange(0, OCC_OCCUPIED + 1)
    table[v] = (v * LETHAL + 50) // 100  # round half up; exact for v >= 0
    return table


COST_TO_OCCUPANCY = _cost_to_occupancy_table()
OCCUPANCY_TO_COST = _occupancy_to_cost_table()
COST_TO_OCCUPANCY.setflags(write=False)
OCCUPANCY_TO_COST.setflags(write=False)


def cost_to_occupancy(costs: np.ndarray) -> np.ndarray:
    """OccupancyGrid values (int8, same shape) of Nav2 costs (uint8)."""
    costs = np.asarray(costs)
    if costs.dtype != np.uint8:
        if costs.size and (costs.min() < 0 or costs.max() > 255):
            raise ValueError("Nav2 costs must lie in 0..255")
        costs = costs.astype(np.uint8)
    return np.take(COST_TO_OCCUPANCY, costs)


def occupancy_to_cost(occupancy: np.ndarray) -> np.ndarray:
    """Nav2 costs (uint8, same shape) of OccupancyGrid values (int8: -1 or 0..100)."""
    occ = np.asarray(occupancy)
    if occ.size and (occ.min() < OCC_UNKNOWN or occ.max() > OCC_OCCUPIED):
        bad = np.unique(occ[(occ < OCC_UNKNOWN) | (occ > OCC_OCCUPIED)])
        raise ValueError(f"OccupancyGrid values must be -1 or 0..100, got {bad[:10].tolist()}")
    return np.take(OCCUPANCY_TO_COST, occ.astype(np.int8, copy=False).view(np.uint8))
