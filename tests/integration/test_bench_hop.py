"""The hop benchmark (``navpatch.bench_hop``) run tiny: bare zenoh-python and the project's bus,
each receiver its own process, give every sample of both payload sizes, and the bus (codec,
validation, the loop hand-off on top of the same transport) is the slower of the two."""

import json
import subprocess
import sys

import pytest

from navpatch.bench_hop import SIZES, hop_bench

pytestmark = pytest.mark.integration


def test_hop_bench_structure():
    hops = hop_bench(samples=20, warmup=5)
    for role in ("bare", "bus"):
        for size in SIZES:
            stats = hops[role][size]
            assert stats["n"] == 20 and hops["lost"][role][size] == 0
            assert 0 < stats["median"] <= stats["p99"]
    for size in SIZES:
        assert hops["bare"][size]["median"] < hops["bus"][size]["median"]
        assert hops["bus_over_bare"][size] > 1
    assert 2000 < hops["bytes"]["2kB"] < 2300 and 240_000 < hops["bytes"]["240kB"] < 241_000


def test_hop_bench_runs_alone(tmp_path):
    cmd = [sys.executable, "-m", "navpatch.bench_hop", "--samples", "5", "--out", str(tmp_path)]
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    hops = json.loads((tmp_path / "hop.json").read_text())["hop_ms"]
    assert {"bare", "bus", "bus_over_bare", "bytes", "lost", "loadavg_1min"} <= set(hops)
