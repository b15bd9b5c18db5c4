"""The topic table (``shared.topics``) is the one statement of the graph's edges: the nodes declare
exactly its subscriptions and outputs, the routers' access-control rules let exactly its
publishers (and nobody else) put on each key, and nobody at all on the simulator's own keys
(``SIM_TOPICS``: a trial's loopback router carries them, no deployment does), and
docs/design.md's service table lists its keys."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import zenoh

from navpatch.nodes import SERVICES, build_node
from navpatch.settings import load_settings
from navpatch.shared.bus import InprocBus
from navpatch.shared.keys import Keys
from navpatch.shared.topics import SIM_TOPICS, TOPICS, inputs_of, outputs_of

ROOT = Path(__file__).resolve().parents[2]
K = Keys("robot0")


def test_every_topic_key_is_the_one_keys_builds():
    every = TOPICS + SIM_TOPICS
    assert len({t.path for t in every}) == len({t.name for t in every}) == len(every)
    for t in every:
        assert t.key(K) == getattr(K, t.name)


class RecordingBus(InprocBus):
    def __init__(self):
        super().__init__()
        self.outputs: dict[str, bool] = {}

    def publisher(self, key, *, block_on_congestion=False):
        if "/health/" not in key:
            self.outputs[key] = block_on_congestion
        return super().publisher(key, block_on_congestion=block_on_congestion)


@pytest.mark.parametrize("service", SERVICES)
def test_nodes_declare_exactly_the_tables_edges(service):
    bus = RecordingBus()
    node = build_node(service, bus, load_settings())
    declared = {(key, schema, cap, latest) for key, schema, _, cap, latest, _ in node._inputs}
    table = {t.name: t for t in TOPICS}
    expected = {
        (table[name].key(K), table[name].schema, inbox.capacity, inbox.latest_only)
        for name, inbox in inputs_of(service).items()
        if not inbox.optional
    }
    assert declared == expected
    sensors = {t.key(K) for t in TOPICS if t.path.startswith("sensors/")}
    ours = K.key("")  # the bridge also publishes ROS 2 topics and, with ROS ingest, sensors
    outputs = {k: v for k, v in bus.outputs.items() if k.startswith(ours) and k not in sensors}
    assert outputs == {
        table[n].key(K): table[n].block_on_congestion
        for n in outputs_of(service)
        if not table[n].path.startswith("sensors/")
    }


def acl(router: str) -> tuple[dict, dict[str, list[str]]]:
    """(rules by id, subjects of each rule) of a router's access control."""
    cfg = zenoh.Config.from_file(str(ROOT / "deploy" / "zenoh" / f"{router}.json5"))
    ac = json.loads(cfg.get_json("access_control"))
    subjects: dict[str, list[str]] = {}
    for policy in ac["policies"]:
        for rule in policy["rules"]:
            subjects.setdefault(rule, []).extend(policy["subjects"])
    return {r["id"]: r for r in ac["rules"]}, subjects


def may_put(router: str, key: str) -> set[str]:
    """The subjects a router lets put on ``key`` (allow rules less deny rules)."""
    rules, subjects = acl(router)
    allowed: dict[str, set[str]] = {"allow": set(), "deny": set()}
    for rule in rules.values():
        if "put" not in rule["messages"] or "ingress" not in rule["flows"]:
            continue
        if any(zenoh.KeyExpr(ke).includes(zenoh.KeyExpr(key)) for ke in rule["key_exprs"]):
            allowed[rule["permission"]] |= set(subjects.get(rule["id"], []))
    return allowed["allow"] - allowed["deny"]


ROBOT_SUBJECT = {"vlm": "edge-link", "grounding": "edge-link"}  # the edge's link carries them
EDGE = ("vlm", "grounding")


def test_robot_router_lets_exactly_each_topics_publishers_put():
    for t in TOPICS:
        expected = {ROBOT_SUBJECT.get(p, p) for p in t.publishers}
        assert may_put("robot", t.key(K)) == expected, t.path
    for service in SERVICES:
        for key in (K.heartbeat(service), K.liveliness(service)):
            assert may_put("robot", key) == {ROBOT_SUBJECT.get(service, service)}, key


def test_no_router_lets_anyone_put_the_simulators_keys():
    for t in SIM_TOPICS:
        assert t.publishers == ("sim",) and not t.subscribers  # the view is no service
        for router in ("robot", "edge"):
            assert may_put(router, t.key(K)) == set(), (router, t.path)


def test_edge_router_lets_in_what_the_edge_services_publish_and_read():
    for t in TOPICS:
        got = may_put("edge", t.key(K))
        edge_publishers = {p for p in t.publishers if p in EDGE}
        if edge_publishers:
            assert got == edge_publishers, t.path
        elif any(s in EDGE for s in t.subscribers):  # from the robot, over the link
            assert got == {"robot-link"}, t.path
    for service in EDGE:
        assert may_put("edge", K.heartbeat(service)) == {service, "robot-link"}


def _expand(cell: str) -> set[str]:
    keys = set()
    for item in re.findall(r"`([^`]+)`", cell):
        m = re.fullmatch(r"(.*)\{(.*)\}(.*)", item)
        parts = m.group(2).split(",") if m else [""]
        keys |= {f"{m.group(1)}{p}{m.group(3)}" if m else item for p in parts}
    return keys


def test_the_design_pages_service_table_lists_the_tables_keys():
    rows = {}
    for line in (ROOT / "docs" / "design.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0] in SERVICES:
            rows[cells[0]] = (_expand(cells[2]), _expand(cells[3]))
    assert set(rows) == set(SERVICES)
    paths = {t.name: t.path for t in TOPICS}
    for service, (consumes, publishes) in rows.items():
        needed = {paths[n] for n, inbox in inputs_of(service).items() if not inbox.optional}
        optional = {paths[n] for n, inbox in inputs_of(service).items() if inbox.optional}
        assert needed <= consumes <= needed | optional, service
        own = {paths[n] for n in outputs_of(service) if not paths[n].startswith("sensors/")}
        assert publishes == own, service
