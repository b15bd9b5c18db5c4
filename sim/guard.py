"""The footprint guard: keeps a velocity command from driving the robot into an obstacle cell.

It stands in for the footprint check of TEB (see ``FootprintGuard``); the navigation controller
(``navpatch.sim.follower``) sends every command through it, path following and recovery alike.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from .navconfig import NavConfig


class FootprintGuard:
    """Keeps a command from driving the footprint into an obstacle cell of the costmap.

    The global path is planned for a disc of the robot's half width, so in a tight spot the
    0.74 m long footprint can still clip a door jamb while the follower cuts in. Like the
    footprint checks of TEB and DWB, the guard predicts the motion under a command (from the
    current velocity, within the acceleration limits) over ``guard_horizon_s`` and counts the
    footprint's perimeter points that fall on obstacle cells; a command is safe when no
    predicted pose touches more of them than the robot touches now (so a robot that a new
    patch already overlaps can still move out). It tries the command, then the same turn rate
    at half and a quarter of the speed (a tighter arc that aligns the robot first), then
    turning in place either way, then stopping.
    """

    def __init__(self, config: NavConfig) -> None:
        self.config = config
        pad = config.guard_margin_m
        hl, hw = 0.5 * config.footprint_length_m + pad, 0.5 * config.footprint_width_m + pad
        corners = np.array([[hl, -hw], [hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
        points = []
        for a, b in itertools.pairwise(corners):
            n = max(1, math.ceil(np.linalg.norm(b - a) / 0.04))
            points.append(a + (b - a) * np.arange(n)[:, None] / n)
        self.perimeter = np.concatenate(points)  # (P, 2) in the robot frame, <= 4 cm apart

    def touches(self, pose, velocity, command, obstacle: np.ndarray, grid) -> np.ndarray:
        """Obstacle-cell perimeter points at t = 0 and at each predicted pose, the base moving
        from its ``velocity`` (v, omega) toward ``command`` within its acceleration limits."""
        cfg, horizon = self.config, self.config.guard_horizon_s
        (x, y, yaw), (v0, w0), (v1, w1) = pose, velocity, command
        reach = max(abs(v0), abs(v1)) * horizon / 0.04
        n = min(48, max(1, math.ceil(max(reach, max(abs(w0), abs(w1)) * horizon / 0.1))))
        t = np.linspace(0.0, horizon, n + 1)
        v = v0 + np.clip(v1 - v0, -cfg.max_accel_mps2 * t, cfg.max_accel_mps2 * t)
        w = w0 + np.clip(
            w1 - w0, -cfg.max_angular_accel_radps2 * t, cfg.max_angular_accel_radps2 * t
        )
        dt = horizon / n
        yaw_t = yaw + np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * dt)])
        heading = 0.5 * (yaw_t[1:] + yaw_t[:-1])
        step = 0.5 * (v[1:] + v[:-1]) * dt
        xs = x + np.concatenate([[0.0], np.cumsum(step * np.cos(heading))])
        ys = y + np.concatenate([[0.0], np.cumsum(step * np.sin(heading))])
        c, s = np.cos(yaw_t)[:, None], np.sin(yaw_t)[:, None]
        px, py = self.perimeter[:, 0], self.perimeter[:, 1]
        wx, wy = xs[:, None] + c * px - s * py, ys[:, None] + s * px + c * py
        rows, cols = grid.world_to_cell(np.stack([wx.ravel(), wy.ravel()], axis=1))
        inside = (rows >= 0) & (rows < grid.height) & (cols >= 0) & (cols < grid.width)
        hit = np.zeros(rows.shape, bool)
        hit[inside] = obstacle[rows[inside], cols[inside]]
        return hit.reshape(n + 1, -1).sum(axis=1)

    def filter(self, pose, velocity, command, obstacle: np.ndarray, grid) -> tuple[float, float]:
        """The first safe one of the command and its fallbacks; (0, 0) when none is."""
        v, w = command
        if self.config.guard_horizon_s <= 0 or (v == 0.0 and w == 0.0):
            return (v, w)
        w_turn = math.copysign(self.config.max_angular_speed_radps, w if w != 0.0 else 1.0)
        for candidate in [(v, w), (0.5 * v, w), (0.25 * v, w), (0.0, w_turn), (0.0, -w_turn)]:
            counts = self.touches(pose, velocity, candidate, obstacle, grid)
            if counts[1:].max() <= counts[0]:
                return candidate
        return (0.0, 0.0)
