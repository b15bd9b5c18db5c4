"""Pictures of a costmap that a newcomer can read: colours, legend, title and scale.

``render_costmap`` draws the cells (free white, inscribed grey, lethal black, unknown blue-grey,
each active patch's cells in its action's colour); ``annotate`` puts a title above the image, a
scale bar in its lower left corner and a legend of coloured swatches below it. ``costmap.png``
(``navpatch replay``) and ``map.png`` (``navpatch sim demo``) are both drawn with these, so the
two use the same colours and say so on the picture.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from navpatch.shared.grid import GridSpec
from navpatch.shared.messages import PatchSet

FONT = cv2.FONT_HERSHEY_SIMPLEX
ACTION_COLOURS_BGR = {"ADD": (40, 40, 220), "REMOVE": (60, 180, 60), "EXTEND": (0, 150, 255)}
FREE_BGR, INSCRIBED_BGR, LETHAL_BGR, UNKNOWN_BGR = (
    (255, 255, 255), (150, 150, 150), (0, 0, 0), (120, 100, 90),
)  # fmt: skip
COSTMAP_LEGEND: list[tuple[str, tuple[int, int, int]]] = [
    ("free", FREE_BGR),
    ("inflated (grey by cost)", (200, 200, 200)),
    ("inscribed", INSCRIBED_BGR),
    ("lethal", LETHAL_BGR),
    ("unknown", UNKNOWN_BGR),
    ("patch ADD (missing obstacle)", ACTION_COLOURS_BGR["ADD"]),
    ("patch REMOVE (passable, tinted)", ACTION_COLOURS_BGR["REMOVE"]),
    ("patch EXTEND (keep-out)", ACTION_COLOURS_BGR["EXTEND"]),
]
"""What each colour of ``render_costmap`` means, in drawing order."""


def render_costmap(costs: np.ndarray, grid: GridSpec, patches: PatchSet | None) -> np.ndarray:
    """BGR image of a costmap with patches coloured by action, row 0 at the top (max y)."""
    img = np.empty((*costs.shape, 3), np.uint8)
    img[:] = FREE_BGR
    soft = (costs > 0) & (costs < 253)
    img[soft] = np.stack([255 - costs[soft] // 2] * 3, axis=1)
    img[costs == 253] = INSCRIBED_BGR
    img[costs == 254] = LETHAL_BGR
    img[costs == 255] = UNKNOWN_BGR
    for p in sorted(patches.patches if patches else [], key=lambda p: p.action != "REMOVE"):
        rows, cols = grid.region_indices(p.region.to_region())
        colour = np.array(ACTION_COLOURS_BGR[p.action.value], np.uint8)
        if p.action.value == "REMOVE":  # show what lies under a clearing patch
            img[rows, cols] = (0.4 * img[rows, cols] + 0.6 * colour).astype(np.uint8)
        else:
            img[rows, cols] = colour
    img = img[::-1]
    scale = max(1, 800 // max(costs.shape))
    return cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)


def scale_bar(img: np.ndarray, metres_per_px: float, margin: int = 12) -> None:
    """A bar of a round length (0.5, 1, 2 or 5 m: about a fifth of the width) in the lower
    left corner, on a white box so that it reads on any cells."""
    target = img.shape[1] * metres_per_px / 5
    length_m = max(v for v in (0.5, 1.0, 2.0, 5.0, 10.0) if v <= max(target, 0.5))
    n = round(length_m / metres_per_px)
    h = img.shape[0]
    x0, y0 = margin, h - margin
    cv2.rectangle(img, (x0 - 6, y0 - 26), (x0 + n + 6, y0 + 6), (255, 255, 255), -1)
    cv2.rectangle(img, (x0, y0 - 6), (x0 + n, y0), (0, 0, 0), -1)
    label = f"{length_m:g} m"
    cv2.putText(img, label, (x0, y0 - 10), FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)


def legend_panel(
    lines: Sequence[tuple[str, tuple[int, int, int]]], width: int, swatch: bool = True
) -> np.ndarray:
    """Rows of ``(text, colour)``: a colour swatch and the text (``swatch=False``: text in the
    colour), on white, ``width`` pixels wide."""
    panel = np.full((18 * len(lines) + 10, width, 3), 255, np.uint8)
    for i, (text, colour) in enumerate(lines):
        y = 18 * (i + 1)
        if swatch:
            cv2.rectangle(panel, (6, y - 11), (20, y + 1), colour, -1)
            cv2.rectangle(panel, (6, y - 11), (20, y + 1), (0, 0, 0), 1)
            cv2.putText(panel, text, (26, y), FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        else:
            cv2.putText(panel, text, (6, y), FONT, 0.45, colour, 1, cv2.LINE_AA)
    return panel


def annotate(
    img: np.ndarray,
    title: str,
    metres_per_px: float,
    legend: Sequence[tuple[str, tuple[int, int, int]]] = COSTMAP_LEGEND,
) -> np.ndarray:
    """``img`` with a scale bar, a title strip above and a legend below (a new image)."""
    img = img.copy()
    scale_bar(img, metres_per_px)
    top = np.full((28, img.shape[1], 3), 255, np.uint8)
    cv2.putText(top, title, (6, 19), FONT, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([top, img, legend_panel(legend, img.shape[1])])


def costmap_picture(
    costs: np.ndarray, grid: GridSpec, patches: PatchSet | None, title: str
) -> np.ndarray:
    """``costmap.png``: the rendered costmap with its title, scale (map frame, x right, y up)
    and legend."""
    img = render_costmap(costs, grid, patches)
    metres_per_px = grid.resolution_m * costs.shape[0] / img.shape[0]
    return annotate(img, f"{title} (map frame: x right, y up)", metres_per_px)
