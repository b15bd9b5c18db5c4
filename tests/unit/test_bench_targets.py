"""``bench_targets.verdict``: issue 15's targets, read off the issue's text, held against
figures made up by hand on either side of each."""

import pytest

from navpatch.bench_targets import verdict

# the issue: "detection to commit over Zenoh <= 5 ms median, <= 15 ms p99", "bus hop <= 2x bare",
# "the geometry core ... make it <= 2.5 ms", "median <= 10 ms and p99 <= 20 ms ... at 2000 x 2000"
ISSUE = {
    "detection_to_commit_ms.zenoh.median": 5.0,
    "detection_to_commit_ms.zenoh.p99": 15.0,
    "hop_ms.bus_over_bare.2kB": 2.0,
    "hop_ms.bus_over_bare.240kB": 2.0,
    "stage_ms.geometry.median": 2.5,
    "fusion_ms.tick_2000.median": 10.0,
    "fusion_ms.tick_2000.p99": 20.0,
}


def result(bare_ms: float, **figures: float) -> dict:
    """A latency result holding ``figures`` (dotted paths with ``__`` for the dots)."""
    out: dict = {"hop_ms": {"bare": {"2kB": {"median": bare_ms}}}}
    for path, value in figures.items():
        node = out
        *parents, leaf = path.split("__")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return out


def figures(values: list[float]) -> dict[str, float]:
    return {p.replace(".", "__"): v for p, v in zip(ISSUE, values, strict=True)}


def test_each_target_is_the_issues_and_met_at_its_limit():
    v = verdict(result(0.2, **figures(list(ISSUE.values()))))
    assert {p: f["at_most"] for p, f in v["figures"].items()} == ISSUE
    assert v["met"] == list(ISSUE) and v["not_met"] == []


def test_the_figures_of_record_of_13_38_meet_what_the_design_doc_says():
    # docs/design.md's table, 13:38 UTC: 7.9 / 11.4 ms, 2.24x / 2.08x, 2.29 ms, 5.3 / 8.5 ms
    v = verdict(result(0.20, **figures([7.9, 11.4, 2.24, 2.08, 2.29, 5.3, 8.5])))
    assert v["not_met"] == [
        "detection_to_commit_ms.zenoh.median",
        "hop_ms.bus_over_bare.2kB",
        "hop_ms.bus_over_bare.240kB",
    ]
    assert v["machine"] == {"bare_hop_2kB_ms": 0.20, "protocol_ms": 0.25,
                            "issue_quiet_ms": 0.04, "within_protocol": True}  # fmt: skip


def test_a_slow_machine_is_named_so():
    v = verdict(result(0.51, **figures([4.9, 14.9, 1.9, 1.9, 2.4, 9.9, 19.9])))
    assert v["not_met"] == [] and v["machine"]["within_protocol"] is False


@pytest.mark.parametrize("missing", list(ISSUE))
def test_a_figure_the_result_lacks_is_an_error_not_a_pass(missing):
    values = figures(list(ISSUE.values()))
    del values[missing.replace(".", "__")]
    with pytest.raises(KeyError, match=missing):
        verdict(result(0.2, **values))


def test_a_figure_that_is_no_number_is_an_error():
    values = figures(list(ISSUE.values()))
    values["stage_ms__geometry__median"] = True
    with pytest.raises(KeyError, match="not a number"):
        verdict(result(0.2, **values))
