"""navpatch-plus's view-aware VLM schedule in a closed-loop trial, in one process and over Zenoh.

The driver owes a step the ProposalSet of a VLM request, and it knows which steps from its own
copy of the VLM's trigger fed the pose it sent with the frame; the VLM service decides from the
pose it received. Over Zenoh a disagreement would leave a step waiting for a set that never
comes, so the same requests both ways (and the same patch events) say the two agree.
"""

import pytest

from navpatch.sim.trial import TrialSpec, run_trial

pytestmark = pytest.mark.integration


def test_plus_trial_asks_the_vlm_early_and_the_same_way_over_zenoh(tmp_path):
    spec = TrialSpec("mixed_a", "navpatch-plus", seed=3, timeout_s=15.0, start_hold_max_s=2.0)
    inproc = run_trial(spec, tmp_path / "inproc")
    zenoh = run_trial(spec, tmp_path / "zenoh", transport="zenoh")
    rec = inproc.record
    assert rec.sensor_time_s == pytest.approx(15.05)
    assert rec.vlm_early_requests >= 1  # the robot drove and turned: the view moved on
    # within the budget: at most burst + 0.2 Hz x 15.05 s = 5.01 requests
    assert rec.vlm_requests <= 5
    assert (zenoh.record.vlm_requests, zenoh.record.vlm_early_requests) == (
        rec.vlm_requests,
        rec.vlm_early_requests,
    )
    events = [[(e.kind, e.patch.instance_id, e.stamp) for e in r.events] for r in (inproc, zenoh)]
    assert events[0] == events[1]
