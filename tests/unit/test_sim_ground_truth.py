"""The simulator's ground truth as a message (``navpatch.sim.ground_truth``, ``SimTruth``):
Mixed-A's message against its layout file read here with plain YAML (names, categories,
actions, keep-out discs, each footprint centred on its object's pose), the codec's round trip,
the shapes a message refuses, and the in-process publisher putting it once on the topic's key."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
import yaml
from badinput import corrupt
from pydantic import ValidationError

from navpatch.shared.bus import InprocBus
from navpatch.shared.codec import MessageError, decode, encode
from navpatch.shared.keys import Keys
from navpatch.shared.sim_messages import SimTruth, TruthShape
from navpatch.sim.ground_truth import ground_truth, publish_ground_truth
from navpatch.sim.layout import load_layout
from navpatch.sim.world import SimWorld

LAYOUT = Path(__file__).resolve().parents[2] / "sim" / "layouts" / "mixed_a.yaml"


@pytest.fixture(scope="module")
def world():
    return SimWorld(load_layout("mixed_a"))


def test_mixed_a_truth_is_its_layout_file(world):
    spec = yaml.safe_load(LAYOUT.read_text())
    msg = ground_truth(world)
    assert (msg.stamp, msg.frame_id, msg.layout) == (0.0, "map", "Mixed-A")
    assert [(o.name, o.category, o.action) for o in msg.objects] == [
        (o["name"], o["category"], o["action"]) for o in spec["objects"]
    ]
    for obj, want in zip(msg.objects, spec["objects"], strict=True):
        # every footprint here is symmetric about the pose: its vertices average to it
        assert obj.footprint.polygon_m.mean(axis=0) == pytest.approx(
            [want["pose"]["x_m"], want["pose"]["y_m"]], abs=1e-9
        )
        zones = want.get("keepout", [])
        assert [(z.center_m, z.radius_m) for z in obj.keepout] == [
            (tuple(z["center_m"]), z["radius_m"]) for z in zones
        ]
    assert sum(len(o.keepout) for o in msg.objects) == 2  # the two cones' discs


def test_truth_round_trips_through_the_codec(world):
    msg = ground_truth(world)
    back = decode(encode(msg), SimTruth)
    for a, b in zip(back.objects, msg.objects, strict=True):
        np.testing.assert_array_equal(a.footprint.polygon_m, b.footprint.polygon_m)
        assert a.model_dump(exclude={"footprint"}) == b.model_dump(exclude={"footprint"})


@pytest.mark.parametrize(
    "fields",
    [
        {},  # no shape at all
        {"center_m": (1.0, 2.0)},  # a disc without its radius
        {"radius_m": 0.5},
        {"center_m": (1.0, 2.0), "radius_m": 0.0},
        {"polygon_m": [[0, 0], [1, 0]]},  # two vertices
        {"polygon_m": [[0, 0], [1, 0], [0, float("nan")]]},
        {"polygon_m": [[0, 0], [1, 0], [0, 2e6]]},  # beyond any map
        {"polygon_m": [[0, 0], [1, 0], [0, 1]], "center_m": (0, 0), "radius_m": 1.0},  # both
    ],
)
def test_a_shape_is_one_polygon_or_one_disc(fields):
    with pytest.raises(ValidationError):
        TruthShape(**fields)


def test_a_broken_truth_payload_is_refused_by_the_codec(world):
    good = ground_truth(world)
    broken = corrupt(good, "objects.0.keepout.0.radius_m", -1.0)
    for payload in (broken, encode(good)[:100]):
        with pytest.raises(MessageError):
            decode(payload, SimTruth)


def test_published_once_in_process_on_the_topics_key(world):
    keys = Keys("robot3")

    async def go():
        bus = InprocBus()
        got = []
        bus.subscribe("navpatch/robot3/sim/ground_truth", lambda k, p: got.append(p))
        pub = publish_ground_truth(bus, keys, world)
        await bus.drain()
        pub.close()
        await bus.close()
        return got

    [payload] = asyncio.run(go())
    assert decode(payload, SimTruth).layout == "Mixed-A"
