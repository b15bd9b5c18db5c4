"""ROS sensor messages as numpy arrays: point clouds, colour and depth images, camera intrinsics.

Every function takes a deserialized message and either returns plain arrays or raises
``SensorError`` with a short reason (``bad_cloud``, ``bad_image``, ``unknown_encoding``,
``bad_camera_info``) that the ingest shell logs and counts:

* ``cloud_points``: x, y, z of a ``sensor_msgs/PointCloud2`` (FLOAT32 or FLOAT64 fields, any
  point step, row padding, either byte order), non-finite points dropped (a non-dense cloud
  marks missing returns with NaN);
* ``color_image``: RGB uint8 (H, W, 3) of an ``Image`` in rgb8, bgr8, rgba8, bgra8 or mono8;
* ``compressed_color_image``: the same from a JPEG or PNG ``CompressedImage``;
* ``depth_image``: metres, float32 (H, W), of an ``Image`` in 16UC1 (millimetres by default; 0
  stays 0, invalid) or 32FC1 (metres);
* ``intrinsics``: fx, fy, cx, cy and the size from a ``CameraInfo``'s K matrix.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from navpatch.shared.schemas import Intrinsics

POINT_FIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
"""sensor_msgs/PointField datatype constants -> numpy type codes."""

COLOR_ENCODINGS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
DEPTH_ENCODINGS = {"16UC1": "u2", "mono16": "u2", "32FC1": "f4"}
MAX_PIXELS = 4096 * 4096


class SensorError(ValueError):
    """A sensor message that cannot be turned into the pipeline's arrays."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


def cloud_points(msg: Any) -> np.ndarray:
    """(N, 3) float32 finite points of a ``sensor_msgs/PointCloud2``."""
    fields = {f.name: f for f in msg.fields}
    if not {"x", "y", "z"} <= fields.keys():
        raise SensorError("bad_cloud", f"fields {sorted(fields)} lack x, y, z")
    order = ">" if msg.is_bigendian else "<"
    formats, offsets = [], []
    for name in ("x", "y", "z"):
        f = fields[name]
        code = POINT_FIELD_DTYPES.get(int(f.datatype))
        if code is None or f.count not in (0, 1):
            raise SensorError("bad_cloud", f"field {name}: datatype {f.datatype}, count {f.count}")
        formats.append(order + code)
        offsets.append(int(f.offset))
    step, width, height = int(msg.point_step), int(msg.width), int(msg.height)
    row_step = int(msg.row_step)
    for off, fmt in zip(offsets, formats, strict=True):
        if off + np.dtype(fmt).itemsize > step:
            raise SensorError("bad_cloud", f"field offset {off} beyond point step {step}")
    if width * step > row_step or len(msg.data) < row_step * height:
        raise SensorError(
            "bad_cloud", f"{len(msg.data)} bytes for {height}x{width} points of {step} B"
        )
    dtype = np.dtype({"names": ["x", "y", "z"], "formats": formats, "offsets": offsets,
                      "itemsize": step})  # fmt: skip
    data = np.asarray(msg.data, dtype=np.uint8)[: row_step * height].reshape(height, row_step)
    rows = np.ascontiguousarray(data[:, : width * step]).reshape(-1).view(dtype)
    xyz = np.stack([rows["x"], rows["y"], rows["z"]], axis=1).astype(np.float32)
    return xyz[np.isfinite(xyz).all(axis=1)]


def _pixels(msg: Any, channels: int, itemsize: int) -> np.ndarray:
    """The (H, W * channels * itemsize) bytes of an image, row padding removed."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0 or h * w > MAX_PIXELS:
        raise SensorError("bad_image", f"image size {w}x{h}")
    row = w * channels * itemsize
    if step < row or len(msg.data) < step * h:
        raise SensorError("bad_image", f"{len(msg.data)} bytes, step {step} for {w}x{h}")
    raw = np.asarray(msg.data, dtype=np.uint8)[: step * h].reshape(h, step)
    return np.ascontiguousarray(raw[:, :row])


def color_image(msg: Any) -> np.ndarray:
    """(H, W, 3) RGB uint8 of a colour ``sensor_msgs/Image``."""
    enc = msg.encoding
    channels = COLOR_ENCODINGS.get(enc)
    if channels is None:
        raise SensorError("unknown_encoding", f"colour image encoding {enc!r}")
    img = _pixels(msg, channels, 1).reshape(int(msg.height), int(msg.width), channels)
    if enc == "mono8":
        return np.repeat(img, 3, axis=2)
    if enc.startswith("bgr"):
        img = img[:, :, 2::-1]
    return np.ascontiguousarray(img[:, :, :3])


def compressed_color_image(msg: Any) -> np.ndarray:
    """(H, W, 3) RGB uint8 of a JPEG or PNG ``sensor_msgs/CompressedImage``."""
    fmt = msg.format.lower()
    if "compresseddepth" in fmt or not any(k in fmt for k in ("jpeg", "jpg", "png")):
        raise SensorError("unknown_encoding", f"compressed image format {msg.format!r}")
    buf = np.asarray(msg.data, dtype=np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_COLOR) if buf.size else None
    if img is None:
        raise SensorError("bad_image", f"{buf.size} bytes do not decode as {msg.format!r}")
    return np.ascontiguousarray(img[:, :, ::-1])


def depth_image(msg: Any, unit_m: float = 0.001) -> np.ndarray:
    """(H, W) float32 metres of a depth ``sensor_msgs/Image`` (16UC1 scaled by ``unit_m``)."""
    code = DEPTH_ENCODINGS.get(msg.encoding)
    if code is None:
        raise SensorError("unknown_encoding", f"depth image encoding {msg.encoding!r}")
    dtype = np.dtype((">" if msg.is_bigendian else "<") + code)
    raw = _pixels(msg, 1, dtype.itemsize).reshape(-1).view(dtype)
    depth = raw.reshape(int(msg.height), int(msg.width))
    if dtype.kind == "u":
        return (depth.astype(np.float32) * np.float32(unit_m)).astype(np.float32)
    return depth.astype(np.float32)


def intrinsics(msg: Any) -> Intrinsics:
    """Pinhole intrinsics of a ``sensor_msgs/CameraInfo`` (K; distortion is not applied, so
    the images should be the rectified ones or have negligible distortion)."""
    k = np.asarray(msg.k, dtype=np.float64)
    try:
        return Intrinsics(
            fx=k[0], fy=k[4], cx=k[2], cy=k[5], width=int(msg.width), height=int(msg.height)
        )
    except ValueError as exc:
        raise SensorError("bad_camera_info", str(exc).splitlines()[0]) from None
