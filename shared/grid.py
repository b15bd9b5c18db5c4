"""Map grids and cell regions, the one spatial vocabulary of every stage.

Two things live here:

* ``GridSpec``: a finite raster in a frame (the costmap, a Nav2 map): resolution, the world
  position of cell (0, 0)'s corner, and its size. Row ``r`` is ``y``, column ``c`` is ``x``,
  exactly as a ROS ``OccupancyGrid`` lays out its data.
* ``Region``: a set of cells on the *world lattice* of a resolution: cell ``(i, j)`` covers
  ``[i*res, (i+1)*res) x [j*res, (j+1)*res)`` in its frame. Regions from different frames of the
  same stage line up cell for cell without any grid being agreed in advance, which is what the
  association and per-cell support of the patch stage need. Fusion maps a region into its costmap
  grid with ``GridSpec.region_indices``.

Regions are immutable; every set operation returns a new one. Cells are kept unique and sorted by
their 64-bit key, so set operations are ``numpy`` merges, not Python loops. A stage that already
holds sorted unique keys (a raster read in lattice order, a merge of two regions) builds its
region with ``Region.from_sorted_keys`` and skips the sort; deduplication sorts rather than
calling ``np.unique``, whose hash table is several times slower on a region's few thousand keys.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

_MASK32 = np.int64(0xFFFFFFFF)
_LITTLE_ENDIAN = sys.byteorder == "little"


def cell_keys(cells: np.ndarray) -> np.ndarray:
    """Pack (N, 2) integer lattice cells into sortable int64 keys (i in the high word)."""
    c = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    return (c[:, 0] << 32) | (c[:, 1] & _MASK32)


def keys_to_cells(keys: np.ndarray) -> np.ndarray:
    """Inverse of ``cell_keys``.

    On a little-endian machine a key's two 32-bit halves already are (j, i) as int32, so the
    cells are a reordered copy of the keys' memory instead of five arithmetic passes.
    """
    k = np.ascontiguousarray(keys, dtype=np.int64).reshape(-1)
    if _LITTLE_ENDIAN:
        return k.view(np.int32).reshape(-1, 2)[:, ::-1].copy()
    i = k >> 32
    j = (k & _MASK32).astype(np.int64)
    j = np.where(j >= 2**31, j - 2**32, j)
    return np.stack([i, j], axis=1).astype(np.int32)


def sorted_unique(keys: np.ndarray, kind: str = "quicksort") -> np.ndarray:
    """Ascending unique int64 keys by a sort and one comparison (``kind="stable"`` merges runs
    that are already sorted in linear time). ``np.unique`` gives the same array, but its hash
    table (numpy 2.x) takes about four times as long on the few thousand cells of a region."""
    s = np.sort(np.asarray(keys, dtype=np.int64).reshape(-1), kind=kind)
    if s.size < 2:
        return s
    keep = np.empty(s.size, dtype=bool)
    keep[0] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    return s[keep]


def raster_keys(mask_ij: np.ndarray, i0: int, j0: int) -> np.ndarray:
    """Sorted keys of the True cells of a raster indexed ``[i - i0, j - j0]`` (column-major
    lattice order, e.g. the transpose of a ``[row, col]`` image).

    ``nonzero`` lists cells by i, then by signed j, which is key order unless the raster's j
    range holds both signs (the low word is unsigned): only then are the keys sorted.
    """
    ii, jj = np.nonzero(mask_ij)
    keys = ((ii + i0) << 32) | ((jj + j0) & _MASK32)
    if j0 < 0 <= j0 + mask_ij.shape[1] - 1:
        keys.sort()
    return keys


@dataclass(frozen=True)
class GridSpec:
    """A finite raster: ``width`` columns along x, ``height`` rows along y."""

    frame_id: str
    resolution_m: float
    origin_x_m: float
    origin_y_m: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if not (self.resolution_m > 0 and np.isfinite(self.resolution_m)):
            raise ValueError(f"grid resolution must be a positive number, got {self.resolution_m}")
        if self.width < 0 or self.height < 0:
            raise ValueError(f"grid size must be non-negative, got {self.width}x{self.height}")
        if not (np.isfinite(self.origin_x_m) and np.isfinite(self.origin_y_m)):
            raise ValueError("grid origin must be finite")

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols), the numpy shape of the grid's data."""
        return (self.height, self.width)

    def lattice_offset(self) -> tuple[int, int]:
        """Lattice cell (i, j) of this grid's cell (col 0, row 0), rounded to the nearest cell."""
        return (
            round(self.origin_x_m / self.resolution_m),
            round(self.origin_y_m / self.resolution_m),
        )

    def world_to_cell(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of world points; may fall outside the grid."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        cols = np.floor((xy[:, 0] - self.origin_x_m) / self.resolution_m).astype(np.int64)
        rows = np.floor((xy[:, 1] - self.origin_y_m) / self.resolution_m).astype(np.int64)
        return rows, cols

    def region_indices(self, region: Region) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of a region's cells that fall inside this grid.

        The region's resolution must equal the grid's: patches are built on the costmap's
        resolution (SPEC: 0.05 m), so a mismatch is a configuration error, not a resampling job.
        """
        if not np.isclose(region.resolution_m, self.resolution_m, rtol=1e-6):
            raise ValueError(
                f"region resolution {region.resolution_m} m differs from grid "
                f"resolution {self.resolution_m} m"
            )
        i0, j0 = self.lattice_offset()
        cols = region.cells[:, 0].astype(np.int64) - i0
        rows = region.cells[:, 1].astype(np.int64) - j0
        inside = (cols >= 0) & (cols < self.width) & (rows >= 0) & (rows < self.height)
        return rows[inside], cols[inside]


@dataclass(frozen=True, eq=False)
class Region:
    """An immutable set of world-lattice cells of one resolution in one frame."""

    cells: np.ndarray  # (N, 2) int32, unique, sorted by cell key
    resolution_m: float
    frame_id: str = "map"

    # construction ---------------------------------------------------------------------------

    @classmethod
    def empty(cls, resolution_m: float, frame_id: str = "map") -> Region:
        return cls(np.zeros((0, 2), np.int32), resolution_m, frame_id)

    @classmethod
    def from_cells(cls, cells: np.ndarray, resolution_m: float, frame_id: str = "map") -> Region:
        """Region from any (N, 2) integer cells; duplicates are merged."""
        return cls.from_sorted_keys(sorted_unique(cell_keys(cells)), resolution_m, frame_id)

    @classmethod
    def from_keys(cls, keys: np.ndarray, resolution_m: float, frame_id: str = "map") -> Region:
        return cls.from_sorted_keys(sorted_unique(keys), resolution_m, frame_id)

    @classmethod
    def from_sorted_keys(
        cls, keys: np.ndarray, resolution_m: float, frame_id: str = "map"
    ) -> Region:
        """Region from cell keys that are already unique and ascending (the caller's promise,
        not checked): no sort, and the keys are kept for the set operations."""
        k = np.ascontiguousarray(keys, dtype=np.int64).reshape(-1)
        region = cls(keys_to_cells(k), resolution_m, frame_id)
        region.__dict__["keys"] = k  # fills the cached property
        return region

    @classmethod
    def from_points(cls, xy: np.ndarray, resolution_m: float, frame_id: str = "map") -> Region:
        """The cells that contain the given ground-plane points (rasterization by binning)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        finite = np.isfinite(xy)
        if not finite.all():
            xy = xy[finite.all(axis=1)]
        return cls.from_cells(np.floor(xy / resolution_m).astype(np.int64), resolution_m, frame_id)

    @classmethod
    def from_mask(
        cls, mask: np.ndarray, i0: int, j0: int, resolution_m: float, frame_id: str = "map"
    ) -> Region:
        """Region from a boolean raster; element [row, col] is lattice cell (i0 + col, j0 + row)."""
        m = np.asarray(mask, dtype=bool)
        return cls.from_sorted_keys(raster_keys(m.T, int(i0), int(j0)), resolution_m, frame_id)

    # views -----------------------------------------------------------------------------------

    @cached_property
    def keys(self) -> np.ndarray:
        return cell_keys(self.cells)

    def __len__(self) -> int:
        return int(self.cells.shape[0])

    @property
    def is_empty(self) -> bool:
        return len(self) == 0

    @property
    def area_m2(self) -> float:
        return len(self) * self.resolution_m**2

    @cached_property
    def centers(self) -> np.ndarray:
        """(N, 2) world coordinates of the cell centres."""
        return (self.cells.astype(np.float64) + 0.5) * self.resolution_m

    @cached_property
    def centroid(self) -> np.ndarray:
        """Mean of the cell centres (NaN for an empty region); read-only, computed once (a patch
        is compared with each new observation of its instance)."""
        c = np.array([np.nan, np.nan]) if self.is_empty else self.centers.mean(axis=0)
        c.setflags(write=False)
        return c

    def bbox(self) -> tuple[int, int, int, int]:
        """(i0, j0, width, height) of the smallest lattice box holding every cell."""
        if self.is_empty:
            return (0, 0, 0, 0)
        i, j = self.cells[:, 0], self.cells[:, 1]  # column reductions beat axis=0 ones
        # sorted by cell key, i in its high word: the first and the last cell bound i
        i0, i1, j0, j1 = int(i[0]), int(i[-1]), int(j.min()), int(j.max())
        return i0, j0, i1 - i0 + 1, j1 - j0 + 1

    def to_mask(self, pad: int = 0) -> tuple[np.ndarray, int, int]:
        """Boolean raster of the region with ``pad`` empty cells around it, and its (i0, j0)."""
        i0, j0, w, h = self.bbox()
        i0, j0 = i0 - pad, j0 - pad
        mask = np.zeros((h + 2 * pad, w + 2 * pad), dtype=np.uint8)
        if not self.is_empty:
            mask[self.cells[:, 1] - j0, self.cells[:, 0] - i0] = 1
        return mask, i0, j0

    # set algebra -----------------------------------------------------------------------------

    def _check(self, other: Region) -> None:
        # np.isclose(a, b, rtol=1e-9) in plain floats: |a - b| <= 1e-8 + 1e-9 * |b|
        a, b = self.resolution_m, other.resolution_m
        if a != b and not abs(a - b) <= 1e-8 + 1e-9 * abs(b):
            raise ValueError("regions of different resolutions cannot be combined")

    def union(self, other: Region) -> Region:
        self._check(other)
        keys = sorted_unique(np.concatenate([self.keys, other.keys]), kind="stable")
        return Region.from_sorted_keys(keys, self.resolution_m, self.frame_id)

    def intersection(self, other: Region) -> Region:
        self._check(other)
        keys = np.intersect1d(self.keys, other.keys, assume_unique=True)
        return Region.from_sorted_keys(keys, self.resolution_m, self.frame_id)

    def iou(self, other: Region) -> float:
        """Intersection over union of the two cell sets (0 when both are empty)."""
        self._check(other)
        inter = np.intersect1d(self.keys, other.keys, assume_unique=True).size
        union = len(self) + len(other) - inter
        return inter / union if union else 0.0

    def centroid_distance_m(self, other: Region) -> float:
        return float(np.linalg.norm(self.centroid - other.centroid))

    def min_distance_m(self, other: Region) -> float:
        """Smallest distance between a cell centre of each region (inf if either is empty)."""
        if self.is_empty or other.is_empty:
            return float("inf")
        small, large = (self, other) if len(self) <= len(other) else (other, self)
        dist, _ = cKDTree(large.centers).query(small.centers, k=1)
        return float(dist.min())

    def same_cells(self, other: Region) -> bool:
        return len(self) == len(other) and bool(np.array_equal(self.keys, other.keys))

    def __repr__(self) -> str:
        return f"Region({len(self)} cells @ {self.resolution_m} m, frame={self.frame_id!r})"
