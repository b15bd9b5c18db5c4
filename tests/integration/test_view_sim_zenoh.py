"""``navpatch view --save`` joins a closed-loop trial over Zenoh late and shows its ground truth.

The trial runs every service as its own process (the driver in this process) and publishes its
world's ground truth once, when it starts. At the first control step the view is started as one
more process on the router the trial reports, and the step waits until the view's ground-truth
subscriber has reached that router: it was declared after the truth was put, so only the
publisher's cache can have given it. The recording, read back with Rerun's dataframe API, holds
one outline per object of the layout file (read here as plain YAML), labelled with its name and
action and centred on its pose, and one ring per keep-out zone, of the zone's radius about its
centre.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
import zenoh
from rrdkit import Recording

from navpatch.shared.keys import Keys
from navpatch.shared.zenoh_bus import ZenohSettings
from navpatch.sim.trial import TrialSpec, run_trial
from navpatch.view import layout as L

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
NAVPATCH = str(Path(sys.executable).with_name("navpatch"))
K = Keys("robot0")


def wait_for_subscriber(router: str, key: str, proc: subprocess.Popen, timeout_s=60.0) -> None:
    """Until a subscriber on ``key`` reaches ``router`` (zenoh's matching status of a probe
    publisher that puts nothing); fail if ``proc`` exits first."""
    cfg = ZenohSettings(mode="client", connect=[router]).to_zenoh()
    with zenoh.open(cfg) as session:
        probe = session.declare_publisher(key)
        deadline = time.monotonic() + timeout_s
        while not probe.matching_status.matching:
            assert proc.poll() is None, f"the view exited ({proc.returncode})"
            assert time.monotonic() < deadline, f"no subscriber on {key} in {timeout_s} s"
            time.sleep(0.05)
        probe.undeclare()


def test_a_view_that_joins_late_shows_the_trials_ground_truth(tmp_path):
    spec = TrialSpec("mixed_a", "navpatch", seed=3, timeout_s=2.0, start_hold_max_s=1.0)
    out, rrd = tmp_path / "trial", tmp_path / "live.rrd"
    views: list[subprocess.Popen] = []
    joined_at: list[float] = []

    def on_step(t: float, status: dict) -> None:
        if views:
            return
        cmd = [NAVPATCH, "view", "--save", str(rrd), "--config", str(out / "config.yaml")]
        with (tmp_path / "view.log").open("w") as log:  # a file: a pipe left unread would block
            views.append(subprocess.Popen([*cmd, "--connect", status["router"]], stderr=log))
        wait_for_subscriber(status["router"], K.sim_truth, views[0])
        joined_at.append(t)

    try:
        run_trial(spec, out, "zenoh", on_step=on_step)
    finally:
        for view in views:
            view.send_signal(signal.SIGINT)
            view.wait(30)
    err = (tmp_path / "view.log").read_text()
    assert joined_at == [0.0]  # while the first step waited: the trial had started
    assert views[0].returncode == 0, err
    assert f"wrote {rrd}" in err and "Traceback" not in err

    got = Recording(rrd)
    objects = yaml.safe_load((ROOT / "sim" / "layouts" / "mixed_a.yaml").read_text())["objects"]
    column = got.static.column
    labels = column(f"/{L.TRUTH_OBJECTS}:LineStrips3D:labels").to_pylist()[0]
    assert labels == [f"{o['name']} ({o['action']})" for o in objects]
    outlines = column(f"/{L.TRUTH_OBJECTS}:LineStrips3D:strips").to_pylist()[0]
    for outline, obj in zip(outlines, objects, strict=True):
        ring = np.array(outline)[:-1, :2]  # closed: the last point is the first
        centre = [obj["pose"]["x_m"], obj["pose"]["y_m"]]  # each footprint is symmetric
        np.testing.assert_allclose(ring.mean(axis=0), centre, atol=1e-6, err_msg=obj["name"])
    zones = [z for o in objects for z in o.get("keepout", [])]
    strips = column(f"/{L.TRUTH_KEEPOUT}:LineStrips3D:strips").to_pylist()[0]
    assert len(strips) == len(zones) == 2
    for strip, zone in zip(strips, zones, strict=True):
        assert zone["kind"] == "disc"
        d = np.array(strip)[:, :2] - zone["center_m"]
        np.testing.assert_allclose(np.hypot(d[:, 0], d[:, 1]), zone["radius_m"], atol=1e-6)
