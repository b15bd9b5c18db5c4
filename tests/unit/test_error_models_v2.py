"""Error models v2: phrase confusion per (phrase, object) pair, distance-caused false boxes
beside and beyond their target, and the camera's physics (stereo depth noise and holes, mount
error, image/pose time offset). Rates are checked against their parameters within 3 binomial
standard deviations; formulas against values worked out by hand."""

import math

import numpy as np
import pytest
from testkit import quiet_error_models

from navpatch.shared.messages import Proposal, RgbImage
from navpatch.shared.schemas import Action, ExtendMode, ExtentLevel, Intrinsics, Transform
from navpatch.sim.backends import SimGroundingBackend
from navpatch.sim.camera_errors import (
    draw_mount_error,
    pose_at_offset,
    stereo_invalid,
)
from navpatch.sim.error_formulas import confusable_pairs, confusion_rate
from navpatch.sim.error_models import load_error_models
from navpatch.sim.layout import load_layout
from navpatch.sim.sensors import SimCamera
from navpatch.sim.truth import AnswerRecord, FrameTruth, ObjectTruth, PerceptionState, TruthStore
from navpatch.sim.world import SimWorld

H, W = 60, 80
CONE = ObjectTruth(
    0, "traffic cone", "orange cone", Action.EXTEND, ExtendMode.AROUND, ExtentLevel.SMALL, 6.0
)
BIN = ObjectTruth(1, "bin", "bin", None, distance_m=3.0)


def params(**values):
    """Every optional error off, the reference resolution this test's frame size."""
    return quiet_error_models(H * W, **values)


def image(seq):
    intr = Intrinsics(fx=60.0, fy=60.0, cx=W / 2, cy=H / 2, width=W, height=H)
    return RgbImage(
        stamp=seq / 6.0,
        frame_id="camera",
        seq=seq,
        intrinsics=intr,
        extrinsic=Transform(),
        image=np.zeros((H, W, 3), np.uint8),
    )


def run(p, n, inst, objects, depth=None, seed=0):
    store = TruthStore(capacity=n + 1)
    for s in range(n):
        store.put(FrameTruth(s, s / 6.0, inst, tuple(objects), 0.0, depth))
    state = PerceptionState()
    state.record_answer(AnswerRecord(0, 0.0, 0.0, 0.0, frozenset({CONE.category})))
    g = SimGroundingBackend(store, params=p, seed=seed, state=state)
    cone = Proposal(
        category=CONE.category,
        phrase=CONE.phrase,
        action=Action.EXTEND,
        confidence=0.9,
        mode=ExtendMode.AROUND,
        extent=ExtentLevel.SMALL,
    )
    return [g.detect(image(s), [cone]) for s in range(n)], g


def within_3_sigma(rate, p, n):
    return abs(rate - p) <= 3 * math.sqrt(p * (1 - p) / n) + 1e-9


def test_confusion_rate_by_hand():
    p = params()
    c, r = p.grounding.confusion, p.grounding.recall
    assert c.max_per_frame == 0.25
    assert confusion_rate(c, 0, r, 1.0) == pytest.approx(0.25)  # own target out of view
    assert confusion_rate(c, 150, r, 1.0) == pytest.approx(0.25 * 0.5)  # at area50: half
    assert confusion_rate(c, 600, r, 4.0) == pytest.approx(0.125)  # the pixel scale
    big = confusion_rate(c, 1e6, r, 1.0)
    assert big == pytest.approx(0.0, abs=1e-6)  # a large own target: no confusion


def test_pairs_are_confusable_at_their_probability():
    hits = total = 0
    for seed in range(400):
        pairs = confusable_pairs(np.random.default_rng(seed), ["a", "b", "c"], 4, 0.10)
        hits, total = hits + len(pairs), total + 12
        assert all(c in "abc" and 0 <= j < 4 for c, j in pairs)
    assert within_3_sigma(hits / total, 0.10, total)


def test_a_confusable_pair_fires_at_its_rate_with_the_target_out_of_view():
    inst = np.zeros((H, W), np.int32)
    inst[10:30, 50:70] = BIN.instance_id  # 400 px bin, no cone in view
    n = 1200
    out, g = run(params(**{"grounding.confusion.pair_probability": 1.0}), n, inst, [CONE, BIN])
    fired = [d for dets in out for d in dets]
    assert within_3_sigma(len(fired) / n, 0.25, n)
    assert g.state.counters["false_confusion"] == len(fired)
    for det in fired:  # each takes the bin's whole mask (SAM segments the object it was given)
        assert np.array_equal(det.mask.to_array(), inst == BIN.instance_id)
    out, _ = run(params(**{"grounding.confusion.pair_probability": 0.0}), 300, inst, [CONE, BIN])
    assert not any(out)  # a pair not drawn confusable never fires


def test_confusion_fades_as_the_own_target_grows():
    inst = np.zeros((H, W), np.int32)
    inst[10:30, 50:70] = BIN.instance_id
    inst[20:50, 5:35] = CONE.instance_id  # 900 px cone: recall 0.95 x 0.97 of its max
    p = params(**{"grounding.confusion.pair_probability": 1.0, "grounding.recall.max": 1.0 - 1e-9})
    _, g = run(p, 1200, inst, [CONE, BIN])
    lam = 0.25 * (1 - 1 / (1 + math.exp(-math.log(900 / 150) / 0.5)))  # 0.0068 by hand
    assert within_3_sigma(g.state.counters["false_confusion"] / 1200, lam, 1200)


def test_distance_boxes_land_beside_or_beyond_the_target_on_background():
    """A cone 6 m away (15 x 10 px) on a floor whose depth grows up the image: every
    distance-caused box is on background no nearer than the cone minus 0.3 m."""
    inst = np.zeros((H, W), np.int32)
    inst[30:45, 35:45] = CONE.instance_id
    rows = np.arange(H, dtype=np.float32)[:, None]
    depth = np.broadcast_to(12.0 - rows * 0.15, (H, W)).astype(np.float32).copy()  # 12 .. 3 m
    depth[inst == CONE.instance_id] = 6.0
    p = params(
        **{
            "grounding.false_positives.scale": 1.0,
            "grounding.false_positives.base_per_frame": 0.0,
            "grounding.recall.max": 1e-9,
        }
    )
    out, g = run(p, 1500, inst, [CONE], depth)
    boxes = [d for dets in out for d in dets]
    assert g.state.counters["false_distance"] > 200 and len(boxes) > 100
    for det in boxes:
        m = det.mask.to_array()
        assert not (m & (inst > 0)).any()
        assert (depth[m] >= 6.0 - 0.30 - 1e-6).all()
    centres = np.array([np.argwhere(d.mask.to_array()).mean(axis=0) for d in boxes])
    lateral = np.abs(centres[:, 1] - 39.5)
    assert np.median(lateral) > 1.0 * math.sqrt(150)  # beside it, not on it


def test_stereo_holes_by_hand():
    """A box 1 m away in front of a wall at 3 m: the wall pixels next to the box lie in its
    stereo shadow; the dark box loses its pixels too (probabilities set to 1)."""
    z = np.full((6, 8), 3.0)
    z[2:4, 3:5] = 1.0
    valid = np.ones_like(z, bool)
    lum = np.full(z.shape, 128.0)
    lum[0, 0] = 10.0
    physics = load_error_models().camera.depth.model_copy(
        update={"invalid_fraction": 0.0, "edge_invalid_probability": 1.0}
    )
    lost = stereo_invalid(z, valid, lum, physics.model_copy(update={"dark_invalid_probability": 0}),
                          np.random.default_rng(0))  # fmt: skip
    ring = np.zeros_like(valid)
    ring[1:5, 2:6] = True
    ring[2:4, 3:5] = False  # the box itself is not shadowed
    assert np.array_equal(lost, ring)
    dark = stereo_invalid(
        z,
        valid,
        lum,
        physics.model_copy(update={"edge_invalid_probability": 0.0, "dark_invalid_probability": 1}),
        np.random.default_rng(0),
    )
    assert np.argwhere(dark).tolist() == [[0, 0]]


def test_depth_noise_follows_the_stereo_formula():
    """RMS = z^2 x 0.08 / (446.8 x 0.05) = 0.003581 z^2: 3.2 cm on a wall at 3 m."""
    p = load_error_models()
    assert p.camera.depth.noise_k == pytest.approx(0.08 / (446.8 * 0.05))
    world = SimWorld(load_layout("add_focused"))
    physics = p.camera.model_copy(
        update={
            "extrinsic": p.camera.extrinsic.model_copy(
                update={"rotation_sigma_deg": 0.0, "translation_sigma_m": 0.0}
            )
        }
    )
    cam = SimCamera(world, errors=physics)
    x = world.layout.room.size_m[0] - 0.35 - 3.0
    y = world.layout.room.size_m[1] / 2
    _, depth, inst = cam.capture(Transform.from_xy_yaw(x, y, 0.0), 0.0, np.random.default_rng(4))
    wall = depth.depth_m[40:100, 100:324]
    valid = wall[wall > 0]
    assert (inst[40:100, 100:324] == 0).all() and valid.size > 0.9 * wall.size
    assert valid.std() == pytest.approx(0.003581 * 9.0, rel=0.15)


def test_mount_error_spread_matches_its_parameters():
    errors = load_error_models().camera
    rng = np.random.default_rng(1)
    ms = [draw_mount_error(rng, errors) for _ in range(3000)]
    t = np.array([m[:3, 3] for m in ms])
    assert t.std(axis=0) == pytest.approx([0.003] * 3, rel=0.1)
    yaw = np.degrees([math.atan2(m[1, 0], m[0, 0]) for m in ms])
    assert yaw.std() == pytest.approx(0.3, rel=0.1)
    for m in ms[:10]:  # a proper rotation
        assert np.allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-12)


def test_pose_at_offset_by_hand():
    """At 0.8 m/s and 0.5 rad/s, 10 ms earlier: 8 mm back along the motion, 0.005 rad less."""
    p0, p1 = Transform.from_xy_yaw(0.0, 0.0, 0.0), Transform.from_xy_yaw(0.08, 0.0, 0.05)
    taken = pose_at_offset(p1, (0.0, p0), 0.1, 0.010)
    assert taken.translation[0] == pytest.approx(0.072) and taken.translation[1] == 0.0
    assert taken.yaw == pytest.approx(0.045)
    assert pose_at_offset(p1, None, 0.1, 0.01) is p1  # first frame: nothing to extrapolate
    assert pose_at_offset(p1, (0.0, p1), 0.1, 0.01) is p1  # standing still


def test_the_vlm_sees_a_thin_object_by_its_length():
    """A cable across the floor is a 1 px line: too small by area (400 px), named once it is
    ``min_visible_length_px`` long (here 60 px at the reference resolution)."""
    from navpatch.sim.backends import SimVlmBackend

    cable = ObjectTruth(2, "floor cable", "black cable", Action.ADD, distance_m=3.0)
    p = params(
        **{
            "vlm.min_visible_px": 400,
            "vlm.min_visible_length_px": 60,
            "vlm.miss_probability": 0.0,
        }
    )
    named = {}
    for length in (50, 70):
        inst = np.zeros((H, W), np.int32)
        inst[40, 5 : 5 + length] = cable.instance_id
        store = TruthStore()
        store.put(FrameTruth(0, 0.0, inst, (cable,), 0.0, None))
        vlm = SimVlmBackend(store, params=p, seed=1, state=PerceptionState())
        named[length] = [q.category for q in vlm.propose(image(0)).proposals]
    assert named == {50: [], 70: ["floor cable"]}


def test_stereo_hole_rates_match_their_parameters():
    """Over a large frame: dark pixels lose 20 %, shadowed ones 50 %, the rest 0.5 %."""
    physics = load_error_models().camera.depth
    z = np.full((400, 400), 3.0)
    z[:, 200:] = 1.0  # a near surface: column 199 lies in its shadow
    lum = np.full(z.shape, 128.0)
    lum[:200, :100] = 10.0  # a dark patch of the far surface
    lost = stereo_invalid(z, np.ones_like(z, bool), lum, physics, np.random.default_rng(3))
    dark, shadow = lost[:200, :100], lost[:, 199]
    plain = lost[200:, :150]
    p_dark = physics.dark_invalid_probability + physics.invalid_fraction * (
        1 - physics.dark_invalid_probability
    )
    assert within_3_sigma(dark.mean(), p_dark, dark.size)
    assert within_3_sigma(shadow.mean(), physics.edge_invalid_probability, shadow.size)
    assert within_3_sigma(plain.mean(), physics.invalid_fraction, plain.size)


def test_time_offset_spread_matches_its_parameters():
    from navpatch.sim.camera_errors import draw_time_offset_s

    errors = load_error_models().camera
    rng = np.random.default_rng(5)
    offsets = np.array([draw_time_offset_s(rng, errors, 0.004) for _ in range(4000)])
    assert offsets.mean() == pytest.approx(0.004, abs=3 * 0.003 / math.sqrt(4000))
    assert offsets.std() == pytest.approx(1e-3 * errors.time_offset.jitter_sigma_ms, rel=0.05)
