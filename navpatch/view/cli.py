"""``navpatch view``: the running pipeline, live in Rerun (native viewer, web viewer or .rrd).

Registered on the main app by ``navpatch.cli``; rerun is imported only when the command runs,
so that ``navpatch --help`` and every other command work without the ``view`` extra.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from navpatch.errors import UserError, check_out_file
from navpatch.options import ConfigOpt, ConnectOpt, DurationOpt, WaitOpt, joining_settings

console = Console(stderr=True, soft_wrap=True)
EXTRA_HINT = "install the view extra: pip install -e '.[view]' (rerun-sdk)"


def register(app: typer.Typer, out_console: Console) -> None:
    """Add ``view`` to ``app``."""
    global console
    console = out_console
    app.command("view")(view)


def _require_rerun(what: str = "navpatch view") -> None:
    try:
        import rerun  # noqa: F401
    except ImportError:
        raise UserError(f"{what} needs rerun-sdk; {EXTRA_HINT}") from None


def has_display() -> bool:
    """Whether a native window can open here (on Linux: an X11 or Wayland display is set)."""
    if not sys.platform.startswith("linux"):
        return True
    return any(os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"))


def check_rerun_file(path: Path | None, option: str = "--rerun") -> None:
    """Refuse, before anything runs, an .rrd option that is not a new .rrd file in a folder
    that can be written, or that cannot be honoured because rerun-sdk is missing."""
    if path is None:
        return
    if path.suffix != ".rrd":
        raise typer.BadParameter("must name a .rrd file", param_hint=option)
    if path.exists():
        raise typer.BadParameter(f"{path} exists already", param_hint=option)
    check_out_file(path, option)
    _require_rerun(option)


def view(
    config: ConfigOpt = None,
    connect: ConnectOpt = None,
    robot: Annotated[
        str | None, typer.Option(help="robot id to view (default: the config's robot_id)")
    ] = None,
    web: Annotated[
        bool, typer.Option("--web", help="serve the web viewer on localhost instead")
    ] = False,
    save: Annotated[
        Path | None, typer.Option("--save", help="record into FILE.rrd, no viewer")
    ] = None,
    web_port: Annotated[int, typer.Option(help="--web: the web viewer's port")] = 9090,
    grpc_port: Annotated[int, typer.Option(help="the viewer's or --web's gRPC port")] = 9876,
    duration: DurationOpt = None,
    wait_s: WaitOpt = 0.0,
) -> None:
    """Join a running pipeline over Zenoh and stream it to Rerun: the costmap and its patches,
    the robot, the camera and detections, patch events and service health. Stops on Ctrl-C,
    SIGTERM or after --duration."""
    import asyncio

    from navpatch.runtime import setup_logging

    if save is not None and web:
        raise typer.BadParameter(
            "records without a viewer; give --save or --web", param_hint="--save"
        )
    check_rerun_file(save, "--save")
    _require_rerun()
    if save is None and not web and not has_display():
        raise UserError("no display for the native viewer; use --web (a browser) or --save F.rrd")
    from navpatch.view.zenoh_view import Target, view_over_zenoh

    setup_logging("WARNING")
    settings = joining_settings(config, connect, robot)
    if save is not None:
        save.parent.mkdir(parents=True, exist_ok=True)
    target = Target(save=save, web=web, web_port=web_port, grpc_port=grpc_port)

    async def go():
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        where = ", ".join(settings.zenoh.connect) or "the Zenoh network"
        into = save or ("the web viewer" if web else "the Rerun viewer")
        console.print(f"viewing {settings.robot_id} from {where} in {into}; Ctrl-C stops")

        def on_url(url: str) -> None:
            console.print(f"web viewer: {url}", markup=False, highlight=False)

        return await view_over_zenoh(settings, target, stop, duration, wait_s, on_url)

    sink = asyncio.run(go())  # a router not there: the CLI's handler says so in one line
    if not sink.messages:  # as `record`: an empty recording is a failure, and leaves no file
        if save is not None:
            save.unlink(missing_ok=True)
        hint = "is the pipeline running, with this robot_id?"
        where = save if save is not None else ", ".join(settings.zenoh.connect)
        raise UserError(f"no message arrived, nothing shown; {hint}", where)
    skipped = sink.stats.get("rejected", 0)
    console.print(f"{sink.messages} messages shown, {skipped} payloads skipped")
    if save is not None:
        console.print(f"wrote {save}")
