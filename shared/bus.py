"""The asyncio message bus every service runs on, and its in-process implementation.

A service sees three things: ``publisher(key, block_on_congestion=...)`` to put payloads,
``subscribe(key, handler, capacity=..., latest_only=...)`` to receive them, and
``declare_token(key)`` to say it is alive. Each subscription owns an ``Inbox``: a bounded
drop-oldest buffer that counts what it drops, drained by one task that awaits the handler item by
item (``InprocBus``, and anything else that runs ``Subscription.pump``), or, on a bus that hands
samples in from other threads (``ZenohBus``), run straight from the loop callback that brings
them in (``Subscription.run_ready``: the same order, one item at a time, no task hop per item).
An expensive consumer asks for ``latest_only`` (capacity 1) so that a slow frame never builds
a queue; an ``accept`` predicate filters payloads before they reach the inbox (a grounding worker
keeps only its share of frames, so that another worker's frame never pushes its own out of a
latest-only inbox).

``InprocBus`` delivers within one event loop, with exactly the same semantics, so the whole
pipeline runs in one process for tests and benchmarks on the same stage code; ``ZenohBus`` (in
``zenoh_bus``) carries the payloads over Zenoh.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

Handler = Callable[[str, bytes], Awaitable[None] | None]


class Inbox:
    """Bounded FIFO that drops its oldest item when full and counts the drops."""

    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError("inbox capacity must be >= 1")
        self.capacity = capacity
        self.dropped = 0
        self.received = 0
        self._items: deque = deque()
        self._ready = asyncio.Event()

    def push(self, item) -> None:
        """Add an item; must run in the loop thread (Zenoh callbacks hand over thread-safely)."""
        self.received += 1
        if len(self._items) >= self.capacity:
            self._items.popleft()
            self.dropped += 1
        self._items.append(item)
        self._ready.set()

    async def get(self):
        while not self._items:
            self._ready.clear()
            await self._ready.wait()
        return self._items.popleft()

    def pop(self):
        """The oldest item, now (the inbox must not be empty)."""
        return self._items.popleft()

    def __len__(self) -> int:
        return len(self._items)


@dataclass
class Subscription:
    """A key's inbox and the task that feeds its handler."""

    key: str
    inbox: Inbox
    handler: Handler
    accept: Callable[[str, bytes], bool] | None = None
    skipped: int = 0
    busy: bool = False
    closed: bool = False
    task: asyncio.Task | None = field(default=None, repr=False)

    async def pump(self) -> None:
        while True:
            key, payload = await self.inbox.get()
            self.busy = True
            try:
                result = self.handler(key, payload)
                if asyncio.iscoroutine(result):
                    await result
            except asyncio.CancelledError:
                raise
            except Exception:  # a handler bug must not kill the subscription
                log.exception("handler for %s failed", self.key)
            finally:
                self.busy = False

    def run_ready(self) -> None:
        """Run the handler on what the inbox holds, now, in the loop (the delivery of a bus whose
        samples arrive in a loop callback, instead of ``pump``): item by item while the handler
        returns plainly; a coroutine it returns becomes the subscription's ``task``, and what
        arrives meanwhile waits in the inbox (drop-oldest, as ever) until that is done."""
        inbox = self.inbox
        while inbox and not self.busy and not self.closed:
            key, payload = inbox.pop()
            try:
                result = self.handler(key, payload)
            except Exception:  # a handler bug must not kill the subscription
                log.exception("handler for %s failed", self.key)
                continue
            if asyncio.iscoroutine(result):
                self.busy = True
                self.task = asyncio.get_running_loop().create_task(result)
                self.task.add_done_callback(self._settled)

    def _settled(self, task: asyncio.Task) -> None:
        self.busy = False
        self.task = None
        if not task.cancelled() and (exc := task.exception()) is not None:
            log.error("handler for %s failed", self.key, exc_info=exc)
        self.run_ready()

    def offer(self, item: tuple[str, bytes]) -> None:
        """Push ``item`` into the inbox unless ``accept`` turns it down (counted as skipped)."""
        if self.accept is not None and not self.accept(*item):
            self.skipped += 1
            return
        self.inbox.push(item)

    @property
    def idle(self) -> bool:
        return not self.busy and len(self.inbox) == 0


class Publisher(ABC):
    key: str

    @abstractmethod
    def put(self, payload: bytes) -> None: ...


class Bus(ABC):
    """Publish/subscribe transport used by every service node.

    ``realtime`` says whether the nodes on it run as live processes that beat on the wall clock
    (Zenoh), so that wall-clock watchdogs on heartbeats apply; the in-process bus runs nodes in
    lockstep without heartbeat loops, and its watchdogs stay off.
    """

    realtime = False
    pumped = True
    """Whether each subscription gets a ``pump`` task; otherwise the bus calls ``run_ready``."""

    def __init__(self) -> None:
        self.subscriptions: list[Subscription] = []

    @abstractmethod
    def publisher(self, key: str, *, block_on_congestion: bool = False) -> Publisher:
        """A publisher; ``block_on_congestion`` asks for BLOCK congestion control (maps, patch
        events), otherwise DROP."""

    def subscribe(
        self,
        key: str,
        handler: Handler,
        *,
        capacity: int = 64,
        latest_only: bool = False,
        accept: Callable[[str, bytes], bool] | None = None,
    ) -> Subscription:
        """Deliver payloads on ``key`` (a key expression) to ``handler`` in arrival order."""
        sub = Subscription(key, Inbox(1 if latest_only else capacity), handler, accept)
        if self.pumped:
            sub.task = asyncio.get_running_loop().create_task(sub.pump(), name=f"sub:{key}")
        self.subscriptions.append(sub)
        self._attach(sub)
        return sub

    @abstractmethod
    def _attach(self, sub: Subscription) -> None: ...

    @abstractmethod
    def declare_token(self, key: str) -> object:
        """Declare a liveliness token; it lives until the bus closes."""

    @abstractmethod
    def watch_liveliness(self, key: str, on_change: Callable[[str, bool], None]) -> None:
        """Call ``on_change(token_key, alive)`` in the loop for tokens under ``key``: the ones
        already declared first, then each appearance and disappearance."""

    async def close(self) -> None:
        tasks = []
        for sub in self.subscriptions:
            sub.closed = True
            if sub.task is not None:
                sub.task.cancel()
                tasks.append(sub.task)
        for task in tasks:  # a handler's own task fails only after its failure was logged
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self.subscriptions.clear()

    @property
    def dropped(self) -> int:
        return sum(s.inbox.dropped for s in self.subscriptions)


def key_matches(pattern: str, key: str) -> bool:
    """Zenoh key-expression match for ``*`` (one chunk) and ``**`` (any chunks); as in zenoh, a
    wildcard never matches a verbatim chunk (one starting with "@")."""
    p, k = pattern.split("/"), key.split("/")

    def rec(i: int, j: int) -> bool:
        if i == len(p):
            return j == len(k)
        if p[i] == "**":
            return any(rec(i + 1, jj) for jj in range(j, len(k) + 1) if _no_verbatim(k[j:jj]))
        if j == len(k):
            return False
        wild = p[i] == "*" and not k[j].startswith("@")
        return (wild or p[i] == k[j]) and rec(i + 1, j + 1)

    return rec(0, 0)


def _no_verbatim(chunks: list[str]) -> bool:
    return not any(c.startswith("@") for c in chunks)


class _InprocPublisher(Publisher):
    def __init__(self, bus: InprocBus, key: str):
        self.bus = bus
        self.key = key

    def put(self, payload: bytes) -> None:
        self.bus.deliver(self.key, bytes(payload))


class InprocBus(Bus):
    """All services in one event loop; payloads still go through the codec."""

    def __init__(self) -> None:
        super().__init__()
        self.tokens: set[str] = set()
        self.published = 0
        self._watchers: list[tuple[str, Callable[[str, bool], None]]] = []

    def publisher(self, key: str, *, block_on_congestion: bool = False) -> Publisher:
        return _InprocPublisher(self, key)

    def _attach(self, sub: Subscription) -> None:
        pass

    def deliver(self, key: str, payload: bytes) -> None:
        self.published += 1
        for sub in self.subscriptions:
            if key_matches(sub.key, key):
                sub.offer((key, payload))

    def declare_token(self, key: str) -> object:
        self.tokens.add(key)
        self._notify(key, True)
        return key

    def undeclare_token(self, key: str) -> None:
        """Drop a token, as a dying process's session would (tests)."""
        if key in self.tokens:
            self.tokens.discard(key)
            self._notify(key, False)

    def watch_liveliness(self, key: str, on_change: Callable[[str, bool], None]) -> None:
        self._watchers.append((key, on_change))
        for token in sorted(self.tokens):
            if key_matches(key, token):
                on_change(token, True)

    def _notify(self, token: str, alive: bool) -> None:
        for key, on_change in self._watchers:
            if key_matches(key, token):
                on_change(token, alive)

    async def drain(self, timeout_s: float = 30.0) -> None:
        """Wait until every inbox is empty and no handler runs (lockstep replay, tests)."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        rounds = 0
        while loop.time() < deadline:
            # yield first; back off to short sleeps while a handler awaits an executor
            await asyncio.sleep(0 if rounds < 200 else 0.0005)
            rounds += 1
            if all(s.idle for s in self.subscriptions):
                # one more turn: a handler that just finished may have published
                await asyncio.sleep(0)
                if all(s.idle for s in self.subscriptions):
                    return
        raise TimeoutError("in-process bus did not drain")
