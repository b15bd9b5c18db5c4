"""The versioned message schemas of the NavPatch graph, one class per edge.

Over 300 lines because it is the one table of the graph's wire schemas, a class per edge.

Sensors in (``RgbImage``, ``DepthImage``, ``LidarScan``, ``Pose``), then one message per stage:
``ProposalSet`` (vlm), ``Detections`` (grounding), ``ObservationSet`` (geometry), ``PatchEvent``
and ``PatchSet`` (patches), ``Costmap`` (fusion), ``OccupancyGrid`` (bridge), and the
``Heartbeat`` every service sends; ``SimTruth``, the simulator's ground truth for the view, has
its own module (``sim_messages``) and is in ``MESSAGE_TYPES`` too.
Masks travel as packed bits, regions as cell indices inside their lattice bounding box; arrays
stay numpy from end to end (see ``codec``).
"""

from __future__ import annotations

import copy
from typing import Annotated
from weakref import WeakKeyDictionary

import numpy as np
from pydantic import Field, model_validator

from .grid import GridSpec, Region
from .schemas import (
    MAP_LIMIT_M,
    Action,
    ExtendMode,
    ExtentLevel,
    FiniteFloat,
    Intrinsics,
    Message,
    Modality,
    Model,
    PatchEventKind,
    Transform,
    ndarray,
)
from .sim_messages import SimTruth

Unit = Annotated[float, Field(ge=0.0, le=1.0)]

# sensors ----------------------------------------------------------------------------------------


class RgbImage(Message):
    SCHEMA = "navpatch.rgb_image"
    seq: int = Field(ge=0)
    intrinsics: Intrinsics
    extrinsic: Transform = Field(description="camera optical frame pose in base_link")
    image: ndarray("u1", ndim=3, last=3)

    @model_validator(mode="after")
    def _size_matches(self):
        h, w = self.image.shape[:2]
        if (w, h) != (self.intrinsics.width, self.intrinsics.height):
            raise ValueError(f"image {w}x{h} does not match intrinsics size")
        return self


class DepthImage(Message):
    """Depth aligned to the RGB image, metres; 0, NaN and inf mark invalid pixels."""

    SCHEMA = "navpatch.depth_image"
    intrinsics: Intrinsics
    extrinsic: Transform
    depth_m: ndarray("f4", ndim=2)

    @model_validator(mode="after")
    def _size_matches(self):
        h, w = self.depth_m.shape
        if (w, h) != (self.intrinsics.width, self.intrinsics.height):
            raise ValueError(f"depth {w}x{h} does not match intrinsics size")
        return self


class LidarScan(Message):
    """One LiDAR sweep in the sensor frame; every point must be finite."""

    SCHEMA = "navpatch.lidar_scan"
    extrinsic: Transform = Field(description="lidar frame pose in base_link")
    points: ndarray("f4", ndim=2, last=3, finite=True)


class Pose(Message):
    """Robot base pose in ``frame_id`` (the map)."""

    SCHEMA = "navpatch.pose"
    child_frame_id: str = "base_link"
    pose: Transform


class CameraView(Model):
    """Where a camera stood and looked, on the map's ground plane: its optical centre and the
    heading of its optical axis (navpatch-plus compares views to know when a phrase is stale)."""

    x_m: FiniteFloat
    y_m: FiniteFloat
    yaw_rad: FiniteFloat


class ViewChange(Model):
    """How far a detection frame's camera view lies from the view of the VLM image its proposals
    came from: the heading difference (wrapped, absolute) and the distance moved."""

    heading_rad: float = Field(ge=0.0, le=np.pi + 1e-9)
    distance_m: float = Field(ge=0.0)


# vlm ---------------------------------------------------------------------------------------------


class Proposal(Model):
    """One category-level correction proposal of the VLM."""

    category: str = Field(min_length=1, max_length=64)
    phrase: str = Field(min_length=1, max_length=128)
    action: Action
    confidence: Unit
    mode: ExtendMode | None = None
    extent: ExtentLevel | None = None

    @model_validator(mode="after")
    def _extend_fields(self):
        if self.action is Action.EXTEND and (self.mode is None or self.extent is None):
            raise ValueError("an EXTEND proposal needs a mode and an extent")
        if self.action is not Action.EXTEND:
            self.mode = None
            self.extent = None
        return self


class ProposalSet(Message):
    """The active proposals: at most one per category, replacing the previous set whole."""

    SCHEMA = "navpatch.proposal_set"
    seq: int = Field(ge=0)
    valid_from: FiniteFloat = Field(description="sensor time from which the set applies")
    source: str = "scripted"
    proposals: list[Proposal] = Field(max_length=64)
    view: CameraView | None = Field(
        None, description="the camera view of the image the VLM saw (None: pose unknown)"
    )

    @model_validator(mode="after")
    def _one_per_category(self):
        cats = [p.category for p in self.proposals]
        if len(cats) != len(set(cats)):
            raise ValueError("a proposal set holds at most one proposal per category")
        return self


# grounding -------------------------------------------------------------------------------------


class Mask(Model):
    """A binary image mask as packed bits (row-major, numpy's big bit order)."""

    height: int = Field(gt=0)
    width: int = Field(gt=0)
    bits: ndarray("u1", ndim=1)

    @model_validator(mode="after")
    def _length(self):
        if self.bits.size != (self.height * self.width + 7) // 8:
            raise ValueError("mask bit count does not match its size")
        return self

    @classmethod
    def from_array(cls, mask: np.ndarray) -> Mask:
        m = np.asarray(mask, dtype=bool)
        return cls(height=m.shape[0], width=m.shape[1], bits=np.packbits(m.ravel()))

    def to_array(self) -> np.ndarray:
        n = self.height * self.width
        return np.unpackbits(self.bits, count=n).view(bool).reshape(self.height, self.width)


class Detection(Model):
    """One detected instance: box (x0, y0, x1, y1 pixels), mask, and its proposal's action."""

    box: tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat]
    mask: Mask
    phrase: str
    category: str
    action: Action
    mode: ExtendMode | None = None
    extent: ExtentLevel | None = None
    score: Unit

    @classmethod
    def of(
        cls,
        proposal: Proposal,
        mask: np.ndarray,
        score: float,
        box: tuple[float, float, float, float] | None = None,
    ) -> Detection:
        """The detection of ``proposal`` (its phrase, category and action) with a boolean
        ``mask``; ``box`` by default the mask's own bounding box, in pixels, end exclusive."""
        if box is None:
            rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
            box = (float(cols[0]), float(rows[0]), float(cols[-1] + 1), float(rows[-1] + 1))
        return cls(
            box=box,
            mask=Mask.from_array(mask),
            phrase=proposal.phrase,
            category=proposal.category,
            action=proposal.action,
            mode=proposal.mode,
            extent=proposal.extent,
            score=score,
        )


class Detections(Message):
    """Every detection in one RGB frame (an empty list is a valid answer)."""

    SCHEMA = "navpatch.detections"
    image_seq: int = Field(ge=0)
    image_width: int = Field(gt=0)
    image_height: int = Field(gt=0)
    intrinsics: Intrinsics = Field(description="of the RGB image (depth is aligned to it)")
    camera_extrinsic: Transform = Field(description="camera optical frame pose in base_link")
    proposal_seq: int = Field(ge=-1, description="proposal set used; -1 when none was active")
    proposal_view: CameraView | None = Field(
        None, description="the proposal set's camera view (ProposalSet.view), passed along"
    )
    detections: list[Detection] = Field(max_length=256)

    @model_validator(mode="after")
    def _mask_sizes(self):
        for d in self.detections:
            if (d.mask.width, d.mask.height) != (self.image_width, self.image_height):
                raise ValueError("a detection mask does not match the image size")
        return self


# geometry ---------------------------------------------------------------------------------------


class RegionMsg(Model):
    """A ``Region`` on the wire: flat cell indices inside its lattice bounding box."""

    frame_id: str = "map"
    resolution_m: FiniteFloat = Field(gt=0)
    i0: int
    j0: int
    width: int = Field(ge=0)
    height: int = Field(ge=0)
    indices: ndarray("u4", ndim=1)

    @model_validator(mode="after")
    def _inside(self):
        if self.indices.size and int(self.indices.max()) >= self.width * self.height:
            raise ValueError("region index outside its bounding box")
        return self

    @classmethod
    def from_region(cls, region: Region) -> RegionMsg:
        """The message of ``region``: built once per ``Region`` object, then a shallow copy.

        Regions are immutable and the stages send one region many times (geometry as a
        modality's, the admitted and the candidate region; patches with every patch set until
        the patch changes), so the bounding box and indices are computed once; the copies share
        read-only indices, as a decoded message's are. Not validated again: the indices lie in
        the box by construction (every receiver validates the message it decodes)."""
        msg = _region_messages.get(region)
        if msg is None:
            i0, j0, w, h = region.bbox()
            i, j = region.cells[:, 0], region.cells[:, 1]
            idx = ((j - j0).astype(np.int64) * w + (i - i0)).astype(np.uint32)
            idx.setflags(write=False)
            msg = cls.model_construct(
                frame_id=str(region.frame_id),
                resolution_m=float(region.resolution_m),
                i0=i0,
                j0=j0,
                width=w,
                height=h,
                indices=idx,
            )
            _region_messages[region] = msg
        return copy.copy(msg)

    def to_region(self) -> Region:
        idx = self.indices.astype(np.int64)
        cells = np.stack(
            [idx % max(self.width, 1) + self.i0, idx // max(self.width, 1) + self.j0], 1
        )
        return Region.from_cells(cells, self.resolution_m, self.frame_id)


_region_messages: WeakKeyDictionary[Region, RegionMsg] = WeakKeyDictionary()
"""``RegionMsg.from_region``'s message of each region still alive."""


class ModalityObservation(Model):
    """One modality's 3D support for an instance and its quality terms (SPEC quality)."""

    modality: Modality
    n_tot_px: int = Field(ge=0)
    n_int_px: int = Field(ge=0)
    n_cand: int = Field(ge=0)
    n_clu: int = Field(ge=0)
    q_bnd: Unit
    q_pts: Unit
    q_clu: Unit
    q: Unit
    passed: bool
    region: RegionMsg | None = None


class InstanceObservation(Model):
    """What geometry made of one detection: per-modality terms, admitted region and weight."""

    detection_index: int = Field(ge=0)
    category: str
    phrase: str
    action: Action
    mode: ExtendMode | None = None
    extent: ExtentLevel | None = None
    score: Unit
    modalities: list[ModalityObservation]
    admitted: bool
    region: RegionMsg | None = Field(None, description="union of the passing modalities' regions")
    candidate_region: RegionMsg | None = Field(
        None, description="union of all modalities' regions, admitted or not (for association)"
    )
    weight: Unit = 0.0
    anchor_xy: tuple[FiniteFloat, FiniteFloat] | None = None


class ObservationSet(Message):
    """Every instance observation of one detection frame, in the map frame."""

    SCHEMA = "navpatch.observation_set"
    image_seq: int = Field(ge=0)
    robot_xy: tuple[FiniteFloat, FiniteFloat]
    observations: list[InstanceObservation]
    view_change: ViewChange | None = Field(
        None, description="this frame's view against its proposals' (None: either is unknown)"
    )


# patches ----------------------------------------------------------------------------------------


class Patch(Model):
    """A committed correction patch of one instance."""

    instance_id: int = Field(ge=0)
    category: str
    action: Action
    mode: ExtendMode | None = None
    extent: ExtentLevel | None = None
    region: RegionMsg
    anchor_xy: tuple[FiniteFloat, FiniteFloat]
    committed_at: FiniteFloat
    updated_at: FiniteFloat
    expires_at: FiniteFloat
    revision: int = Field(0, ge=0, description="0 at COMMIT, +1 at each REPLACE")


class PatchEvent(Message):
    SCHEMA = "navpatch.patch_event"
    kind: PatchEventKind
    patch: Patch
    reason: str = ""


class PatchSet(Message):
    """The full active patch set after processing the observation set of ``stamp``."""

    SCHEMA = "navpatch.patch_set"
    seq: int = Field(ge=0)
    strategy: str
    image_seq: int = Field(
        -1, ge=-1, description="frame whose observations gave this set; -1: clock"
    )
    patches: list[Patch]


# fusion and bridge -----------------------------------------------------------------------------


def _map_bounded(grid: GridSpec) -> None:
    """A grid on the wire lies within ``MAP_LIMIT_M``: its origin, and its resolution (a ROS
    ``MapMetaData`` holds it as float32, which 1e300 m would overflow in the bridge)."""
    if grid.resolution_m > MAP_LIMIT_M:
        raise ValueError(f"grid resolution must be at most {MAP_LIMIT_M:g} m")
    if max(abs(grid.origin_x_m), abs(grid.origin_y_m)) > MAP_LIMIT_M:
        raise ValueError(f"grid origin must be within {MAP_LIMIT_M:g} m of the map origin")


class Costmap(Message):
    """The corrected costmap in Nav2 cost values (0 free .. 253 inscribed, 254 lethal, 255)."""

    SCHEMA = "navpatch.costmap"
    seq: int = Field(ge=0)
    grid: GridSpec
    data: ndarray("u1", ndim=2)
    n_patches: int = Field(0, ge=0)

    @model_validator(mode="after")
    def _shape(self):
        _map_bounded(self.grid)
        if self.data.shape != self.grid.shape:
            raise ValueError(
                f"costmap data {self.data.shape} does not match grid {self.grid.shape}"
            )
        return self


class OccupancyGrid(Message):
    """ROS-style occupancy values (-1 unknown, 0..100) on a grid, as Nav2 publishes them."""

    SCHEMA = "navpatch.occupancy_grid"
    seq: int = Field(ge=0)
    grid: GridSpec
    data: ndarray("i1", ndim=2)

    @model_validator(mode="after")
    def _bounded(self):
        _map_bounded(self.grid)
        return self


class Heartbeat(Message):
    """Liveness and health of one service; ``stamp`` here is the wall clock of the service."""

    SCHEMA = "navpatch.heartbeat"
    service: str
    worker: str = "0"
    uptime_s: FiniteFloat
    counters: dict[str, int]
    processing_ms_median: FiniteFloat = 0.0
    processing_ms_p99: FiniteFloat = 0.0
    last_stamp: FiniteFloat | None = Field(None, description="newest sensor stamp processed")


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.SCHEMA: cls
    for cls in (
        RgbImage,
        DepthImage,
        LidarScan,
        Pose,
        ProposalSet,
        Detections,
        ObservationSet,
        PatchEvent,
        PatchSet,
        Costmap,
        OccupancyGrid,
        Heartbeat,
        SimTruth,
    )
}
