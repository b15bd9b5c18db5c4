"""Running one service as its own process: settings, logging, uvloop, allocator, Zenoh, shutdown.

``python -m navpatch.services.<name>`` (``main_from_argv``) and ``navpatch run <name>`` both end
here: a service starts from the runtime, never from the CLI (typer, rich, the simulator's
commands). The effective
configuration is logged at start; SIGINT and SIGTERM stop the node, and the Zenoh session is
closed on every exit path (an unclosed session hangs the interpreter). The lifecycle rules of
``navpatch.lifecycle`` apply here: a launched service dies with its launcher, a service whose
router is gone for ``service.router_lost_exit_s`` exits with status 1, and a worker id already
live refuses to start (one line on stderr, status 1).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys

from navpatch.lifecycle import ServiceRefused, bind_to_launcher, refuse_duplicate, watch_router
from navpatch.nodes import build_node
from navpatch.settings import NavPatchSettings, effective_config, load_settings
from navpatch.shared.keys import Keys
from navpatch.shared.memory import retain_freed_memory
from navpatch.shared.zenoh_bus import ZenohBus

log = logging.getLogger("navpatch")


LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
"""The one log line format of the services and of every command."""


def setup_logging(level: str = "INFO") -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO), format=LOG_FORMAT)


def install_uvloop() -> bool:
    """Use uvloop's event loop when it is installed (it is a declared dependency on Linux)."""
    try:
        import uvloop
    except ImportError:
        return False
    asyncio.set_event_loop_policy(uvloop.EventLoopPolicy())
    return True


async def serve(name: str, settings: NavPatchSettings, worker: str = "0") -> int:
    """Run service ``name`` on a Zenoh bus until SIGINT/SIGTERM (0) or its router is gone (1)."""
    bus = ZenohBus(settings.zenoh)
    watch = None
    try:
        key = Keys(settings.robot_id).liveliness(name, worker)
        refuse_duplicate(bus.session, key, f"{name}[{worker}] of {settings.robot_id}")
        node = build_node(name, bus, settings, worker)
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError):
                loop.add_signal_handler(sig, node.stop)
        lost = []
        lost_s = settings.service.router_lost_exit_s
        if lost_s > 0 and settings.zenoh.mode != "router" and settings.zenoh.connect:

            def on_lost() -> None:
                log.error(
                    "%s[%s]: no router for %g s at %s; exiting",
                    name,
                    worker,
                    lost_s,
                    settings.zenoh.connect,
                )
                lost.append(True)
                node.stop()

            has_router = lambda: bool(bus.session.info.routers_zid())  # noqa: E731
            watch = loop.create_task(watch_router(has_router, lost_s, on_lost))
        log.info("%s[%s] up on %s", name, worker, settings.zenoh.connect or settings.zenoh.listen)
        await node.run()
        return 1 if lost else 0
    finally:
        if watch is not None:
            watch.cancel()
        await bus.close()
        log.info("%s[%s] stopped", name, worker)


def main(name: str, config: str | None = None, worker: str = "0") -> None:
    """A service's process: bound to its launcher first, then settings, logging, the node."""
    bind_to_launcher()
    settings = load_settings(config)
    setup_logging(settings.service.log_level)
    log.info("effective configuration of %s:\n%s", name, effective_config(settings))
    install_uvloop()
    retain_freed_memory()
    try:
        code = asyncio.run(serve(name, settings, worker))
    except ServiceRefused as exc:
        sys.stderr.write(f"error: {exc}\n")
        sys.exit(1)
    if code:
        sys.exit(code)


def main_from_argv(name: str, argv: list[str] | None = None) -> None:
    """Entry of ``python -m navpatch.services.<name>`` (``--config FILE``, ``--worker ID``)."""
    parser = argparse.ArgumentParser(prog=f"python -m navpatch.services.{name}")
    parser.add_argument("--config", "-c", default=None, help="YAML configuration file")
    parser.add_argument("--worker", default="0", help="worker id (several workers of a service)")
    args = parser.parse_args(argv)
    main(name, args.config, args.worker)
