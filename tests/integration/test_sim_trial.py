"""A few seconds of a closed-loop trial: sensors in, corrected costmaps out, the robot moves."""

import numpy as np
import pytest

from navpatch.sim.trial import TrialSpec, run_trial

pytestmark = pytest.mark.integration


def test_short_closed_loop_trial(tmp_path):
    spec = TrialSpec("mixed_a", "navpatch", seed=3, timeout_s=5.0, start_hold_max_s=2.0)
    r = run_trial(spec, tmp_path)
    assert r.extras["frames"] == 31  # 6 Hz over 0..5 s
    assert r.costmap is not None and r.costmap.stamp > 4.0
    # path[k] is the pose after step k, at (k + 1) * 0.05 s: still through the 2 s hold
    held = r.path[: int(2.0 / spec.control_dt_s)]
    assert np.allclose(held, r.path[0]) and np.allclose(r.path[0][:2], (1.0, 2.5))
    assert np.linalg.norm(r.path[-1][:2] - r.path[0][:2]) > 0.2  # then it drove
    assert r.record.timed_out and not r.record.collided
    assert r.record.observations_routed >= 1
