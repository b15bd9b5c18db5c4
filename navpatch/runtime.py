"""Running one service as its own process: settings, logging, uvloop, Zenoh, clean shutdown.

``python -m navpatch.services.<name>`` and ``navpatch run <name>`` both end here. The effective
configuration is logged at start; SIGINT and SIGTERM stop the node, and the Zenoh session is
closed on every exit path (an unclosed session hangs the interpreter).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal

from navpatch.nodes import build_node
from navpatch.settings import NavPatchSettings, effective_config, load_settings
from navpatch.shared.zenoh_bus import ZenohBus

log = logging.getLogger("navpatch")


def setup_logging(level: str = "INFO") -> None:
    logging.basicConfig(
        level=getattr(logging, level.upper(), logging.INFO),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )


def install_uvloop() -> bool:
    """Use uvloop's event loop when it is installed (it is a declared dependency on Linux)."""
    try:
        import uvloop
    except ImportError:
        return False
    asyncio.set_event_loop_policy(uvloop.EventLoopPolicy())
    return True


async def serve(name: str, settings: NavPatchSettings, worker: str = "0") -> None:
    """Run service ``name`` on a Zenoh bus until SIGINT/SIGTERM."""
    bus = ZenohBus(settings.zenoh)
    try:
        node = build_node(name, bus, settings, worker)
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError):
                loop.add_signal_handler(sig, node.stop)
        log.info("%s[%s] up on %s", name, worker, settings.zenoh.connect or settings.zenoh.listen)
        await node.run()
    finally:
        await bus.close()
        log.info("%s[%s] stopped", name, worker)


def main(name: str, config: str | None = None, worker: str = "0") -> None:
    settings = load_settings(config)
    setup_logging(settings.service.log_level)
    log.info("effective configuration of %s:\n%s", name, effective_config(settings))
    install_uvloop()
    asyncio.run(serve(name, settings, worker))
