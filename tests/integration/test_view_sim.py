"""``sim demo --rerun``: five seconds of a closed-loop Mixed-A trial recorded as the Rerun view
(services in process), read back with Rerun's dataframe API. Checked against the trial itself:
the layout's ground truth (one outline per object, labelled by name and action, one per
keep-out zone), one camera image per frame, the patch events, and the costmap the controller
drove on against the recording's costmap at that stamp."""

from __future__ import annotations

import numpy as np
import pytest
from rrdkit import Recording, grid_values

from navpatch.services.bridge.convert import cost_to_occupancy
from navpatch.sim.layout import load_layout
from navpatch.sim.trial import TrialSpec, run_trial
from navpatch.view import layout as L

pytestmark = pytest.mark.integration


def test_sim_trial_recorded_as_the_view(tmp_path):
    spec = TrialSpec("mixed_a", "navpatch", seed=3, timeout_s=5.0, start_hold_max_s=2.0)
    rrd = tmp_path / "trial.rrd"
    result = run_trial(spec, tmp_path / "trial", rerun=rrd)
    view = Recording(rrd)

    layout = load_layout("mixed_a")
    labels = view.static.column(f"/{L.TRUTH_OBJECTS}:LineStrips3D:labels").to_pylist()[0]
    want = [f"{o.name} ({o.action.value})" if o.action else o.name for o in layout.objects]
    assert labels == want
    zones = view.static.column(f"/{L.TRUTH_KEEPOUT}:LineStrips3D:strips").to_pylist()[0]
    assert len(zones) == sum(len(o.keepout) for o in layout.objects) > 0

    assert len(view.rows(f"/{L.CAMERA_IMAGE}")) == result.extras["frames"] == 31
    assert len(view.rows(f"/{L.EVENTS}")) == len(result.events)
    cm = result.costmap
    at = [r for r in view.rows(f"/{L.COSTMAP}") if r["t"] <= cm.stamp + 1e-9][-1]
    np.testing.assert_array_equal(grid_values(at), cost_to_occupancy(cm.data).view(np.uint8))
