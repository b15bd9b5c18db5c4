"""Which workers of a peer service are alive: liveliness tokens plus heartbeats, on the wall clock.

A liveliness token says a Zenoh session is open; it vanishes at once when the process is killed,
but a stalled process (SIGSTOP, a hung loop) keeps it for the whole lease. So a worker counts as
alive while its token is declared *and* it showed a sign of life (its token appearing, a
heartbeat, or any message the watcher attributes to it) within ``timeout_s``.

``PeerTracker`` is the pure rule (times come in as arguments); ``PeerWatch`` is the thin shell
that feeds it from a bus (the peer's heartbeat keys and liveliness tokens) and re-checks it on a
timer, calling ``on_change(alive_workers)`` whenever the set of live workers changes. Fusion
watches the patch service this way (its fail-safe); grounding workers watch each other (their
round robin).
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass

from .bus import Bus
from .keys import Keys


@dataclass
class _Peer:
    token: bool = False
    last_sign: float = float("-inf")


class PeerTracker:
    """Alive = token declared and a sign of life within ``timeout_s`` (pure: time is passed in)."""

    def __init__(self, timeout_s: float):
        if timeout_s <= 0:
            raise ValueError("timeout_s must be > 0")
        self.timeout_s = timeout_s
        self._peers: dict[str, _Peer] = {}

    def token(self, worker: str, alive: bool, now: float) -> None:
        peer = self._peers.setdefault(worker, _Peer())
        peer.token = alive
        if alive:
            peer.last_sign = now
        else:
            del self._peers[worker]

    def beat(self, worker: str, now: float) -> None:
        """A heartbeat; it counts only for a worker whose token is declared."""
        peer = self._peers.get(worker)
        if peer is not None:
            peer.last_sign = max(peer.last_sign, now)

    def touch_all(self, now: float) -> None:
        """A sign of life from the service as a whole (a message that names no worker)."""
        for peer in self._peers.values():
            peer.last_sign = max(peer.last_sign, now)

    def alive(self, now: float) -> frozenset[str]:
        return frozenset(
            w for w, p in self._peers.items() if p.token and now - p.last_sign <= self.timeout_s
        )


class PeerWatch:
    """Feeds a ``PeerTracker`` from ``bus`` for ``service``'s workers; reports changes."""

    def __init__(
        self,
        bus: Bus,
        keys: Keys,
        service: str,
        timeout_s: float,
        on_change: Callable[[frozenset[str]], None],
        *,
        check_period_s: float = 0.05,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.tracker = PeerTracker(timeout_s)
        self.on_change = on_change
        self.check_period_s = check_period_s
        self.clock = clock
        self.alive: frozenset[str] = frozenset()
        self._task: asyncio.Task | None = None
        self._bus, self._keys, self._service = bus, keys, service

    def start(self) -> None:
        """Subscribe to the peer's heartbeats and tokens and start the timer (in the loop)."""
        keys, service = self._keys, self._service
        self._bus.subscribe(keys.heartbeat(service, "*"), self._on_heartbeat, capacity=256)
        self._bus.watch_liveliness(keys.liveliness(service, "*"), self._on_token)
        self._task = asyncio.get_running_loop().create_task(self._run(), name="peer-watch")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task

    def touch_all(self) -> None:
        self.tracker.touch_all(self.clock())

    def check(self) -> None:
        alive = self.tracker.alive(self.clock())
        if alive != self.alive:
            self.alive = alive
            self.on_change(alive)

    def _on_heartbeat(self, key: str, payload: bytes) -> None:
        self.tracker.beat(key.rsplit("/", 1)[-1], self.clock())

    def _on_token(self, key: str, alive: bool) -> None:
        self.tracker.token(key.rsplit("/", 1)[-1], alive, self.clock())
        self.check()

    async def _run(self) -> None:
        while True:
            self.check()
            await asyncio.sleep(self.check_period_s)
