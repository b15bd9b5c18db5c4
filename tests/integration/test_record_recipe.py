"""The recording recipe of docs/usage.md, run as written: ``navpatch record`` and ``navpatch replay
--synthetic`` as two processes over Zenoh on loopback, the MCAP read back with the ``mcap``
library (records, channels, metadata) and one costmap decoded with rosbags' CDR deserializer.

The recipe is taken from docs/usage.md (the shell block after ``<!-- record-recipe -->``), so
the page cannot drift from what this test runs; only its port is swapped for a free one.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from navpatch.launcher import free_port
from navpatch.services.bridge.ros.types import typestore

pytestmark = pytest.mark.integration
README = Path(__file__).resolve().parents[2] / "docs" / "usage.md"
RECIPE_PORT = "7450"


def recipe() -> str:
    text = README.read_text(encoding="utf-8")
    match = re.search(r"<!-- record-recipe -->\s*```(?:sh|bash)?\n(.*?)```", text, re.S)
    assert match, "docs/usage.md: no shell block after <!-- record-recipe -->"
    return match.group(1)


def test_record_recipe(tmp_path):
    script = recipe()
    assert RECIPE_PORT in script
    script = script.replace(RECIPE_PORT, str(free_port()))
    env = os.environ | {"PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    t0 = time.time()
    done = subprocess.run(
        ["bash", "-euo", "pipefail", "-c", script],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    mcap_path = tmp_path / "out/record/replay.mcap"
    events = json.loads((tmp_path / "out/record/replay/events.json").read_text())

    with mcap_path.open("rb") as f:
        reader = make_reader(f)
        topics: dict[str, int] = {}
        first: dict[str, tuple[str, bytes, int]] = {}
        for schema, channel, message in reader.iter_messages():
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
            first.setdefault(channel.topic, (schema.name, message.data, message.log_time))
        f.seek(0)
        meta = {}
        for record in make_reader(f).iter_metadata():
            meta.update(record.metadata)

    assert topics["/navpatch/patch_events"] == len(events) > 0  # every event, once
    assert topics["/navpatch/costmap"] > 10
    assert topics["/navpatch/patches"] > 10
    schema_name, cdr, log_time = first["/navpatch/costmap"]
    assert schema_name == "nav_msgs/msg/OccupancyGrid"
    grid = typestore().deserialize_cdr(cdr, schema_name)
    assert grid.info.width * grid.info.height == len(grid.data)
    # --wall-clock-base: stamps are wall time (not 1970), log time and header alike
    assert t0 - 5 < log_time / 1e9 < time.time() + 5
    assert abs(grid.header.stamp.sec + grid.header.stamp.nanosec / 1e9 - log_time / 1e9) < 1e-3
    # the start time in the metadata (rosbag2 custom_data in its serialized metadata)
    assert "navpatch.first_message_wall_time" in json.dumps(meta)
