"""The fusion core: static layer + LiDAR obstacle layer + active patches -> corrected costmap.

SPEC's fusion rules, in the order ``compose`` applies them:

1. master = static layer, combined by maximum with the live obstacle layer; REMOVE cells take
   their obstacle marks out first, so REMOVE clears the obstacle layer only and never touches a
   static LETHAL 254 or UNKNOWN 255 cell.
2. ADD and EXTEND cells become LETHAL 254, over whatever is there (a REMOVE on the same cell, an
   UNKNOWN static cell: the paper makes them non-traversable, and UNKNOWN may be traversable to
   a planner that allows unknown space).
3. inflation: cells within inflation_radius_m of a LETHAL cell become INSCRIBED 253; LETHAL and
   UNKNOWN are kept.

The static layer and its own inflation are computed once (static cells are never cleared, so
their inflation is always in the result); a compose copies that base, writes the obstacle window
and the patch cells, and inflates only around what it wrote. The patch overlay is rasterised
when the patch set changes, not per publish.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, NamedTuple

import numpy as np

from navpatch.shared.grid import GridSpec, Region

from .config import FusionConfig
from .obstacle_layer import ObstacleLayer
from .overlay import LETHAL, PatchOverlay, inflate, inflation_kernel, merge_boxes
from .static_map import UNKNOWN, StaticMap, static_map_from_config


class Layers(NamedTuple):
    """A composed costmap and its label image (0 none, 1 ADD, 2 REMOVE, 3 EXTEND per cell)."""

    costs: np.ndarray
    labels: np.ndarray


class FusionCore:
    """Holds the layers of one costmap and composes the corrected costmap on demand."""

    def __init__(self, config: FusionConfig, static_map: StaticMap | None = None) -> None:
        """Build the core on ``static_map``, or on the map the configuration names."""
        self.config = config
        self.static = static_map if static_map is not None else static_map_from_config(config)
        if not np.isclose(self.static.grid.resolution_m, config.resolution_m, rtol=1e-6):
            raise ValueError(
                f"static map resolution {self.static.grid.resolution_m} m differs from the "
                f"configured costmap resolution {config.resolution_m} m"
            )
        self.obstacles = ObstacleLayer(self.grid, config)
        self.overlay = PatchOverlay(self.grid)
        self._kernel = inflation_kernel(config.inflation_radius_m, self.grid.resolution_m)
        self._base = self.static.costs.copy()
        inflate(self._base, self._kernel)

    @property
    def grid(self) -> GridSpec:
        return self.static.grid

    @property
    def n_patches(self) -> int:
        return self.overlay.n_patches

    def set_patches(self, patches: Iterable[tuple[Any, Region]]) -> None:
        """Replace the active patch list with (action, region) pairs.

        The action is "ADD", "REMOVE" or "EXTEND", or an enum member whose value is one of
        them. Regions seen in the previous list are not rasterised again.
        """
        self.overlay = PatchOverlay(self.grid, patches, cache=self.overlay.raster_by_region)

    def update_lidar(
        self, points_map: np.ndarray, sensor_origin_xy: np.ndarray, stamp: float
    ) -> None:
        """Fold a LiDAR scan, already in the map frame, into the obstacle layer."""
        self.obstacles.update(points_map, sensor_origin_xy, stamp)

    def update_scan(
        self, points_lidar: np.ndarray, map_from_lidar: np.ndarray, stamp: float
    ) -> None:
        """Fold a LiDAR scan in its own frame, given the 4 x 4 map_from_lidar at its stamp."""
        t = map_from_lidar
        pts = np.asarray(points_lidar).astype(np.float64) @ t[:3, :3].T + t[:3, 3]
        self.update_lidar(pts, t[:2, 3], stamp)

    def compose(self, stamp: float) -> np.ndarray:
        """The corrected costmap at sensor time ``stamp``, a new (rows, cols) uint8 array."""
        out = self._base.copy()
        overlay = self.overlay
        touched = list(overlay.lethal_boxes)

        # 1. obstacle layer, less the REMOVE cells, by maximum over the static layer
        live = self.obstacles.live_window(stamp)
        if live is not None:
            box, marks = live
            r0, r1, c0, c1 = box
            marks &= ~overlay.remove_mask[r0:r1, c0:c1]
            if not self.config.obstacle_overrides_unknown:
                marks &= self.static.costs[r0:r1, c0:c1] != UNKNOWN
            np.putmask(out[r0:r1, c0:c1], marks, LETHAL)
            touched.append(box)

        # 2. ADD and EXTEND: lethal, winning over REMOVE
        out.put(overlay.lethal_flat, LETHAL)

        # 3. inflation around what steps 1 and 2 wrote (the static layer's is in the base)
        if self._kernel is not None:
            for box in merge_boxes(touched, self._kernel.shape[0] // 2):
                inflate(out, self._kernel, box)
        return out

    def compose_layers(self, stamp: float) -> Layers:
        """The corrected costmap and the read-only label image of the active patches."""
        return Layers(self.compose(stamp), self.overlay.labels)
