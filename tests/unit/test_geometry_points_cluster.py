"""Candidate points (LiDAR projection, depth back-projection) and Euclidean clustering."""

import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import pdist, squareform

from navpatch.services.geometry.cluster import connected_clusters, euclidean_clusters
from navpatch.services.geometry.points import (
    depth_candidates,
    lidar_candidates,
    project_points,
    regular_stride,
)
from navpatch.shared.schemas import Intrinsics, Transform

# 10 x 8 image, f = 100 px, principal point (5, 4)
K = Intrinsics(fx=100.0, fy=100.0, cx=5.0, cy=4.0, width=10, height=8)
# optical frame in base_link: z_opt = +x_base, x_opt = -y_base, y_opt = -z_base, 0.5 m up
R_OPT = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _cam_in_base() -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = R_OPT
    m[:3, 3] = (0.0, 0.0, 0.5)
    return Transform.from_matrix(m).matrix()


def test_lidar_point_lands_in_known_pixel():
    # LiDAR at base (0, 0, 0.5), axes of base_link. Point (2, -0.05, 0.02) in the lidar frame:
    # camera frame x = 0.05 (right), y = -0.02 (up), z = 2.0.
    # u = 100 * 0.05 / 2 + 5 = 7.5 -> column 7; v = 100 * -0.02 / 2 + 4 = 3.0 -> row 3.
    T_base_lidar = Transform(translation=(0.0, 0.0, 0.5)).matrix()
    T_cam_lidar = np.linalg.inv(_cam_in_base()) @ T_base_lidar
    pts = np.array(
        [
            [2.0, -0.05, 0.02],  # pixel (3, 7): in the mask
            [-2.0, -0.05, 0.02],  # behind the camera
            [2.0, -2.0, 0.02],  # u = 105: outside the image
            [2.0, 0.05, 0.02],  # u = 2.5 -> column 2: outside the mask
        ]
    )
    mask = np.zeros((8, 10), bool)
    mask[3, 7] = True
    cand = lidar_candidates(pts, T_cam_lidar, K, mask)
    np.testing.assert_allclose(cand, [[0.05, -0.02, 2.0]], atol=1e-12)
    proj = project_points(pts @ R_OPT, K)  # R_OPT^T p: lidar -> camera without the offset
    assert len(proj.points_cam) == 2  # the point behind and the one outside are gone


def test_projection_pixel_boundaries_floor():
    # u = 9.999 -> column 9 inside; u = 10.0 -> outside (width 10); v = -0.001 -> outside
    z = 1.0
    pts = np.array([[(9.999 - 5) / 100 * z, 0.0, z], [(10.0 - 5) / 100 * z, 0.0, z]])
    pts = np.vstack([pts, [[0.0, (-0.001 - 4) / 100, 1.0]]])
    proj = project_points(pts, K)
    assert proj.cols.tolist() == [9] and proj.rows.tolist() == [4]


def test_depth_back_projection_of_a_known_pixel():
    # pixel (row 2, col 7) at 2.0 m, through its centre (7.5, 2.5):
    # x = (7.5 - 5) * 2 / 100 = 0.05, y = (2.5 - 4) * 2 / 100 = -0.03, z = 2.0
    depth = np.zeros((8, 10), np.float32)
    depth[2, 7] = 2.0
    depth[2, 6] = np.nan  # invalid
    depth[2, 5] = np.inf  # invalid
    depth[2, 4] = 0.1  # below 0.2 m
    depth[2, 3] = 7.0  # beyond 6.0 m
    depth[5, 5] = 3.0  # valid but outside the mask
    mask = np.zeros((8, 10), bool)
    mask[2, 2:8] = True
    cand = depth_candidates(depth, K, mask, 0.2, 6.0, 4000)
    np.testing.assert_allclose(cand, [[0.05, -0.03, 2.0]], atol=1e-12)


def test_back_projection_inverts_projection():
    depth = np.full((8, 10), 1.5, np.float32)
    mask = np.ones((8, 10), bool)
    cand = depth_candidates(depth, K, mask, 0.2, 6.0, 4000)
    proj = project_points(cand, K)
    rows, cols = np.nonzero(mask)
    assert proj.rows.tolist() == rows.tolist() and proj.cols.tolist() == cols.tolist()


def test_depth_cap_takes_a_regular_stride():
    # 10 valid pixels, cap 4: stride ceil(10 / 4) = 3 -> items 0, 3, 6, 9
    assert regular_stride(10, 4).tolist() == [0, 3, 6, 9]
    assert regular_stride(3, 4).tolist() == [0, 1, 2]
    depth = np.full((8, 10), 2.0, np.float32)
    mask = np.zeros((8, 10), bool)
    mask[1, :] = True  # 10 pixels, row-major columns 0..9
    cand = depth_candidates(depth, K, mask, 0.2, 6.0, 4)
    cols = cand[:, 0] * 100 / 2.0 + 5 - 0.5
    np.testing.assert_allclose(cols, [0, 3, 6, 9], atol=1e-9)


def _blob(center, n_side=3, spacing=0.02):
    g = np.arange(n_side) * spacing
    gx, gy = np.meshgrid(g, g)
    return np.c_[gx.ravel(), gy.ravel(), np.zeros(n_side * n_side)] + np.asarray(center)


def test_two_groups_half_a_metre_apart_the_nearer_is_selected():
    near = _blob((0.0, 0.0, 2.0), 4)  # 16 points at 2.0 m
    far = _blob((0.0, 0.0, 2.5), 5)  # 25 points at 2.5 m: larger but farther
    tiny = np.array([[1.0, 0.0, 1.0], [1.05, 0.0, 1.0]])  # 2 points: dropped (< 3)
    pts = np.vstack([far, tiny, near])
    c = euclidean_clusters(pts, 0.12, 3)
    assert sorted(c.sizes.tolist()) == [16, 25]
    assert c.selected_size == 16
    np.testing.assert_array_equal(c.selected_indices, np.arange(27, 43))
    assert (c.labels[25:27] == -1).all()  # the dropped pair
    assert c.median_distance_m[c.selected] == pytest.approx(np.median(np.linalg.norm(near, axis=1)))


def test_link_distance_is_inclusive_threshold():
    chain = np.array([[0.0, 0.0, 1.0], [0.11, 0.0, 1.0], [0.22, 0.0, 1.0]])
    assert connected_clusters(chain, 0.12).tolist() == [0, 0, 0]
    gapped = np.array([[0.0, 0.0, 1.0], [0.13, 0.0, 1.0], [0.26, 0.0, 1.0]])
    assert len(set(connected_clusters(gapped, 0.12).tolist())) == 3


@pytest.mark.parametrize("n", [0, 1, 2])
def test_too_few_points(n):
    pts = np.arange(n * 3, dtype=float).reshape(n, 3) * 0.01 + [0, 0, 1]
    c = euclidean_clusters(pts, 0.12, 3)
    assert c.selected == -1 and c.selected_size == 0 and c.selected_indices.size == 0
    assert c.labels.shape == (n,)
    if n:
        assert euclidean_clusters(pts, 0.12, 1).selected_size == n  # all linked


def test_components_match_brute_force():
    # dense blobs (many points per voxel) and sparse strays, compared with all-pairs components
    rng = np.random.default_rng(7)
    for _ in range(40):
        k = int(rng.integers(1, 6))
        centers = rng.uniform(-0.5, 0.5, (k, 3))
        n = int(rng.integers(2, 250))
        pts = centers[rng.integers(0, k, n)] + rng.normal(0, rng.uniform(0.005, 0.2), (n, 3))
        ours = connected_clusters(pts, 0.12)
        _, ref = connected_components(squareform(pdist(pts)) <= 0.12, directed=False)
        assert len(set(zip(ours.tolist(), ref.tolist(), strict=True))) == len(set(ref.tolist()))
        assert len(set(ours.tolist())) == len(set(ref.tolist()))
