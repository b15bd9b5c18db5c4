"""The pipeline's benchmarks: ``navpatch bench latency``, ``bench grounding``, ``bench plot``,
``bench grounding-fanout``.

They live apart from ``navpatch.cli`` (which registers them) so that the service commands stay
small; the benchmark modules are imported inside the commands, on demand.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from navpatch.runtime import setup_logging

bench_app = typer.Typer()
console = Console(stderr=True, soft_wrap=True)


def register(bench: typer.Typer, out_console: Console) -> None:
    """Add these commands to ``bench``."""
    global console
    console = out_console
    for info in bench_app.registered_commands:
        bench.registered_commands.append(info)


@bench_app.command("latency")
def bench_latency(
    out: Annotated[Path, typer.Option("--out", help="output folder")],
    trials: Annotated[int, typer.Option(help="commits measured per transport")] = 200,
) -> None:
    """Detection-to-commit latency (Zenoh and in-process), stage compute, fusion time."""
    from navpatch.bench import run_latency_bench
    from navpatch.errors import check_out_dir

    check_out_dir(out)  # refused at the start: nothing written

    setup_logging("WARNING")
    result = run_latency_bench(out, trials=trials)
    console.print_json(json.dumps(result))
    steps = result["detection_to_commit_steps_ms"]
    parts = ", ".join(
        f"{k} {v['median']:.2f}" for k, v in steps.items() if isinstance(v, dict) and "median" in v
    )
    console.print(f"detection to commit, traced peer run, step medians (ms): {parts}")
    targets, quiet = result["targets"], result["targets"]["machine"]
    for path, t in targets["figures"].items():
        mark = "met" if t["met"] else "NOT met"
        console.print(f"{path}: {t['value']:.2f} (target <= {t['at_most']:g} {t['unit']}) {mark}")
    console.print(
        f"machine: bare 2 kB hop {quiet['bare_hop_2kB_ms']:.3f} ms (protocol <= "
        f"{quiet['protocol_ms']:g}, the issue's quiet machine {quiet['issue_quiet_ms']:g})"
    )


@bench_app.command("grounding")
def bench_grounding(
    out: Annotated[Path, typer.Option("--out", help="output folder")],
    model_dir: Annotated[
        Path | None,
        typer.Option(help="folder holding grounding-dino-tiny/ and sam2.1-hiera-tiny/"),
    ] = None,
    random_weights: Annotated[
        bool, typer.Option(help="the real architectures at random weights (no download)")
    ] = False,
    tiny: Annotated[bool, typer.Option(help="random tiny models (smoke test, no weights)")] = False,
    device: Annotated[str, typer.Option(help="auto, cpu, cuda or cuda:N")] = "auto",
    phrases: Annotated[str, typer.Option(help="phrase counts, comma-separated (1 to 8)")] = "1,4,8",
    frames: Annotated[int, typer.Option(min=1, help="frames measured per phrase count")] = 50,
    width: Annotated[int, typer.Option(min=32, help="image width, px")] = 640,
    height: Annotated[int, typer.Option(min=32, help="image height, px")] = 480,
    max_boxes: Annotated[
        int | None,
        typer.Option(min=1, help="boxes per frame at most (default: 32; random: phrase count)"),
    ] = None,
    detector_dtype: Annotated[str, typer.Option(help="float32, float16, bfloat16")] = "float32",
    segmenter_dtype: Annotated[str, typer.Option(help="auto, float32, float16, bfloat16")] = "auto",
    sweep: Annotated[
        str,
        typer.Option(help="speed-lever configurations to time too: levers (all) or names"),
    ] = "",
) -> None:
    """GroundingDINO + SAM 2.1 per-frame latency for 1, 4, 8 phrases; writes grounding.json."""
    from navpatch.bench_grounding import run_grounding_bench, summary
    from navpatch.errors import check_out_dir

    check_out_dir(out)  # refused at the start: nothing written

    if sum((model_dir is not None, random_weights, tiny)) != 1:
        raise typer.BadParameter(
            "give one of: --model-dir DIR (downloaded weights), --random-weights, --tiny"
        )
    try:
        counts = [int(n) for n in phrases.split(",") if n.strip()]
    except ValueError:
        raise typer.BadParameter(f"--phrases {phrases!r}: expected numbers like 1,4,8") from None
    setup_logging("WARNING")
    try:
        result = run_grounding_bench(
            out,
            model_dir=model_dir,
            device=device,
            frames=frames,
            phrase_counts=counts,
            tiny=tiny,
            random_weights=random_weights,
            width=width,
            height=height,
            max_boxes=max_boxes,
            detector_dtype=detector_dtype,
            segmenter_dtype=segmenter_dtype,
            sweep=sweep,
        )
    except (FileNotFoundError, ValueError) as exc:
        raise typer.BadParameter(str(exc)) from exc
    for line in summary(result):
        console.print(line)
    console.print(f"wrote {out / 'grounding.json'}")


@bench_app.command("grounding-fanout")
def bench_grounding_fanout(
    out: Annotated[Path, typer.Option("--out", help="output folder")],
    workers: Annotated[str, typer.Option(help="worker counts, comma-separated")] = "1,2,3",
    modes: Annotated[
        str, typer.Option(help="peer, client, client-tcp (no shared memory), edge-tcp (2 routers)")
    ] = "peer,client,client-tcp,edge-tcp",
    frames: Annotated[int, typer.Option(min=1, help="RGB frames sent per run")] = 60,
    rate_hz: Annotated[float, typer.Option(min=0.1, help="camera rate, Hz")] = 6.0,
    width: Annotated[int, typer.Option(min=8, help="image width, px")] = 640,
    height: Annotated[int, typer.Option(min=8, help="image height, px")] = 480,
) -> None:
    """RGB bytes per second each grounding worker receives over Zenoh; writes fanout.json."""
    from navpatch.bench_fanout import MODES, run_fanout_bench, summary
    from navpatch.errors import check_out_dir

    check_out_dir(out)  # refused at the start: nothing written
    try:
        counts = tuple(int(n) for n in workers.split(",") if n.strip())
    except ValueError:
        raise typer.BadParameter(f"--workers {workers!r}: expected numbers like 1,2,3") from None
    chosen = tuple(m.strip() for m in modes.split(",") if m.strip())
    if not counts or min(counts) < 1 or not chosen or set(chosen) - set(MODES):
        raise typer.BadParameter(f"--workers: counts >= 1; --modes: of {', '.join(MODES)}")
    setup_logging("WARNING")
    result = run_fanout_bench(
        out,
        workers=counts,
        modes=chosen,
        frames=frames,
        rate_hz=rate_hz,
        width=width,
        height=height,
    )
    for line in summary(result):
        console.print(line)
    console.print(f"wrote {out / 'fanout.json'}")


@bench_app.command("plot")
def bench_plot(
    json_file: Annotated[
        Path, typer.Argument(help="ablation.json or latency.json", exists=True, dir_okay=False)
    ],
    out: Annotated[
        Path | None, typer.Option("--out", help="PNG to write (default: beside the JSON)")
    ] = None,
) -> None:
    """Redraw a benchmark's figure from its JSON (ablation.png, latency.png): the view extra."""
    from navpatch.errors import UserError
    from navpatch.plots import plot_json

    try:
        path = plot_json(json_file, out)
    except ModuleNotFoundError as exc:
        if exc.name is None or exc.name.split(".")[0] != "matplotlib":
            raise
        raise UserError("matplotlib is not installed: pip install 'navpatch[view]'") from exc
    except ValueError as exc:  # not a benchmark's JSON, or no JSON at all
        raise typer.BadParameter(str(exc)) from exc
    console.print(f"wrote {path}")
