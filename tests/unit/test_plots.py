"""``navpatch.plots`` on small hand-made results: the PNG is a valid PNG of the figure's size in
pixels, and the figure holds the panels, bars, labels and lines worked out by hand from the JSON.

matplotlib is imported at the top on purpose: without the ``view`` extra these tests fail (an
import error), they do not skip.
"""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path

import matplotlib  # noqa: F401 - the view extra must be installed: fail, do not skip
import pytest
from matplotlib.container import BarContainer
from typer.testing import CliRunner

from navpatch import plots
from navpatch.cli import app

REPO = Path(__file__).resolve().parents[2]

# three configurations; the paper has "a" and "b" (not "c"), and no PUR for "b"
ABLATION = {
    "configs": {
        name: {
            "sr": sr,
            "fcr": 0.25,
            "mcr": 0.5,
            "pur": 0.1,
            "trials": 4,
            "counts": {
                "trials": 4,
                "success": round(4 * sr),
                "false_commits": 1,
                "committed": 4,
                "missed": 3,
                "visible": 6,
                "changed": 2,
                "routed": 20,
            },
        }
        for name, sr in (("a", 0.75), ("b", 0.5), ("c", 0.0))
    },
    "paper": {
        "configs": {
            "a": {"trials": 50, "sr": 0.86, "fcr": 0.407, "mcr": 0.249, "pur": 0.069},
            "b": {"trials": 50, "sr": 0.7, "fcr": 0.684, "mcr": 0.224},
        }
    },
    "provenance": {"command": "navpatch bench ablation --trials 4"},
}
LATENCY = {
    plots.SAMPLES_KEY: {
        "inproc": [1.0, 2.0, 3.0, 4.0, 100.0],  # median 3
        "zenoh": [10.0, 20.0, 30.0],  # median 20
        "zenoh_via_router": [5.0] * 7,
    }
}


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR chunk, after checking the signature."""
    raw = path.read_bytes()
    assert raw[:8] == b"\x89PNG\r\n\x1a\n"
    assert raw[12:16] == b"IHDR"
    return struct.unpack(">II", raw[16:24])


def bar_heights(ax) -> list[list[float]]:
    return [[r.get_height() for r in c] for c in ax.containers if isinstance(c, BarContainer)]


def test_ablation_png_is_a_png_of_the_figure_size(tmp_path):
    src = tmp_path / "ablation.json"
    src.write_text(json.dumps(ABLATION))
    path = plots.ablation_png(src)
    assert path == tmp_path / "ablation.png"  # beside the JSON, by default
    assert png_size(path) == (1200, 800)  # 12 x 8 in at 100 dpi


def test_ablation_figure_one_panel_per_rate_ours_beside_the_papers():
    fig = plots.ablation_figure(ABLATION)
    axes = fig.get_axes()
    assert [ax.get_title() for ax in axes] == [
        "SR strict (success rate)",
        "FCR per event (false commit rate)",
        "MCR (missed object rate)",
        "PUR (patch update rate)",
    ]
    sr, fcr, mcr, pur = (bar_heights(ax) for ax in axes)
    assert sr == [[0.75, 0.5, 0.0], [0.86, 0.7]]  # ours for a, b, c; the paper's for a, b
    assert fcr == [[0.25] * 3, [0.407, 0.684]]
    assert mcr == [[0.5] * 3, [0.249, 0.224]]
    assert pur == [[0.1] * 3, [0.069]]  # the paper has no PUR for b
    # our bars beside the paper's: "a" at 0, "b" at 1, ours left and the paper's right
    ours, paper = (c for c in axes[0].containers if isinstance(c, BarContainer))
    assert [r.get_x() + r.get_width() / 2 for r in ours] == pytest.approx([-0.2, 0.8, 1.8])
    assert [r.get_x() + r.get_width() / 2 for r in paper] == pytest.approx([0.2, 1.2])


def test_ablation_figure_labels_counts_and_trials():
    fig = plots.ablation_figure(ABLATION)
    sr_axes, fcr_axes = fig.get_axes()[:2]
    labels = [t.get_text() for t in sr_axes.texts]
    assert labels == ["3/4", "2/4", "0/4", "86%", "70%"]  # counts on ours, rates on the paper's
    assert [t.get_text() for t in fcr_axes.texts][:3] == ["1/4"] * 3
    ticks = [t.get_text() for t in sr_axes.get_xticklabels()]
    assert ticks == ["a\n4 trials\n(paper 50)", "b\n4 trials\n(paper 50)", "c\n4 trials\n(paper -)"]
    assert "navpatch bench ablation --trials 4" in fig.get_suptitle()


def test_the_committed_results_draw(tmp_path):
    """Both committed reports (the paper's five configurations and the plus ablation) have the
    shape the figure reads: one bar of ours per configuration in every panel."""
    for src in ("docs/results/ablation.json", "docs/results/plus/ablation.json"):
        report = json.loads((REPO / src).read_text())
        fig = plots.ablation_figure(report)
        for ax in fig.get_axes():
            assert len(bar_heights(ax)[0]) == len(report["configs"])


def test_latency_png_one_histogram_per_transport(tmp_path):
    src = tmp_path / "latency.json"
    src.write_text(json.dumps(LATENCY))
    assert png_size(plots.latency_png(src)) == (1000, 800)
    fig = plots.latency_figure(LATENCY)
    axes = fig.get_axes()
    assert [ax.get_title() for ax in axes] == [
        "inproc: 5 samples",
        "zenoh: 3 samples",
        "zenoh_via_router: 7 samples",
    ]
    for ax, n in zip(axes, (5, 3, 7), strict=True):
        (bins,) = bar_heights(ax)
        assert len(bins) == plots.LATENCY_BINS and sum(bins) == n
    # the median line of each panel (the p99 line is dashed beside it)
    medians = [ax.get_lines()[0].get_xdata()[0] for ax in axes]
    assert medians == [3.0, 20.0, 5.0]
    assert axes[0].get_legend().get_texts()[0].get_text() == "p50 3.0 ms"
    # shared bins: 0 to the largest sample (100 ms) and 2 % more, 40 equal bins
    (first,) = (c for c in axes[1].containers if isinstance(c, BarContainer))
    assert first[0].get_width() == pytest.approx(102.0 / 40)


def test_bench_plot_redraws_from_json(tmp_path):
    (tmp_path / "ablation.json").write_text(json.dumps(ABLATION))
    (tmp_path / "latency.json").write_text(json.dumps(LATENCY))
    for name, size in (("ablation", (1200, 800)), ("latency", (1000, 800))):
        out = tmp_path / f"{name}_again.png"
        run = CliRunner().invoke(
            app, ["bench", "plot", str(tmp_path / f"{name}.json"), "--out", str(out)]
        )
        assert run.exit_code == 0, run.output
        assert png_size(out) == size
    (tmp_path / "other.json").write_text(json.dumps({"machine": {}}))
    run = CliRunner().invoke(app, ["bench", "plot", str(tmp_path / "other.json")])
    assert run.exit_code == 2 and "neither an ablation report" in run.output


def test_optional_is_a_line_without_matplotlib_and_raises_the_rest():
    def no_matplotlib():
        raise ModuleNotFoundError("No module named 'matplotlib'", name="matplotlib")

    def no_other():
        raise ModuleNotFoundError("No module named 'numpyy'", name="numpyy")

    assert plots.optional(no_matplotlib) is None
    with pytest.raises(ModuleNotFoundError):
        plots.optional(no_other)
    assert plots.optional(lambda p: p, Path("x.png")) == Path("x.png")


def test_metrics_are_the_papers_rates_and_counts():
    from navpatch.sim.paper import RATE_COUNTS, RATES

    assert [m[0] for m in plots.METRICS] == list(RATES)
    assert {m[0]: (m[2], m[3]) for m in plots.METRICS} == {r: RATE_COUNTS[r] for r in RATES}


def test_only_the_plots_module_imports_matplotlib():
    pattern = re.compile(r"^\s*(import|from)\s+matplotlib\b", re.MULTILINE)
    importers = [
        str(p.relative_to(REPO))
        for folder in ("navpatch", "services", "shared", "sim")
        for p in (REPO / folder).rglob("*.py")
        if pattern.search(p.read_text())
    ]
    assert importers == ["navpatch/plots.py"]
