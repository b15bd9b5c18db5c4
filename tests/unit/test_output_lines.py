"""What the commands print and draw for a person: the shutdown line in words, one log format,
the costmap picture's title, scale and legend."""

from __future__ import annotations

import logging

import numpy as np

from navpatch.picture import COSTMAP_LEGEND, costmap_picture, render_costmap
from navpatch.progress import exit_summary
from navpatch.runtime import LOG_FORMAT
from navpatch.shared.grid import GridSpec


def test_exit_summary_in_words():
    assert exit_summary({"vlm[0]": 0, "fusion[0]": 0}) == "stopped: all 2 services exited cleanly"
    line = exit_summary({"vlm[0]": 0, "fusion[0]": 1, "bridge[0]": -9})
    assert line == (
        "stopped: 1 exited cleanly; fusion[0] exited with status 1, bridge[0] ended by SIGKILL"
    )
    assert "{" not in line


def test_one_log_format():
    record = logging.LogRecord("navpatch.launcher", logging.INFO, "", 0, "service x", (), None)
    line = logging.Formatter(LOG_FORMAT).format(record)
    assert line.endswith(" INFO navpatch.launcher: service x")


def test_costmap_picture_has_title_scale_and_legend():
    grid = GridSpec(
        frame_id="map", origin_x_m=0.0, origin_y_m=0.0, resolution_m=0.05, width=100, height=80
    )
    costs = np.zeros((80, 100), np.uint8)
    costs[:, 0] = 254
    costs[0, :] = 255
    plain = render_costmap(costs, grid, None)
    picture = costmap_picture(costs, grid, None, "test")
    assert picture.shape[1] == plain.shape[1]
    # a title strip above and one legend row per entry below
    assert picture.shape[0] >= plain.shape[0] + 28 + 18 * len(COSTMAP_LEGEND)
    assert "unknown" in [text for text, _ in COSTMAP_LEGEND]
    # the scale bar: black pixels in the lower left corner of the map, on a white box
    map_part = picture[28 : 28 + plain.shape[0]]
    corner = map_part[-20:, 10:60]
    assert (corner == 0).all(axis=2).any() and (corner == 255).all(axis=2).any()
