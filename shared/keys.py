"""Key expressions of the NavPatch graph, all built here from a robot id.

Every key is ``navpatch/<robot>/<topic>``, so several robots share one Zenoh network and a
wildcard such as ``navpatch/*/costmap`` watches a fleet. No service writes a key literal.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

ROOT = "navpatch"
_ROBOT_ID = re.compile(r"^[A-Za-z0-9_\-]+$")


@dataclass(frozen=True)
class Keys:
    """The keys of one robot."""

    robot: str = "robot0"

    def __post_init__(self) -> None:
        if not _ROBOT_ID.match(self.robot):
            raise ValueError(f"robot id {self.robot!r} must match {_ROBOT_ID.pattern}")

    def key(self, *parts: str) -> str:
        return "/".join((ROOT, self.robot, *parts))

    # sensors in
    @property
    def rgb(self) -> str:
        return self.key("sensors", "rgb")

    @property
    def depth(self) -> str:
        return self.key("sensors", "depth")

    @property
    def lidar(self) -> str:
        return self.key("sensors", "lidar")

    @property
    def pose(self) -> str:
        return self.key("sensors", "pose")

    # stage outputs
    @property
    def proposals(self) -> str:
        return self.key("vlm", "proposals")

    @property
    def detections(self) -> str:
        return self.key("grounding", "detections")

    @property
    def observations(self) -> str:
        return self.key("geometry", "observations")

    @property
    def patch_events(self) -> str:
        return self.key("patches", "events")

    @property
    def patch_set(self) -> str:
        return self.key("patches", "active")

    @property
    def costmap(self) -> str:
        return self.key("fusion", "costmap")

    @property
    def occupancy_grid(self) -> str:
        return self.key("bridge", "costmap")

    # the simulator's
    @property
    def sim_truth(self) -> str:
        """The trial's world ground truth (``SimTruth``), once a trial; not the truth link's
        per-frame ``sim/truth`` (``navpatch.sim.truth_link``)."""
        return self.key("sim", "ground_truth")

    # health
    def heartbeat(self, service: str, worker: str = "0") -> str:
        return self.key("health", service, worker)

    def liveliness(self, service: str, worker: str = "0") -> str:
        return self.key("alive", service, worker)

    @property
    def all_heartbeats(self) -> str:
        return self.key("health", "**")
