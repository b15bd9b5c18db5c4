"""Fault injection on the synthetic scenario in real time over Zenoh (``navpatch.faults``):
each service killed with SIGKILL in turn and restarted, the patch service stalled with SIGSTOP,
the router cut and restored, input frames delayed and reordered. No other service crashed, the
costmap kept coming (gaps only within the fail-safe's bound, outside fusion's own downtime and
the cut), no REMOVE outlived a silent patch stream, and the run reached its last frame."""

import asyncio

import pytest

from navpatch.faults import DEFAULT_PLAN, check, run_faults
from navpatch.launcher import Launcher

pytestmark = pytest.mark.integration


def test_services_fail_safe_under_faults(synthetic, tmp_path):
    _, settings, config_path, frames = synthetic
    env = {"NAVPATCH_PATCHES__SNAPSHOT_PATH": str(tmp_path / "patches.json")}
    with Launcher(config_path=str(config_path), extra_env=env, log_dir=tmp_path) as up:
        up.wait_ready(60)
        rec = asyncio.run(run_faults(up, settings, frames))
        alive_at_end = up.alive()
    problems = check(rec, silence_s=settings.fusion.patch_silence_s)
    assert problems == [], "\n".join(problems)
    assert alive_at_end == {"vlm", "grounding", "geometry", "patches", "fusion", "bridge"}
    killed = {f.target for _, f in rec.faults if f.action == "kill"}
    assert killed == alive_at_end  # every service was killed once and came back
    assert len(rec.costmaps) > 0.6 * frames[-1].stamp * settings.fusion.publish_rate_hz
    assert [f for _, f in rec.faults] == list(DEFAULT_PLAN)
