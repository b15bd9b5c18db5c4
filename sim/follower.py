"""Local control: a pure-pursuit path follower and the navigation controller that replans.

The paper's local planner is TEB; a pure-pursuit follower is its simplest stand-in that keeps
what the evaluation depends on: the footprint moves along the planned corridor within the speed
limit, turns in place when the path lies behind it (SPEC's base can), and slows to a stop at the
goal. ``PurePursuit.command`` steers toward the path point one lookahead ahead of the robot's
projection on the path, with curvature 2 sin(alpha) / distance; the speed falls with the heading
error, with the distance to the goal, and where the turn rate limit would be exceeded.

``FootprintGuard`` stands in for the footprint check of TEB: the global path is planned for a
disc, so before a command goes out the guard predicts the rectangle's motion under it and slows,
turns or stops the robot rather than touch an obstacle cell.

``NavigationController`` owns the path: it plans when it has none, when a costmap with new
content arrives (``replan_on_costmap_change``), every ``replan_period_s`` and when the remaining
path crosses a lethal cell. Time is the sim time passed to ``update``; nothing reads a clock.
"""

from __future__ import annotations

import math
from enum import StrEnum

import numpy as np

from navpatch.shared.messages import Costmap

from .guard import FootprintGuard
from .navconfig import NavConfig
from .planner import GlobalPlanner
from .robot import wrap_angle

__all__ = ["FootprintGuard", "NavStatus", "NavigationController", "PurePursuit"]


class NavStatus(StrEnum):
    """Where the controller stands."""

    IDLE = "idle"  # no goal
    WAITING = "waiting"  # a goal but no costmap yet
    FOLLOWING = "following"
    NO_PATH = "no_path"  # the planner found none; stopped, retrying
    REACHED = "reached"


class PurePursuit:
    """Pure pursuit with turn-in-place, on one path at a time."""

    def __init__(self, config: NavConfig | None = None) -> None:
        self.config = config or NavConfig()
        self.set_path(None)

    def set_path(self, path: np.ndarray | None) -> None:
        """Follow a new (N, 2) path from its start (None: stop)."""
        self.path = None if path is None else np.asarray(path, dtype=np.float64).reshape(-1, 2)
        self.progress_m = 0.0
        self.turning = False
        if self.path is not None:
            seg = np.linalg.norm(np.diff(self.path, axis=0), axis=1)
            self._s = np.concatenate([[0.0], np.cumsum(seg)])

    def remaining_path(self) -> np.ndarray | None:
        """The path from the robot's projection on it to its end."""
        if self.path is None:
            return None
        first = int(np.searchsorted(self._s, self.progress_m, side="right"))
        return np.vstack([self._point_at(self.progress_m), self.path[first:]])

    def _point_at(self, s: float) -> np.ndarray:
        return np.array(
            [np.interp(s, self._s, self.path[:, 0]), np.interp(s, self._s, self.path[:, 1])]
        )

    def _project(self, xy: np.ndarray) -> float:
        """Arc length of the closest path point, searched only ahead of the last progress (up to
        twice the lookahead plus 1 m), so that a path passing near itself does not jump."""
        a, b = self.path[:-1], self.path[1:]
        d = b - a
        len2 = np.maximum(np.einsum("ij,ij->i", d, d), 1e-12)
        t = np.clip(np.einsum("ij,ij->i", xy - a, d) / len2, 0.0, 1.0)
        s = self._s[:-1] + t * np.sqrt(len2)
        dist = np.linalg.norm(a + t[:, None] * d - xy, axis=1)
        window = (s >= self.progress_m - 1e-9) & (
            s <= self.progress_m + 2 * self.config.lookahead_m + 1.0
        )
        dist = np.where(window, dist, np.inf)
        if not np.isfinite(dist).any():
            return self.progress_m
        return max(self.progress_m, float(s[int(np.argmin(dist))]))

    def goal_distance(self, x: float, y: float) -> float:
        """m from the robot to the path's end (inf without a path)."""
        if self.path is None:
            return math.inf
        return float(math.hypot(self.path[-1, 0] - x, self.path[-1, 1] - y))

    def command(self, x: float, y: float, yaw: float) -> tuple[float, float]:
        """(v m/s, omega rad/s) toward the path; (0, 0) without a path or at the goal."""
        cfg = self.config
        if self.path is None or len(self.path) < 2:
            return (0.0, 0.0)
        xy = np.array([x, y])
        d_goal = self.goal_distance(x, y)
        if d_goal <= cfg.goal_tolerance_m:
            return (0.0, 0.0)
        self.progress_m = self._project(xy)
        target = self._point_at(min(self.progress_m + cfg.lookahead_m, self._s[-1]))
        to_target = target - xy
        dist = float(np.hypot(*to_target))
        if dist < 1e-6:  # the projection sits on the target: aim at the goal instead
            to_target, dist = self.path[-1] - xy, d_goal
        alpha = wrap_angle(math.atan2(to_target[1], to_target[0]) - yaw)
        # turn in place while the heading error is large (with hysteresis)
        if abs(alpha) > cfg.turn_in_place_enter_rad:
            self.turning = True
        elif abs(alpha) < cfg.turn_in_place_exit_rad:
            self.turning = False
        if self.turning:
            w_max = cfg.max_angular_speed_radps
            return (0.0, max(-w_max, min(w_max, cfg.turn_gain_per_s * alpha)))
        # drive: pure-pursuit curvature, speed limited by heading, goal and turn rate
        kappa = 2.0 * math.sin(alpha) / dist
        v = cfg.max_speed_mps * max(math.cos(alpha), 0.0)
        v = min(v, cfg.max_speed_mps * d_goal / cfg.slowdown_distance_m)
        if abs(kappa) > 1e-9:
            v = min(v, cfg.max_angular_speed_radps / abs(kappa))
        v = min(max(v, cfg.min_speed_mps), cfg.max_speed_mps)
        w = max(-cfg.max_angular_speed_radps, min(cfg.max_angular_speed_radps, v * kappa))
        return (v, w)


class NavigationController:
    """Global planning plus path following toward one goal, fed with costmaps and poses."""

    def __init__(
        self,
        config: NavConfig | None = None,
        planner: GlobalPlanner | None = None,
        follower: PurePursuit | None = None,
    ) -> None:
        self.config = config or NavConfig()
        self.planner = planner or GlobalPlanner(self.config)
        self.follower = follower or PurePursuit(self.config)
        self.guard = FootprintGuard(self.config)
        self.goal: np.ndarray | None = None
        self.status = NavStatus.IDLE
        self.n_plans = 0
        self.plan_ms: list[float] = []
        self._costmap: Costmap | None = None
        self._costmap_key: tuple | None = None
        self._last_plan_t = -math.inf
        self._dirty = False
        self._last_command = (0.0, 0.0)
        self._no_path_since: float | None = None
        self._turned, self._last_yaw = 0.0, None
        self.recovery_phase: str | None = None  # wait, spin, face_goal, hold; None on a path

    @property
    def path(self) -> np.ndarray | None:
        return self.follower.path

    def set_goal(self, goal_xy) -> None:
        """A new goal: the next update plans toward it."""
        self.goal = np.asarray(goal_xy, dtype=np.float64).reshape(2)
        self.follower.set_path(None)
        self.status = NavStatus.WAITING
        self._dirty = True

    def update(
        self,
        t: float,
        x: float,
        y: float,
        yaw: float,
        costmap: Costmap | None = None,
        velocity: tuple[float, float] | None = None,
    ) -> tuple[float, float]:
        """Take the newest costmap (if any), the pose at sim time ``t`` and the measured
        (v, omega) (None: assume the last command was reached); (v, omega) to send."""
        command = self._update(t, x, y, yaw, costmap, velocity or self._last_command)
        self._last_command = command
        return command

    def _update(self, t, x, y, yaw, costmap, velocity) -> tuple[float, float]:
        if costmap is not None and costmap is not self._costmap:
            key = (costmap.grid, hash(costmap.data.tobytes()))
            if key != self._costmap_key and self.config.replan_on_costmap_change:
                self._dirty = True
            self._costmap, self._costmap_key = costmap, key
        if self.goal is None:
            self.status = NavStatus.IDLE
            return (0.0, 0.0)
        if math.hypot(self.goal[0] - x, self.goal[1] - y) <= self.config.goal_tolerance_m:
            self.status = NavStatus.REACHED
            return (0.0, 0.0)
        if self._costmap is None:
            self.status = NavStatus.WAITING
            return (0.0, 0.0)
        if self._should_plan(t):
            self._replan(t, x, y)
        if self.follower.path is None:
            return self._recovery(t, x, y, yaw, velocity)
        self._no_path_since, self.recovery_phase = None, None
        command = self.follower.command(x, y, yaw)
        tm = self.planner.traversal(self._costmap)
        return self.guard.filter((x, y, yaw), velocity, command, tm.obstacle, tm.grid)

    def _recovery(self, t, x, y, yaw, velocity) -> tuple[float, float]:
        """No path: one bounded recovery per no-path episode (ours, after Nav2's spin).

        Stand for ``recovery_delay_s``, then turn in place at ``recovery_spin_radps`` until the
        measured yaw has turned ``recovery_max_turn_rad`` (one full turn: the camera sees the
        scene around it again, so stale corrections get refreshed), then turn the shorter way
        to face the goal and hold there. Replanning goes on meanwhile (``_should_plan``); a path
        found ends the episode, and the next episode may turn again. Every command passes the
        footprint guard, so a turn refused next to a wall does not count as turned.
        """
        cfg = self.config
        if self._no_path_since is None:
            self._no_path_since, self._turned, self._last_yaw = t, 0.0, yaw
        spin = cfg.recovery_spin_radps
        if self._last_yaw is not None:
            self._turned += wrap_angle(yaw - self._last_yaw) * math.copysign(1.0, spin or 1.0)
        self._last_yaw = yaw
        if spin <= 0 or t - self._no_path_since < cfg.recovery_delay_s:
            self.recovery_phase = "wait"
            return (0.0, 0.0)
        if self._turned < cfg.recovery_max_turn_rad - 1e-9:
            self.recovery_phase, command = "spin", (0.0, spin)
        else:
            alpha = wrap_angle(math.atan2(self.goal[1] - y, self.goal[0] - x) - yaw)
            if abs(alpha) <= cfg.recovery_face_tolerance_rad:
                self.recovery_phase = "hold"
                return (0.0, 0.0)
            w = max(-abs(spin), min(abs(spin), cfg.turn_gain_per_s * alpha))
            self.recovery_phase, command = "face_goal", (0.0, w)
        tm = self.planner.traversal(self._costmap)
        return self.guard.filter((x, y, yaw), velocity, command, tm.obstacle, tm.grid)

    def _should_plan(self, t: float) -> bool:
        since = t - self._last_plan_t
        if self.follower.path is None:
            return self._dirty or since >= self.config.retry_period_s
        if self._dirty or since >= self.config.replan_period_s:
            return True
        if since < self.config.retry_period_s:  # a blocked path replans at most this often
            return False
        remaining = self.follower.remaining_path()
        return remaining is not None and self.planner.is_blocked(self._costmap, remaining)

    def _replan(self, t: float, x: float, y: float) -> None:
        path = self.planner.plan(self._costmap, (x, y), self.goal)
        self.n_plans += 1
        self.plan_ms.append(self.planner.stats.ms)
        self._last_plan_t, self._dirty = t, False
        self.follower.set_path(path)
        self.status = NavStatus.NO_PATH if path is None else NavStatus.FOLLOWING
