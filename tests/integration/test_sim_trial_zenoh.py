"""The same closed-loop trial in one process and with every service its own process over Zenoh.

The simulated perception in the service processes reads the ground truth from the truth link,
the driver settles each step on what it owes, so one seed must give the same trial both ways:
the same patch events, the same robot path and the same costmap under the controller.
"""

import numpy as np
import pytest

from navpatch.sim.trial import TrialSpec, run_trial

pytestmark = pytest.mark.integration


def _events(result):
    return [(e.kind, e.patch.action, e.patch.instance_id, e.stamp) for e in result.events]


def test_trial_over_zenoh_matches_inproc(tmp_path):
    spec = TrialSpec("mixed_a", "navpatch", seed=3, timeout_s=5.0, start_hold_max_s=2.0)
    inproc = run_trial(spec, tmp_path / "inproc")
    zenoh = run_trial(spec, tmp_path / "zenoh", transport="zenoh")

    assert zenoh.extras["transport"] == "zenoh"
    assert zenoh.extras["frames"] == inproc.extras["frames"] == 31
    assert len(_events(inproc)) >= 2  # the trial commits patches: the comparison says something
    assert _events(zenoh) == _events(inproc)
    np.testing.assert_array_equal(zenoh.path, inproc.path)
    assert np.linalg.norm(inproc.path[-1][:2] - inproc.path[0][:2]) > 0.2  # the robot drove
    assert zenoh.costmap is not None and inproc.costmap is not None
    assert zenoh.costmap.stamp == inproc.costmap.stamp
    np.testing.assert_array_equal(zenoh.costmap.data, inproc.costmap.data)
    for name in ("observations_routed", "observations_changed", "timed_out", "collided"):
        assert getattr(zenoh.record, name) == getattr(inproc.record, name), name
    assert (tmp_path / "zenoh" / "logs" / "grounding.log").exists()
