"""The simulated base: a unicycle with speed and acceleration limits and a rectangular footprint.

The paper's Ranger Mini V3 is a four-wheel-steering base that can turn in place; for a follower
that commands a forward speed and a turn rate its motion is a unicycle's. ``step`` applies the
command the way a base controller would: clamp to the speed limits (SPEC: 0.8 m/s), move the
velocities toward the command no faster than the acceleration limits allow, then integrate the
pose exactly along the arc those velocities trace over the step. Time is the caller's ``dt``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .collision import footprint_polygon
from .navconfig import NavConfig


@dataclass
class RobotState:
    """Pose in the map frame (m, m, rad) and body velocities (m/s forward, rad/s)."""

    x: float
    y: float
    yaw: float
    v: float = 0.0
    omega: float = 0.0


def wrap_angle(a: float) -> float:
    """The angle in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _approach(current: float, target: float, max_change: float) -> float:
    return current + max(-max_change, min(max_change, target - current))


class Robot:
    """A kinematic robot that follows (v, omega) commands within its limits."""

    def __init__(self, x: float, y: float, yaw: float, config: NavConfig | None = None) -> None:
        self.config = config or NavConfig()
        self.state = RobotState(float(x), float(y), wrap_angle(float(yaw)))

    def step(self, cmd_v: float, cmd_omega: float, dt: float) -> RobotState:
        """Advance ``dt`` seconds under the command; returns the new state."""
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be a positive number of seconds, got {dt}")
        if not (math.isfinite(cmd_v) and math.isfinite(cmd_omega)):
            raise ValueError("velocity commands must be finite")
        cfg, s = self.config, self.state
        # limits: speed, then acceleration
        v_target = max(-cfg.max_speed_mps, min(cfg.max_speed_mps, cmd_v))
        w_target = max(-cfg.max_angular_speed_radps, min(cfg.max_angular_speed_radps, cmd_omega))
        v = _approach(s.v, v_target, cfg.max_accel_mps2 * dt)
        w = _approach(s.omega, w_target, cfg.max_angular_accel_radps2 * dt)
        # exact arc for constant (v, w) over the step; a straight line when w is ~0
        if abs(w) > 1e-9:
            yaw1 = s.yaw + w * dt
            x = s.x + v / w * (math.sin(yaw1) - math.sin(s.yaw))
            y = s.y - v / w * (math.cos(yaw1) - math.cos(s.yaw))
        else:
            yaw1 = s.yaw
            x = s.x + v * dt * math.cos(s.yaw)
            y = s.y + v * dt * math.sin(s.yaw)
        self.state = RobotState(x, y, wrap_angle(yaw1), v, w)
        return self.state

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x, y, yaw) in the map frame."""
        return (self.state.x, self.state.y, self.state.yaw)

    def footprint(self) -> np.ndarray:
        """The (4, 2) footprint corners in the map frame."""
        cfg = self.config
        return footprint_polygon(
            self.state.x,
            self.state.y,
            self.state.yaw,
            cfg.footprint_length_m,
            cfg.footprint_width_m,
        )
