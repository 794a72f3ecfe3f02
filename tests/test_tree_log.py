"""A teammate's tree in the recording: the graph laid out as a tree and coloured by state, logged on change only;
the activation series logged when they move."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.tree import AndNode, OrNode, TaskTree, ThenNode, place
from agents.tree_log import STATE_COLOURS, TreeLog, layout, node_state
from bus.recording import Recording, activation, tree_graph
from tests.rrd import entity_rows

pytestmark = pytest.mark.timeout(60)


def tree() -> TaskTree:
    return TaskTree(ThenNode("serve", AndNode("first", place("cup"), place("burger")),
                             OrNode("last", place("sugar"), place("apple"))))


def test_layout_puts_each_goal_above_its_children_and_leaves_in_task_order() -> None:
    t = tree()
    pos = layout(t)
    leaves = ["PLACE-cup", "PLACE-burger", "PLACE-sugar", "PLACE-apple"]
    assert [pos[n][0] for n in leaves] == sorted(pos[n][0] for n in leaves)
    for name, node in t.nodes.items():
        if node.parent is not None:
            assert pos[name][1] > pos[node.parent.name][1]
    assert pos["first"][0] == (pos["PLACE-cup"][0] + pos["PLACE-burger"][0]) / 2


def test_a_node_worked_by_someone_else_is_coloured_apart_from_mine() -> None:
    t = tree()
    t.set_working("PLACE-cup", "baxter")
    t.set_working("PLACE-burger", "pr2")
    assert node_state(t, "PLACE-cup", "pr2") == "other"
    assert node_state(t, "PLACE-burger", "pr2") == "working"
    t.set_done("PLACE-cup", "baxter")
    assert node_state(t, "PLACE-cup", "pr2") == "done"


def test_the_graph_is_logged_when_a_state_changes_and_only_then(tmp_path: Path) -> None:
    t = tree()
    rec = Recording("test-run", [str(tmp_path / "part.rrd")], "pr2")
    log = TreeLog(rec, "pr2", t)
    pots = {b: 1.0 for b in t.behaviors}
    t.update(pots)
    log.update(lambda: pots, 0.0)
    log.update(lambda: pots, 0.1)  # nothing changed
    t.set_working("PLACE-cup", "pr2")
    log.update(lambda: pots, 0.2)
    rec.close()
    rows = entity_rows(tmp_path / "part.rrd")
    graphs = [r for r in rows[tree_graph("pr2")] if r.get("GraphNodes:node_ids")]
    assert len(graphs) == 2
    last = graphs[-1]
    i = last["GraphNodes:node_ids"].index("PLACE-cup")
    r, g, b = STATE_COLOURS["working"]
    assert last["GraphNodes:colors"][i] == (r << 24) | (g << 16) | (b << 8) | 0xFF
    assert any(r.get("GraphEdges:edges") for r in rows[tree_graph("pr2")])
    assert rows[activation("pr2", "PLACE-cup", "potential")]


def test_nothing_is_logged_or_computed_with_the_recording_off() -> None:
    t = tree()
    log = TreeLog(Recording.off("pr2"), "pr2", t)
    log.update(dict, 0.0)
    assert log._shown == ()
