"""The view's drawing of the simulator's ground truth (``view.log.truth``) and its logger's rules
for it (``view.sink``), worked by hand on a two-object world: outlines closed and labelled
``name (ACTION)`` in the action's colour, a disc as a ring of its radius, logged once as static
(the same truth again counted, a new one logged), and every malformed payload counted and
logged, never raised."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
import rerun as rr
from badinput import corrupt, garbage, with_version, wrong_schema

from navpatch.shared.codec import encode
from navpatch.shared.messages import Pose
from navpatch.shared.schemas import Transform
from navpatch.shared.sim_messages import SimTruth, TruthObject, TruthShape
from navpatch.view import layout as L
from navpatch.view import log as V
from navpatch.view.sink import RerunSink

SQUARE = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]


def world(radius: float = 0.5) -> SimTruth:
    cone = TruthObject(
        name="cone",
        category="traffic cone",
        action="EXTEND",
        footprint=TruthShape(polygon_m=SQUARE),
        keepout=[TruthShape(center_m=(3.0, 4.0), radius_m=radius)],
    )
    box = TruthObject(name="box", category="box", footprint=TruthShape(polygon_m=SQUARE))
    return SimTruth(stamp=0.0, frame_id="map", layout="test", objects=[cone, box])


def arrow(batch):
    return batch.as_arrow_array().to_pylist()


def test_outlines_labels_and_zones():
    (p1, objects), (p2, zones) = V.truth(world())
    assert (p1, p2) == (L.TRUTH_OBJECTS, L.TRUTH_KEEPOUT)
    assert arrow(objects.labels) == ["cone (EXTEND)", "box"]  # a distractor: its name alone
    strips = [np.array(s) for s in arrow(objects.strips)]
    assert strips[0][:, :2].tolist() == [*SQUARE, SQUARE[0]]  # closed
    assert np.all(strips[0][:, 2] == pytest.approx(L.Z_ABOVE))
    [ring] = [np.array(s) for s in arrow(zones.strips)]
    assert np.hypot(ring[:, 0] - 3.0, ring[:, 1] - 4.0) == pytest.approx(np.full(len(ring), 0.5))
    assert ring[0] == pytest.approx(ring[-1])


def test_logged_once_as_static_and_again_when_it_changes():
    sink = RerunSink(rr.RecordingStream("navpatch-test"))  # nowhere: a stream without a sink
    sink.handle(world())
    sink.handle(world())  # heard live and from the cache: the same truth
    assert sink.stats[L.TRUTH_OBJECTS] == sink.stats[L.TRUTH_KEEPOUT] == 1
    assert sink.stats["truth_repeated"] == 1
    sink.handle(world(radius=0.7))  # another trial's world on the same robot
    assert sink.stats[L.TRUTH_OBJECTS] == 2
    sink.close()


def test_malformed_truth_payloads_are_counted_and_logged_not_raised(caplog):
    sink = RerunSink(rr.RecordingStream("navpatch-test"))
    handle = sink.handler(SimTruth)
    good = world()
    pose = Pose(stamp=1.0, frame_id="map", pose=Transform.from_xy_yaw(0, 0, 0))
    bad = [
        *garbage(),
        with_version(good, 99),
        wrong_schema(good, pose),
        corrupt(good, "stamp", math.inf),
        corrupt(good, "objects.0.keepout.0.radius_m", -1.0),
        corrupt(good, "objects.1.footprint.polygon_m", None),  # neither polygon nor disc
        corrupt(good, "objects.0.action", "JUMP"),
    ]
    with caplog.at_level(logging.WARNING, logger="navpatch.view.sink"):
        for payload in bad:
            handle("navpatch/robot0/sim/ground_truth", payload)
    assert sink.stats["rejected"] == len(bad)
    assert sink.messages == 0 and sink.stats[L.TRUTH_OBJECTS] == 0
    assert len([r for r in caplog.records if "skipped a payload" in r.message]) == len(bad)
    handle("navpatch/robot0/sim/ground_truth", encode(good))  # the view goes on
    assert sink.stats[L.TRUTH_OBJECTS] == 1
    sink.close()
