"""The patch service killed (SIGKILL) in the middle of the synthetic scenario over Zenoh and
started again: it reloads its snapshot, so the run ends with exactly the events and the final
costmap of an uninterrupted run, and the services around it never restart."""

import asyncio

import numpy as np
import pytest
from testkit import matched

from navpatch.launcher import Launcher
from navpatch.lockstep import Driver, run_inproc
from navpatch.shared.keys import Keys
from navpatch.shared.zenoh_bus import ZenohBus

pytestmark = pytest.mark.integration
K = Keys("robot0")
KILL_AT = 90  # frames in: the curtain's REMOVE and the cone's EXTEND are committed by then


def event_key(e):
    return (e.kind.value, e.patch.instance_id, round(e.stamp, 6), e.patch.revision)


def test_patch_service_restart_loses_nothing(synthetic, tmp_path):
    _, settings, config_path, frames = synthetic
    reference = asyncio.run(run_inproc(settings, frames))
    env = {"NAVPATCH_PATCHES__SNAPSHOT_PATH": str(tmp_path / "patches.json")}

    async def go(up: Launcher):
        bus = ZenohBus(up.client_settings())
        try:
            driver = Driver(bus, K, settings)
            await matched(bus.session, [K.pose, K.lidar, K.depth, K.rgb])
            await driver.run(frames[:KILL_AT])
            committed = [e for e in driver.recorder.rec.events if e.kind.value == "COMMIT"]
            up.kill("patches")  # SIGKILL: no chance to write anything more
            others = {n: c.proc.pid for n, c in up.children.items() if n != "patches"}
            up.restart("patches")
            await asyncio.to_thread(up.wait_ready, 60)
            await asyncio.sleep(0.3)
            rec = await driver.run(frames[KILL_AT:])
            return rec, committed, others
        finally:
            await bus.close()

    with Launcher(config_path=str(config_path), extra_env=env, log_dir=tmp_path) as up:
        up.wait_ready(60)
        rec, committed, others = asyncio.run(go(up))
        assert up.check() == []
        assert {n: c.proc.pid for n, c in up.children.items() if n != "patches"} == others
    assert {e.patch.action.value for e in committed} >= {"REMOVE", "EXTEND"}
    assert [event_key(e) for e in rec.events] == [event_key(e) for e in reference.events]
    np.testing.assert_array_equal(rec.final_costmap.data, reference.final_costmap.data)
    assert "patches restored from" in (tmp_path / "patches.log").read_text()
