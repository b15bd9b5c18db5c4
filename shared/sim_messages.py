"""The simulator's message: ``SimTruth``, the simulated world's ground truth (objects, their
outlines and keep-out zones), published once a trial starts for the view (``navpatch view``);
kept apart from ``messages``, the pipeline's schemas, which no stage of the pipeline reads it
beside. ``messages.MESSAGE_TYPES`` lists it with the others."""

from __future__ import annotations

import numpy as np
from pydantic import Field, model_validator

from .schemas import (
    MAP_LIMIT_M,
    Action,
    Coordinate,
    FiniteFloat,
    Message,
    Model,
    ndarray,
)


class TruthShape(Model):
    """A ground-truth outline on the map's ground plane, metres: a polygon (``polygon_m``, at
    least 3 vertices) or a disc (``center_m`` and ``radius_m``), exactly one of the two."""

    polygon_m: ndarray("f8", ndim=2, last=2, finite=True) | None = None
    center_m: tuple[Coordinate, Coordinate] | None = None
    radius_m: FiniteFloat | None = Field(None, gt=0.0, le=MAP_LIMIT_M)

    @model_validator(mode="after")
    def _one_shape(self):
        disc = [v is not None for v in (self.center_m, self.radius_m)]
        if any(disc) and not all(disc):
            raise ValueError("a disc needs both center_m and radius_m")
        if (self.polygon_m is not None) == all(disc):
            raise ValueError("a shape is a polygon or a disc, exactly one")
        if self.polygon_m is not None:
            if len(self.polygon_m) < 3:
                raise ValueError("a polygon needs at least 3 vertices")
            if np.abs(self.polygon_m).max() > MAP_LIMIT_M:
                raise ValueError(f"polygon vertices must be within {MAP_LIMIT_M:g} m of the origin")
        return self


class TruthObject(Model):
    """One annotated object of the simulated world: the action NavPatch should take on it (None:
    a distractor), its footprint and, for an EXTEND object, its keep-out zones."""

    name: str = Field(min_length=1, max_length=64)
    category: str = Field(min_length=1, max_length=64)
    action: Action | None = None
    footprint: TruthShape
    keepout: list[TruthShape] = Field(default_factory=list, max_length=64)


class SimTruth(Message):
    """The simulated world's ground truth, in the map frame: every object of the trial's layout
    and its keep-out zones. Published once when a trial starts, kept for late joiners (the view)."""

    SCHEMA = "navpatch.sim_truth"
    layout: str = Field(min_length=1, max_length=128)
    objects: list[TruthObject] = Field(max_length=1024)
