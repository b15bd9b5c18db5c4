"""The benchmarks' figures, drawn from their JSON: ``ablation.png`` and ``latency.png``.

``navpatch bench ablation`` writes ``ablation.png`` beside ``ablation.json``: one panel per rate
the paper reports (SR strict, FCR per event, MCR, PUR), each configuration's bar beside the
paper's, our bars labelled with the counts they come from (``29/50``) and every configuration
with its trial counts, ours and the paper's. ``navpatch bench latency`` writes ``latency.png``
beside ``latency.json``: a histogram of the detection-to-commit samples per transport, with the
median and p99. Both read only the JSON, so ``navpatch bench plot FILE.json`` redraws them from a
committed result without running a trial again.

matplotlib comes from the optional ``view`` extra and is imported inside the drawing functions:
nothing else in the pipeline imports it, and a benchmark run without the extra still writes its
JSON (``optional`` logs one line instead of the figure). The Agg canvas is attached to each
figure by hand, without pyplot: headless, and no global figure state between calls.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from pathlib import Path
from textwrap import wrap
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from matplotlib.figure import Figure

log = logging.getLogger("navpatch.plots")

DPI = 100
ABLATION_SIZE_IN = (12.0, 8.0)  # 1200 x 800 px at DPI
LATENCY_SIZE_IN = (10.0, 8.0)  # 1000 x 800 px
LATENCY_BINS = 40
SAMPLES_KEY = "detection_to_commit_samples_ms"  # latency.json: raw samples per transport
OURS, PAPER = "#3b6ea8", "#c8873a"

# The paper's four rates, each with the counts it is the ratio of (as sim.paper.RATE_COUNTS;
# a unit test holds the two equal: this module sits below the simulator and cannot import it)
METRICS: tuple[tuple[str, str, str, str], ...] = (
    ("sr", "SR strict (success rate)", "success", "trials"),
    ("fcr", "FCR per event (false commit rate)", "false_commits", "committed"),
    ("mcr", "MCR (missed object rate)", "missed", "visible"),
    ("pur", "PUR (patch update rate)", "changed", "routed"),
)


def _figure(size_in: tuple[float, float]) -> Figure:
    """An empty figure on an Agg canvas (headless; no pyplot, so nothing to close)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size_in, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as a PNG of exactly its size in pixels (figure inches x ``DPI``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=DPI)
    return path


def _trial_label(name: str, ours: dict[str, Any], paper: dict[str, Any] | None) -> str:
    theirs = f"paper {paper['trials']}" if paper and "trials" in paper else "paper -"
    return f"{name}\n{ours.get('trials', '?')} trials\n({theirs})"


def ablation_figure(report: dict[str, Any]) -> Figure:
    """Per metric, each configuration's rate beside the paper's (none drawn where the paper
    has no value), our bars labelled numerator/denominator, ticks with the trial counts."""
    configs: dict[str, dict[str, Any]] = report["configs"]
    paper_configs: dict[str, dict[str, Any]] = report.get("paper", {}).get("configs", {})
    names = list(configs)
    fig = _figure(ABLATION_SIZE_IN)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    width = 0.4
    for ax, (key, title, num, den) in zip(axes, METRICS, strict=True):
        xs = range(len(names))
        ours = [configs[n].get(key) or 0.0 for n in names]
        bars = ax.bar([x - width / 2 for x in xs], ours, width, color=OURS, label="ours (sim)")
        counts = [configs[n].get("counts", {}) for n in names]
        ax.bar_label(bars, [f"{c.get(num, '?')}/{c.get(den, '?')}" for c in counts], fontsize=6.5)
        with_paper = [(x, n) for x, n in enumerate(names) if key in paper_configs.get(n, {})]
        if with_paper:
            theirs = [paper_configs[n][key] for _, n in with_paper]
            pbars = ax.bar(
                [x + width / 2 for x, _ in with_paper], theirs, width, color=PAPER, label="paper"
            )
            ax.bar_label(pbars, [f"{100 * v:.0f}%" for v in theirs], fontsize=6.5)
        ax.set_title(title, fontsize=10)
        ax.set_ylim(0, 1.12)
        ax.yaxis.set_major_formatter(lambda v, _: f"{100 * v:.0f}%")
        ax.set_xticks(list(xs), [_trial_label(n, configs[n], paper_configs.get(n)) for n in names])
        ax.tick_params(axis="x", labelsize=7, labelbottom=True)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    command = report.get("provenance", {}).get("command", "")
    title = "\n".join(["NavPatch ablation, simulation beside the paper", *wrap(command, 150)])
    fig.suptitle(title, fontsize=10)
    return fig


def latency_figure(latency: dict[str, Any]) -> Figure:
    """One histogram panel per transport of the raw detection-to-commit samples (shared x
    axis), with the median and p99 marked and the sample count in the title."""
    import numpy as np

    samples: dict[str, list[float]] = latency[SAMPLES_KEY]
    fig = _figure(LATENCY_SIZE_IN)
    axes = np.atleast_1d(fig.subplots(len(samples), 1, sharex=True))
    top = max((max(v) for v in samples.values() if v), default=1.0)
    edges = np.linspace(0.0, top * 1.02, LATENCY_BINS + 1)
    for ax, (transport, ms) in zip(axes, samples.items(), strict=True):
        a = np.asarray(ms, dtype=np.float64)
        ax.hist(a, bins=edges, color=OURS)
        if len(a):
            for q, style in ((50, "-"), (99, "--")):
                v = float(np.percentile(a, q))
                ax.axvline(v, color=PAPER, linestyle=style, label=f"p{q} {v:.1f} ms")
            ax.legend(loc="upper right", fontsize=8)
        ax.set_title(f"{transport}: {len(a)} samples", fontsize=10)
        ax.set_ylabel("samples")
    axes[-1].set_xlabel("detection to commit, ms")
    fig.suptitle("navpatch bench latency: detection-to-commit", fontsize=11)
    return fig


def ablation_png(json_path: Path, png_path: Path | None = None) -> Path:
    """Draw ``ablation.json`` into ``png_path`` (default: ``ablation.png`` beside it)."""
    report = json.loads(Path(json_path).read_text())
    return save_png(ablation_figure(report), png_path or Path(json_path).with_suffix(".png"))


def latency_png(json_path: Path, png_path: Path | None = None) -> Path:
    """Draw ``latency.json``'s raw samples into ``png_path`` (default: ``latency.png``)."""
    latency = json.loads(Path(json_path).read_text())
    return save_png(latency_figure(latency), png_path or Path(json_path).with_suffix(".png"))


def plot_json(json_path: Path, png_path: Path | None = None) -> Path:
    """The figure of a benchmark's JSON, picked by its content: an ablation report (its
    ``configs``) or a latency result (its raw samples)."""
    data = json.loads(Path(json_path).read_text())
    if isinstance(data, dict) and isinstance(data.get("configs"), dict):
        return ablation_png(json_path, png_path)
    if isinstance(data, dict) and isinstance(data.get(SAMPLES_KEY), dict):
        return latency_png(json_path, png_path)
    raise ValueError(
        f"{json_path}: neither an ablation report ('configs') nor a latency result "
        f"({SAMPLES_KEY!r})"
    )


def optional(plot: Callable[..., Path], *args: Any) -> Path | None:
    """``plot(*args)``, or one warning line and ``None`` where matplotlib (the ``view`` extra)
    is not installed: a benchmark's JSON is its result, the figure a view of it."""
    try:
        return plot(*args)
    except ModuleNotFoundError as exc:
        if exc.name is None or exc.name.split(".")[0] != "matplotlib":
            raise
        log.warning("no figure: matplotlib is not installed (pip install 'navpatch[view]')")
        return None
