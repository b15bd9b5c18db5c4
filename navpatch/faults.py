"""Fault injection: the synthetic scenario in real time over Zenoh while services are broken.

The six services run as processes around the launcher's router. A feeder publishes the
scenario's frames at their sensor rate (wall time follows sensor time, ``speed`` times faster),
with jitter and the odd swapped pair of frames (delayed and reordered input). Meanwhile the plan
kills each service in turn with SIGKILL and starts it again, stalls the patch service with
SIGSTOP (then SIGCONT), and cuts the router and brings it back. An observer records, on the wall
clock, every costmap, patch set and heartbeat.

``check`` then says what went wrong, if anything: a service that died unasked, a handler error,
a gap in the costmap stream longer than the fail-safe allows outside the windows where fusion
itself was down or the network was cut, a REMOVE still applied after the patch stream had been
silent for longer than its timeout, or a run that did not reach its last frame.
"""

from __future__ import annotations

import asyncio
import random
import signal
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from navpatch.launcher import Launcher
from navpatch.settings import NavPatchSettings
from navpatch.shared.codec import decode, encode
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Costmap, Heartbeat, PatchSet
from navpatch.shared.schemas import Action
from navpatch.shared.zenoh_bus import ZenohBus


@dataclass(frozen=True)
class Fault:
    at_s: float  # wall seconds after the first frame, at speed 1
    action: str  # "kill" (SIGKILL + restart), "stop", "cont", "cut", "restore"
    target: str = ""


DEFAULT_PLAN: tuple[Fault, ...] = (
    Fault(4.0, "kill", "vlm"),
    Fault(7.0, "kill", "grounding"),
    Fault(10.0, "kill", "geometry"),
    Fault(13.0, "kill", "patches"),
    Fault(16.0, "kill", "fusion"),
    Fault(18.5, "kill", "bridge"),
    Fault(21.0, "stop", "patches"),
    Fault(24.0, "cont", "patches"),
    Fault(26.0, "cut"),
    Fault(27.5, "restore"),
)


@dataclass
class Record:
    """What the observer saw, on the wall clock (seconds since the first frame)."""

    costmaps: list[tuple[float, Costmap]] = field(default_factory=list)
    patch_sets: list[tuple[float, PatchSet]] = field(default_factory=list)
    beats: list[tuple[float, Heartbeat]] = field(default_factory=list)
    faults: list[tuple[float, Fault]] = field(default_factory=list)
    dead: list[str] = field(default_factory=list)
    frames_sent: int = 0
    frames_total: int = 0
    back: dict[str, float] = field(default_factory=dict)  # first sign of a restarted service


async def run_faults(
    up: Launcher,
    settings: NavPatchSettings,
    frames: Sequence,
    plan: Sequence[Fault] = DEFAULT_PLAN,
    *,
    speed: float = 1.0,
    seed: int = 0,
) -> Record:
    """Feed ``frames`` in real time through ``up``'s services while ``plan`` breaks them."""
    keys = Keys(settings.robot_id)
    rec = Record(frames_total=len(frames))
    bus = ZenohBus(up.client_settings())
    t0 = [time.monotonic()]

    def now() -> float:
        return (time.monotonic() - t0[0]) * speed

    def tap(schema, sink):
        return lambda key, payload: sink.append((now(), decode(payload, schema)))

    bus.subscribe(keys.costmap, tap(Costmap, rec.costmaps), capacity=100_000)
    bus.subscribe(keys.patch_set, tap(PatchSet, rec.patch_sets), capacity=100_000)
    bus.subscribe(keys.all_heartbeats, tap(Heartbeat, rec.beats), capacity=100_000)
    pubs = {
        n: bus.publisher(getattr(keys, n), block_on_congestion=True)
        for n in ("pose", "lidar", "depth")
    }
    pubs["rgb"] = bus.publisher(keys.rgb, block_on_congestion=True)
    try:
        await asyncio.sleep(0.5)
        t0[0] = time.monotonic() - frames[0].stamp / speed
        injector = asyncio.create_task(_inject(up, plan, rec, now, speed))
        await _feed(frames, pubs, rec, now, speed, random.Random(seed))
        await injector
        await asyncio.sleep(1.5 / speed)
        rec.dead = up.check()
    finally:
        await bus.close()
    return rec


async def _feed(frames, pubs, rec: Record, now, speed: float, rng: random.Random) -> None:
    order = list(frames)
    for i in range(10, len(order) - 1, 15):  # every 15th pair of frames goes out swapped
        order[i], order[i + 1] = order[i + 1], order[i]
    for frame in order:
        wait = frame.stamp - now()
        if wait > 0:
            await asyncio.sleep(wait / speed)
        parts = [("pose", frame.pose), ("lidar", frame.lidar), ("depth", frame.depth)]
        for name, msg in [*parts, ("rgb", frame.rgb)]:
            if msg is None:
                continue
            if rng.random() < 0.1:  # a delayed message
                await asyncio.sleep(rng.uniform(0.0, 0.08) / speed)
            pubs[name].put(encode(msg))
        rec.frames_sent += 1


async def _inject(up: Launcher, plan, rec: Record, now, speed: float) -> None:
    for fault in sorted(plan, key=lambda f: f.at_s):
        wait = fault.at_s - now()
        if wait > 0:
            await asyncio.sleep(wait / speed)
        rec.faults.append((now(), fault))
        if fault.action == "kill":
            await asyncio.to_thread(up.kill, fault.target, signal.SIGKILL)
            up.restart(fault.target)
        elif fault.action == "stop":
            up.kill(fault.target, signal.SIGSTOP)
        elif fault.action == "cont":
            up.kill(fault.target, signal.SIGCONT)
        elif fault.action == "cut":
            await asyncio.to_thread(up.cut_router)
        elif fault.action == "restore":
            await asyncio.to_thread(up.restore_router)


# the verdict ---------------------------------------------------------------------------------


def _windows(rec: Record, actions: set[str], targets: set[str], until) -> list[tuple[float, float]]:
    """Wall-time windows that open at a fault and close at ``until(t, fault)``."""
    return [(t, until(t, f)) for t, f in rec.faults if f.action in actions and f.target in targets]


def _first_after(samples, t: float, pred=lambda x: True) -> float:
    return next((ts for ts, x in samples if ts > t and pred(x)), float("inf"))


def check(rec: Record, *, silence_s: float = 2.0, slack_s: float = 1.5) -> list[str]:
    """Violations of the fail-safe rules in ``rec`` (empty: the run was safe)."""
    problems = []
    if rec.dead:
        problems.append(f"services died unasked: {rec.dead}")
    if rec.frames_sent != rec.frames_total:
        problems.append(f"only {rec.frames_sent} of {rec.frames_total} frames sent")
    errors: dict[str, int] = {}
    for _, hb in rec.beats:  # counters restart with a process: the most any beat reported
        errors[hb.service] = max(errors.get(hb.service, 0), hb.counters.get("errors", 0))
    problems += [f"{s}: {n} handler errors" for s, n in errors.items() if n]
    if not rec.costmaps or rec.costmaps[-1][0] < rec.faults[-1][0]:
        problems.append("the costmap stream did not outlive the faults")
        return problems

    # fusion down (killed until it publishes again) or the network cut: no costmap is owed
    excused = _windows(rec, {"kill"}, {"fusion"}, lambda t, f: _first_after(rec.costmaps, t))
    cuts = [t for t, f in rec.faults if f.action == "cut"]
    restores = [t for t, f in rec.faults if f.action == "restore"]
    excused += [(c, _first_after(rec.costmaps, r)) for c, r in zip(cuts, restores, strict=True)]
    bound = silence_s + slack_s
    for (a, _), (b, _) in zip(rec.costmaps, rec.costmaps[1:], strict=False):
        if b - a > bound and not any(lo - slack_s <= a and b <= hi + slack_s for lo, hi in excused):
            problems.append(f"costmap gap {b - a:.2f} s at t={a:.2f} s (bound {bound:.1f} s)")

    # patch stream silent (killed until its first set, stalled until its first set after SIGCONT)
    silent = _windows(rec, {"kill"}, {"patches"}, lambda t, f: _first_after(rec.patch_sets, t))
    conts = [t for t, f in rec.faults if f.action == "cont" and f.target == "patches"]
    silent += [
        (t, _first_after(rec.patch_sets, c))
        for (t, f), c in zip(
            [(t, f) for t, f in rec.faults if f.action == "stop" and f.target == "patches"],
            conts,
            strict=True,
        )
    ]
    for lo, hi in silent:
        before = [ps for ts, ps in rec.patch_sets if ts <= lo]
        if not before:
            continue
        keep = sum(p.action is not Action.REMOVE for p in before[-1].patches)
        had_remove = any(p.action is Action.REMOVE for p in before[-1].patches)
        for ts, cm in rec.costmaps:
            if lo + silence_s + slack_s <= ts < hi and cm.n_patches > keep:
                problems.append(f"REMOVE outlived a silent patch stream: costmap at {ts:.2f} s")
                break
        for ts, hb in rec.beats:
            late = lo + silence_s + slack_s <= ts < hi
            if late and hb.service == "fusion" and hb.counters.get("remove_applied", 0):
                problems.append(f"fusion still applied a REMOVE at {ts:.2f} s")
                break
        if not had_remove:
            problems.append(f"no REMOVE was active when the patch stream went silent at {lo:.1f}")
    return problems
