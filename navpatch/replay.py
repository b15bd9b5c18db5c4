"""``navpatch replay --synthetic``: the synthetic scenario through the whole pipeline.

Writes into the output folder:

* ``costmap.png``: the final corrected costmap (free white, inscribed grey, lethal black, unknown
  blue-grey) with each active patch's cells coloured by action (ADD red, REMOVE green, EXTEND
  orange), y pointing up;
* ``events.json``: every patch event, each with ``kind``, ``action``, ``instance_id``,
  ``category``, ``stamp``, ``revision``, ``anchor_xy``, ``resolution_m`` and ``cells`` (world
  lattice cells ``[i, j]``: cell ``(i, j)`` spans ``[i*res, (i+1)*res) x [j*res, (j+1)*res)``);
* ``summary.json``: message counts, events by kind and action, the final patch set;
* ``config.yaml``: the configuration the services ran with; the static map and VLM script the
  scenario generated.
"""

from __future__ import annotations

import asyncio
import json
from collections import Counter
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from navpatch.pipeline import Recording, run_inproc, run_over_zenoh
from navpatch.services.fusion.static_map import write_map
from navpatch.settings import NavPatchSettings, load_settings
from navpatch.shared.grid import GridSpec
from navpatch.shared.messages import PatchEvent, PatchSet

ACTION_COLOURS_BGR = {"ADD": (40, 40, 220), "REMOVE": (60, 180, 60), "EXTEND": (0, 150, 255)}


def prepare(out: Path, seed: int = 0, overrides: dict[str, Any] | None = None):
    """Generate the scenario's files and the configuration the services will load."""
    from navpatch.synthetic import SyntheticScenario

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
    for section, values in (overrides or {}).items():
        config.setdefault(section, {}).update(values)
    config_path = out / "config.yaml"
    config_path.write_text(yaml.safe_dump(config, sort_keys=True))
    return scenario, load_settings(config_path), config_path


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


def render_costmap(costs: np.ndarray, grid: GridSpec, patches: PatchSet | None) -> np.ndarray:
    """BGR image of a costmap with patches coloured by action, row 0 at the top (max y)."""
    img = np.empty((*costs.shape, 3), np.uint8)
    img[:] = (255, 255, 255)
    soft = (costs > 0) & (costs < 253)
    img[soft] = np.stack([255 - costs[soft] // 2] * 3, axis=1)
    img[costs == 253] = (150, 150, 150)
    img[costs == 254] = (0, 0, 0)
    img[costs == 255] = (120, 100, 90)
    for p in sorted(patches.patches if patches else [], key=lambda p: p.action != "REMOVE"):
        rows, cols = grid.region_indices(p.region.to_region())
        colour = np.array(ACTION_COLOURS_BGR[p.action.value], np.uint8)
        if p.action.value == "REMOVE":  # show what lies under a clearing patch
            img[rows, cols] = (0.4 * img[rows, cols] + 0.6 * colour).astype(np.uint8)
        else:
            img[rows, cols] = colour
    img = img[::-1]
    scale = max(1, 800 // max(costs.shape))
    return cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)


def write_outputs(out: Path, rec: Recording, transport: str) -> dict[str, Any]:
    final = rec.final_costmap
    if final is None:
        raise RuntimeError("the pipeline published no costmap")
    cv2.imwrite(
        str(out / "costmap.png"), render_costmap(final.data, final.grid, rec.final_patch_set)
    )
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
) -> tuple[dict[str, Any], Recording]:
    """Run the synthetic scenario and write the outputs; returns the summary and recording."""
    scenario, settings, config_path = prepare(out, seed, overrides)
    rec = asyncio.run(_run(scenario, settings, config_path, transport, out))
    return write_outputs(out, rec, transport), rec


async def _run(scenario, settings: NavPatchSettings, config_path: Path, transport: str, out):
    if transport == "inproc":
        return await run_inproc(settings, scenario.frames())
    if transport == "zenoh":
        return await run_over_zenoh(settings, scenario.frames(), str(config_path), out / "logs")
    raise ValueError(f"unknown transport {transport!r}; use 'zenoh' or 'inproc'")
