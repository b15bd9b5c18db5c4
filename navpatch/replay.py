"""``navpatch replay --synthetic``: the synthetic scenario through the whole pipeline.

Writes into the output folder:

* ``costmap.png``: the final corrected costmap (free white, inscribed grey, lethal black, unknown
  blue-grey) with each active patch's cells coloured by action (ADD red, REMOVE green, EXTEND
  orange), y pointing up, with a title (source, strategy, stamp), a scale bar and a legend
  (``navpatch.picture``);
* ``events.json``: every patch event, each with ``kind``, ``action``, ``instance_id``,
  ``category``, ``stamp``, ``revision``, ``anchor_xy``, ``resolution_m`` and ``cells`` (world
  lattice cells ``[i, j]``: cell ``(i, j)`` spans ``[i*res, (i+1)*res) x [j*res, (j+1)*res)``);
* ``summary.json``: message counts, events by kind and action, the final patch set;
* ``config.yaml``: the configuration the services ran with; the static map and VLM script the
  scenario generated.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections import Counter
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from navpatch.lockstep import Recording, run_inproc, run_over_zenoh
from navpatch.picture import costmap_picture
from navpatch.progress import frame_bar
from navpatch.services.fusion.static_map import write_map
from navpatch.settings import NavPatchSettings, load_settings
from navpatch.shared.messages import PatchEvent


def prepare(
    out: Path, seed: int = 0, overrides: dict[str, Any] | None = None, base: Path | None = None
):
    """Generate the scenario's files and the configuration the services will load: ``base``
    (a user's YAML file, validated first so that a wrong one is refused before anything runs)
    with the scenario's own map, VLM script and scripted backends over it, then ``overrides``."""
    from navpatch.synthetic import SyntheticScenario

    user: dict[str, Any] = {}
    if base is not None:
        load_settings(base)  # raises on an invalid file
        user = yaml.safe_load(Path(base).read_text()) or {}
    out.mkdir(parents=True, exist_ok=True)
    scenario = SyntheticScenario(seed=seed)
    grid, costs = scenario.static_map()
    map_yaml = write_map(out / "static_map.yaml", grid, costs)
    script = out / "vlm_script.yaml"
    scenario.write_vlm_script(script)
    config: dict[str, Any] = {
        "vlm": {"backend": "scripted", "backend_options": {"script_path": str(script)}},
        "grounding": {"backend": "scripted", "backend_options": {"synthetic_seed": seed}},
        "fusion": {"map_yaml": str(map_yaml)},
    }
    for layer in (config, overrides or {}):
        for section, values in layer.items():
            user.setdefault(section, {}).update(values)
    config = user
    config_path = out / "config.yaml"
    config_path.write_text(yaml.safe_dump(config, sort_keys=True))
    return scenario, load_settings(config_path), config_path


def rerun_view(path: Path | None, settings: NavPatchSettings):
    """The Rerun view's sink recording into ``path`` around a run (nothing when None)."""
    if path is None:
        return contextlib.nullcontext()
    from navpatch.view.sink import recording_file

    return recording_file(path, settings)


def event_record(ev: PatchEvent) -> dict[str, Any]:
    region = ev.patch.region.to_region()
    return {
        "kind": ev.kind.value,
        "action": ev.patch.action.value,
        "instance_id": ev.patch.instance_id,
        "category": ev.patch.category,
        "stamp": ev.stamp,
        "revision": ev.patch.revision,
        "anchor_xy": list(ev.patch.anchor_xy),
        "resolution_m": region.resolution_m,
        "cells": region.cells.tolist(),
    }


def write_outputs(out: Path, rec: Recording, transport: str, title: str = "replay") -> dict:
    final = rec.final_costmap
    if final is None:
        raise RuntimeError("the pipeline published no costmap")
    title = f"{title}, final costmap at {final.stamp:.1f} s"
    picture = costmap_picture(final.data, final.grid, rec.final_patch_set, title)
    cv2.imwrite(str(out / "costmap.png"), picture)
    events = [event_record(ev) for ev in rec.events]
    (out / "events.json").write_text(json.dumps(events, indent=1))
    by = Counter(f"{e['kind']}.{e['action']}" for e in events)
    summary = {
        "transport": transport,
        "messages": dict(rec.counts),
        "events": dict(Counter(e["kind"] for e in events)),
        "events_by_action": dict(sorted(by.items())),
        "final_costmap": {"stamp": final.stamp, "seq": final.seq, "n_patches": final.n_patches},
        "final_patches": [
            {"instance_id": p.instance_id, "category": p.category, "action": p.action.value}
            for p in (rec.final_patch_set.patches if rec.final_patch_set else [])
        ],
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    np.save(out / "costmap.npy", final.data)
    return summary


def replay_synthetic(
    out: Path,
    *,
    transport: str = "zenoh",
    seed: int = 0,
    overrides: dict[str, Any] | None = None,
    config: Path | None = None,
    port: int = 0,
    progress: bool = False,
    rerun: Path | None = None,
) -> tuple[dict[str, Any], Recording]:
    """Run the synthetic scenario and write the outputs; returns the summary and recording.
    ``config``: a YAML file under the scenario's settings (see ``prepare``); ``port``: the
    router's port over Zenoh (0: a free one), so that ``navpatch record`` can listen in;
    ``progress``: a progress bar of the frames on stderr; ``rerun``: an .rrd file that the
    Rerun view of the run is recorded into (``navpatch.view``, the ``view`` extra)."""
    if transport not in ("zenoh", "inproc"):
        raise ValueError(f"unknown transport {transport!r}; use 'zenoh' or 'inproc'")
    scenario, settings, config_path = prepare(out, seed, overrides, config)
    bar = frame_bar(progress, scenario.n_frames, f"synthetic replay over {transport}")
    with rerun_view(rerun, settings) as view, bar as advance:
        frames = (advance(f) for f in scenario.frames())
        attach = view.attach if view is not None else None
        if transport == "inproc":
            rec = asyncio.run(run_inproc(settings, frames, attach))
        else:
            logs = out / "logs"
            rec = asyncio.run(
                run_over_zenoh(settings, frames, str(config_path), logs, port, attach)
            )
    title = f"synthetic replay (seed {seed}, {settings.patches.strategy}, {transport})"
    return write_outputs(out, rec, transport, title), rec


# rosbag2 replay --------------------------------------------------------------------------------


def replay_bag(
    bag: Path,
    out: Path,
    *,
    config: Path | None = None,
    transport: str = "inproc",
    realtime: bool = False,
    rate: float = 1.0,
    progress: bool = False,
    overrides: dict[str, Any] | None = None,
    rerun: Path | None = None,
) -> tuple[dict[str, Any], Recording]:
    """Feed a rosbag2 (folder, .mcap or .db3) through the pipeline and write the outputs.

    The bag's sensor topics are those of ``bridge.ros.ingest.topics`` in the configuration
    (whether or not the bridge's own ingest is enabled), turned into the pipeline's messages by
    the same ``IngestCore``; the rest of the configuration (static map, backends) is the
    pipeline's. ``realtime`` keeps the recorded pace (``rate`` times), otherwise the pipeline
    runs as fast as it computes (in lockstep). Writes what ``replay --synthetic`` writes, and
    the bag's counts (read, rejected by reason) in ``summary.json``; ``rerun``: as for
    ``replay_synthetic``.
    """
    settings = load_settings(config, **(overrides or {}))
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(yaml.safe_dump(settings.model_dump(mode="json")))
    feed = _BagFeed(bag, settings, realtime, rate, progress)
    with rerun_view(rerun, settings) as view:
        feed.attach = view.attach if view is not None else None
        rec = asyncio.run(feed.run(transport, str(config) if config else None, out))
    summary = write_outputs(out, rec, transport)
    summary["bag"] = feed.stats()
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary, rec


class _BagFeed:
    """Publishes a bag's converted messages on the pipeline's sensor keys, in bag order."""

    def __init__(self, bag: Path, settings: NavPatchSettings, realtime: bool, rate: float, bar):
        from navpatch.services.bridge.ros.bag import bag_info
        from navpatch.services.bridge.ros.ingest import ROLES, IngestCore, input_routes

        if rate <= 0:
            raise ValueError("rate must be positive")
        self.bag, self.settings, self.realtime, self.rate, self.bar = (
            bag, settings, realtime, rate, bar,
        )  # fmt: skip
        cfg = settings.bridge.ros.ingest
        self.core = IngestCore(cfg)
        info = bag_info(bag)
        self.routes = {t: r for t, r in input_routes(cfg).items() if t in info["topics"]}
        wrong = {
            t: info["topics"][t][0]
            for t, role in self.routes.items()
            if info["topics"][t][0] != ROLES[role][0]
        }
        if wrong:
            raise ValueError(f"bag topics of another type than configured: {wrong}")
        if not self.routes:
            have = sorted(info["topics"])
            raise ValueError(f"no configured sensor topic in the bag; it has {have}")
        self.total = sum(info["topics"][t][1] for t in self.routes)
        self.read = 0
        self.rejected: Counter[str] = Counter()
        self.published: Counter[str] = Counter()
        self.unfinished_frames = 0
        self.attach = None  # a listener added to the bus first (the Rerun view of --rerun)

    def stats(self) -> dict[str, Any]:
        return {
            "path": str(self.bag),
            "topics": self.routes,
            "messages_read": self.read,
            "published": dict(self.published),
            "rejected": dict(self.rejected),
            "frames_not_completed": self.unfinished_frames,
        }

    async def run(self, transport: str, config_path: str | None, out: Path) -> Recording:
        if transport == "inproc":
            from navpatch.nodes import SERVICES, build_node
            from navpatch.shared.bus import InprocBus

            bus = InprocBus()
            nodes = [build_node(name, bus, self.settings) for name in SERVICES]
            try:
                if self.attach is not None:
                    self.attach(bus)
                for node in nodes:
                    await node.start()
                return await self._feed(bus)
            finally:
                for node in nodes:
                    await node.on_stop()
                await bus.close()
        if transport == "zenoh":
            from navpatch.launcher import Launcher
            from navpatch.shared.zenoh_bus import ZenohBus

            robot = self.settings.robot_id
            with Launcher(config_path=config_path, robot_id=robot, log_dir=out / "logs") as up:
                await asyncio.to_thread(up.wait_ready, 60.0)
                bus = ZenohBus(up.client_settings())
                try:
                    if self.attach is not None:
                        self.attach(bus)
                    await asyncio.sleep(0.2)  # let the subscriptions propagate
                    return await self._feed(bus)
                finally:
                    await bus.close()
        raise ValueError(f"unknown transport {transport!r}; use 'inproc' or 'zenoh'")

    async def _feed(self, bus) -> Recording:
        from rich.progress import Progress

        from navpatch.lockstep import Driver
        from navpatch.services.bridge.ros.bag import read_bag
        from navpatch.services.bridge.ros.ingest import IngestError
        from navpatch.shared.bus import InprocBus
        from navpatch.shared.codec import encode
        from navpatch.shared.keys import Keys
        from navpatch.shared.messages import DepthImage, LidarScan, Pose, RgbImage

        driver = Driver(bus, Keys(self.settings.robot_id), self.settings)
        stream = {Pose: "pose", LidarScan: "lidar", DepthImage: "depth", RgbImage: "rgb"}
        inproc = isinstance(bus, InprocBus)
        loop = asyncio.get_running_loop()
        t0: tuple[int, float] | None = None
        with Progress(disable=not self.bar, transient=True) as bar:
            task = bar.add_task(f"replay {self.bag.name}", total=self.total)
            for topic, _, stamp_ns, raw in read_bag(self.bag, self.routes):
                self.read += 1
                bar.advance(task)
                if self.realtime:  # the recorded pace, from the bag's log times
                    t0 = t0 or (stamp_ns, loop.time())
                    wait = (stamp_ns - t0[0]) / 1e9 / self.rate - (loop.time() - t0[1])
                    if wait > 0:
                        await asyncio.sleep(wait)
                try:
                    msgs = self.core.handle(self.routes[topic], raw)
                except IngestError as exc:
                    self.rejected[exc.reason] += 1
                    continue
                for msg in msgs:
                    name = stream[type(msg)]
                    if isinstance(msg, RgbImage) and driver.trigger.due(msg.stamp):
                        driver.trigger.fire(msg.stamp)
                        driver.expected_proposals += 1
                    driver.pub[name].put(encode(msg))
                    self.published[name] += 1
                    if inproc:
                        await bus.drain()
                    elif isinstance(msg, RgbImage) and not self.realtime:
                        await self._wait_frame(driver, msg.seq)
        if not inproc:
            await driver._settle()
        return driver.recorder.rec

    async def _wait_frame(self, driver, seq: int, timeout_s: float = 10.0) -> None:
        """Lockstep over Zenoh: until the frame's PatchSet (a frame may never complete)."""
        try:
            await driver.recorder.wait_for(seq, driver.expected_proposals, timeout_s)
        except TimeoutError:
            self.unfinished_frames += 1
