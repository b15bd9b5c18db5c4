"""What the patch stage remembers of an object instance: its track and its committed patch.

Plain dataclasses, with a JSON-compatible form for the service's snapshots (``to_data`` /
``from_data``), so that a restarted patch service resumes with the same instances and patches.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from navpatch.shared.grid import Region
from navpatch.shared.schemas import Action, ExtendMode, ExtentLevel

from .evidence import (
    EvidenceWindow,
    region_from_data,
    region_to_data,
    window_from_data,
    window_to_data,
)


@dataclass
class PatchState:
    """The committed patch of an instance (see ``core`` for the meaning of the stamps)."""

    region: Region
    anchor_xy: tuple[float, float]
    action: Action
    mode: ExtendMode | None
    extent: ExtentLevel | None
    committed_at: float
    updated_at: float
    expires_at: float
    revision: int = 0


@dataclass
class Track:
    """A persistent object instance: its latest accepted region, evidence and patch."""

    instance_id: int
    category: str
    action: Action
    mode: ExtendMode | None
    extent: ExtentLevel | None
    last_region: Region
    last_accepted_at: float
    window: EvidenceWindow = field(default_factory=EvidenceWindow)
    replacement: EvidenceWindow = field(default_factory=EvidenceWindow)
    patch: PatchState | None = None

    @property
    def reference_region(self) -> Region:
        """The region association compares with: the patch if committed, else the latest one."""
        return self.patch.region if self.patch is not None else self.last_region

    def to_data(self) -> dict[str, Any]:
        """The track as plain data (JSON-compatible), for snapshots."""
        patch = None
        if self.patch is not None:
            p = self.patch
            patch = {
                "region": region_to_data(p.region),
                "anchor_xy": list(p.anchor_xy),
                **_labels_to_data(p),
                "committed_at": p.committed_at,
                "updated_at": p.updated_at,
                "expires_at": p.expires_at,
                "revision": p.revision,
            }
        return {
            "instance_id": self.instance_id,
            "category": self.category,
            **_labels_to_data(self),
            "last_region": region_to_data(self.last_region),
            "last_accepted_at": self.last_accepted_at,
            "window": window_to_data(self.window),
            "replacement": window_to_data(self.replacement),
            "patch": patch,
        }

    @classmethod
    def from_data(cls, d: dict[str, Any]) -> Track:
        """Inverse of ``to_data``."""
        patch = None
        if d["patch"] is not None:
            p = d["patch"]
            patch = PatchState(
                region_from_data(p["region"]),
                tuple(p["anchor_xy"]),
                *_labels_from_data(p),
                committed_at=p["committed_at"],
                updated_at=p["updated_at"],
                expires_at=p["expires_at"],
                revision=p["revision"],
            )
        return cls(
            d["instance_id"],
            d["category"],
            *_labels_from_data(d),
            region_from_data(d["last_region"]),
            d["last_accepted_at"],
            window_from_data(d["window"]),
            window_from_data(d["replacement"]),
            patch,
        )


_LABELS = (("action", Action), ("mode", ExtendMode), ("extent", ExtentLevel))


def _labels_to_data(x: Track | PatchState) -> dict[str, str | None]:
    """Action, mode and extent as their string values (None stays None)."""
    return {k: None if getattr(x, k) is None else getattr(x, k).value for k, _ in _LABELS}


def _labels_from_data(d: dict[str, Any]) -> tuple[Action, ExtendMode | None, ExtentLevel | None]:
    return tuple(None if d[k] is None else enum(d[k]) for k, enum in _LABELS)
