"""The thin shell every stage node is built on: validated input, counters, heartbeat, liveness.

A node subclasses ``Service``, declares its inputs with ``self.on(key, Schema, handler)`` and its
outputs with ``self.output(key, block_on_congestion=...)``. Every payload is decoded and validated
here; a payload that fails, or that the stage core refuses with a ``Rejected`` error, is logged with
its reason, counted under ``rejected`` and ``rejected.<reason>``, and the service keeps running. A
handler bug is logged with its traceback and counted under ``errors``. Every received message is
either processed or rejected, once. A part of an accepted message that the core cannot use (a
detection with an empty mask, a frame that never got a pose) is ``discard``-ed: logged and counted
under ``discarded.<reason>`` without making its message a rejection. Heartbeats publish the counters
(received, rejected, discarded, dropped, processed, published, errors) and processing times.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections import Counter, deque
from collections.abc import Awaitable, Callable
from typing import TypeVar

import numpy as np

from . import trace
from .bus import Bus, Publisher
from .codec import MessageError, decode, encode
from .keys import Keys
from .messages import Heartbeat
from .schemas import Message
from .topics import Topic

M = TypeVar("M", bound=Message)
log = logging.getLogger(__name__)


class Rejected(ValueError):
    """A well-formed message the stage refuses (stamp out of order, mask size mismatch...)."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


class Output:
    """A typed publisher that encodes messages and counts them."""

    def __init__(self, service: Service, publisher: Publisher):
        self._service = service
        self._pub = publisher
        self.key = publisher.key

    def put(self, msg: Message) -> None:
        start = time.perf_counter() if trace.ENABLED else 0.0
        self._pub.put(encode(msg))
        self._service.counters["published"] += 1
        if trace.ENABLED:
            kind = getattr(msg, "kind", None)
            trace.put(self.key, msg.stamp, start, None if kind is None else str(kind))


class Service:
    """Base of every stage node (I/O only: the stage logic lives in its pure core)."""

    name = "service"

    def __init__(
        self, bus: Bus, keys: Keys, *, worker: str = "0", heartbeat_period_s: float = 1.0
    ) -> None:
        self.bus = bus
        self.keys = keys
        self.worker = worker
        self.heartbeat_period_s = heartbeat_period_s
        self.counters: Counter[str] = Counter()
        self.timings_ms: deque[float] = deque(maxlen=512)
        self.last_stamp: float | None = None
        self._inputs: list[tuple[str, type[Message], Callable, int, bool, Callable | None]] = []
        self._started = time.monotonic()
        self._stopping = asyncio.Event()
        self._heartbeat: Publisher | None = None
        self._log_budget: dict[str, int] = {}
        self._newest: dict[str, float] = {}

    # declaration ---------------------------------------------------------------------------

    def on(
        self,
        key: str,
        schema: type[M],
        handler: Callable[[M], Awaitable[None] | None],
        *,
        capacity: int = 64,
        latest_only: bool = False,
        accept: Callable[[str, bytes], bool] | None = None,
    ) -> None:
        """Receive ``schema`` messages on ``key``; declared before ``start``. ``accept`` filters
        raw payloads before the inbox (see ``Bus.subscribe``)."""
        self._inputs.append((key, schema, handler, capacity, latest_only, accept))

    def output(self, key: str, *, block_on_congestion: bool = False) -> Output:
        return Output(self, self.bus.publisher(key, block_on_congestion=block_on_congestion))

    def on_topic(
        self,
        topic: Topic,
        handler: Callable[[M], Awaitable[None] | None],
        *,
        accept: Callable[[str, bytes], bool] | None = None,
    ) -> None:
        """Receive ``topic`` (``shared.topics``) with the schema and this service's inbox as the
        topic table declares them."""
        inbox = topic.subscribers[self.name]
        key = topic.key(self.keys)
        self.on(key, topic.schema, handler, capacity=inbox.capacity, latest_only=inbox.latest_only,
                accept=accept)  # fmt: skip

    def output_topic(self, topic: Topic) -> Output:
        """Publish ``topic`` with the congestion control the topic table declares."""
        if self.name not in topic.publishers:
            raise ValueError(f"{self.name} is no publisher of {topic.path} ({topic.publishers})")
        return self.output(topic.key(self.keys), block_on_congestion=topic.block_on_congestion)

    # lifecycle -----------------------------------------------------------------------------

    async def start(self) -> None:
        """Subscribe every input, declare the liveliness token, start the heartbeat."""
        for key, schema, handler, capacity, latest_only, accept in self._inputs:
            self.bus.subscribe(
                key,
                self._wrap(schema, handler),
                capacity=capacity,
                latest_only=latest_only,
                accept=accept,
            )
        self.bus.declare_token(self.keys.liveliness(self.name, self.worker))
        self._heartbeat = self.bus.publisher(self.keys.heartbeat(self.name, self.worker))
        await self.on_start()

    async def on_start(self) -> None:
        """Hook for nodes that start timers or backends."""

    async def run(self) -> None:
        """Start, beat until ``stop()``, then close the node's own resources."""
        await self.start()
        try:
            while not self._stopping.is_set():
                self.publish_heartbeat()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._stopping.wait(), self.heartbeat_period_s)
        finally:
            await self.on_stop()

    async def on_stop(self) -> None:
        """Hook to release backends."""

    def stop(self) -> None:
        self._stopping.set()

    # internals -----------------------------------------------------------------------------

    def _wrap(self, schema: type[M], handler: Callable[[M], Awaitable[None] | None]):
        """The subscription's handler: decode and validate, call ``handler``, count the outcome.

        A plain function, not a coroutine: most stage handlers are synchronous, and a message
        they handle then costs no coroutine of its own (the pump awaits only what is returned);
        an async handler's coroutine is finished by ``_finish`` with the same accounting."""

        def handle(key: str, payload: bytes) -> Awaitable[None] | None:
            self.counters["received"] += 1
            t0 = time.perf_counter()
            try:
                msg = decode(payload, schema)
                decoded = time.perf_counter() if trace.ENABLED else 0.0
                result = handler(msg)
            except (MessageError, Rejected) as exc:
                self.reject(exc.reason, f"{key}: {exc}")
                return None
            except Exception:
                self._handler_failed(key)
                return None
            if asyncio.iscoroutine(result):
                return self._finish(key, result, t0, (payload, msg.stamp, decoded))
            self._processed(t0)
            if trace.ENABLED:
                trace.handled(key, payload, msg.stamp, t0, decoded)
            return None

        return handle

    async def _finish(
        self, key: str, result: Awaitable[None], t0: float, traced: tuple[bytes, float, float]
    ) -> None:
        try:
            await result
        except (MessageError, Rejected) as exc:
            self.reject(exc.reason, f"{key}: {exc}")
        except Exception:
            self._handler_failed(key)
        else:
            self._processed(t0)
            if trace.ENABLED:
                trace.handled(key, traced[0], traced[1], t0, traced[2])

    def _processed(self, t0: float) -> None:
        self.counters["processed"] += 1
        self.timings_ms.append((time.perf_counter() - t0) * 1e3)

    def _handler_failed(self, key: str) -> None:
        self.counters["errors"] += 1
        log.exception("%s: handler failed on %s", self.name, key)

    def check_order(self, stream: str, stamp: float, slack_s: float = 0.0) -> None:
        """Refuse a stamp older than the newest seen on ``stream`` by more than ``slack_s``."""
        newest = self._newest.get(stream)
        if newest is not None and stamp < newest - slack_s:
            raise Rejected("stamp_out_of_order", f"{stream}: {stamp:.3f} after {newest:.3f}")
        self._newest[stream] = stamp if newest is None else max(newest, stamp)

    def reject(self, reason: str, detail: str) -> None:
        """Count and log a rejected message; the log is rate-limited per reason."""
        self._count("rejected", reason, 1, "%s rejected a message (%s): %s", detail)

    def discard(self, reason: str, detail: str, n: int = 1) -> None:
        """Count and log ``n`` unusable parts of an accepted message; rate-limited per reason."""
        what = f"%s discarded {n} part(s) of a message (%s): %s"
        self._count("discarded", reason, n, what, detail)

    def _count(self, kind: str, reason: str, n: int, fmt: str, detail: str) -> None:
        """``kind`` and ``kind.reason`` up by ``n``; the first 20 of a reason logged, then one
        in a thousand."""
        key = f"{kind}.{reason}"
        self.counters[kind] += n
        self.counters[key] += n
        seen = self._log_budget.get(key, 0)
        self._log_budget[key] = seen + 1
        if seen < 20 or seen % 1000 == 0:
            log.warning(fmt, self.name, reason, detail)

    def extra_counters(self) -> dict[str, int]:
        """Stage-specific counters (the core's own drops and rejections) for the heartbeat."""
        return {}

    def publish_heartbeat(self) -> None:
        if self._heartbeat is None:
            return
        counters = dict(self.counters)
        counters["dropped"] = self.bus.dropped
        counters.update(self.extra_counters())
        times = np.fromiter(self.timings_ms, float) if self.timings_ms else np.zeros(1)
        self._heartbeat.put(
            encode(
                Heartbeat(
                    stamp=time.time(),
                    frame_id="wall",
                    service=self.name,
                    worker=self.worker,
                    uptime_s=time.monotonic() - self._started,
                    counters=counters,
                    processing_ms_median=float(np.median(times)),
                    processing_ms_p99=float(np.percentile(times, 99)),
                    last_stamp=self.last_stamp,
                )
            )
        )
