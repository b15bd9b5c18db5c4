"""The camera's pose inverse and the sensors' poses in the camera, once per distinct extrinsic.

A robot's extrinsics (camera, LiDAR and depth poses in ``base_link``) do not change from frame
to frame, yet every frame needs the camera pose inverted (``np.linalg.inv``) and each sensor pose
composed with that inverse: some 60 us of small-matrix numpy on the benchmark machine. The
results are kept for the last distinct extrinsics, keyed by the exact bits of their numbers (so
that -0.0 and 0.0, equal as floats, never share an entry), and handed out read-only: the same
arrays the computation gives, bit for bit. Pure: the cache changes no result, only its cost.
"""

from __future__ import annotations

import struct

import numpy as np

from navpatch.shared.schemas import Transform

_MAX_ENTRIES = 64  # distinct extrinsics kept; a robot has a handful, a test suite a few dozen
_cache: dict[bytes, tuple[np.ndarray, ...]] = {}


def _key(*transforms: Transform) -> bytes:
    values = [v for t in transforms for v in (*t.translation, *t.rotation)]
    return struct.pack(f"<{len(values)}d", *values)


def _kept(key: bytes, arrays: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    for a in arrays:
        a.setflags(write=False)
    if len(_cache) >= _MAX_ENTRIES:
        _cache.clear()
    _cache[key] = arrays
    return arrays


def camera_matrices(camera_extrinsic: Transform) -> tuple[np.ndarray, np.ndarray]:
    """(T_base_cam, T_cam_base): the camera pose in ``base_link`` and its inverse."""
    key = b"cam" + _key(camera_extrinsic)
    hit = _cache.get(key)
    if hit is None:
        T_base_cam = camera_extrinsic.matrix()
        hit = _kept(key, (T_base_cam, np.linalg.inv(T_base_cam)))
    return hit[0], hit[1]


def sensor_in_camera(
    camera_extrinsic: Transform, sensor_extrinsic: Transform
) -> tuple[np.ndarray, bool]:
    """(T_cam_sensor = inv(T_base_cam) @ T_base_sensor, whether it is exactly the identity)."""
    key = b"sen" + _key(camera_extrinsic, sensor_extrinsic)
    hit = _cache.get(key)
    if hit is None:
        T_cam_base = camera_matrices(camera_extrinsic)[1]
        T = T_cam_base @ sensor_extrinsic.matrix()
        hit = _kept(key, (T, np.array(np.array_equal(T, np.eye(4)))))
    return hit[0], bool(hit[1])
