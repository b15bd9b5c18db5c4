"""``navpatch view``'s shell: join a running graph over Zenoh and stream it to Rerun.

The view is one more Zenoh client (or peer) of the network, with the same ``zenoh`` settings and
credentials as the services (``NavPatchSettings.zenoh``: user, password file, TLS), and listens
to one robot's keys; it publishes nothing. Where the stream goes:

* ``spawn`` (default): the native viewer, started by the ``rerun`` executable of rerun-sdk;
* ``web``: Rerun's gRPC server for the recording and its web viewer, on 127.0.0.1 (a child
  process, ``Target``), the address printed (open it in a browser);
* ``save``: an .rrd file, no viewer.

The static map is read from the configuration's ``fusion.map_yaml`` (as fusion reads it) when
the file is there; without it, the map view starts at the first costmap. The simulator's ground
truth is published once, when a trial starts, into a zenoh-ext cache (``navpatch.sim.
ground_truth``): the view subscribes it with history (``join_late``), so that it shows the
objects and keep-out zones however late it joins.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import socket
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from navpatch.lifecycle import bound_command
from navpatch.shared.keys import Keys
from navpatch.shared.sim_messages import SimTruth

log = logging.getLogger(__name__)
SERVER_MEMORY_LIMIT = "1GiB"
"""What the web server keeps for a browser that opens late (the oldest dropped beyond): about
an hour of the synthetic replay's stream (JPEG frames at 6 Hz dominate it)."""


@dataclass
class Target:
    """Where the recording goes: one of ``save`` (a path), ``web`` or the native viewer.

    ``web`` runs Rerun's own server as a child process (``rerun --serve-web``),
    bound to 127.0.0.1: the SDK's in-process servers listen on every interface, and a view of
    a robot's map is nobody else's business. ``close`` stops it."""

    save: Path | None = None
    web: bool = False
    web_port: int = 9090
    grpc_port: int = 9876
    server: subprocess.Popen | None = None

    def open(self, stream, on_url: Callable[[str], None]) -> None:
        """Connect ``stream`` to its sink; ``on_url`` hears the web viewer's address."""
        if self.save is not None:
            stream.save(self.save)
        elif self.web:
            grpc = f"rerun+http://127.0.0.1:{self.grpc_port}/proxy"
            cmd = [rerun_executable(), "--serve-web", "--bind", "127.0.0.1"]
            cmd += ["--port", str(self.grpc_port), "--web-viewer-port", str(self.web_port)]
            cmd += ["--server-memory-limit", SERVER_MEMORY_LIMIT]
            env = {**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "warn")}
            # bound: a SIGKILLed view takes its server with it
            self.server = subprocess.Popen(bound_command(cmd), stdout=subprocess.DEVNULL, env=env)
            _wait_listening(self.grpc_port, self.server)
            stream.connect_grpc(grpc)
            on_url(f"http://127.0.0.1:{self.web_port}/?url={grpc}")
        else:  # the viewer of this environment, not whatever `rerun` PATH finds (or none)
            import rerun as rr

            rr.spawn(port=self.grpc_port, executable_path=rerun_executable(), recording=stream)

    def close(self) -> None:
        if self.server is not None and self.server.poll() is None:
            self.server.terminate()
            try:
                self.server.wait(5)
            except subprocess.TimeoutExpired:
                self.server.kill()
                self.server.wait()


def rerun_executable() -> str:
    """The viewer binary that rerun-sdk ships (``rerun_cli/rerun``; ``$RERUN_CLI_PATH`` wins),
    run directly: ``python -m rerun_cli`` would start it as a grandchild that outlives a
    terminate."""
    import rerun_cli

    return os.environ.get("RERUN_CLI_PATH") or str(Path(rerun_cli.__file__).with_name("rerun"))


def _wait_listening(port: int, proc: subprocess.Popen, timeout_s: float = 30.0) -> None:
    """Until something accepts connections on 127.0.0.1:``port``; fail if ``proc`` dies first."""
    deadline = time.monotonic() + timeout_s
    while True:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        if proc.poll() is not None:
            raise RuntimeError(
                f"the Rerun web server exited ({proc.returncode}); port {port} taken?"
            )
        if time.monotonic() > deadline:
            raise TimeoutError(f"the Rerun web server is not listening on {port}")
        time.sleep(0.05)


async def open_bus(zenoh_settings, wait_s: float, stop: asyncio.Event):
    """A Zenoh bus, retried every 0.25 s for up to ``wait_s`` while no router answers."""
    from navpatch.shared.zenoh_bus import ZenohBus

    deadline = time.monotonic() + wait_s
    while True:
        try:
            return ZenohBus(zenoh_settings)
        except Exception:  # zenoh.ZError: nothing listens at the endpoint (yet)
            if time.monotonic() >= deadline or stop.is_set():
                raise
            await asyncio.sleep(0.25)


def _static_map(settings):
    from navpatch.services.fusion.static_map import static_map_from_config

    if settings.fusion.map_yaml is None or not Path(settings.fusion.map_yaml).is_file():
        return None
    try:
        return static_map_from_config(settings.fusion)
    except ValueError as exc:  # a map the view cannot read is no reason to show nothing
        log.warning("view: static map not shown (%s)", exc)
        return None


async def view_over_zenoh(
    settings,
    target: Target,
    stop: asyncio.Event,
    duration_s: float | None = None,
    wait_s: float = 0.0,
    on_url: Callable[[str], None] = print,
):
    """Stream ``settings.robot_id``'s pipeline to ``target`` until ``stop`` is set or
    ``duration_s`` (wall clock) has passed; returns the sink (its ``stats``, ``handle_ms``). The
    .rrd of ``target.save`` is complete when this returns."""
    from .sink import RerunSink, new_stream

    bus = await open_bus(settings.zenoh, wait_s, stop)  # first: no file for a network not there
    try:
        stream = new_stream(f"navpatch view of {settings.robot_id}")
        target.open(stream, on_url)
    except BaseException:
        target.close()
        await bus.close()
        raise
    keys = Keys(settings.robot_id)
    sink = RerunSink(stream, keys)
    late = None
    try:
        static = _static_map(settings)
        if static is not None:
            sink.log_static_map(static)
        sink.attach(bus, skip={keys.sim_truth})
        late = join_late(bus, keys.sim_truth, sink.handler(SimTruth))
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(stop.wait(), duration_s)
        await _drain(bus)
    finally:
        if late is not None:
            with contextlib.suppress(Exception):  # already undeclared by a closing session
                late.undeclare()
        await bus.close()
        sink.close()
        target.close()
    return sink


def join_late(bus, key: str, handler, capacity: int = 16):
    """Subscribe ``handler`` to ``key`` on ``bus`` (a ``ZenohBus``) with history: a zenoh-ext
    advanced subscriber that queries the publishers' caches when it is declared, and again when
    a publisher appears later (``detect_late_publishers``), besides hearing every put. Its
    payloads go through an inbox and a pump like the bus's own subscriptions (and count among
    ``bus.subscriptions``, which ``_drain`` waits for and ``close`` stops). Returns the entity,
    to undeclare before the session closes."""
    import zenoh.ext

    from navpatch.shared.bus import Inbox, Subscription

    loop = asyncio.get_running_loop()
    sub = Subscription(key, Inbox(capacity), handler)
    sub.task = loop.create_task(sub.pump(), name=f"sub:{key}")
    bus.subscriptions.append(sub)

    def on_sample(sample) -> None:
        with contextlib.suppress(RuntimeError):  # the loop closed during shutdown
            loop.call_soon_threadsafe(sub.offer, (str(sample.key_expr), sample.payload.to_bytes()))

    history = zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1)
    return zenoh.ext.declare_advanced_subscriber(bus.session, key, on_sample, history=history)


async def _drain(bus, timeout_s: float = 2.0) -> None:
    """Let what already arrived reach the recording before the subscriptions stop."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    await asyncio.sleep(0.05)
    while loop.time() < deadline and not all(s.idle for s in bus.subscriptions):
        await asyncio.sleep(0.02)
