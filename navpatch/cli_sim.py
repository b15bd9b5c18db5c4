"""The simulation's commands: ``navpatch bench ablation``, ``bench calibrate``, ``sim demo``.

They live apart from ``navpatch.cli`` (which registers them) so that the service commands stay
small; everything of ``navpatch.sim`` is imported inside the commands, on demand.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from navpatch.errors import check_out_dir
from navpatch.options import Transport, plain
from navpatch.runtime import setup_logging
from navpatch.sim import BENCH_TIMEOUT_S
from navpatch.view.cli import check_rerun_file

bench_app = typer.Typer()
sim_app = typer.Typer(no_args_is_help=True, help="The closed-loop MuJoCo simulation.")
console = Console(stderr=True, soft_wrap=True)


def register(app: typer.Typer, bench: typer.Typer, out_console: Console) -> None:
    """Add these commands to ``bench`` and a ``sim`` group to ``app``."""
    global console
    console = out_console
    for info in bench_app.registered_commands:
        bench.registered_commands.append(info)
    app.add_typer(sim_app, name="sim")


def _split(text: str | None) -> list[str] | None:
    return [s.strip() for s in text.split(",") if s.strip()] if text else None


def _rates_table(title: str, rows: dict[str, dict]) -> Table:
    table = Table(title=title)
    cols = ("configuration", "trials", "SR strict", "SR phys.", "FCR/event", "FCR/patch")
    for col in (*cols, "MCR", "PUR"):
        table.add_column(col, justify="left" if col == "configuration" else "right")
    keys = ("sr", "sr_physical", "fcr", "fcr_patch", "mcr", "pur")
    for name, r in rows.items():
        rates = ["-" if r.get(k) is None else f"{100 * r[k]:.1f} %" for k in keys]
        table.add_row(name, str(r.get("trials", "")), *rates)
    return table


@bench_app.command("ablation")
def bench_ablation(
    out: Annotated[Path, typer.Option("--out", help="output folder")],
    trials: Annotated[int, typer.Option(min=1, help="trials per layout and configuration")] = 10,
    layouts: Annotated[
        str | None, typer.Option(help="comma-separated layout names, stems or files (default: all)")
    ] = None,
    layouts_dir: Annotated[
        Path | None,
        typer.Option(help="read layouts from this folder instead of the shipped one"),
    ] = None,
    seed: Annotated[
        int | None, typer.Option(help="evaluation seed base (default: the error models' file)")
    ] = None,
    configs: Annotated[
        str | None, typer.Option(help="comma-separated configurations (default: all six)")
    ] = None,
    timeout_s: Annotated[
        float, typer.Option(help="per-trial timeout, sim seconds")
    ] = BENCH_TIMEOUT_S,
    wall_limit_s: Annotated[
        float | None, typer.Option(help="per-trial wall-clock limit, seconds (default: none)")
    ] = None,
    workers: Annotated[int | None, typer.Option(help="worker processes (default: CPUs)")] = None,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """The paper's ablation in simulation; writes ablation.json, .md and .png to --out."""
    from navpatch.sim.ablation import run_ablation
    from navpatch.sim.trial import CONFIGURATIONS

    check_out_dir(out)
    setup_logging("WARNING")
    try:
        report = run_ablation(
            out,
            trials,
            layouts=_split(layouts),
            layouts_dir=layouts_dir,
            configurations=_split(configs) or CONFIGURATIONS,
            seed=seed,
            timeout_s=timeout_s,
            workers=workers,
            wall_limit_s=wall_limit_s,
            progress=progress,
        )
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from exc
    title = f"ablation ({report['ablation']['wall_time_s']:.0f} s)"
    table = _rates_table(title, report["configs"])
    console.print(table)
    names = [n for n in ("ablation.json", "ablation.md", "ablation.png") if (out / n).exists()]
    console.print(f"wrote {', '.join(names)} in {out}")


@bench_app.command("calibrate")
def bench_calibrate(
    out: Annotated[Path, typer.Option("--out", help="output folder")],
    trials: Annotated[int, typer.Option(min=1, help="trials per layout and grid point")] = 2,
    layouts: Annotated[
        str | None, typer.Option(help="comma-separated layout names (default: all)")
    ] = None,
    timeout_s: Annotated[
        float, typer.Option(help="per-trial timeout, sim seconds")
    ] = BENCH_TIMEOUT_S,
    workers: Annotated[int | None, typer.Option(help="worker processes (default: CPUs)")] = None,
    write: Annotated[
        bool, typer.Option(help="write the chosen point into sim/error_models.yaml")
    ] = False,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """Calibrate the error models by their file's protocol; writes calibration.json."""
    from navpatch.sim.calibration import run_calibration, write_calibration

    check_out_dir(out)
    setup_logging("WARNING")
    try:
        report = run_calibration(
            out,
            trials,
            layouts=_split(layouts),
            timeout_s=timeout_s,
            workers=workers,
            progress=progress,
        )
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from exc
    rows = {
        ", ".join(f"{k.rsplit('.', 1)[-1]}={v:g}" for k, v in r["point"].items()): r["rates"]
        | {"trials": r["counts"]["trials"]}
        for r in report["points"]
    }
    console.print(_rates_table(f"calibration ({report['wall_time_s']:.0f} s)", rows))
    chosen = report["chosen"]
    console.print(
        f"chosen {chosen['point']} (score {chosen['score_pp']:.1f} pp, within acceptance: "
        f"{report['within_acceptance']}); wrote {out / 'calibration.json'}"
    )
    if write:
        write_calibration(report)
        console.print("wrote the chosen values into sim/error_models.yaml")


@sim_app.command("demo")
def sim_demo(
    out: Annotated[Path, typer.Option("--out", help="output folder")],
    layout: Annotated[str, typer.Option(help="layout name, stem or file")] = "mixed_a",
    transport: Annotated[
        Transport, typer.Option(help="zenoh (processes) or inproc")
    ] = Transport.ZENOH,
    seed: Annotated[int, typer.Option(help="trial seed")] = 0,
    timeout_s: Annotated[float, typer.Option(help="trial timeout, sim seconds")] = 90.0,
    rerun: Annotated[
        Path | None, typer.Option(help="also record the Rerun view into FILE.rrd (view extra)")
    ] = None,
) -> None:
    """One closed-loop trial with a progress display; writes report.json and map.png."""
    from navpatch.lifecycle import StartCancelled, sigint_event
    from navpatch.sim.demo import run_demo
    from navpatch.sim.failure_chain import describe
    from navpatch.sim.layout import load_layout

    transport = plain(transport)
    if timeout_s <= 0:
        raise typer.BadParameter(
            f"{timeout_s:g} s: a trial needs a positive timeout", None, None, "--timeout-s"
        )
    check_out_dir(out)  # refused at the start: nothing written
    check_rerun_file(rerun)
    load_layout(layout)  # a layout error names the file and the object
    setup_logging("WARNING")
    stop = sigint_event()  # Ctrl-C ends the trial cleanly; a second one aborts
    console.print(f"running {layout} over {transport}; Ctrl-C stops and writes what was measured")
    try:
        report = run_demo(out, layout, transport, seed, timeout_s, console, stop, rerun)
    except StartCancelled:  # Ctrl-C before the first step: the services are stopped again
        console.print("interrupted while the services started: nothing measured, no report")
        raise typer.Exit(130) from None
    table = Table(title=f"{report['layout']} over {transport} ({report['wall_time_s']:.0f} s)")
    table.add_column("outcome")
    table.add_column("value", justify="right")
    rates, rate_keys = report["rates"], ("sr", "sr_physical", "fcr", "fcr_patch", "mcr", "pur")
    rows = {
        "success": report["success"],
        "failure": report["failure"] or "-",
        "failure (physical)": report["failure_physical"] or "-",
        "start hold": f"{report['start_hold_s']:.1f} s",
        "sim time": f"{report['sim_time_s']:.1f} s",
        **{
            k.upper().replace("_PHYSICAL", " physical").replace("_PATCH", " per patch"): "-"
            if rates.get(k) is None
            else f"{100 * rates[k]:.1f} %"
            for k in rate_keys
        },
        "patch events": len(report["events"]),
    }
    for key, value in rows.items():
        table.add_row(key, str(value))
    console.print(table)
    for line in describe(report.get("failure_chain")):  # why it failed, in patches and objects
        console.print(line, markup=False)
    drawn = f" and {out / 'map.png'}" if (out / "map.png").exists() else ""
    console.print(f"wrote {out / 'report.json'}{drawn}")
    if rerun is not None:
        console.print(f"wrote {rerun} (the Rerun view: rerun {rerun})")
    if report["interrupted"]:
        console.print("interrupted: report.json holds what was measured until Ctrl-C")
        raise typer.Exit(130)
