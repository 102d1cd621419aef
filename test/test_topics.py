"""atom_previz/topics.py: the one topic table, against docs/node.md and what the node and a bag offer."""
import re
from pathlib import Path

from atom_previz.topics import PUB, SUB, TOPIC, TOPICS, recorded

ROOT = Path(__file__).resolve().parent.parent


def doc_rows() -> dict:
    """name -> (kind, type, QoS text) of docs/node.md's pub and sub rows."""
    text = (ROOT / "docs" / "node.md").read_text()
    rows = {}
    row = r"^\| ((?:pub|sub)(?: \(Foxglove\))?) \| `([^`]+)` \| (\S+) \| ([^|]+) \|$"
    for kind, name, type_, qos in re.findall(row, text, re.M):
        rows[name] = (kind, type_, qos.strip())
    return rows


def test_docs_topic_table_is_the_code_table():
    rows = doc_rows()
    assert sorted(rows) == sorted(t.name for t in TOPICS)
    for t in TOPICS:
        kind, type_, qos = rows[t.name]
        assert kind == (t.direction if t.dds else f"{t.direction} (Foxglove)"), t.name
        assert type_ == t.type.replace("/msg/", "/"), t.name
        durability = "transient local" if t.latched else "volatile"
        assert qos.startswith(f"reliable, {durability}, depth {t.depth}"), (t.name, qos)


def test_names_resolve_under_the_node_and_bags_hold_what_the_node_records():
    assert TOPIC["cloud"].resolve("/atom_previz") == "/atom_previz/cloud"
    assert TOPIC["cloud"].resolve("/robots/sim/") == "/robots/sim/cloud"
    assert TOPIC["clock"].resolve("/robots/sim") == "/clock"
    assert list(recorded("/atom_previz")) == ["/atom_previz/markers", "/atom_previz/cloud", "/clock", "/diagnostics",
                                              "/atom_previz/wrench", "/atom_previz/actuators", "/atom_previz/poses"]
    assert {t.direction for t in TOPICS} == {PUB, SUB}
