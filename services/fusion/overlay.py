"""Rasterised patch overlay and inflation, the pieces that fusion composes per publish.

``PatchOverlay`` turns the active patch list into what each compose needs, once per patch-set
change rather than once per publish (SPEC publishes at 5 Hz while patches change rarely):

* the flat cell indices that ADD and EXTEND make LETHAL, and the bounding box of each patch,
  which is where their inflation can reach;
* a boolean mask of the REMOVE cells, which take cells out of the obstacle layer only;
* a label image (0 none, 1 ADD, 2 REMOVE, 3 EXTEND) for visualisation; on a cell several
  patches share, the later of REMOVE, ADD, EXTEND names it (ADD/EXTEND win as they do in cost).

Inflation gives INSCRIBED 253 to every cell whose centre lies within the radius of a LETHAL
cell's centre, and leaves LETHAL and UNKNOWN as they are. It is a dilation of the lethal mask
with a disc of cells (``cv2.dilate``) merged by maximum: 253 < 254 < 255, so the maximum keeps
lethal and unknown cells and raises every lower cost.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import cv2
import numpy as np

from navpatch.shared.grid import GridSpec, Region

ACTIONS = ("ADD", "REMOVE", "EXTEND")
LABELS = {"ADD": 1, "REMOVE": 2, "EXTEND": 3}
LETHAL = 254
INSCRIBED = 253
Box = tuple[int, int, int, int]  # (row0, row1, col0, col1), half-open
Raster = tuple[np.ndarray, Box]  # flat cell indices in the grid, their bounding box
RegionKey = tuple[str, float, bytes]
# a cv2 call costs about as much as handling this many cells: boxes merge below it (measured)
_CALL_COST_CELLS = 20_000


def action_name(action: Any) -> str:
    """'ADD', 'REMOVE' or 'EXTEND' from a string or an enum member with such a ``value``."""
    name = str(getattr(action, "value", action)).upper()
    if name not in ACTIONS:
        raise ValueError(f"unknown patch action {action!r}; valid actions are {ACTIONS}")
    return name


class PatchOverlay:
    """The active patches of one grid, rasterised once and reused by every compose."""

    def __init__(
        self,
        grid: GridSpec,
        patches: Iterable[tuple[Any, Region]] = (),
        cache: dict[RegionKey, Raster] | None = None,
    ) -> None:
        """Rasterise ``patches``; ``cache`` holds the rasters of an earlier overlay's regions.

        Regions are recognised by content, so a patch set that arrives again as new objects
        (each message decodes to fresh regions) costs no rasterising.
        """
        self.grid = grid
        old = cache or {}
        self.raster_by_region: dict[RegionKey, Raster] = {}
        flats: dict[str, list[np.ndarray]] = {a: [] for a in ACTIONS}
        self.lethal_boxes: list[Box] = []
        for action, region in patches:
            name = action_name(action)
            key = region_key(region)
            raster = self.raster_by_region.get(key) or old.get(key) or self._raster(region)
            self.raster_by_region[key] = raster
            flat, box = raster
            if flat.size == 0:
                continue
            flats[name].append(flat)
            if name != "REMOVE":
                self.lethal_boxes.append(box)
        self.n_patches = sum(len(v) for v in flats.values())
        self._flats = {a: _concat(v) for a, v in flats.items()}
        self.lethal_flat = np.concatenate([self._flats["ADD"], self._flats["EXTEND"]])
        self.remove_mask = np.zeros(grid.shape, dtype=bool)
        self.remove_mask.reshape(-1)[self._flats["REMOVE"]] = True
        self._labels: np.ndarray | None = None

    def _raster(self, region: Region) -> Raster:
        """Flat indices of the region's cells inside the grid, and their bounding box."""
        if region.frame_id != self.grid.frame_id:
            raise ValueError(
                f"patch region is in frame {region.frame_id!r}, the costmap in "
                f"{self.grid.frame_id!r}"
            )
        rows, cols = self.grid.region_indices(region)
        flat = (rows * self.grid.width + cols).astype(np.intp)
        if flat.size == 0:
            return flat, (0, 0, 0, 0)
        return flat, (int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1)

    @property
    def labels(self) -> np.ndarray:
        """Read-only (rows, cols) uint8 image of which action touched each cell."""
        if self._labels is None:
            labels = np.zeros(self.grid.shape, dtype=np.uint8)
            flat = labels.reshape(-1)
            for name in ("REMOVE", "ADD", "EXTEND"):
                flat[self._flats[name]] = LABELS[name]
            labels.setflags(write=False)
            self._labels = labels
        return self._labels


def region_key(region: Region) -> RegionKey:
    """What identifies a region's cells: frame, resolution and the sorted cell bytes."""
    return (region.frame_id, float(region.resolution_m), region.cells.tobytes())


def _concat(parts: Sequence[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.intp)


def inflation_kernel(radius_m: float, resolution_m: float) -> np.ndarray | None:
    """Disc of the cells whose centres lie within ``radius_m`` of the centre cell; None if 0 wide.

    Cell centres lie a whole number of cells apart, so offset (dr, dc) is inside exactly when
    dr^2 + dc^2 <= (radius / resolution)^2 (a tiny tolerance absorbs the float division).
    """
    r = radius_m / resolution_m + 1e-9
    n = int(np.floor(r))
    if n < 1:
        return None
    dr, dc = np.mgrid[-n : n + 1, -n : n + 1]
    return ((dr * dr + dc * dc) <= r * r).astype(np.uint8)


def merge_boxes(boxes: Sequence[Box], pad: int) -> list[Box]:
    """The boxes to inflate: one enclosing box when that is cheaper than one call per box."""
    if len(boxes) <= 1:
        return list(boxes)
    r0, r1, c0, c1 = zip(*boxes, strict=True)
    union = (max(r1) - min(r0) + 2 * pad) * (max(c1) - min(c0) + 2 * pad)
    separate = sum((b[1] - b[0] + 2 * pad) * (b[3] - b[2] + 2 * pad) for b in boxes)
    if union <= separate + _CALL_COST_CELLS * (len(boxes) - 1):
        return [(min(r0), max(r1), min(c0), max(c1))]
    return list(boxes)


def inflate(costs: np.ndarray, kernel: np.ndarray | None, box: Box | None = None) -> None:
    """Inflate the LETHAL cells of ``costs`` (inside ``box``, padded by the kernel) in place.

    Only the lethal cells inside the box are sources; give a box that holds every lethal cell
    whose inflation is not already in ``costs``.
    """
    if kernel is None:
        return
    pad = kernel.shape[0] // 2
    h, w = costs.shape
    r0, r1, c0, c1 = box if box is not None else (0, h, 0, w)
    r0, r1, c0, c1 = max(r0 - pad, 0), min(r1 + pad, h), max(c0 - pad, 0), min(c1 + pad, w)
    if r0 >= r1 or c0 >= c1:
        return
    window = costs[r0:r1, c0:c1]
    # numpy for the comparisons: cv2 reads a tiny array beside a scalar as a scalar itself
    grown = cv2.dilate((window == LETHAL).view(np.uint8), kernel)  # 0 / 1
    np.multiply(grown, INSCRIBED, out=grown)
    np.maximum(window, grown, out=window)
