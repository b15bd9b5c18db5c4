"""Shared fixtures: the synthetic scenario's frames and a configuration for its scripted run."""

import os

import pytest
from hypothesis import settings

from navpatch.replay import prepare

# CI runs the property tests on a fixed seed so a red run is reproducible; locally they explore.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture(scope="session")
def synthetic(tmp_path_factory):
    """(scenario, settings, config path, frames) of the synthetic scenario, generated once."""
    out = tmp_path_factory.mktemp("synthetic")
    scenario, settings, config_path = prepare(out)
    frames = list(scenario.frames())
    return scenario, settings, config_path, frames


@pytest.fixture(scope="session")
def captured(synthetic):
    """Every payload the in-process pipeline published on the first 60 frames, by key."""
    import asyncio
    from collections import defaultdict

    from navpatch.lockstep import Driver
    from navpatch.nodes import SERVICES, build_node
    from navpatch.shared.bus import InprocBus
    from navpatch.shared.keys import Keys

    _, settings, _, frames = synthetic

    async def go():
        bus = InprocBus()
        taps = defaultdict(list)
        bus.subscribe("navpatch/**", lambda k, p: taps[k].append(p), capacity=1_000_000)
        nodes = [build_node(n, bus, settings) for n in SERVICES]
        for node in nodes:
            await node.start()
        await Driver(bus, Keys(settings.robot_id), settings).run(frames[:60])
        await bus.close()
        return dict(taps)

    return asyncio.run(go())
