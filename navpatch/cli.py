"""The ``navpatch`` command line: run a service, bring the graph up, replay, benchmark.

Over 300 lines because typer declares each option inline: ``up`` and ``replay`` are the bulk.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from navpatch.cli_errors import DEBUG_HELP, App, global_options
from navpatch.errors import UserError, check_out_dir, check_out_file, check_port_free
from navpatch.nodes import SERVICES
from navpatch.options import (
    ConfigOpt,
    ConnectOpt,
    DurationOpt,
    Perception,
    Profile,
    Strategy,
    Transport,
    WaitOpt,
    joining_settings,
    plain,
)
from navpatch.progress import exit_summary
from navpatch.runtime import setup_logging
from navpatch.view.cli import check_rerun_file

HELP_NAMES = {"help_option_names": ["-h", "--help"]}  # -h too, on every command
app = App(
    no_args_is_help=True,
    add_completion=False,
    help=__doc__.split("\n\n", 1)[0],  # the summary line, not the length note
    pretty_exceptions_enable=False,
    context_settings=HELP_NAMES,
)
bench_app = typer.Typer(no_args_is_help=True, help="Benchmarks that write JSON results.")
app.add_typer(bench_app, name="bench")
console = Console(stderr=True, soft_wrap=True)


def show_version(value: bool) -> None:
    """``navpatch --version``: the installed package's version, then exit."""
    if value:
        from importlib.metadata import version

        sys.stdout.write(f"navpatch {version('navpatch')}\n")
        raise typer.Exit()


@app.callback()
def root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=show_version, is_eager=True, help="print the version"),
    ] = False,
    debug: Annotated[bool, typer.Option("--debug", help=DEBUG_HELP)] = False,
) -> None:
    """Options before the command: ``navpatch --debug replay ...``, ``navpatch --version``."""
    global_options(debug)  # --debug: tracebacks instead of one-line errors


@app.command()
def run(
    service: Annotated[str, typer.Argument(help=f"one of: {', '.join(SERVICES)}")],
    config: ConfigOpt = None,
    worker: Annotated[str, typer.Option(help="worker id")] = "0",
) -> None:
    """Run one service in this process (connects to Zenoh as configured)."""
    if service not in SERVICES:
        raise typer.BadParameter(f"unknown service {service!r}; known: {', '.join(SERVICES)}")
    from navpatch.runtime import main

    main(service, str(config) if config else None, worker)


@app.command()
def up(
    config: ConfigOpt = None,
    port: Annotated[int, typer.Option(help="router port on 127.0.0.1 (0: a free one)")] = 7447,
    services: Annotated[
        str | None, typer.Option(help="comma-separated services (default: the profile's)")
    ] = None,
    log_dir: Annotated[
        Path | None,
        typer.Option(help="each service's log (default: $XDG_STATE_HOME/navpatch/logs/up-TIME)"),
    ] = None,
    profile: Annotated[
        Profile,
        typer.Option(help="all; robot: bridge fusion patches geometry; edge: vlm grounding"),
    ] = Profile.ALL,
    router_config: Annotated[
        Path | None,
        typer.Option(help="router JSON5 of deploy/zenoh (access control, TLS link)", exists=True),
    ] = None,
    secrets_dir: Annotated[
        Path | None, typer.Option(help="passwords and dictionaries of deploy/make_secrets.sh")
    ] = None,
    certs_dir: Annotated[
        Path | None, typer.Option(help="certificates of deploy/make_certs.sh")
    ] = None,
    listen: Annotated[
        list[str] | None, typer.Option(help="router listen endpoint (repeat; replaces the file's)")
    ] = None,
    connect: Annotated[
        list[str] | None, typer.Option(help="router connect endpoint, e.g. tls/robot:7448")
    ] = None,
    workers: Annotated[
        list[str] | None, typer.Option(help="SERVICE=N workers, e.g. grounding=3 (repeat)")
    ] = None,
    perception: Annotated[
        Perception | None,
        typer.Option(
            help="scripted, or real: openai VLM + GroundingDINO/SAM 2.1 (default: config)"
        ),
    ] = None,
    model_dir: Annotated[
        Path | None, typer.Option(help="grounding models: grounding-dino-tiny/, sam2.1-hiera-tiny/")
    ] = None,
    strategy: Annotated[
        Strategy | None, typer.Option(help="patch-update strategy (default: config)")
    ] = None,
) -> None:
    """Start a router and the profile's services, each its own process; Ctrl-C stops them all."""
    from navpatch.launcher import PROFILES, Launcher, ServiceDied, StartCancelled
    from navpatch.lifecycle import default_log_dir
    from navpatch.perception_mode import check, perception_overrides, to_env
    from navpatch.settings import load_settings

    profile, perception, strategy = plain(profile), plain(perception), plain(strategy)
    setup_logging("INFO")
    names = [s.strip() for s in services.split(",") if s.strip()] if services else PROFILES[profile]
    counts = {}
    for item in workers or []:
        name, _, n = item.partition("=")
        if not n.isdigit() or int(n) < 1:
            raise typer.BadParameter(f"--workers {item!r}: expected SERVICE=N with N >= 1")
        counts[name] = int(n)
    try:  # the backends' settings, checked before anything starts
        overrides = perception_overrides(perception, model_dir)
        if strategy is not None:
            overrides["patches"] = {"strategy": strategy}
        check(load_settings(config, **overrides), names, model_dir is not None)
    except UserError:  # a file's mistake: its own line, status 1
        raise
    except ValueError as exc:  # the options do not fit together: a usage error
        raise typer.BadParameter(str(exc)) from exc
    if not listen and not router_config:  # the port, before anything starts
        check_port_free(port)
    stopping = threading.Event()  # Ctrl-C/SIGTERM: during start, cancel it; then, stop

    def on_signal(*_):
        stopping.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    log_dir = log_dir or default_log_dir()
    console.print(f"service logs: {log_dir}")
    launcher = Launcher(
        config_path=str(config) if config else None,
        services=names,
        port=port,
        log_dir=log_dir,
        workers=counts,
        router_config_path=str(router_config) if router_config else None,
        profile=profile,
        secrets_dir=secrets_dir,
        certs_dir=certs_dir,
        listen=listen or None,
        connect=connect or None,
        extra_env=to_env(overrides),
    )
    code = 0
    try:
        launcher.start()
        launcher.wait_ready(60, cancel=stopping)
        console.print(f"[green]up[/]: {', '.join(names)} on {launcher.endpoint}; Ctrl-C stops")
        while not stopping.is_set():
            for name in launcher.check():
                console.print(f"[red]service {name} died[/] (see {log_dir / (name + '.log')})")
            time.sleep(0.2)
    except ServiceDied as exc:  # a service died before the graph was ready: stop the rest
        console.print(f"error: {exc}", markup=False, highlight=False)
        code = 1
    except StartCancelled:
        console.print("interrupted during start; stopping the services")
        code = 130
    finally:
        codes = launcher.stop()
        console.print(exit_summary(codes))
    if code:
        raise typer.Exit(code)


@app.command()
def replay(
    out: Annotated[Path, typer.Option("--out", help="output folder")],
    bag: Annotated[
        Path | None,
        typer.Argument(help="rosbag2 folder, .mcap or .db3 recorded on a robot", exists=True),
    ] = None,
    synthetic: Annotated[bool, typer.Option("--synthetic", help="the synthetic scenario")] = False,
    config: ConfigOpt = None,
    transport: Annotated[
        Transport | None,
        typer.Option(help="zenoh (processes) or inproc; default zenoh, a bag inproc"),
    ] = None,
    strategy: Annotated[Strategy | None, typer.Option(help="patch-update strategy")] = None,
    realtime: Annotated[bool, typer.Option(help="a bag at its recorded pace")] = False,
    rate: Annotated[float, typer.Option(min=0.01, help="with --realtime: speed factor")] = 1.0,
    seed: int = 0,
    port: Annotated[
        int,
        typer.Option(help="--synthetic over zenoh: the router's port on 127.0.0.1 (0: a free one)"),
    ] = 0,
    rerun: Annotated[
        Path | None, typer.Option(help="also record the Rerun view into FILE.rrd (view extra)")
    ] = None,
) -> None:
    """Replay the synthetic scenario or a ROS 2 bag through the pipeline; writes costmap.png,
    events.json and summary.json."""
    if synthetic == (bag is not None):
        raise typer.BadParameter("give a BAG or --synthetic (not both)")
    transport, strategy = plain(transport), plain(strategy)
    check_out_dir(out)
    check_rerun_file(rerun)
    from navpatch import replay as rp

    setup_logging("WARNING")
    t0 = time.perf_counter()
    if synthetic:
        transport = transport or "zenoh"
        if transport == "zenoh" and port:
            console.print(f"router on tcp/127.0.0.1:{port} (navpatch record --connect ...)")
        try:
            summary, _ = rp.replay_synthetic(
                out,
                transport=transport,
                seed=seed,
                overrides={"patches": {"strategy": strategy}} if strategy else None,
                config=config,
                port=port,
                progress=True,
                rerun=rerun,
            )
        except UserError:  # the --config file's mistake: its own line, status 1
            raise
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from exc
    else:
        transport = transport or "inproc"
        overrides = {"patches": {"strategy": strategy}} if strategy else None
        from navpatch.services.bridge.ros.bag import bag_info

        try:  # a bag that does not read is refused before --out is made
            bag_info(bag)
        except Exception as exc:
            raise UserError(f"not a readable rosbag2 or MCAP ({exc})", bag) from None
        try:
            summary, _ = rp.replay_bag(
                bag,
                out,
                config=config,
                transport=transport,
                realtime=realtime,
                rate=rate,
                progress=True,
                overrides=overrides,
                rerun=rerun,
            )
        except UserError:
            raise
        except (ValueError, RuntimeError, OSError) as exc:  # a bag that does not read
            raise UserError(str(exc) or type(exc).__name__, bag) from exc
        info = summary["bag"]
        console.print(
            f"bag: {info['messages_read']} messages read, published {info['published']}, "
            f"rejected {info['rejected'] or 'none'}"
        )
    table = Table(title=f"replay ({transport}, {time.perf_counter() - t0:.1f} s)")
    table.add_column("event")
    table.add_column("count", justify="right")
    for key, n in summary["events_by_action"].items():
        table.add_row(key, str(n))
    console.print(table)
    console.print(f"wrote {out / 'costmap.png'} and {out / 'events.json'}")
    if rerun is not None:
        console.print(f"wrote {rerun} (the Rerun view: rerun {rerun})")


@app.command()
def record(
    out: Annotated[Path, typer.Option("--out", help="the MCAP file to write (FILE.mcap)")],
    config: ConfigOpt = None,
    duration: DurationOpt = None,
    connect: ConnectOpt = None,
    wait_s: WaitOpt = 0.0,
    wall_clock_base: Annotated[
        bool,
        typer.Option(help="stamps as wall time from the first message (not sensor time from 0)"),
    ] = False,
) -> None:
    """Record the pipeline's outputs from Zenoh as ROS 2 messages in MCAP (Foxglove, ros2 bag).
    Stops on Ctrl-C, SIGTERM or after --duration."""
    import asyncio

    from navpatch.record import record_over_zenoh

    if out.suffix != ".mcap":
        raise typer.BadParameter("--out must name a .mcap file")
    if out.exists():
        raise typer.BadParameter(f"{out} exists already")
    check_out_file(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    setup_logging("WARNING")
    settings = joining_settings(config, connect)

    async def go():
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        where = ", ".join(settings.zenoh.connect) or "the Zenoh network"
        robot = settings.robot_id
        console.print(f"recording {robot}'s outputs from {where} into {out}; Ctrl-C stops")
        return await record_over_zenoh(out, settings, duration, stop, wait_s, wall_clock_base)

    counts = asyncio.run(go())
    if not counts:  # an empty recording is a failure, and no file is left for it
        out.unlink(missing_ok=True)
        hint = "is the pipeline running, with this robot_id?"
        raise UserError(f"no message arrived from the router, nothing recorded; {hint}", out)
    got = ", ".join(f"{n} on {topic}" for topic, n in sorted(counts.items())) or "no messages"
    console.print(f"wrote {out}: {got}")


@app.command("config")
def show_config(config: ConfigOpt = None) -> None:
    """Print the effective configuration (defaults, file, environment)."""
    from navpatch.settings import effective_config, load_settings

    sys.stdout.write(effective_config(load_settings(config)) + "\n")


@app.command("config-doc")
def config_doc(
    out: Annotated[Path | None, typer.Option(help="file to write (default: stdout)")] = None,
) -> None:
    """Write the configuration reference (docs/configuration.md) from the settings models."""
    from navpatch.config_doc import write

    write(out)


from navpatch import cli_bench, cli_sim  # noqa: E402 - more commands, on the apps above
from navpatch.view import cli as cli_view  # noqa: E402

cli_bench.register(bench_app, console)
cli_sim.register(app, bench_app, console)
cli_view.register(app, console)


if __name__ == "__main__":
    app()
