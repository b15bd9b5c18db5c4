"""A deterministic synthetic scenario that drives the whole NavPatch pipeline end to end.

``world`` holds the analytic room and objects and their ray casting, ``sensors`` the RGB-D camera
and LiDAR built on it, ``scenario`` the scripted run (robot poses, object moves, every sensor
frame, the static map and the scripted VLM's answers) that ``navpatch replay --synthetic`` plays.
"""

from .scenario import SyntheticFrame, SyntheticScenario, build_world

__all__ = ["SyntheticFrame", "SyntheticScenario", "build_world"]
