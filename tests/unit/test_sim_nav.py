"""Simulated navigation: contact geometry, kinematic robot, global planner, follower, controller.

Over 300 lines because contact, robot, planner and follower share these hand-worked scenes.

Expected values are worked out by hand in the comments; the closed loops run robot.step at 20 Hz.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from navpatch.shared.grid import GridSpec
from navpatch.shared.messages import Costmap
from navpatch.sim.collision import (
    Disc,
    check,
    footprint_polygon,
    polygon_distance,
    polygons_intersect,
)
from navpatch.sim.follower import FootprintGuard, NavigationController, NavStatus, PurePursuit
from navpatch.sim.navconfig import NavConfig
from navpatch.sim.planner import GlobalPlanner, plan, traversal_costs
from navpatch.sim.robot import Robot

RES = 0.05
DT = 0.05


def costmap(data: np.ndarray, seq: int = 0) -> Costmap:
    h, w = data.shape
    grid = GridSpec("map", RES, 0.0, 0.0, w, h)
    return Costmap(stamp=0.0, frame_id="map", seq=seq, grid=grid, data=data)


def box(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def wall_map(gaps: list[tuple[int, int]], size: int = 100) -> np.ndarray:
    """A 5 x 5 m map with a lethal wall across rows 48..51 (y 2.40..2.60 m), open in ``gaps``
    (half-open column ranges)."""
    data = np.zeros((size, size), np.uint8)
    data[48:52, :] = 254
    for c0, c1 in gaps:
        data[48:52, c0:c1] = 0
    return data


def dense(path: np.ndarray, step: float = 0.01) -> np.ndarray:
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.arange(0.0, s[-1] + 1e-9, step)
    return np.column_stack([np.interp(t, s, path[:, 0]), np.interp(t, s, path[:, 1])])


# collision ---------------------------------------------------------------------------------------


def test_footprint_corners_by_hand():
    # yaw 90 deg: the 0.74 m length lies along y; front-right corner (0.37, -0.25) -> (0.25, 0.37)
    fp = footprint_polygon(1.0, 2.0, math.pi / 2)
    assert fp[0] == pytest.approx([1.25, 2.37])
    assert fp[2] == pytest.approx([0.75, 1.63])


@pytest.mark.parametrize(("x0", "touching"), [(0.36, True), (0.37, True), (0.38, False)])
def test_footprint_vs_box_at_one_centimetre(x0, touching):
    fp = footprint_polygon(0.0, 0.0, 0.0)  # x in [-0.37, 0.37]
    obstacle = box(x0, -0.1, x0 + 0.5, 0.1)
    assert polygons_intersect(fp, obstacle) is touching
    assert polygon_distance(fp, obstacle) == pytest.approx(max(0.0, x0 - 0.37), abs=1e-12)


def test_footprint_vs_disc_keepout_at_one_centimetre():
    fp = footprint_polygon(0.0, 0.0, 0.0)
    assert check(fp, keepout_shapes=[Disc(0.37 + 0.29, 0.0, 0.3)])["keepout_violation"]
    assert not check(fp, keepout_shapes=[Disc(0.37 + 0.31, 0.0, 0.3)])["keepout_violation"]
    # the corner of a footprint turned 45 deg, reaching hypot(0.37, 0.25) = 0.4465 m
    corner = footprint_polygon(0.0, 0.0, math.atan2(0.25, 0.37))
    reach = math.hypot(0.37, 0.25)
    assert check(corner, keepout_shapes=[Disc(reach + 0.09, 0.0, 0.1)])["collision"]
    assert not check(corner, keepout_shapes=[Disc(reach + 0.11, 0.0, 0.1)])["collision"]


def test_crossing_nested_and_concave_polygons():
    fp = footprint_polygon(0.0, 0.0, 0.0)
    # a plus sign: no vertex of either lies inside the other, yet the edges cross
    assert polygon_distance(fp, box(-0.1, -1.0, 0.1, 1.0)) == 0.0
    assert polygon_distance(fp, box(-2.0, -2.0, 2.0, 2.0)) == 0.0  # footprint inside
    # an L whose notch holds the footprint 5 cm clear of both arms (bounding boxes overlap)
    ell = np.array([[-1, -1], [1.5, -1], [1.5, -0.30], [0.42, -0.30], [0.42, 1.0], [-1, 1.0]])
    fp_in_notch = footprint_polygon(0.9, 0.25, 0.0)  # x 0.53..1.27, y 0.0..0.5
    assert polygon_distance(fp_in_notch, ell) == pytest.approx(min(0.53 - 0.42, 0.0 + 0.30))


def test_check_reports_ids_and_curtain_overlap():
    fp = footprint_polygon(0.0, 0.0, 0.0)
    hard = {"wall": box(0.5, -1.0, 0.7, 1.0), "cable": box(-0.2, 0.2, 0.2, 0.26)}
    curtain = {"curtain": box(-0.02, -0.8, 0.02, 0.8)}
    out = check(fp, hard, [Disc(0.0, 3.0, 0.5)], curtain)
    assert out["hard_hits"] == ["cable"] and out["collision"] and out["hard_collision"]
    assert not out["keepout_violation"] and out["keepout_hits"] == []
    assert out["passable_overlaps"] == ["curtain"]
    assert out["min_hard_clearance_m"] == 0.0
    clear = check(footprint_polygon(0.0, -0.5, 0.0), {"wall": hard["wall"]}, None, curtain)
    assert not clear["collision"] and clear["min_hard_clearance_m"] == pytest.approx(0.13)
    assert clear["passable_overlaps"] == ["curtain"]


# robot -------------------------------------------------------------------------------------------


def test_robot_limits_and_exact_arc():
    robot = Robot(0.0, 0.0, 0.0)
    speeds = [robot.step(5.0, 5.0, DT).v for _ in range(40)]
    assert speeds[0] == pytest.approx(0.05)  # 1.0 m/s^2 * 0.05 s
    assert max(speeds) == pytest.approx(0.8) and robot.state.omega == pytest.approx(1.2)
    # at steady (0.5 m/s, 0.5 rad/s) a full turn of 2 pi / 0.5 s closes the circle of r = 1 m
    robot = Robot(0.0, 0.0, 0.0)
    robot.state.v, robot.state.omega = 0.5, 0.5
    for _ in range(round(2 * math.pi / 0.5 / 0.01)):
        robot.step(0.5, 0.5, 0.01)
    assert (robot.state.x, robot.state.y) == pytest.approx((0.0, 0.0), abs=0.01)
    turn = Robot(1.0, 1.0, 0.0)
    for _ in range(10):
        turn.step(0.0, 1.0, DT)
    assert (turn.state.x, turn.state.y) == (1.0, 1.0) and turn.state.yaw > 0.3


# planner -----------------------------------------------------------------------------------------


def test_traversal_costs_by_hand():
    data = np.zeros((41, 41), np.uint8)
    data[20, 20] = 254
    data[0, 40] = 126  # soft, far from the lethal cell
    data[40, 40] = 253
    data[40, 0] = 255
    costs = traversal_costs(data, RES, NavConfig())
    # 5 cells away: edge distance 0.25 - 0.025 = 0.225 < 0.25 m -> impassable
    assert np.isinf(costs[20, 25])
    # 6 cells: edge 0.275 m; ramp ((0.55 - 0.275) / 0.30)^2 = 0.8403; 1 + 6 * 0.8403 = 6.042
    assert costs[20, 26] == pytest.approx(1 + 6 * (0.275 / 0.30) ** 2)
    assert costs[20, 32] == pytest.approx(1.0)  # edge 0.575 m, beyond the 0.55 m ramp
    assert costs[0, 40] == pytest.approx(1 + 3 * 126 / 252)
    assert costs[40, 40] == pytest.approx(50.0)  # INSCRIBED, not an obstacle by default
    assert np.isinf(costs[40, 0])  # UNKNOWN is an obstacle


def test_path_goes_through_the_gap_and_none_when_it_is_lethal():
    # gap of 1.0 m at x 0.5..1.5 m; start and goal at x 3.5 m on either side of the wall
    planner = GlobalPlanner()
    path = planner.plan(costmap(wall_map([(10, 30)])), (3.5, 1.0), (3.5, 4.0))
    assert path is not None
    assert path[0] == pytest.approx([3.5, 1.0]) and path[-1] == pytest.approx([3.5, 4.0])
    pts = dense(path)
    crossing = pts[(pts[:, 1] >= 2.40 - 0.25) & (pts[:, 1] <= 2.60 + 0.25)]
    assert crossing[:, 0].min() >= 0.5 + 0.25 - 1e-9 and crossing[:, 0].max() <= 1.5 - 0.25
    # every point of the path lies in free configuration space
    tm = planner.traversal(costmap(wall_map([(10, 30)])))
    rows, cols = tm.grid.world_to_cell(pts)
    assert np.isfinite(tm.costs[rows, cols]).all()
    assert plan(costmap(wall_map([])), (3.5, 1.0), (3.5, 4.0)) is None


def test_plan_on_a_grid_with_an_offset_origin():
    # the same wall, its grid's corner at (-3, 2): the 1 m gap spans x -2.5..-1.5 m
    grid = GridSpec("map", RES, -3.0, 2.0, 100, 100)
    cm = Costmap(stamp=0.0, frame_id="map", seq=0, grid=grid, data=wall_map([(10, 30)]))
    pts = dense(plan(cm, (0.5, 3.0), (0.5, 6.0)))
    crossing = pts[np.abs(pts[:, 1] - 4.5) < 0.1]
    assert crossing[:, 0].min() >= -2.25 and crossing[:, 0].max() <= -1.75


@pytest.mark.parametrize(("width_cells", "passable"), [(8, False), (10, False), (11, True)])
def test_footprint_dilation_refuses_gaps_narrower_than_the_robot(width_cells, passable):
    # 0.40 m and 0.50 m gaps are too narrow for the 0.50 m wide robot; 0.55 m fits
    cm = costmap(wall_map([(40, 40 + width_cells)]))
    assert (plan(cm, (2.0, 1.0), (2.0, 4.0)) is not None) is passable


def test_wide_gap_taken_over_a_nearer_narrow_one():
    cm = costmap(wall_map([(45, 53), (80, 100)]))  # 0.40 m gap straight ahead, 1.0 m far right
    pts = dense(plan(cm, (2.45, 1.0), (2.45, 4.0)))
    crossing = pts[np.abs(pts[:, 1] - 2.5) < 0.1]
    assert crossing[:, 0].min() > 4.0


def test_escape_from_inside_an_inflated_zone_and_goal_snap():
    data = np.zeros((100, 100), np.uint8)
    data[40:60, 40:60] = 254  # a 1 m box at x, y 2.0..3.0 m
    planner = GlobalPlanner()
    start = (1.9, 2.5)  # 0.10 m from the box: inside its 0.25 m dilation
    path = planner.plan(costmap(data), start, (0.5, 0.5))
    assert path is not None and planner.stats.escaped
    assert path[0] == pytest.approx(start) and path[-1] == pytest.approx([0.5, 0.5])
    # engulfed by a patch: a start on a lethal cell still escapes, crossing it dearly
    path = planner.plan(costmap(data), (2.05, 2.5), (0.5, 0.5))
    assert path is not None and planner.stats.escaped
    # a goal 0.1 m from the box moves to the nearest free cell, within 0.5 m of it
    path = planner.plan(costmap(data), (0.5, 0.5), (3.1, 2.5))
    assert planner.stats.goal_snapped
    assert np.linalg.norm(path[-1] - [3.1, 2.5]) <= 0.5
    assert plan(costmap(data), (-1.0, 0.5), (0.5, 0.5)) is None  # start off the map


def test_guided_search_matches_the_full_search_and_reuses_costs():
    data = wall_map([(10, 30), (70, 90)], size=200)[:, :]
    data[120:140, 100:160] = 254
    cm = costmap(data)
    guided, full = GlobalPlanner(), GlobalPlanner(NavConfig(coarse_factor=1))

    def length(p):
        return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())

    g, f = guided.plan(cm, (1.0, 1.0), (9.0, 9.0)), full.plan(cm, (1.0, 1.0), (9.0, 9.0))
    assert not guided.stats.fallback_full_search
    assert length(g) == pytest.approx(length(f), rel=0.05)
    guided.plan(cm, (1.2, 1.0), (9.0, 9.0))
    assert guided.stats.cached_costs


# follower and controller -------------------------------------------------------------------------


def run_follower(path, pose, seconds=30.0):
    follower, robot = PurePursuit(), Robot(*pose)
    follower.set_path(np.asarray(path, float))
    trace, commands = [], []
    for _ in range(int(seconds / DT)):
        v, w = follower.command(*robot.pose)
        commands.append((v, w))
        robot.step(v, w, DT)
        trace.append((robot.state.x, robot.state.y, robot.state.v))
        if (v, w) == (0.0, 0.0) and robot.state.v == 0.0:
            break
    return np.array(trace), commands


@pytest.mark.parametrize(
    ("path", "max_deviation_m"),
    [([(0.0, 0.0), (5.0, 0.0)], 0.01), ([(0.0, 0.0), (4.0, 0.0), (4.0, 4.0)], 0.2)],
)
def test_follower_reaches_the_goal_within_the_speed_limit(path, max_deviation_m):
    trace, _ = run_follower(path, (0.0, 0.0, 0.0))
    assert np.abs(trace[:, 2]).max() <= 0.8 + 1e-12
    assert np.abs(trace[:, 2]).max() > 0.7  # it does drive at speed on the straights
    assert np.linalg.norm(trace[-1, :2] - path[-1]) <= NavConfig().goal_tolerance_m
    poly = dense(np.asarray(path, float), 0.005)
    gap = np.linalg.norm(trace[:, None, :2] - poly[None], axis=2).min(axis=1)
    assert gap.max() <= max_deviation_m


def test_follower_turns_in_place_when_the_goal_is_behind():
    trace, commands = run_follower([(0.0, 0.0), (-3.0, 0.0)], (0.0, 0.0, 0.0))
    v0, w0 = commands[0]
    assert v0 == 0.0 and abs(w0) == pytest.approx(1.2)
    turning = [i for i, (v, _) in enumerate(commands) if v == 0.0]
    assert len(turning) > 10  # about 2.6 s of 120 deg at <= 1.2 rad/s before it drives
    assert np.linalg.norm(trace[-1, :2] - [-3.0, 0.0]) <= 0.2


def test_controller_replans_around_a_new_obstacle_and_reaches_the_goal():
    base = wall_map([(40, 60)])  # 1 m gap at x 2.0..3.0 m
    walls = [box(0.0, 2.4, 2.0, 2.6), box(3.0, 2.4, 5.0, 2.6)]
    nav, robot = NavigationController(), Robot(2.5, 0.6, math.pi / 2)
    nav.set_goal((2.5, 4.4))
    added = base.copy()
    added[70:76, 44:56] = 254  # an ADD patch (x 2.2..2.8, y 3.5..3.8) appears at t = 2 s
    box_added = box(2.2, 3.5, 2.8, 3.8)
    t, plans_before = 0.0, None
    while t < 40.0 and nav.status is not NavStatus.REACHED:
        cm = costmap(base, seq=0) if t < 2.0 else costmap(added, seq=1)
        if t >= 2.0 and plans_before is None:
            plans_before = nav.n_plans
        v, w = nav.update(t, *robot.pose, cm)
        robot.step(v, w, DT)
        assert abs(robot.state.v) <= 0.8
        assert not check(robot.footprint(), [*walls, box_added])["collision"]
        t += DT
    assert nav.status is NavStatus.REACHED
    assert nav.n_plans > plans_before  # the new costmap content made it replan


@pytest.mark.parametrize(
    ("gap_m", "expected"), [(1.0, (0.8, 0.0)), (0.5, (0.4, 0.0)), (0.3, (0.0, 0.0))]
)
def test_guard_slows_or_stops_short_of_a_wall(gap_m, expected):
    # wall from x = 2.0 m; the front is gap_m short of it, driving at 0.8 m/s. In 0.8 s with
    # 1 m/s^2: keeping 0.8 m/s covers 0.64 m; 0.4 m/s (0.4 s braking, 0.24 m, then 0.16 m)
    # 0.40 m; 0.2 m/s 0.34 m; turning in place still brakes 0.32 m; stopping is the last resort
    data = np.zeros((40, 60), np.uint8)
    data[:, 40:] = 254
    cm = costmap(data)
    x = 2.0 - 0.37 - gap_m
    out = FootprintGuard(NavConfig()).filter(
        (x, 1.0, 0.0), (0.8, 0.0), (0.8, 0.0), data >= 254, cm.grid
    )
    assert out == pytest.approx(expected)


def test_guard_keeps_the_footprint_off_the_jambs_of_a_narrow_door():
    # a 0.70 m door in a wall at x 2.9..3.1 m, entered diagonally: the path, planned for a
    # disc, is wide enough for the robot, but following it the 0.74 m long body clips a jamb
    # (it does with guard_horizon_s=0) unless the guard slows it to turn first
    data = np.zeros((100, 120), np.uint8)
    data[:, 58:62] = 254
    data[43:57, 58:62] = 0  # door y 2.15..2.85 m
    walls = [box(2.9, 0.0, 3.1, 2.15), box(2.9, 2.85, 3.1, 5.0)]
    nav, robot = NavigationController(), Robot(2.3, 4.3, 0.0)
    nav.set_goal((3.7, 0.7))
    cm, t = costmap(data), 0.0
    while t < 30.0 and nav.status is not NavStatus.REACHED:
        v, w = nav.update(t, *robot.pose, cm, (robot.state.v, robot.state.omega))
        robot.step(v, w, DT)
        assert not check(robot.footprint(), walls)["collision"], f"touched a jamb at t={t:.2f}"
        t += DT
    assert nav.status is NavStatus.REACHED


def test_controller_stops_without_a_path():
    nav = NavigationController()
    nav.set_goal((2.5, 4.0))
    assert nav.update(0.0, 2.5, 1.0, 0.0, None) == (0.0, 0.0) and nav.status is NavStatus.WAITING
    assert nav.update(0.1, 2.5, 1.0, 0.0, costmap(wall_map([]))) == (0.0, 0.0)
    assert nav.status is NavStatus.NO_PATH


def test_spin_recovery_after_the_delay_and_not_next_to_a_wall():
    # no path (the wall has no gap): stand for recovery_delay_s = 1 s, then turn in place at
    # 0.5 rad/s, as Nav2's spin recovery; a path again ends it
    nav = NavigationController()
    nav.set_goal((2.5, 4.0))
    blocked = costmap(wall_map([]))
    assert nav.update(0.0, 2.5, 1.0, 0.0, blocked) == (0.0, 0.0)
    assert nav.update(0.95, 2.5, 1.0, 0.0, blocked) == (0.0, 0.0)
    assert nav.update(1.0, 2.5, 1.0, 0.0, blocked) == (0.0, 0.5)
    assert nav.status is NavStatus.NO_PATH
    v, w = nav.update(1.6, 2.5, 1.0, 0.0, costmap(wall_map([(40, 60)]), seq=1))
    assert nav.status is NavStatus.FOLLOWING and (v, w) != (0.0, 0.5)
    # alongside the wall, 2 cm off it (the side is 0.25 m from the centre, the corners 0.44 m):
    # a turn would sweep a corner into it, so the guard refuses the spin either way
    tight = NavigationController(NavConfig(recovery_delay_s=0.0))
    tight.set_goal((2.5, 4.0))
    assert tight.update(0.0, 2.5, 2.40 - 0.25 - 0.02, 0.0, blocked) == (0.0, 0.0)
    assert tight.status is NavStatus.NO_PATH
    assert tight.update(0.05, 2.5, 1.0, 0.0, blocked) == (0.0, 0.5)  # in the open it spins


def run_recovery(nav, robot, cm, t0, t1):
    """Drive ``robot`` with ``nav`` on ``cm`` from t0 to t1; (times, unwrapped yaw, commands)."""
    ts, yaws, commands, unwrapped, last = [], [], [], 0.0, robot.state.yaw
    t, nav.phases = t0, []
    while t < t1 - 1e-9:
        v, w = nav.update(t, *robot.pose, cm, (robot.state.v, robot.state.omega))
        nav.phases.append(nav.recovery_phase)
        robot.step(v, w, DT)
        unwrapped += math.remainder(robot.state.yaw - last, 2 * math.pi)
        last = robot.state.yaw
        ts.append(t)
        yaws.append(unwrapped)
        commands.append((v, w))
        t += DT
    return np.array(ts), np.array(yaws), commands


def test_recovery_turns_one_full_turn_then_faces_the_goal_and_holds():
    # no path (the wall has no gap); goal straight ahead in +y, so the goal direction is yaw
    # pi/2 and the robot starts at yaw 0. Expected by hand: stand 1 s (recovery_delay_s), turn
    # ccw at 0.5 rad/s until the measured yaw has turned 2 pi (about 12.6 s, to t ~ 13.6 s),
    # then turn the shorter way (ccw, pi/2 more) to face +y and hold: in all 2.5 pi = 7.85 rad,
    # never more (plus the braking of a 3 rad/s^2 base, about 0.04 rad), never turning back
    nav, robot = NavigationController(), Robot(2.5, 1.0, 0.0)
    nav.set_goal((2.5, 4.0))
    blocked = costmap(wall_map([]))
    ts, yaw, commands = run_recovery(nav, robot, blocked, 0.0, 30.0)
    assert all(c == (0.0, 0.0) for c, t in zip(commands, ts, strict=True) if t < 1.0)
    spins = [c for c, t in zip(commands, ts, strict=True) if 1.0 <= t < 13.0]
    assert all(c == (0.0, 0.5) for c in spins)  # the full turn at the spin rate
    first_face = nav.phases.index("face_goal")  # the step whose yaw had turned 2 pi
    assert set(nav.phases[:first_face]) == {"wait", "spin"}
    assert yaw[first_face - 1] == pytest.approx(2 * math.pi, abs=0.03)  # one step is 0.025
    assert 13.5 < ts[first_face] < 13.8  # 1 s + 2 pi / 0.5 + about 0.1 s of acceleration
    assert yaw.max() <= 2.5 * math.pi + 0.06 and np.all(np.diff(yaw) >= -1e-9)
    assert yaw[-1] == pytest.approx(2.5 * math.pi, abs=0.06)  # faces the goal direction
    assert all(c == (0.0, 0.0) for c, t in zip(commands, ts, strict=True) if t > 20.0)
    assert nav.status is NavStatus.NO_PATH and nav.recovery_phase == "hold"
    # a path ends the episode; a new episode turns again from 0
    nav.update(30.0, *robot.pose, costmap(wall_map([(40, 60)]), seq=1))
    assert nav.status is NavStatus.FOLLOWING and nav.recovery_phase is None
    ts, yaw, commands = run_recovery(nav, robot, costmap(wall_map([]), seq=2), 30.05, 33.0)
    assert nav.status is NavStatus.NO_PATH and nav.recovery_phase == "spin"
    assert commands[-1] == (0.0, 0.5) and yaw[-1] - yaw[0] > 0.5  # turning again


def test_recovery_without_a_full_turn_does_not_count_a_refused_spin():
    # alongside the wall, 2 cm off it: the guard refuses every turn, so nothing counts as
    # turned and the robot never starts facing the goal (the phase stays "spin")
    nav = NavigationController(NavConfig(recovery_delay_s=0.0))
    nav.set_goal((2.5, 4.0))
    robot = Robot(2.5, 2.40 - 0.25 - 0.02, 0.0)
    _, yaw, commands = run_recovery(nav, robot, costmap(wall_map([])), 0.0, 3.0)
    assert all(c == (0.0, 0.0) for c in commands) and abs(yaw[-1]) < 1e-9
    assert nav.recovery_phase == "spin"
