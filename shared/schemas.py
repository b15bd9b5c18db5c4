"""Building blocks of the message schemas: the base message, enums, arrays, geometry.

Every message on the bus is a ``Message``: a pydantic model that names its schema and version,
carries the sensor-time ``stamp`` (seconds) of the data it describes and the ``frame_id`` that data
is expressed in. Arrays are plain ``numpy`` arrays validated for dtype and shape, so a stage core
works on the decoded message directly without a second set of types.
"""

from __future__ import annotations

import math
from enum import StrEnum
from typing import Annotated, Any, ClassVar

import numpy as np
from pydantic import AllowInfNan, BaseModel, ConfigDict, Field, Strict, field_validator
from pydantic.functional_validators import BeforeValidator

SCHEMA_VERSION = 1
"""Version of every schema in this module; a decoder refuses any other."""


class Action(StrEnum):
    """The map action a VLM proposal asks for (SPEC: ADD, REMOVE, EXTEND)."""

    ADD = "ADD"
    REMOVE = "REMOVE"
    EXTEND = "EXTEND"


class ExtendMode(StrEnum):
    """Shape of an EXTEND keep-out region (SPEC: AROUND, ACROSS, BEHIND)."""

    AROUND = "AROUND"
    ACROSS = "ACROSS"
    BEHIND = "BEHIND"


class ExtentLevel(StrEnum):
    """Predefined EXTEND extent levels; their metres live in the geometry config."""

    SMALL = "small"
    MEDIUM = "medium"
    LARGE = "large"


class Modality(StrEnum):
    """The two 3D-support modalities of SPEC's quality filter."""

    LIDAR = "lidar"
    DEPTH = "depth"


class PatchEventKind(StrEnum):
    COMMIT = "COMMIT"
    REPLACE = "REPLACE"
    REVOKE = "REVOKE"


ALLOWED_DTYPES = frozenset(
    np.dtype(d).str for d in ("?", "u1", "i1", "u2", "i2", "u4", "i4", "u8", "i8", "f4", "f8")
)


def _check_integer_range(arr: np.ndarray, want: np.dtype) -> None:
    """Refuse values an integer array of ``want`` cannot hold exactly: a cast would silently
    turn NaN, 3.7 or 300 into some other number (a uint8 costmap cell, a mask bit)."""
    if arr.dtype.kind == "f":
        if not np.isfinite(arr).all():
            raise ValueError(f"array holds NaN or infinite values for {want}")
        if not (arr == np.trunc(arr)).all():
            raise ValueError(f"array holds non-integer values for {want}")
    info = np.iinfo(want)
    lo, hi = arr.min(), arr.max()
    if lo < info.min or hi > info.max:
        raise ValueError(f"array values {lo}..{hi} out of range for {want}")


def ndarray(dtype: str, ndim: int | None = None, last: int | None = None, finite: bool = False):
    """Annotated numpy field: coerce to ``dtype``; check ``ndim``, the last axis, finiteness."""
    want = np.dtype(dtype)
    finite = finite and want.kind == "f"

    def check(value: Any) -> np.ndarray:
        arr = value if isinstance(value, np.ndarray) else np.asarray(value)
        if arr.dtype != want:  # a decoded array mostly has its dtype already: one comparison
            if arr.dtype == object:
                raise ValueError("object arrays are not allowed")
            if arr.dtype.kind not in "biuf":
                raise ValueError(f"expected a numeric array of {want}, got {arr.dtype}")
            if want.kind in "iu" and arr.size:
                _check_integer_range(arr, want)
            with np.errstate(over="ignore"):  # a float too large for ``want`` becomes inf,
                arr = arr.astype(want)  # which ``finite`` refuses below
        if ndim is not None and arr.ndim != ndim:
            raise ValueError(f"expected a {ndim}-D array, got shape {arr.shape}")
        if last is not None and (arr.ndim == 0 or arr.shape[-1] != last):
            raise ValueError(f"expected last axis of length {last}, got shape {arr.shape}")
        if finite and not np.isfinite(arr).all():
            raise ValueError("array holds NaN or infinite values")
        return arr

    return Annotated[np.ndarray, BeforeValidator(check)]


FiniteFloat = Annotated[float, Strict(), AllowInfNan(False)]
"""A finite number: a float or an int (numpy's included), never a string or a bool, neither NaN
nor infinite. Checked in pydantic's compiled core, not by a Python validator: a pose or an
extrinsic holds seven of them and every stage receives them at sensor rates (issue 15's hop)."""

MAP_LIMIT_M = 1.0e6
"""m; no robot map is this large. A translation beyond it is refused as corrupt: the cell
lattices and ray windows downstream would overflow their integer indices on such coordinates."""

Coordinate = Annotated[FiniteFloat, Field(ge=-MAP_LIMIT_M, le=MAP_LIMIT_M)]
"""A finite position in metres, within ``MAP_LIMIT_M`` of its frame's origin."""


class Model(BaseModel):
    """Base of every schema part: strict about unknown fields, numpy arrays allowed."""

    model_config = ConfigDict(arbitrary_types_allowed=True, extra="forbid", frozen=False)


class Message(Model):
    """A top-level bus message: schema name and version, sensor-time stamp, frame id."""

    SCHEMA: ClassVar[str] = "navpatch.message"
    VERSION: ClassVar[int] = SCHEMA_VERSION

    stamp: FiniteFloat = Field(ge=0, description="sensor time of the data, seconds")
    frame_id: str = Field(min_length=1)


class Intrinsics(Model):
    """Pinhole intrinsics of an image, in pixels."""

    fx: FiniteFloat = Field(gt=0)
    fy: FiniteFloat = Field(gt=0)
    cx: FiniteFloat
    cy: FiniteFloat
    width: int = Field(gt=0)
    height: int = Field(gt=0)


class Transform(Model):
    """A rigid transform: ``translation`` (m) and unit quaternion ``rotation`` (x, y, z, w).

    As a pose of frame B in frame A it maps B coordinates to A: ``p_A = R p_B + t``.
    """

    translation: tuple[Coordinate, Coordinate, Coordinate] = (0.0, 0.0, 0.0)
    rotation: tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat] = (0.0, 0.0, 0.0, 1.0)

    @field_validator("rotation")
    @classmethod
    def _unit_quaternion(cls, q: tuple[float, float, float, float]):
        x, y, z, w = q  # spelled out: this runs for every pose and extrinsic received
        n = math.sqrt(sum((x * x, y * y, z * z, w * w)))
        if not 0.9 < n < 1.1:
            raise ValueError(f"rotation must be a unit quaternion, norm is {n:.3f}")
        if abs(n - 1.0) < 1e-9:  # already unit: keep the exact value (decode == encode)
            return q
        return (x / n, y / n, z / n, w / n)

    def matrix(self) -> np.ndarray:
        """4x4 homogeneous matrix."""
        x, y, z, w = self.rotation
        m = np.eye(4)
        m[:3, :3] = [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
        m[:3, 3] = self.translation
        return m

    @classmethod
    def from_matrix(cls, m: np.ndarray) -> Transform:
        r = np.asarray(m, dtype=np.float64)[:3, :3]
        t = np.asarray(m, dtype=np.float64)[:3, 3]
        w = math.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
        x = math.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2
        y = math.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2
        z = math.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2
        x = math.copysign(x, r[2, 1] - r[1, 2])
        y = math.copysign(y, r[0, 2] - r[2, 0])
        z = math.copysign(z, r[1, 0] - r[0, 1])
        return cls(translation=tuple(t), rotation=(x, y, z, w))

    @classmethod
    def from_xy_yaw(cls, x: float, y: float, yaw: float, z: float = 0.0) -> Transform:
        return cls(translation=(x, y, z), rotation=(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))

    @property
    def yaw(self) -> float:
        x, y, z, w = self.rotation
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
