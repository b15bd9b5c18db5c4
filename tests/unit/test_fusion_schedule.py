"""Fusion's sensor-time schedule: ticks on the patch clock, fail-safe on a silent patch stream."""

import numpy as np
import pytest
from testkit import patch_set

from navpatch.services.fusion.config import FusionConfig
from navpatch.services.fusion.core import FusionCore
from navpatch.services.fusion.schedule import FusionSchedule
from navpatch.services.fusion.static_map import StaticMap
from navpatch.shared.grid import GridSpec
from navpatch.shared.service import Rejected

GRID = GridSpec("map", 0.05, 0.0, 0.0, 40, 40)


def schedule(**cfg) -> FusionSchedule:
    core = FusionCore(FusionConfig(**cfg), StaticMap(GRID, np.zeros(GRID.shape, np.uint8)))
    return FusionSchedule(core, lambda t: np.eye(4))


def test_ticks_follow_the_patch_clock_at_5_hz():
    s = schedule()
    assert [c.stamp for c in s.add_patch_set(patch_set(0.1, "ADD"))] == [0.0]
    # patch clock 0.1 -> 0.65: ticks 0.2, 0.4, 0.6
    assert [c.stamp for c in s.add_patch_set(patch_set(0.65, "ADD"))] == pytest.approx(
        [0.2, 0.4, 0.6]
    )
    # sensor time alone does not tick while the patch stream is alive (< 2 s ahead)
    assert s.add_sensor_time(2.5) == []
    cm = s.add_patch_set(patch_set(0.8, "ADD"))[-1]
    assert cm.data[10, 10] == 254 and cm.n_patches == 1


def test_silent_patch_stream_drops_remove_and_keeps_add():
    s = schedule(inflation_radius_m=0.0)
    s.add_patch_set(patch_set(1.0, "ADD", "REMOVE"))
    assert s.core.n_patches == 2
    maps = s.add_sensor_time(3.1)  # 2.1 s of silence > 2 s: ticks on sensor time
    assert maps and maps[-1].stamp == pytest.approx(3.0)
    assert s.core.n_patches == 1  # the REMOVE went at once, the ADD stays
    assert maps[-1].data[10, 10] == 254


def test_geometric_only_ignores_patches_and_old_input_is_refused():
    s = schedule(apply_patches=False)
    cm = s.add_patch_set(patch_set(0.5, "ADD"))[-1]
    assert cm.n_patches == 0 and cm.data[10, 10] == 0
    with pytest.raises(Rejected):
        s.add_patch_set(patch_set(0.3, "ADD"))
