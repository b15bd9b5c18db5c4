"""What a trial is: its spec, its result, and the pipeline configuration it runs with.

``TrialSpec`` holds everything that defines a trial (layout, configuration, seed, timeouts, the
start hold, which covers two VLM answers); ``trial_config`` turns it into the services'
configuration (the simulated VLM and grounding backends, the patch strategy, the layout's
static map). The closed loop itself is
``navpatch.sim.trial``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from navpatch.services.fusion.static_map import write_map
from navpatch.settings import load_settings
from navpatch.shared.messages import Costmap, PatchEvent, PatchSet

from .layout import Layout
from .metrics import TrialRecord
from .truth import FrameTruth, ObjectTruth
from .world import SimWorld

CONFIGURATIONS = (
    "frame-wise",
    "quality-only",
    "temporal-only",
    "navpatch",
    "geometric-only",
    "navpatch-plus",
)
"""The default ablation: the paper's four strategies, the geometric baseline, and ours."""
PLUS_ABLATIONS: dict[str, dict[str, Any]] = {
    "plus-no-view": {"patches": {"view_trust": False}, "vlm": {"enabled": False}},
    "plus-no-distance": {"patches": {"distance_weight": False}},
    "plus-no-route": {"patches": {"route_critical": False}},
    "plus-no-conflicts": {"patches": {"conflicts": False}},
}
"""navpatch-plus with one mechanism off (``plus-no-view`` also stops the VLM's view trigger),
for the per-mechanism ablation (``--configs``)."""
KNOWN_CONFIGURATIONS = (*CONFIGURATIONS, *PLUS_ABLATIONS)
HEARTBEAT_PERIOD_S = 0.2
"""Wall-clock heartbeat period of the service processes: the final counters wait for one."""


@dataclass
class TrialSpec:
    layout: str
    configuration: str = "navpatch"
    seed: int = 0
    timeout_s: float = 120.0
    control_dt_s: float = 0.05
    camera_hz: float = 6.0
    lidar_hz: float = 10.0
    start_hold_answers: int = 2
    """The start hold (ours; the paper does not say): the robot stands at its start, as an
    operator sends the goal once the robot is up, until the pipeline has received this many VLM
    answers (the trigger fires every 5 s of sensor time, the simulated answer takes effect about
    1.8 s later, at its ``valid_from``: the second one at about 6.8 s) ..."""
    start_hold_extra_s: float = 1.5
    """... plus this long (one evidence window), so that a category first named in the last of
    those answers can commit ..."""
    start_hold_max_s: float = 12.0
    """... and never longer than this, so that a silent VLM cannot hold the robot for ever
    (ours). Every configuration holds alike; the hold reads only the ProposalSets the driver
    receives, which both transports deliver before the step settles (``hold_until``)."""
    error_overrides: dict[str, Any] | None = None
    """dotted overrides of the error-model file for this trial (the calibration's grid)."""
    shade_rgb: bool = True
    """False: the camera's RGB is unlit flat colours (``SimCamera.shade``); the benchmark pool
    turns shading off, its simulated perception reads ray-hit ids and never the pixels."""
    give_up_s: float = 40.0
    """s of sim time with no path at all after which the trial ends as a timeout: a blocking
    patch's 20 s lifetime plus four VLM periods to see the scene again, while the robot turns
    once in place and then faces the goal (``NavConfig.recovery_max_turn_rad``); 0 waits for
    the timeout (ours)."""

    def hold_until(self, answers_valid_from: Sequence[float]) -> float:
        """Sim time at which the start hold ends, given the ``valid_from`` of the VLM answers
        received so far, in arrival order (``start_hold_max_s`` while too few have come)."""
        n = self.start_hold_answers
        if n <= 0:
            return min(self.start_hold_extra_s, self.start_hold_max_s)
        if len(answers_valid_from) < n:
            return self.start_hold_max_s
        return min(answers_valid_from[n - 1] + self.start_hold_extra_s, self.start_hold_max_s)


@dataclass
class TrialResult:
    """``costmap`` and ``patch_set`` are the last ones the controller's step saw."""

    record: TrialRecord
    path: np.ndarray
    costmap: Costmap | None
    events: list[PatchEvent]
    sim_time_s: float
    wall_time_s: float
    extras: dict[str, Any] = field(default_factory=dict)
    patch_set: PatchSet | None = None


def trial_config(spec: TrialSpec, layout: Layout, out: Path, truth: str, link=None):
    """(world, configuration dict) of one trial: sim backends, the layout's static map."""
    if spec.configuration not in KNOWN_CONFIGURATIONS:
        known = ", ".join(KNOWN_CONFIGURATIONS)
        raise ValueError(f"unknown configuration {spec.configuration!r}; known: {known}")
    world = SimWorld(layout)
    grid, costs = world.static_map()
    map_yaml = write_map(out / f"{layout.name}_map.yaml", grid, costs)
    options = {"truth": truth, "seed": spec.seed} | ({"link": dict(link)} if link else {})
    if spec.error_overrides:
        options["params"] = dict(spec.error_overrides)
    strategy = "navpatch" if spec.configuration == "geometric-only" else spec.configuration
    ablated = PLUS_ABLATIONS.get(spec.configuration, {})
    if ablated:
        strategy = "navpatch-plus"
    config = {
        "service": {"heartbeat_period_s": HEARTBEAT_PERIOD_S},
        # the paper's VLM output goes unfiltered: the safety policy (ours) is lifted, so every
        # configuration sees the error models' wrong actions as the paper's system would
        "vlm": {
            "backend": "sim",
            "backend_options": options,
            "policy": {"removable_categories": None, "remove_phrase_strict": False},
            **({"view_trigger": ablated["vlm"]} if "vlm" in ablated else {}),
        },
        "grounding": {"backend": "sim", "backend_options": options, "remove_phrase_strict": False},
        "patches": {"strategy": strategy, **({"plus": ablated["patches"]} if ablated else {})},
        "fusion": {
            "map_yaml": str(map_yaml),
            "apply_patches": spec.configuration != "geometric-only",
        },
    }
    return world, config


def trial_settings(spec: TrialSpec, layout: Layout, out: Path, truth_name: str):
    """The pipeline's settings for one trial, the truth registered as ``truth_name``."""
    world, config = trial_config(spec, layout, out, truth_name)
    return world, load_settings(**config)


def frame_truth(world: SimWorld, seq, stamp, inst, depth, robot_xy, yaw) -> FrameTruth:
    objects = tuple(
        ObjectTruth(
            index=i,
            category=o.category,
            phrase=o.phrase,
            action=o.action,
            mode=o.mode,
            extent=o.extent,
            distance_m=float(np.linalg.norm(o.pose.xy - robot_xy)),
        )
        for i, o in enumerate(world.layout.objects)
    )
    return FrameTruth(
        seq=seq, stamp=stamp, instance=inst, objects=objects, camera_yaw_rad=yaw, depth_m=depth
    )
