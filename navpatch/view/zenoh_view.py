"""``navpatch view``'s shell: join a running graph over Zenoh and stream it to Rerun.

The view is one more Zenoh client (or peer) of the network, with the same ``zenoh`` settings and
credentials as the services (``NavPatchSettings.zenoh``: user, password file, TLS), and listens
to one robot's keys; it publishes nothing. Where the stream goes:

* ``spawn`` (default): the native viewer, started by the ``rerun`` executable of rerun-sdk;
* ``web``: a gRPC server for the recording and the web viewer on localhost, both by Rerun, the
  address printed (open it in a browser);
* ``save``: an .rrd file, no viewer.

The static map is read from the configuration's ``fusion.map_yaml`` (as fusion reads it) when
the file is there; without it, the map view starts at the first costmap.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from navpatch.shared.keys import Keys

log = logging.getLogger(__name__)


@dataclass
class Target:
    """Where the recording goes: one of ``save`` (a path), ``web`` or the native viewer."""

    save: Path | None = None
    web: bool = False
    web_port: int = 9090
    grpc_port: int = 9876

    def open(self, stream, on_url: Callable[[str], None]) -> None:
        """Connect ``stream`` to its sink; ``on_url`` hears the web viewer's address."""
        import rerun as rr

        if self.save is not None:
            stream.save(self.save)
        elif self.web:
            grpc = stream.serve_grpc(grpc_port=self.grpc_port)
            rr.serve_web_viewer(web_port=self.web_port, open_browser=False, connect_to=grpc)
            on_url(f"http://127.0.0.1:{self.web_port}/?url={grpc}")
        else:
            stream.spawn(port=self.grpc_port)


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
        await bus.close()
        raise
    sink = RerunSink(stream, Keys(settings.robot_id))
    try:
        static = _static_map(settings)
        if static is not None:
            sink.log_static_map(static)
        sink.attach(bus)
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(stop.wait(), duration_s)
        await _drain(bus)
    finally:
        await bus.close()
        sink.close()
    return sink


async def _drain(bus, timeout_s: float = 2.0) -> None:
    """Let what already arrived reach the recording before the subscriptions stop."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    await asyncio.sleep(0.05)
    while loop.time() < deadline and not all(s.idle for s in bus.subscriptions):
        await asyncio.sleep(0.02)
