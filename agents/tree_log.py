"""A teammate's tree in the run's recording: the tree as a graph (laid out top-down, nodes coloured by state, as
this teammate sees them) whenever a state changes, and every behavior's activation level and potential as series.

Series are logged when a value moved and at most ``SERIES_HZ_WALL`` times a wall second: the update loop runs at
20 Hz and most values sit still, so this keeps a robot's logging to a few entries a cycle.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

from agents.tree import BehaviorNode, GoalNode, TaskTree, TreeNode
from bus.recording import Recording, activation, tree_graph

SERIES_HZ_WALL = 10.0
MOVED = 1e-3  # a level or potential that changed less than this since it was last logged is not logged again

STATE_COLOURS: dict[str, tuple[int, int, int]] = {
    "done": (60, 180, 75),
    "working": (0, 110, 230),  # by this teammate
    "other": (245, 130, 48),  # worked on by someone else (a teammate or a person)
    "active": (255, 205, 40),
    "inactive": (170, 170, 170),
}


def layout(tree: TaskTree) -> dict[str, tuple[float, float]]:
    """Top-down positions: leaves spread left to right in task order, a goal above the middle of its children."""
    pos: dict[str, tuple[float, float]] = {}
    next_x = 0.0

    def place(node: TreeNode, depth: int) -> float:
        nonlocal next_x
        if isinstance(node, GoalNode):
            xs = [place(c, depth + 1) for c in node.children]
            x = sum(xs) / len(xs) if xs else next_x
        else:
            x, next_x = next_x, next_x + 120.0
        pos[node.name] = (x, 100.0 * depth)
        return x

    place(tree.root, 0)
    return pos


def node_state(tree: TaskTree, name: str, me: str) -> str:
    """What the graph colours a node by: ``STATE_COLOURS``' keys."""
    node = tree.nodes[name]
    if isinstance(node, BehaviorNode) and not node.done and node.working_by not in (None, me):
        return "other"
    return tree.state_of(name, me)


def node_label(tree: TaskTree, name: str) -> str:
    node = tree.nodes[name]
    kind = type(node).__name__.removesuffix("Node").upper() if isinstance(node, GoalNode) else ""
    who = f" ({node.working_by or node.done_by})" if isinstance(node, BehaviorNode) and (
        node.working_by or node.done_by) else ""
    return f"{kind} {name}{who}".strip() if kind and kind != name else f"{name}{who}"


class TreeLog:
    """Logs teammate ``me``'s tree into ``recording``; ``update`` once per update cycle, after ``tree.update``."""

    def __init__(self, recording: Recording, me: str, tree: TaskTree) -> None:
        self.recording, self.me, self.tree = recording, me, tree
        self._pos = layout(tree)
        self._edges = [(n.parent.name, n.name) for n in tree.nodes.values() if n.parent is not None]
        self._shown: tuple[str, ...] = ()
        self._series: dict[str, float] = {}
        self._series_at = 0.0

    def update(self, potentials: Callable[[], Mapping[str, float]], sim_s: float) -> None:
        """The graph if a state changed; the series if due, ``potentials`` computed only then."""
        if not self.recording.on:
            return
        self.graph(sim_s)
        now = time.monotonic()
        if now - self._series_at < 1.0 / SERIES_HZ_WALL:
            return
        self._series_at = now
        current = potentials()
        for name, b in self.tree.behaviors.items():
            for which, value in (("level", b.activation_level), ("potential", current.get(name, 0.0))):
                path = activation(self.me, name, which)
                before = self._series.get(path)
                if before is None or abs(before - value) >= MOVED:
                    self._series[path] = value
                    self.recording.later(path, "scalar", (value,), sim_s)

    def graph(self, sim_s: float) -> None:
        """The tree graph again when any node's state or worker changed since it was last logged."""
        ra = self.recording.archetypes
        names = list(self.tree.nodes)
        labels = tuple(f"{node_state(self.tree, n, self.me)}:{node_label(self.tree, n)}" for n in names)
        if labels == self._shown:
            return
        first = not self._shown
        self._shown = labels
        path = tree_graph(self.me)
        colours = [STATE_COLOURS[lab.split(":", 1)[0]] for lab in labels]
        self.recording.log(path, ra.GraphNodes(
            names, positions=[self._pos[n] for n in names], colors=colours,
            labels=[lab.split(":", 1)[1] for lab in labels], show_labels=True), sim_s=sim_s)
        if first:
            self.recording.log(path, ra.GraphEdges(self._edges), static=True)
