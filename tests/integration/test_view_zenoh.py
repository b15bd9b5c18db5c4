"""``navpatch view --save FILE.rrd`` joining a running graph: the six services as processes on a
loopback router, the view as one more process (its own Zenoh client, from the same
configuration), 40 synthetic frames driven through, then SIGINT. The recording, read back with
Rerun's dataframe API, holds what the pipeline published, as the driver's own subscriber heard
it: the entity paths, one row per frame and per message, the final costmap's cells, and every
service's heartbeat counters (their last values the services' final counters)."""

from __future__ import annotations

import asyncio
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rrdkit import Recording, grid_values
from testkit import matched, until

from navpatch.launcher import Launcher
from navpatch.lockstep import Driver
from navpatch.nodes import SERVICES
from navpatch.services.bridge.convert import cost_to_occupancy
from navpatch.shared.codec import decode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Heartbeat
from navpatch.shared.zenoh_bus import ZenohBus
from navpatch.view import layout as L

pytestmark = pytest.mark.integration
K = Keys("robot0")
NAVPATCH = str(Path(sys.executable).with_name("navpatch"))
N_FRAMES = 40


def test_view_save_over_zenoh(synthetic, tmp_path):
    _, settings, config_path, frames = synthetic
    rrd = tmp_path / "live.rrd"
    env = {"NAVPATCH_SERVICE__HEARTBEAT_PERIOD_S": "0.2"}

    async def drive(up: Launcher):
        bus = ZenohBus(up.client_settings())
        beats: dict[str, list[Heartbeat]] = {}

        def on_beat(key: str, payload: bytes) -> None:
            hb = decode(payload, Heartbeat)
            beats.setdefault(hb.service, []).append(hb)

        # the view subscribes to the heartbeats last: once it matches, all its keys are declared
        # (matched before this session's own subscriber on them, which would match at once)
        await matched(bus.session, [K.heartbeat("probe")], timeout_s=30)
        bus.subscribe(K.all_heartbeats, on_beat, capacity=10_000)
        rec = await Driver(bus, K, settings).run(frames[:N_FRAMES])
        seen = {s: len(beats.get(s, [])) for s in SERVICES}
        await until(  # three beats each after the run: the counters have stopped moving
            lambda: all(len(beats.get(s, [])) >= seen[s] + 3 for s in SERVICES), 10, "beats"
        )
        await bus.close()
        return rec, {s: b[-1] for s, b in beats.items()}

    with Launcher(config_path=str(config_path), extra_env=env) as up:
        up.wait_ready(60)
        cmd = [NAVPATCH, "view", "--save", str(rrd), "--config", str(config_path)]
        with (tmp_path / "view.log").open("w") as log:  # a file: a pipe left unread would block
            view = subprocess.Popen([*cmd, "--connect", up.endpoint], stderr=log)
            try:
                rec, last_beats = asyncio.run(drive(up))
            finally:
                view.send_signal(signal.SIGINT)
                view.wait(30)
        assert up.check() == []
    err = (tmp_path / "view.log").read_text()
    assert view.returncode == 0, err
    assert f"wrote {rrd}" in err and "Traceback" not in err

    got = Recording(rrd)
    assert len(got.rows(f"/{L.CAMERA_IMAGE}")) == N_FRAMES
    assert len(got.rows(f"/{L.DETECTION_BOXES}")) == N_FRAMES
    labels = got.rows(f"/{L.PATCH_LABELS}")
    assert [r["t"] for r in labels] == pytest.approx([ps.stamp for ps in rec.patch_sets])
    for row, ps in zip(labels, rec.patch_sets, strict=True):
        assert len(row["Points3D:labels"] or []) == len(ps.patches)
    assert len(got.rows(f"/{L.EVENTS}")) == len(rec.events)
    assert len(got.rows(f"/{L.PROPOSALS}")) == len(rec.proposals) > 0
    assert f"/{L.STATIC_MAP}" in got.static_entities  # read from the configuration's map

    final = rec.final_costmap
    costmap = got.rows(f"/{L.COSTMAP}")
    at_final = [r for r in costmap if r["t"] <= final.stamp + 1e-9][-1]
    np.testing.assert_array_equal(
        grid_values(at_final), cost_to_occupancy(final.data).view(np.uint8)
    )

    for service in SERVICES:
        processed = got.rows(f"/{L.health_path(service, '0', 'processed')}")
        assert processed, (service, [e for e in got.entities if e.startswith("/health")])
        values = [r["Scalars:scalars"][0] for r in processed]
        assert values == sorted(values)  # a counter never goes down
        assert values[-1] == last_beats[service].counters["processed"] > 0
        median = got.rows(f"/{L.health_path(service, '0', 'processing_ms.median')}")
        assert median[-1]["Scalars:scalars"][0] == pytest.approx(
            last_beats[service].processing_ms_median
        )
