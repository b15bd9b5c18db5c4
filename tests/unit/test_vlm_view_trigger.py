"""navpatch-plus's view-aware VLM schedule (``services.vlm.trigger``) on a simulated clock.

Defaults throughout unless a test says otherwise: period 5 s, heading 0.5 rad, position 1 m,
min interval 2 s, idle period 10 s, budget 0.2 Hz, burst 2. Frames come every 0.5 s (exact in
binary); the token counts in the comments are worked by hand: a request spends one, the bucket
refills 0.2 per second up to 2 and starts full.
"""

import asyncio
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from navpatch.nodes import vlm_config
from navpatch.services.vlm.backend import VlmAnswer, VlmBackend
from navpatch.services.vlm.config import ViewTriggerConfig, VlmConfig
from navpatch.services.vlm.core import VlmCore
from navpatch.services.vlm.node import VlmNode
from navpatch.services.vlm.trigger import PeriodicTrigger, ViewTrigger
from navpatch.settings import load_settings
from navpatch.shared.bus import InprocBus
from navpatch.shared.codec import decode, encode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import CameraView, Pose, Proposal, ProposalSet, RgbImage
from navpatch.shared.schemas import Intrinsics, Transform

ON = VlmConfig(view_trigger={"enabled": True})


def view(yaw=0.0, x=0.0, y=0.0) -> CameraView:
    return CameraView(x_m=x, y_m=y, yaw_rad=yaw)


def schedule(core: VlmCore, view_at, t_end: float, dt: float = 0.5) -> list[float]:
    """Stamps of the frames sent to the VLM, frame k at k * dt seeing ``view_at(t)``; each
    answer comes back at once."""
    sent = []
    for k in range(round(t_end / dt) + 1):
        t = k * dt
        if core.should_request(t, view_at(t)):
            sent.append(t)
            core.accept(VlmAnswer([], 0.0), t, "cam", "test")
    return sent


def test_turning_in_place_asks_early_after_min_interval_then_at_the_budget():
    # 0.3 rad/s: the heading leaves 0.5 rad at 1.67 s -> early at 2.0 (tokens 1.4 -> 0.4);
    # again at 3.67 s, but at 4.0 only 0.8 tokens: the 5.0 frame (1.0 token) is early too;
    # then 0 tokens: every 5 s (10, 15, 20), which is SPEC's period, so not early
    core = VlmCore(ON)
    assert schedule(core, lambda t: view(yaw=0.3 * t), 20.0) == [0.0, 2.0, 5.0, 10.0, 15.0, 20.0]
    assert core.request_counters() == {"requests": 6, "requests_early": 2}


def test_a_turn_right_after_a_request_waits_min_interval():
    # still until 10.5, then facing 1 rad: requests at 0 and 10 (idle period), the turned view
    # at 10.5 has to wait until 12.0 (2 s after 10), then still again: next at 22.0
    core = VlmCore(ON)
    sent = schedule(core, lambda t: view(yaw=1.0 if t >= 10.5 else 0.0), 30.0)
    assert sent == [0.0, 10.0, 12.0, 22.0]
    assert core.request_counters() == {"requests": 4, "requests_early": 1}


def test_standing_still_asks_every_idle_period():
    # jitter under the thresholds (0.1 rad, 0.3 m) is no new view
    core = VlmCore(ON)
    jitter = lambda t: view(yaw=0.1 * math.sin(t), x=0.3 * math.cos(t))  # noqa: E731
    assert schedule(core, jitter, 35.0) == [0.0, 10.0, 20.0, 30.0]
    assert core.request_counters()["requests_early"] == 0


def test_driving_straight_is_held_to_the_budget():
    # 1 m/s: a new view every second; early at 2 (tokens 1.4 -> 0.4) and 5 (1.0 -> 0), then
    # one token every 5 s
    core = VlmCore(ON)
    sent = schedule(core, lambda t: view(x=1.0 * t), 30.0)
    assert sent == [0.0, 2.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0]
    assert core.request_counters()["requests_early"] == 2


def test_a_full_bucket_allows_a_burst_of_two():
    # still until 20 (requests 0, 10, 20: the bucket refills to 2 between them, 1 left after
    # 20)... then a turn every 2 s from 20.5: 22 (1.4 -> 0.4), 24 has 0.8, 25 has 1.0
    burst = VlmConfig(view_trigger={"enabled": True, "burst": 2})
    core = VlmCore(burst)

    def turns(t):  # 1 rad more every 2 s from 20.5
        return view(yaw=0.0 if t < 20.5 else 1.0 * (1 + int((t - 20.5) // 2)))

    assert schedule(core, turns, 26.0) == [0.0, 10.0, 20.0, 22.0, 25.0]


def test_without_a_view_the_spec_period_applies():
    core = VlmCore(ON)
    assert schedule(core, lambda t: None, 16.0) == [0.0, 5.0, 10.0, 15.0]


def test_disabled_keeps_the_spec_schedule_exactly():
    # 6 Hz frames and a turning view: the first frame, then every 5 s, whatever the view does
    for config in (VlmConfig(), VlmConfig(view_trigger={"enabled": False})):
        core = VlmCore(config)
        assert isinstance(core.trigger, PeriodicTrigger)
        fired = []
        for k in range(0, 80):
            t = k / 6
            if core.should_request(t, view(yaw=2.0 * t)):
                fired.append(round(t, 3))
                core.accept(VlmAnswer([], 0.0), t, "cam", "test")
        assert fired == [0.0, 5.0, 10.0]
        assert core.request_counters() == {"requests": 3, "requests_early": 0}


def test_enabled_null_follows_the_patch_strategy():
    assert VlmConfig().resolved("navpatch").view_trigger.enabled is False
    assert VlmConfig().resolved("navpatch-plus").view_trigger.enabled is True
    assert ON.resolved("navpatch").view_trigger.enabled is True
    off = VlmConfig(view_trigger={"enabled": False})
    assert off.resolved("navpatch-plus").view_trigger.enabled is False
    plus = load_settings(patches={"strategy": "navpatch-plus"})
    assert vlm_config(plus).view_trigger.enabled is True
    assert vlm_config(load_settings()).view_trigger.enabled is False
    with pytest.raises(ValueError, match="extra"):
        ViewTriggerConfig(heading_deg=30)


# the budget, over random motion ------------------------------------------------------------

steps = st.lists(
    st.tuples(
        st.floats(0.02, 1.5),  # dt, s
        st.floats(-1.5, 1.5),  # heading change, rad
        st.floats(-2.0, 2.0),  # x move, m
        st.floats(-2.0, 2.0),  # y move, m
        st.booleans(),  # the pose is unknown at this frame
    ),
    min_size=1,
    max_size=300,
)


@settings(max_examples=150, deadline=None)
@given(
    steps=steps,
    burst=st.integers(1, 4),
    budget_hz=st.floats(0.05, 1.0),
    min_interval_s=st.floats(0.0, 3.0),
    period_s=st.floats(0.5, 10.0),
)
def test_any_window_holds_at_most_burst_plus_budget_times_its_length(
    steps, burst, budget_hz, min_interval_s, period_s
):
    cfg = ViewTriggerConfig(
        enabled=True, burst=burst, budget_hz=budget_hz, min_interval_s=min_interval_s
    )
    trigger = ViewTrigger(period_s, cfg)
    t, yaw, x, y, sent = 0.0, 0.0, 0.0, 0.0, []
    for dt, dyaw, dx, dy, unknown in steps:
        t, yaw, x, y = t + dt, yaw + dyaw, x + dx, y + dy
        v = None if unknown else view(yaw=math.remainder(yaw, 2 * math.pi), x=x, y=y)
        if trigger.due(t, v):
            trigger.fire(t, v)
            sent.append(t)
    # the tightest windows start and end at a request: sent[i..j] is j - i + 1 requests
    for i in range(len(sent)):
        for j in range(i, len(sent)):
            assert j - i + 1 <= burst + budget_hz * (sent[j] - sent[i]) + 1e-6
    gaps = np.diff(sent)
    assert (gaps >= min_interval_s - 1e-6).all()
    assert trigger.requests == len(sent) and trigger.early <= len(sent)


# the node: poses in, the image's view out ------------------------------------------------------

MOUNT = Transform(translation=(0.2, 0.0, 0.5), rotation=(-0.5, 0.5, -0.5, 0.5))


class OneCone(VlmBackend):
    answer_source = "test"

    def propose(self, image):
        return VlmAnswer(
            [Proposal(category="cone", phrase="cone", action="ADD", confidence=0.9)], 0.0
        )


def rgb(stamp: float, seq: int = 0) -> RgbImage:
    return RgbImage(
        stamp=stamp,
        frame_id="cam",
        seq=seq,
        intrinsics=Intrinsics(fx=10, fy=10, cx=2, cy=2, width=4, height=4),
        extrinsic=MOUNT,
        image=np.zeros((4, 4, 3), np.uint8),
    )


def test_node_stamps_the_proposal_set_with_the_view_of_its_image():
    # poses at 0 and 1 s: (0, 0) facing +x, then (1, 0) facing +y; the image at 0.5 s sees from
    # the pose half way, (0.5, 0) at yaw pi/4, so its lens is at (0.5 + 0.2 cos 45, 0.2 sin 45);
    # an image at 20 s (no pose within 0.1 s) has no view
    async def run():
        bus, keys, got = InprocBus(), Keys("robot0"), []
        node = VlmNode(bus, keys, VlmConfig(), OneCone())
        bus.subscribe(keys.proposals, lambda k, p: got.append(decode(p, ProposalSet)))
        await node.start()
        poses, images = bus.publisher(keys.pose), bus.publisher(keys.rgb)
        poses.put(encode(Pose(stamp=0.0, frame_id="map", pose=Transform.from_xy_yaw(0, 0, 0))))
        poses.put(
            encode(Pose(stamp=1.0, frame_id="map", pose=Transform.from_xy_yaw(1, 0, math.pi / 2)))
        )
        await bus.drain()
        images.put(encode(rgb(0.5)))
        await bus.drain()
        images.put(encode(rgb(20.0, 1)))
        await bus.drain()
        counters = node.extra_counters()
        await node.on_stop()
        await bus.close()
        return got, counters

    got, counters = asyncio.run(run())
    assert len(got) == 2
    v = got[0].view
    c = 0.2 * math.cos(math.pi / 4)
    assert (v.x_m, v.y_m, v.yaw_rad) == pytest.approx((0.5 + c, c, math.pi / 4))
    assert got[1].view is None
    assert counters["requests"] == 2 and counters["requests_early"] == 0
