"""EXTEND and REMOVE regions robust to a mask's bleed onto the floor (issue 9, rule 1).

Scene, built by hand and pushed through ``observe``: a depth camera 0.5 m above base_link looks
along +x (optical z = base x, x = -base y, y = -base z); a 320 x 240 image, f = 170 px,
principal point (160, 120); the robot stands at the map origin with yaw 0, so map = base. A
traffic cone stands on the floor at map (1.5, 0): base radius 0.15 m, 0.6 m tall, its surface at
radius 0.15 - 0.25 z. Every pixel's ray ``(t, -a t, 0.5 - b t)`` (t the optical depth,
a = (col + 0.5 - 160) / 170, b = (row + 0.5 - 120) / 170) is intersected with the cone and the
floor z = 0; the depth image holds the nearer hit. The mask is the cone's silhouette grown by
4 px (a 9 x 9 square): the bleed sees the floor beside and in front of the cone's base. Beside
the base, the bleed rows see the floor farther and farther away up to the horizon; one row
apart those floor points lie d^2 / (0.5 * 170) apart, under the 0.12 m clustering distance
until d = sqrt(0.12 * 85) = 3.2 m, so a floor strip 1.5 m long chains into the cone's cluster.

True keep-out of AROUND small: r_obj_true + e = 0.15 + 0.30 = 0.45 m; within 20 %: a disc
radius in [0.36, 0.54] m. The old rule (every cluster point, r_obj = the maximum) reaches from
the anchor near 1.5 m to the strip's end beyond 3.2 m: r_obj about 1.7 m, a disc about 2.0 m.
Without the floor band the percentile alone is not enough either: the strip holds more than a
tenth of the cluster's points (two 4 px columns over the 30 rows from the base's row,
0.5 * 170 / 1.5 = 57 px below the horizon, up to the break's 85 / 3.2 = 27 px, plus 4 rows of
about 45 px in front of the base: about 420 floor pixels against the cone's roughly 1300), so the
90th percentile lies in the strip.
"""

from __future__ import annotations

import math
from collections import Counter

import cv2
import numpy as np
import pytest

from navpatch.services.geometry.config import GeometryConfig
from navpatch.services.geometry.core import observe
from navpatch.services.geometry.kernels import selected_ground
from navpatch.services.geometry.regions import extend_frame, extend_region
from navpatch.shared.messages import DepthImage, Detection, Detections, Mask
from navpatch.shared.schemas import (
    Action,
    ExtendMode,
    ExtentLevel,
    Intrinsics,
    Modality,
    Transform,
)

W, H, F = 320, 240, 170.0
K = Intrinsics(fx=F, fy=F, cx=160.0, cy=120.0, width=W, height=H)
CAM_Z = 0.5
CONE_X, CONE_R, CONE_H = 1.5, 0.15, 0.6
RES = 0.05
OLD_RULE = {"floor_band_m": None, "r_obj_percentile": 100.0}


def _camera_extrinsic() -> Transform:
    m = np.eye(4)
    m[:3, :3] = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
    m[:3, 3] = (0.0, 0.0, CAM_Z)
    return Transform.from_matrix(m)


def _scene() -> tuple[np.ndarray, np.ndarray]:
    """(depth image, cone silhouette) by ray casting, formulas in the module docstring."""
    rows, cols = np.mgrid[0:H, 0:W].astype(np.float64)
    a = (cols + 0.5 - K.cx) / F
    b = (rows + 0.5 - K.cy) / F
    # floor z = 0: 0.5 - b t = 0
    with np.errstate(divide="ignore"):
        t_floor = np.where(b > 0, CAM_Z / b, np.inf)
    # cone: (t - 1.5)^2 + (a t)^2 = (0.15 - 0.25 (0.5 - b t))^2 = (0.025 + 0.25 b t)^2
    k = CONE_R / CONE_H
    c0 = CONE_R - k * CAM_Z  # 0.025
    qa = 1.0 + a * a - (k * b) ** 2
    qb = -2.0 * CONE_X - 2.0 * c0 * k * b
    qc = CONE_X**2 - c0**2
    disc = qb * qb - 4.0 * qa * qc
    t_cone = np.full((H, W), np.inf)
    for sign in (1.0, -1.0):  # the far root first, so the near one wins where both are valid
        with np.errstate(invalid="ignore"):
            t = (-qb + sign * np.sqrt(disc)) / (2.0 * qa)
        z = CAM_Z - b * t
        ok = (disc >= 0) & (t > 0) & (z >= 0) & (z <= CONE_H)
        t_cone = np.where(ok & (t < t_cone), t, t_cone)
    cone = t_cone < t_floor
    depth = np.minimum(t_cone, t_floor)
    depth[~np.isfinite(depth)] = 0.0  # no return above the horizon
    return depth.astype(np.float32), cone


DEPTH, CONE = _scene()
BLED = cv2.dilate(CONE.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)


def _observe(action: Action, config: GeometryConfig, counters: Counter | None = None):
    mode = ExtendMode.AROUND if action is Action.EXTEND else None
    extent = ExtentLevel.SMALL if action is Action.EXTEND else None
    det = Detection(
        box=(0, 0, W, H),
        mask=Mask.from_array(BLED),
        phrase="traffic cone",
        category="cone",
        action=action,
        mode=mode,
        extent=extent,
        score=0.9,
    )
    dets = Detections(
        stamp=1.0,
        frame_id="cam",
        image_seq=1,
        image_width=W,
        image_height=H,
        intrinsics=K,
        camera_extrinsic=_camera_extrinsic(),
        proposal_seq=1,
        detections=[det],
    )
    depth = DepthImage(
        stamp=1.0, frame_id="cam", intrinsics=K, extrinsic=_camera_extrinsic(), depth_m=DEPTH
    )
    pose = Transform.from_xy_yaw(0.0, 0.0, 0.0)
    (obs,) = observe(dets, None, depth, pose, config, counters).observations
    (mod,) = obs.modalities
    assert mod.modality is Modality.DEPTH
    return obs, mod


def _disc_radius_m(region_msg) -> float:
    """Radius of the disc with the region's area: sqrt(n * 0.05^2 / pi)."""
    return math.sqrt(len(region_msg.to_region()) * RES * RES / math.pi)


def test_scene_has_the_bleed_it_is_meant_to_have():
    # the bleed adds floor pixels at depths from the cone's base out to the horizon
    bleed = BLED & ~CONE
    floor_depths = DEPTH[bleed & (DEPTH > 0)]
    assert floor_depths.min() < 1.45 and floor_depths.max() > 3.2
    assert not (BLED[:8].any() or BLED[-8:].any() or BLED[:, :8].any() or BLED[:, -8:].any())


def test_cone_with_floor_bleed_gives_a_true_sized_around_disc():
    obs, mod = _observe(Action.EXTEND, GeometryConfig())
    assert mod.region is not None and mod.n_int_px == mod.n_tot_px  # no border truncation
    assert 0.36 <= _disc_radius_m(mod.region) <= 0.54  # 0.45 m +- 20 %
    # the anchor is the centroid of the visible (near) half of the cone: between the front
    # of its base (x 1.35) and its axis (x 1.5), on y = 0
    assert 1.35 < obs.anchor_xy[0] < 1.5 and abs(obs.anchor_xy[1]) < 0.02


def test_old_max_rule_fails_the_cone():
    # every cluster point and r_obj = max: the disc reaches to the end of the floor strip
    _, mod = _observe(Action.EXTEND, GeometryConfig(**OLD_RULE))
    assert _disc_radius_m(mod.region) > 1.5  # more than three times the 0.54 m bound
    assert len(mod.region.to_region()) > 2800  # pi * 1.5^2 / 0.05^2 = 2827 cells


def test_percentile_without_floor_band_is_not_enough():
    _, mod = _observe(Action.EXTEND, GeometryConfig(floor_band_m=None))
    assert _disc_radius_m(mod.region) > 0.54


def test_quality_terms_stay_those_of_the_cluster():
    # leaving the floor points out changes the region only, never n_clu or q
    _, new = _observe(Action.EXTEND, GeometryConfig())
    _, old = _observe(Action.EXTEND, GeometryConfig(**OLD_RULE))
    assert (new.n_cand, new.n_clu, new.q) == (old.n_cand, old.n_clu, old.q)


def test_add_keeps_the_floor_points():
    # ADD (a flat object's rule) keeps the bleed: its footprint reaches the strip's end
    _, mod = _observe(Action.ADD, GeometryConfig())
    assert mod.region.to_region().centers[:, 0].max() > 3.0


def test_floor_only_cluster_gives_no_extend_region_and_is_counted():
    # a band of 0.7 m puts the whole 0.6 m cone on the "floor": nothing is left, no region,
    # counted; the quality terms are still computed from the cluster
    counters: Counter[str] = Counter()
    obs, mod = _observe(Action.EXTEND, GeometryConfig(floor_band_m=0.7), counters)
    assert mod.region is None and not obs.admitted and mod.n_clu > 8 and mod.q > 0
    assert counters == {"cluster_on_floor": 1}


# the region builders on hand-placed points ---------------------------------------------------


def test_off_floor_by_hand():
    # the floor band: z >= 0.05 m stays, NaN heights count as on the floor (identity pose)
    pts = np.array([[0, 0, 0.0], [1, 0, 0.049], [2, 0, 0.05], [3, 0, 0.3], [4, 0, np.nan]])
    labels = np.zeros(len(pts), dtype=np.int64)
    xy, _, _ = selected_ground(pts, labels, -1, np.eye(4), 0.05, True, 1e6)
    assert xy[:, 0].tolist() == [2.0, 3.0]


# Ten points on the x axis at x = 0.1 * k (k = 0..9) plus one outlier at x = 5.51: centroid
# x = (4.5 + 5.51) / 11 = 0.91; distances 0.91 - 0.1 k = 0.91, 0.81, .., 0.01 and 5.51 - 0.91 =
# 4.6. Sorted, the 90th percentile is order statistic 0.9 * 10 = 9 exactly: 0.91 (the point at
# x = 0), where the maximum is 4.6.
LINE = np.c_[np.r_[np.arange(10) * 0.1, 5.51], np.zeros(11)]


def test_r_obj_is_the_percentile_not_the_maximum():
    f = extend_frame(LINE, np.array([0.0, -3.0]), 0.0, r_obj_percentile=90.0)
    assert f.anchor[0] == pytest.approx(0.91)
    assert f.r_obj_m == pytest.approx(0.91)
    assert f.r_max_m == pytest.approx(4.6)
    # 100: the maximum (the old rule, the function's default)
    assert extend_frame(LINE, np.array([0.0, -3.0]), 0.0).r_obj_m == pytest.approx(4.6)


def test_around_with_percentile_still_holds_the_outlier_cell():
    # disc radius 0.91 + 0.30 = 1.21 m around (0.91, 0); the outlier (cell 110, x 5.51) lies
    # 4.6 m out, so the disc's shortcut must not skip the footprint join. Along row j = 0
    # (centre y 0.025) the disc reaches cell 41 (centre 2.075: 1.1653 m) but not cell 42
    # (2.125: 1.2153 m > 1.21).
    r = extend_region(LINE, np.array([0.0, -3.0]), 0.0, ExtendMode.AROUND, 0.30, RES, 90.0)
    keys = set(map(tuple, r.cells.tolist()))
    assert (110, 0) in keys
    assert (41, 0) in keys and (42, 0) not in keys and (109, 0) not in keys
    # with the maximum the disc of 4.9 m swallows everything up to the outlier
    r = extend_region(LINE, np.array([0.0, -3.0]), 0.0, ExtendMode.AROUND, 0.30, RES)
    assert (109, 0) in set(map(tuple, r.cells.tolist()))
