"""The static layer: a Nav2 map_server map read from YAML + image, as Nav2 costs.

Reading follows nav2_map_server's ``loadMapYaml`` / ``loadMapFromFile`` rule for rule, so a map
that works with a stock Nav2 gives the same cells here:

* YAML keys ``image`` (relative to the YAML's folder), ``resolution``, ``origin`` [x, y, yaw],
  ``negate``, ``occupied_thresh``, ``free_thresh`` are required; ``mode`` defaults to trinary.
* shade = mean of the colour channels / max value (plus the alpha channel in trinary mode, as
  map_server averages it in); occupancy p = 1 - shade, or shade when ``negate``.
* trinary: p > occupied_thresh -> 100, p < free_thresh -> 0, else -1 (unknown). scale: the same,
  with a translucent pixel unknown and values in between scaled to 1..99. raw: round(shade*255)
  when in 0..100, else unknown.
* image row 0 is the top of the map (largest y), so rows are flipped: grid row 0 is origin y.

Occupancy then becomes cost by Nav2 StaticLayer's ``interpretValue`` (lethal threshold, trinary
costmap, track_unknown_space). A map with a yaw in its origin is rejected: ``GridSpec`` and the
patch lattice are axis-aligned in the map frame, and Nav2's costmap ignores the yaw too, so a
rotated map would silently misplace every cell.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from navpatch.shared import yamlio
from navpatch.shared.grid import GridSpec

from .config import FusionConfig

FREE = 0
LETHAL = 254
UNKNOWN = 255
OCC_UNKNOWN = -1
OCC_OCCUPIED = 100
MAP_MODES = ("trinary", "scale", "raw")
# map_saver's trinary pixel values (occupied 0, free 254, unknown 205) and the classic thresholds
# that keep 205 unknown on reading (p = 50/255 = 0.196..., not below free_thresh 0.196).
_PIX_OCCUPIED, _PIX_FREE, _PIX_UNKNOWN = 0, 254, 205
_WRITE_OCCUPIED_THRESH, _WRITE_FREE_THRESH = 0.65, 0.196


@dataclass(frozen=True)
class MapMetadata:
    """The fields of a map_server YAML, image path resolved."""

    image_path: Path
    resolution_m: float
    origin_x_m: float
    origin_y_m: float
    origin_yaw_rad: float
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str = "trinary"


@dataclass(frozen=True, eq=False)
class StaticMap:
    """The static layer: a grid in the map frame and its Nav2 costs (row 0 at origin y)."""

    grid: GridSpec
    costs: np.ndarray  # (height, width) uint8: 0 free, 254 lethal, 255 unknown

    def __post_init__(self) -> None:
        if self.costs.shape != self.grid.shape or self.costs.dtype != np.uint8:
            raise ValueError(
                f"static costs must be uint8 of shape {self.grid.shape}, "
                f"got {self.costs.dtype} {self.costs.shape}"
            )


def read_map_yaml(path_yaml: str | Path) -> MapMetadata:
    """Parse a map_server YAML; ValueError names the missing or malformed key."""
    path_yaml = Path(path_yaml).expanduser()
    try:
        doc = yamlio.safe_load(path_yaml.read_text())
    except OSError as e:
        raise ValueError(f"cannot read map YAML {path_yaml}: {e}") from e
    except yaml.YAMLError as e:
        raise ValueError(f"map YAML {path_yaml} is not valid YAML: {e}") from e
    if not isinstance(doc, dict):
        raise ValueError(f"map YAML {path_yaml} must hold a mapping, got {type(doc).__name__}")

    def need(key: str):
        if key not in doc or doc[key] is None:
            raise ValueError(f"map YAML {path_yaml} lacks the required key {key!r}")
        return doc[key]

    image = need("image")
    if not isinstance(image, str) or not image:
        raise ValueError(f"map YAML {path_yaml}: 'image' must be a non-empty file name")
    origin = need("origin")
    if not isinstance(origin, list | tuple) or len(origin) != 3:
        raise ValueError(f"map YAML {path_yaml}: 'origin' must be [x, y, yaw], got {origin!r}")
    mode = str(doc.get("mode", "trinary")).lower()
    if mode not in MAP_MODES:
        raise ValueError(f"map YAML {path_yaml}: mode {mode!r} is not one of {MAP_MODES}")
    try:
        resolution = float(need("resolution"))
        ox, oy, yaw = (float(v) for v in origin)
        occupied, free = float(need("occupied_thresh")), float(need("free_thresh"))
        negate = bool(int(need("negate")))
    except (TypeError, ValueError) as e:
        raise ValueError(f"map YAML {path_yaml}: malformed number: {e}") from e
    if not (resolution > 0 and np.isfinite([resolution, ox, oy, yaw]).all()):
        raise ValueError(f"map YAML {path_yaml}: resolution must be > 0 and origin finite")
    if not 0.0 <= free < occupied <= 1.0:
        raise ValueError(
            f"map YAML {path_yaml}: need 0 <= free_thresh < occupied_thresh <= 1, "
            f"got {free}, {occupied}"
        )
    image_path = Path(image).expanduser()
    if not image_path.is_absolute():
        image_path = path_yaml.parent / image_path
    return MapMetadata(image_path, resolution, ox, oy, yaw, negate, occupied, free, mode)


def image_to_occupancy(image: np.ndarray, meta: MapMetadata) -> np.ndarray:
    """OccupancyGrid values (int8, -1/0..100) of a map image, rows flipped to grid order."""
    img = np.asarray(image)
    max_value = float(np.iinfo(img.dtype).max) if img.dtype.kind in "ui" else 1.0
    img = img.astype(np.float64) / max_value
    if img.ndim == 2:
        color, alpha = img[:, :, None], None
    elif img.ndim == 3 and img.shape[2] in (1, 3, 4):
        color = img[:, :, :3] if img.shape[2] >= 3 else img
        alpha = img[:, :, 3] if img.shape[2] == 4 else None
    else:
        raise ValueError(f"map image must be gray, BGR or BGRA, got shape {img.shape}")
    channels = color.shape[2]
    total = color.sum(axis=2)
    if meta.mode == "trinary" and alpha is not None:
        total, channels = total + alpha, channels + 1
    shade = total / channels
    occ = shade if meta.negate else 1.0 - shade

    out = np.full(shade.shape, OCC_UNKNOWN, dtype=np.int8)
    if meta.mode == "raw":
        percent = np.round(shade * 255.0)
        known = (percent >= 0) & (percent <= OCC_OCCUPIED)
        out[known] = percent[known].astype(np.int8)
    else:
        occupied = occ > meta.occupied_thresh
        free = occ < meta.free_thresh
        if meta.mode == "scale":
            between = ~occupied & ~free
            scaled = (occ - meta.free_thresh) / (meta.occupied_thresh - meta.free_thresh) * 100.0
            out[between] = np.rint(scaled[between]).astype(np.int8)
        out[occupied] = OCC_OCCUPIED
        out[free] = 0
        if meta.mode == "scale" and alpha is not None:
            out[alpha < 1.0] = OCC_UNKNOWN
    return np.ascontiguousarray(out[::-1])


def occupancy_to_static_costs(
    occupancy: np.ndarray,
    track_unknown_space: bool = True,
    lethal_threshold: int = 100,
    trinary_costmap: bool = True,
) -> np.ndarray:
    """Nav2 StaticLayer ``interpretValue`` over a whole grid of occupancy values."""
    value = np.asarray(occupancy).astype(np.int8).view(np.uint8)  # -1 -> 255, as Nav2 reads it
    if trinary_costmap:
        costs = np.where(value >= lethal_threshold, LETHAL, FREE).astype(np.uint8)
    else:
        scaled = (value.astype(np.float64) / lethal_threshold * LETHAL).astype(np.uint8)
        costs = np.where(value >= lethal_threshold, LETHAL, scaled).astype(np.uint8)
    costs[value == UNKNOWN] = UNKNOWN if track_unknown_space else FREE
    return costs


def load_map(
    path_yaml: str | Path,
    track_unknown_space: bool = True,
    lethal_threshold: int = 100,
    trinary_costmap: bool = True,
    frame_id: str = "map",
) -> StaticMap:
    """Load a map_server map (YAML + PGM/PNG) into a ``StaticMap``."""
    meta = read_map_yaml(path_yaml)
    if abs(meta.origin_yaw_rad) > 1e-9:
        raise ValueError(
            f"map {path_yaml} has origin yaw {meta.origin_yaw_rad} rad; only axis-aligned maps "
            "(yaw 0) are supported, as the costmap grid and the patch lattice have no rotation"
        )
    if not meta.image_path.is_file():
        raise ValueError(f"map image {meta.image_path} named by {path_yaml} does not exist")
    image = cv2.imread(str(meta.image_path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f"map image {meta.image_path} could not be decoded")
    occupancy = image_to_occupancy(image, meta)
    costs = occupancy_to_static_costs(
        occupancy, track_unknown_space, lethal_threshold, trinary_costmap
    )
    grid = GridSpec(
        frame_id,
        meta.resolution_m,
        meta.origin_x_m,
        meta.origin_y_m,
        width=costs.shape[1],
        height=costs.shape[0],
    )
    return StaticMap(grid, costs)


def empty_map(grid: GridSpec) -> StaticMap:
    """An all-free static map on ``grid``: nothing known to block, nothing unknown."""
    return StaticMap(grid, np.zeros(grid.shape, dtype=np.uint8))


def static_map_from_config(config: FusionConfig) -> StaticMap:
    """The static map that a configuration names: its YAML, or an empty map of default size."""
    if config.map_yaml is not None:
        return load_map(
            config.map_yaml,
            config.track_unknown_space,
            config.static_lethal_threshold,
            config.static_trinary_costmap,
            config.frame_id,
        )
    res = config.resolution_m
    grid = GridSpec(
        config.frame_id,
        res,
        config.default_origin_x_m,
        config.default_origin_y_m,
        width=round(config.default_map_width_m / res),
        height=round(config.default_map_height_m / res),
    )
    return empty_map(grid)


def write_map(path_yaml: str | Path, grid: GridSpec, costs: np.ndarray) -> Path:
    """Write ``costs`` as a trinary map_server map: ``<name>.yaml`` beside ``<name>.pgm``.

    LETHAL 254 is written occupied, UNKNOWN 255 unknown, every other cost free: inflation (253)
    and soft costs are derived layers that Nav2 recomputes, not map content. Pixels and the
    thresholds are map_saver's, with free_thresh 0.196 so that unknown reads back as unknown.
    Returns the YAML path, the one to load.
    """
    costs = np.asarray(costs)
    if costs.shape != grid.shape:
        raise ValueError(f"costs of shape {costs.shape} do not match grid {grid.shape}")
    path_yaml = Path(path_yaml)
    image_path = path_yaml.with_suffix(".pgm")
    pixels = np.full(costs.shape, _PIX_FREE, dtype=np.uint8)
    pixels[costs == LETHAL] = _PIX_OCCUPIED
    pixels[costs == UNKNOWN] = _PIX_UNKNOWN
    if not cv2.imwrite(str(image_path), np.ascontiguousarray(pixels[::-1])):
        raise ValueError(f"could not write map image {image_path}")
    doc = {
        "image": image_path.name,
        "mode": "trinary",
        "resolution": float(grid.resolution_m),
        "origin": [float(grid.origin_x_m), float(grid.origin_y_m), 0.0],
        "negate": 0,
        "occupied_thresh": _WRITE_OCCUPIED_THRESH,
        "free_thresh": _WRITE_FREE_THRESH,
    }
    path_yaml.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path_yaml
