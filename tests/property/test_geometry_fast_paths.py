"""The geometry core's shortcuts give exactly what the plain numpy they stand for gives.

Each shortcut (issue 15: geometry compute) is held to its plain reference, written out here the
way the core computed it before: bit for bit, not within a tolerance, because the observations
must not change by a single bit.
"""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.sparse.csgraph import connected_components

from navpatch.services.geometry.candidates import (
    POINT_RANGE_LIMIT_M,
    FrameMasks,
    all_near,
    within_range,
)
from navpatch.services.geometry.cluster import euclidean_clusters
from navpatch.services.geometry.extrinsics import camera_matrices, sensor_in_camera
from navpatch.services.geometry.kernels import selected_ground
from navpatch.services.geometry.points import (
    depth_block,
    depth_candidates,
    project_lidar,
    project_points,
)
from navpatch.services.geometry.quality import border_counts
from navpatch.services.geometry.regions import (
    add_region,
    disc_region,
    extend_frame,
    extend_region,
    percentile_linear,
    rectangle_region,
)
from navpatch.shared.grid import Region
from navpatch.shared.schemas import ExtendMode, Intrinsics, Transform

SETTINGS = settings(deadline=None, max_examples=80)

values = arrays(
    np.float64,
    st.integers(min_value=1, max_value=200),
    elements=st.floats(min_value=0.0, max_value=50.0, allow_nan=False),
)
percent = st.one_of(st.sampled_from([0.0, 50.0, 90.0, 99.9, 100.0]), st.floats(0.0, 100.0))


@SETTINGS
@given(values, percent)
def test_percentile_linear_is_numpy_percentile(v, pct):
    assert percentile_linear(v, pct, float(v.max())) == float(np.percentile(v, pct))


def test_percentile_linear_hand_worked():
    # 5 values, 90 %: virtual index 4 * 0.9 = 3.6 between 4.0 and 10.0, gamma 0.6 >= 0.5:
    # numpy's form b - (b - a) * (1 - gamma) = 10 - 6 * 0.4 = 7.6
    v = np.array([10.0, 1.0, 4.0, 2.0, 3.0])
    assert percentile_linear(v, 90.0, 10.0) == 10.0 - 6.0 * (1 - (4 * 0.9 - 3))
    assert math.isclose(percentile_linear(v, 90.0, 10.0), 7.6)
    assert percentile_linear(np.array([2.0, np.nan]), 50.0, np.nan) != 0.0  # NaN left to numpy


coords = st.one_of(
    st.floats(min_value=-3e4, max_value=3e4),
    st.sampled_from([float("nan"), float("inf"), -float("inf"), POINT_RANGE_LIMIT_M, -1e4 - 1]),
)


@SETTINGS
@given(arrays(np.float64, st.tuples(st.integers(0, 30), st.just(3)), elements=coords))
def test_range_checks_match_the_mask(points):
    plain = (np.abs(points) <= POINT_RANGE_LIMIT_M).all(axis=1)
    assert all_near(points) == bool(plain.all())
    counters = {"points_beyond_range": 0}
    kept = within_range(points, counters)
    np.testing.assert_array_equal(kept, points[plain])
    assert counters["points_beyond_range"] == int(np.count_nonzero(~plain))


K = Intrinsics(fx=52.3, fy=49.1, cx=7.4, cy=5.2, width=15, height=11)
depth_px = st.one_of(
    st.floats(min_value=0.0, max_value=8.0, width=32),
    st.sampled_from([0.0, float("nan"), float("inf"), 0.5, 6.0]),
)


def _plain_depth_candidates(depth, mask, min_m, max_m, max_points):
    """The back-projection as written before the shortcuts: one mask, one stack."""
    idx = np.flatnonzero(mask.reshape(-1))
    z = depth.reshape(-1).take(idx)
    lo, hi = np.float64(min_m), np.float64(max_m)  # float64 bounds on float32 depth
    valid = (z >= lo) & (z <= hi) if min_m > 0 else (z > 0) & (z <= hi)
    if not math.isfinite(max_m):
        valid &= np.isfinite(z)
    idx, z = idx[valid], z[valid]
    if z.size > max_points:
        keep = np.arange(0, z.size, -(-z.size // max_points))
        idx, z = idx[keep], z[keep]
    z = z.astype(np.float64)
    f = idx.astype(np.float64)
    rows = np.floor((f + 0.5) / depth.shape[1])
    cols = f - rows * depth.shape[1]
    x = (cols + 0.5 - K.cx) * z / K.fx
    y = (rows + 0.5 - K.cy) * z / K.fy
    return np.stack([x, y, z], axis=1)


@SETTINGS
@given(
    arrays(np.float32, (11, 15), elements=depth_px),
    st.lists(arrays(np.bool_, (11, 15)), min_size=1, max_size=4),
    st.sampled_from([(0.2, 6.0), (0.0, math.inf), (0.5, 3.0)]),
    st.integers(min_value=1, max_value=200),
)
def test_depth_block_is_each_mask_back_projected(depth, masks, bounds, max_points):
    lo, hi = bounds
    block, cuts = depth_block(depth, K, np.stack(masks).reshape(len(masks), -1), lo, hi, max_points)
    assert block.flags.c_contiguous and block.shape[1] == 3
    for got, mask in zip(np.split(block, cuts), masks, strict=True):
        want = _plain_depth_candidates(depth, mask, lo, hi, max_points)
        assert got.tobytes() == want.tobytes()
        assert depth_candidates(depth, K, mask, lo, hi, max_points).tobytes() == want.tobytes()


@SETTINGS
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(3, 60), st.just(3)),
        elements=st.floats(min_value=0.5, max_value=2.0),
    )
)
def test_single_cluster_median_is_the_sorted_median(points):
    # points in a 1.5 m cube and 2 m links: every point joins the one cluster
    c = euclidean_clusters(points, 2.0, 3)
    d = np.sort(np.sqrt((points * points).sum(axis=1)))
    n = d.size
    assert c.selected == 0 and c.selected_size == n and c.selects_all
    assert c.median_distance_m[0] == 0.5 * (d[(n - 1) // 2] + d[n // 2])


@SETTINGS
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(0, 40), st.just(2)),
        elements=st.one_of(
            st.floats(min_value=-5.0, max_value=5.0), st.sampled_from([float("nan"), float("inf")])
        ),
    )
)
def test_add_region_is_from_points(xy):
    got, want = add_region(xy, 0.05), Region.from_points(xy, 0.05)
    assert got.keys.tobytes() == want.keys.tobytes()
    assert got.cells.tobytes() == want.cells.tobytes()


quaternion = st.one_of(
    st.sampled_from([(0.0, 0.0, 0.0, 1.0), (0.5, -0.5, 0.5, -0.5)]),
    st.tuples(*[st.floats(-1.0, 1.0)] * 4)
    .filter(lambda q: sum(c * c for c in q) > 0.25)
    .map(lambda q: tuple(c / math.sqrt(sum(v * v for v in q)) for c in q)),
)
translation = st.tuples(*[st.sampled_from([0.0, -0.0, 0.1, -0.25, 1.5])] * 3)


@SETTINGS
@given(translation, quaternion, translation, quaternion)
def test_kept_extrinsics_are_the_computed_ones(t_cam, q_cam, t_sen, q_sen):
    cam, sen = (
        Transform(translation=t_cam, rotation=q_cam),
        Transform(translation=t_sen, rotation=q_sen),
    )
    for _ in range(2):  # computed, then kept
        T_base_cam, T_cam_base = camera_matrices(cam)
        T_cam_sen, identity = sensor_in_camera(cam, sen)
        assert T_base_cam.tobytes() == cam.matrix().tobytes()
        assert T_cam_base.tobytes() == np.linalg.inv(cam.matrix()).tobytes()
        want = np.linalg.inv(cam.matrix()) @ sen.matrix()
        assert T_cam_sen.tobytes() == want.tobytes()
        assert identity == bool(np.array_equal(want, np.eye(4)))
        assert not T_cam_sen.flags.writeable


def test_signed_zero_extrinsics_are_kept_apart():
    plus = Transform(translation=(0.0, 0.0, 0.0))
    minus = Transform(translation=(-0.0, 0.0, 0.0))
    assert np.signbit(camera_matrices(minus)[0][0, 3])
    assert not np.signbit(camera_matrices(plus)[0][0, 3])
    _, identity = sensor_in_camera(plus, plus)
    assert identity


@SETTINGS
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(1, 60), st.just(3)),
        elements=st.floats(min_value=0.5, max_value=1.5),
    ),
    st.sampled_from([0.05, 0.12, 0.3]),
    st.integers(min_value=1, max_value=6),
)
def test_selection_is_the_nearest_kept_cluster(points, distance_m, min_points):
    # independent reference: components of the brute-force link graph, clusters under
    # min_points dropped, the smallest median distance to the camera (then the larger) selected
    diff = points[:, None, :] - points[None, :, :]
    d2 = diff[..., 0] ** 2 + diff[..., 1] ** 2 + diff[..., 2] ** 2
    _, comp = connected_components(d2 <= distance_m * distance_m, directed=False)
    dist = np.sqrt((points * points).sum(axis=1))
    kept = [np.flatnonzero(comp == c) for c in np.unique(comp)]
    kept = [m for m in kept if m.size >= min_points]
    c = euclidean_clusters(points, distance_m, min_points)
    if not kept:
        assert c.selected == -1 and c.selected_size == 0
        return
    medians = [float(np.median(dist[m])) for m in kept]
    best = min(range(len(kept)), key=lambda i: (medians[i], -kept[i].size))
    top = (medians[best], kept[best].size)
    ties = [i for i, m in enumerate(kept) if (medians[i], m.size) == top]
    assert c.selected_size == kept[best].size
    assert c.median_distance_m[c.selected] == medians[best]
    if len(ties) == 1:
        assert c.selected_indices.tolist() == kept[best].tolist()


@SETTINGS
@given(
    st.integers(1, 13),
    st.integers(1, 17),
    st.integers(0, 4),
    st.integers(0, 5),
    st.integers(0, 2**31),
    st.booleans(),
)
def test_frame_masks_are_the_unpacked_masks(h, w, k, band, seed, dirty_padding):
    # the compiled scan of packed masks against the plain numpy of each unpacked mask: its set
    # pixels, N_tot, and N_int of quality.border_counts; bits past the last pixel are padding
    rng = np.random.default_rng(seed)
    masks = rng.random((k, h, w)) < rng.random()
    bits = [np.packbits(m.reshape(-1)) for m in masks]
    if dirty_padding and (h * w) % 8:
        for b in bits:
            b[-1] |= 0xFF >> ((h * w) % 8)
    fm = FrameMasks.of(bits, h, w, band)
    starts = [0, *fm.ends[:-1].tolist()]
    for j, m in enumerate(masks):
        want = np.flatnonzero(m.reshape(-1))
        assert fm.pixels[starts[j] : fm.ends[j]].tolist() == want.tolist()
        assert (int(fm.n_int[j]), fm.n_tot(j)) == border_counts(m, band)
        np.testing.assert_array_equal(fm.array(j), m)


@SETTINGS
@given(
    arrays(
        np.float32, st.tuples(st.integers(0, 300), st.just(3)), elements=st.floats(-8, 8, width=32)
    ),
    st.lists(arrays(np.bool_, (11, 15)), min_size=1, max_size=4),
)
def test_projection_and_mask_gathering_are_the_plain_numpy(pts, masks):
    # the plain recipe: transform (by the BLAS, which may round the last bit otherwise than the
    # compiled sum: the one tolerance of this module), z > 0.01, u = fx x / z + cx in [0, W),
    # v likewise, pixel (floor v, floor u); then each mask's points by a boolean index
    T = np.array([[0, -1, 0, 0.1], [0, 0, -1, 0.2], [1, 0, 0, -0.3], [0, 0, 0, 1.0]])
    xyz = pts.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K.fx * xyz[:, 0] * (1.0 / xyz[:, 2]) + K.cx
        v = K.fy * xyz[:, 1] * (1.0 / xyz[:, 2]) + K.cy
    keep = (xyz[:, 2] > 0.01) & (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
    proj = project_lidar(pts, T, K)
    np.testing.assert_allclose(proj.points_cam, xyz[keep], rtol=0, atol=1e-12)
    assert proj.rows.tolist() == np.floor(v[keep]).astype(int).tolist()
    assert proj.cols.tolist() == np.floor(u[keep]).astype(int).tolist()
    bits = np.stack([np.packbits(m.reshape(-1)) for m in masks])
    for got, m in zip(proj.in_masks(bits), masks, strict=True):
        want = xyz[keep][m[proj.rows, proj.cols]]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        assert got.flags.c_contiguous
        np.testing.assert_array_equal(proj.in_mask(m), got)
    # camera-frame points projected again (no transform) land on the same pixels
    again = project_points(proj.points_cam, K)
    assert (again.rows.tolist(), again.cols.tolist()) == (proj.rows.tolist(), proj.cols.tolist())


@SETTINGS
@given(
    arrays(np.float64, st.tuples(st.integers(1, 80), st.just(3)), elements=st.floats(-5, 5)),
    st.integers(0, 3),
    st.integers(-1, 3),
    st.sampled_from([0.05, 0.3]),
    st.booleans(),
)
def test_selected_ground_is_the_cluster_moved_and_filtered(cand, seed, selected, band, floor):
    # plain numpy: the cluster's rows (every row for -1), moved into the map, the rows whose x or
    # y lies beyond the limit (2.5 m here) dropped and counted, then those under the floor band
    # when asked, their (x, y) and the mean of those
    labels = np.random.default_rng(seed).integers(0, 4, len(cand))
    T = np.array([[0.6, -0.8, 0, 3.0], [0.8, 0.6, 0, -1.0], [0, 0, 1, 0.4], [0, 0, 0, 1.0]])
    rows = cand if selected < 0 else cand[labels == selected]
    moved = rows @ T[:3, :3].T + T[:3, 3]
    inside = (np.abs(moved[:, :2]) <= 2.5).all(axis=1)
    moved = moved[inside]
    if floor:
        moved = moved[moved[:, 2] >= band]
    xy, anchor, beyond = selected_ground(cand, labels, selected, T, band, floor, 2.5)
    assert beyond == int(np.count_nonzero(~inside))
    np.testing.assert_allclose(xy, moved[:, :2], rtol=0, atol=1e-12)
    if len(moved):
        np.testing.assert_allclose(anchor, moved[:, :2].mean(axis=0), rtol=0, atol=1e-12)
    else:
        assert np.isnan(anchor).all()


@SETTINGS
@given(
    arrays(np.float64, st.tuples(st.integers(1, 40), st.just(2)), elements=st.floats(-3, 3)),
    st.tuples(st.floats(-6, 6), st.floats(-6, 6)),
    st.sampled_from(list(ExtendMode)),
    st.floats(0.0, 1.5),
    st.sampled_from([0.05, 0.1]),
)
def test_extend_region_is_the_numpy_shape_joined_with_the_footprint(xy, robot, mode, e, res):
    # the compiled raster (kernels.shape_keys) against the numpy rasters of the same rule:
    # disc_region / rectangle_region joined with the cells of the points and of the anchor
    f = extend_frame(xy, np.array(robot), 0.3, 90.0)
    got = extend_region(xy, np.array(robot), 0.3, mode, e, res, 90.0)
    width = max(f.r_obj_m, 0.5 * res)
    if mode is ExtendMode.AROUND:
        shape = disc_region(f.anchor, f.r_obj_m + e, res)
    elif mode is ExtendMode.ACROSS:
        shape = rectangle_region(f.anchor, f.u, width, f.r_obj_m + e, res)
    else:
        c = f.anchor + (f.r_obj_m + 0.5 * e) * f.u
        shape = rectangle_region(c, f.u, max(0.5 * e, 0.5 * res), width, res)
    want = shape.union(Region.from_points(np.vstack([xy, f.anchor[None, :]]), res))
    assert got.keys.tolist() == want.keys.tolist()
