"""The patch stage's counters, published in its heartbeat (PUR is computed from two of them)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass


@dataclass
class PatchCounters(Mapping[str, int]):
    """What the node publishes; PUR = observations_changed / observations_routed (SPEC).

    A read-only mapping of counter name to count, so ``dict(counters)`` is the published form.
    """

    observations_routed: int = 0  # accepted observations assigned to an instance (new or not)
    observations_changed: int = 0  # routed observations that produced a COMMIT or REPLACE
    quality_rejected_associated: int = 0
    quality_rejected_unmatched: int = 0
    observations_ignored: int = 0  # no usable region at all
    instances_created: int = 0
    candidates_forgotten: int = 0
    commits: int = 0
    replaces: int = 0
    revokes: int = 0

    @property
    def pur(self) -> float:
        """Patch update rate over the observations routed so far (0 before any)."""
        routed = self.observations_routed
        return self.observations_changed / routed if routed else 0.0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)

    def __getitem__(self, name: str) -> int:
        if name not in self.__dataclass_fields__:
            raise KeyError(name)
        return getattr(self, name)

    def __iter__(self) -> Iterator[str]:
        return iter(self.__dataclass_fields__)

    def __len__(self) -> int:
        return len(self.__dataclass_fields__)
