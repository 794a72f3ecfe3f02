"""A teammate's own copy of the shared task tree, and the controller that picks its next behavior.

Every teammate holds a ``TaskTree`` built from the same scenario and decides for itself. Goal nodes
(``ThenNode``, ``AndNode``, ``OrNode``) encode the task's constraints; ``BehaviorNode`` leaves are the
physical actions. One ``TaskTree.update`` is one cycle of the paper's update loop:

* activation level spreads top-down: the root has 1.0; an AND splits its level into equal shares among
  its unfinished children, a THEN passes all of it to its first unfinished child, an OR passes it to
  every alternative until one has started (is worked on, or has progress done), then only to that one;
* activation potential spreads bottom-up: a behavior's potential is its metric value while it is
  eligible and 0 otherwise; an AND takes the max of its children, a THEN its first unfinished child's,
  an OR the max, or only the started alternative's;
* the eligible behavior with the highest potential (> 0, ties to the first in tree order) is selected
  and flagged ``active``.

A behavior is *eligible* when it is reached by activation (which encodes "every THEN predecessor done"
and "no other OR alternative started or done"), not done, not worked on by anyone, and not under a
``lower_activation``. Eligibility gates on *reachability*, never on the size of the level, so a wide AND
activates all its children however small their shares, and nothing decays: levels are a function of
the tree's state, re-derived whenever that state changes, so a long action never loses activation.

Cost: state changes (working, done, released, reopened, lowered) update done/started counters along
the behavior's ancestor chain and mark the tree dirty; the next cycle re-derives the activated part of
the tree once. A steady cycle only visits the eligible behaviors and the activated goal nodes.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import ClassVar, Protocol

from bus.vocabulary import NodeState

__all__ = [
    "AndNode",
    "BehaviorNode",
    "GoalNode",
    "NodeState",
    "OrNode",
    "TaskSpec",
    "TaskTree",
    "ThenNode",
    "TreeNode",
    "place",
]


class TaskSpec(Protocol):
    """What ``TaskTree.from_spec`` reads from a spec node (``scenarios.schema.TaskNode`` fits)."""

    @property
    def type(self) -> str: ...

    @property
    def label(self) -> str: ...

    @property
    def object(self) -> str | None: ...

    @property
    def children(self) -> Sequence[TaskSpec]: ...


class TreeNode:
    """A node of a task tree: its name, its place in the tree and the state the paper gives every node
    (activation level, activation potential, active, done). ``done`` is read-only: change it through the tree."""

    __slots__ = (
        "name",
        "parent",
        "activation_level",
        "activation_potential",
        "active",
        "_done",
        "_n_started",
        "_lowered_until",
        "_ancestors",
        "_tree",
    )
    is_goal: ClassVar[bool] = False

    def __init__(self, name: str) -> None:
        if not name:
            raise ValueError("a tree node needs a non-empty name")
        self.name = name
        self.parent: GoalNode | None = None
        self.activation_level = 0.0
        self.activation_potential = 0.0
        self.active = False
        self._done = False
        self._n_started = 0
        self._lowered_until = 0
        self._ancestors: tuple[GoalNode, ...] = ()
        self._tree: TaskTree | None = None

    @property
    def done(self) -> bool:
        return self._done

    @property
    def started(self) -> bool:
        """Some behavior at or below this node is being worked on or is done."""
        return self._n_started > 0

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self.name!r}, level={self.activation_level:.3g}, "
            f"potential={self.activation_potential:.3g}, active={self.active}, done={self._done})"
        )


class BehaviorNode(TreeNode):
    """A leaf: one physical action (place ``object``), worked on by at most one teammate at a time.
    ``working_by``/``done_by`` are read-only; change them with ``TaskTree.set_working`` and friends."""

    __slots__ = ("object", "_working_by", "_done_by", "_eligible", "_index", "_held")

    def __init__(self, name: str, object: str) -> None:
        super().__init__(name)
        self.object = object
        self._working_by: str | None = None
        self._done_by: str | None = None
        self._eligible = False
        self._index = 0
        self._held = False

    @property
    def working_by(self) -> str | None:
        return self._working_by

    @property
    def done_by(self) -> str | None:
        return self._done_by


def place(obj: str, name: str | None = None) -> BehaviorNode:
    """A PLACE behavior on ``obj``, named like the scenario format names it (``PLACE-<obj>``)."""
    return BehaviorNode(name or f"PLACE-{obj}", obj)


class GoalNode(TreeNode):
    """An inner node encoding one constraint on how its children may run; subclasses say which children
    receive activation, what share each gets, and when the goal counts as done."""

    __slots__ = ("children", "_n_done", "_receivers")
    is_goal: ClassVar[bool] = True
    kind: ClassVar[str] = ""

    def __init__(self, name: str, *children: TreeNode) -> None:
        super().__init__(name)
        if len(children) == 1 and isinstance(children[0], (list, tuple)):
            children = tuple(children[0])
        if not children:
            raise ValueError(f"{self.kind or 'goal'} node {name!r} needs at least one child")
        for c in children:
            if not isinstance(c, TreeNode):
                raise TypeError(f"child of {name!r} is not a TreeNode: {c!r}")
        self.children: tuple[TreeNode, ...] = tuple(children)
        self._n_done = 0
        self._receivers: tuple[TreeNode, ...] = ()

    def _activated_children(self) -> tuple[TreeNode, ...]:
        raise NotImplementedError

    def _child_level(self, level: float, n_receivers: int) -> float:
        return level

    def _done_rule(self) -> bool:
        return self._n_done == len(self.children)


class ThenNode(GoalNode):
    """Children run strictly in order: only the first unfinished child is activated."""

    __slots__ = ()
    kind: ClassVar[str] = "THEN"

    def _activated_children(self) -> tuple[TreeNode, ...]:
        for c in self.children:
            if not c._done:
                return (c,)
        return ()


class AndNode(GoalNode):
    """Children run in any order, several at once: every unfinished child gets an equal share."""

    __slots__ = ()
    kind: ClassVar[str] = "AND"

    def _activated_children(self) -> tuple[TreeNode, ...]:
        return tuple(c for c in self.children if not c._done)

    def _child_level(self, level: float, n_receivers: int) -> float:
        return level / n_receivers if n_receivers else 0.0


class OrNode(GoalNode):
    """Exactly one alternative is carried out: all are activated until one has started, then only that one."""

    __slots__ = ()
    kind: ClassVar[str] = "OR"

    def started_alternative(self) -> TreeNode | None:
        """The alternative that has started (the first in tree order, should peers' reports ever disagree)."""
        for c in self.children:
            if c._n_started > 0:
                return c
        return None

    def _activated_children(self) -> tuple[TreeNode, ...]:
        chosen = self.started_alternative()
        return self.children if chosen is None else (chosen,)

    def _done_rule(self) -> bool:
        return self._n_done > 0


_GOAL_TYPES: dict[str, type[GoalNode]] = {"THEN": ThenNode, "AND": AndNode, "OR": OrNode}


class TaskTree:
    """One teammate's copy of the task: its nodes, its view of who works on or has done what, and the
    update cycle that selects this teammate's next behavior."""

    __slots__ = (
        "root",
        "nodes",
        "behaviors",
        "_cycle",
        "_dirty",
        "_lowered",
        "_next_expiry",
        "_reached",
        "_frontier",
        "_goals_bottom_up",
        "_selected",
        "_conflicting",
    )

    def __init__(self, root: TreeNode) -> None:
        self.root = root
        self.nodes: dict[str, TreeNode] = {}
        self.behaviors: dict[str, BehaviorNode] = {}
        stack: list[tuple[TreeNode, GoalNode | None]] = [(root, None)]
        while stack:
            node, parent = stack.pop()
            if node._tree is not None:
                raise ValueError(f"node {node.name!r} already belongs to a task tree")
            if node.name in self.nodes:
                raise ValueError(f"duplicate node name {node.name!r}")
            node._tree = self
            node.parent = parent
            node._ancestors = (*parent._ancestors, parent) if parent is not None else ()
            self.nodes[node.name] = node
            if isinstance(node, GoalNode):
                stack.extend((c, node) for c in reversed(node.children))
            elif isinstance(node, BehaviorNode):
                node._index = len(self.behaviors)
                self.behaviors[node.name] = node
            else:
                raise TypeError(f"{node!r} is neither a goal nor a behavior node")
        self._cycle = 0
        self._dirty = True
        self._lowered: dict[str, int] = {}
        self._next_expiry = 0
        self._reached: list[TreeNode] = []
        self._frontier: list[BehaviorNode] = []
        self._goals_bottom_up: list[GoalNode] = []
        self._selected: BehaviorNode | None = None
        self._conflicting: dict[str, tuple[str, ...]] = {}

    @classmethod
    def from_spec(cls, spec: TaskSpec) -> TaskTree:
        """A fresh tree from a scenario's task (``scenarios.schema.TaskNode`` or anything shaped like it)."""

        def build(s: TaskSpec) -> TreeNode:
            if s.type == "PLACE":
                if not s.object:
                    raise ValueError(f"PLACE node {s.label!r} has no object")
                return BehaviorNode(s.label, s.object)
            goal = _GOAL_TYPES.get(s.type)
            if goal is None:
                raise ValueError(f"unknown node type {s.type!r}")
            return goal(s.label, *(build(c) for c in s.children))

        return cls(build(spec))

    # ------------------------------------------------------------------ the update cycle
    def update(self, potentials: Mapping[str, float]) -> str | None:
        """One update cycle; returns the selected behavior (eligible, highest potential > 0) or None.

        ``potentials`` maps behavior names to this teammate's metric values; missing, negative or NaN
        values count as 0.
        """
        self._refresh()
        best: BehaviorNode | None = None
        best_p = 0.0
        get = potentials.get
        for b in self._frontier:
            p = get(b.name, 0.0)
            if not p > 0.0:
                p = 0.0
            b.activation_potential = p
            if p > best_p:
                best, best_p = b, p
        for g in self._goals_bottom_up:
            receivers = g._receivers
            if len(receivers) == 1:
                g.activation_potential = receivers[0].activation_potential
            else:
                m = 0.0
                for c in receivers:
                    v = c.activation_potential
                    if v > m:
                        m = v
                g.activation_potential = m
        self._select(best)
        self._cycle += 1
        return best.name if best is not None else None

    @property
    def cycle(self) -> int:
        """How many update cycles have run."""
        return self._cycle

    @property
    def selected(self) -> str | None:
        """The behavior the last update selected, while it stays eligible and flagged active."""
        self._refresh()
        b = self._selected
        return b.name if b is not None and b.active else None

    def _select(self, b: BehaviorNode | None) -> None:
        prev = self._selected
        if prev is not None and prev is not b:
            prev.active = False
        if b is not None:
            b.active = True
        self._selected = b

    def _refresh(self) -> None:
        if self._lowered and self._cycle >= self._next_expiry:
            cycle = self._cycle
            for name in [n for n, until in self._lowered.items() if until <= cycle]:
                del self._lowered[name]
                self.nodes[name]._lowered_until = 0
            self._next_expiry = min(self._lowered.values(), default=0)
            self._dirty = True
        if self._dirty:
            self._dirty = False
            self._spread_activation()
            if self._selected is not None and not self._selected._eligible:
                self._select(None)

    def _spread_activation(self) -> None:
        """Re-derive activation levels, the eligible frontier and the goals to aggregate, top-down."""
        for n in self._reached:
            n.activation_level = 0.0
            n.activation_potential = 0.0
        for was in self._frontier:
            was._eligible = False
        cycle = self._cycle
        reached: list[TreeNode] = []
        frontier: list[BehaviorNode] = []
        goals: list[GoalNode] = []
        root = self.root
        if not root._done and root._lowered_until <= cycle:
            root.activation_level = 1.0
            stack: list[TreeNode] = [root]
            while stack:
                n = stack.pop()
                reached.append(n)
                if n.is_goal:
                    g: GoalNode = n  # type: ignore[assignment]  # is_goal says so, cheaper than isinstance here
                    receivers = g._activated_children()
                    g._receivers = receivers
                    goals.append(g)
                    level = g._child_level(g.activation_level, len(receivers))
                    for c in reversed(receivers):
                        if c._lowered_until <= cycle:
                            c.activation_level = level
                            stack.append(c)
                else:
                    b: BehaviorNode = n  # type: ignore[assignment]  # not is_goal: a leaf
                    if b._working_by is None and not b._held:
                        b._eligible = True
                        frontier.append(b)
        goals.reverse()
        self._reached = reached
        self._frontier = frontier
        self._goals_bottom_up = goals

    # ------------------------------------------------------------------ eligibility
    def eligible(self) -> list[str]:
        """The behaviors that may be selected now, in tree order."""
        self._refresh()
        return [b.name for b in self._frontier]

    def is_eligible(self, name: str) -> bool:
        b = self._behavior(name)
        self._refresh()
        return b._eligible

    @property
    def complete(self) -> bool:
        return self.root._done

    # ------------------------------------------------------------------ state changes
    def set_working(self, name: str, agent: str) -> bool:
        """``agent`` works on behavior ``name``; False (no change) if it is done or already so."""
        b = self._behavior(name)
        if b._done or b._working_by == agent:
            return False
        self._apply(b, agent, False)
        return True

    def clear_working(self, name: str, agent: str) -> bool:
        """``agent``'s work on ``name`` was released or failed: the behavior is free again (and an OR whose
        started alternative this was opens its other alternatives again). No change unless ``agent`` works on it."""
        b = self._behavior(name)
        if b._working_by != agent:
            return False
        self._apply(b, None, b._done)
        return True

    def clear_agent(self, agent: str) -> list[str]:
        """Clear every unfinished behavior ``agent`` works on (its liveliness went away); returns their names."""
        names = [n for n, b in self.behaviors.items() if b._working_by == agent]
        for n in names:
            self.clear_working(n, agent)
        return names

    def set_done(self, name: str, agent: str) -> bool:
        """Behavior ``name`` was done by ``agent``; done propagates upward. False if it was already done
        (the first ``done_by`` is kept)."""
        b = self._behavior(name)
        if b._done:
            return False
        b._done_by = agent
        self._apply(b, None, True)
        return True

    def reopen(self, name: str) -> bool:
        """A done behavior turns out not done (its action failed, seen later); goal done flags follow."""
        b = self._behavior(name)
        if not b._done:
            return False
        b._done_by = None
        self._apply(b, b._working_by, False)
        return True

    def _apply(self, b: BehaviorNode, working_by: str | None, done: bool) -> None:
        started = done or working_by is not None
        if started != (b._n_started > 0):
            delta = 1 if started else -1
            b._n_started += delta
            for a in b._ancestors:
                a._n_started += delta
        b._working_by = working_by
        if done != b._done:
            b._done = done
            node: TreeNode = b
            while node.parent is not None:
                p = node.parent
                p._n_done += 1 if node._done else -1
                now = p._done_rule()
                if now == p._done:
                    break
                p._done = now
                node = p
        self._dirty = True

    # ------------------------------------------------------------------ lowering
    def lower_activation(self, name: str, cycles: int = 20) -> None:
        """Suppress node ``name`` (and, for a goal, everything below it) for the next ``cycles`` update
        cycles, so the loop picks another behavior; ``cycles <= 0`` lifts a lowering."""
        node = self.nodes[name]
        if cycles <= 0:
            if self._lowered.pop(name, None) is not None:
                node._lowered_until = 0
                self._next_expiry = min(self._lowered.values(), default=0)
                self._dirty = True
            return
        until = self._cycle + cycles
        node._lowered_until = until
        self._lowered[name] = until
        self._next_expiry = min(self._lowered.values())
        self._dirty = True

    def hold(self, name: str, held: bool = True) -> None:
        """Keep behavior ``name`` out of the eligible frontier until released (``held=False``), whatever its
        lowering: a peer's pending claim on it, which a claim of mine would most likely lose."""
        b = self._behavior(name)
        if b._held != held:
            b._held = held
            self._dirty = True

    def held(self) -> list[str]:
        """The behaviors held out of the frontier, in tree order."""
        return [n for n, b in self.behaviors.items() if b._held]

    def lowered(self) -> dict[str, int]:
        """Lowered nodes and how many more update cycles each stays suppressed."""
        self._refresh()
        return {n: until - self._cycle for n, until in self._lowered.items()}

    # ------------------------------------------------------------------ conflicts
    def conflicts(self, a: str, b: str) -> bool:
        """True iff starting behavior ``a`` excludes ``b``: the same behavior, or their lowest common ancestor is
        an OR."""
        na, nb = self._behavior(a), self._behavior(b)
        if na is nb:
            return True
        lca: GoalNode | None = None
        for x, y in zip(na._ancestors, nb._ancestors, strict=False):
            if x is not y:
                break
            lca = x
        return isinstance(lca, OrNode)

    def conflicting(self, name: str) -> list[str]:
        """Every other behavior that starting ``name`` excludes (those in other alternatives of its OR
        ancestors), in tree order."""
        cached = self._conflicting.get(name)
        if cached is None:
            b = self._behavior(name)
            found: list[BehaviorNode] = []
            path = (*b._ancestors, b)
            for depth, a in enumerate(b._ancestors):
                if isinstance(a, OrNode):
                    on_path = path[depth + 1]
                    for alt in a.children:
                        if alt is not on_path:
                            found.extend(_behaviors_under(alt))
            found.sort(key=lambda x: x._index)
            cached = tuple(x.name for x in found)
            self._conflicting[name] = cached
        return list(cached)

    # ------------------------------------------------------------------ reporting
    def state_of(self, name: str, me: str) -> NodeState:
        """Node ``name`` as teammate ``me`` reports it: done, working (by ``me``), active (selected/claimed by
        ``me``), or inactive."""
        node = self.nodes[name]
        self._refresh()
        return _state(node, me)

    def behavior_states(self, me: str) -> Iterator[tuple[str, BehaviorNode, NodeState]]:
        """Every behavior with its state as ``me`` reports it (``state_of``), in tree order: one pass for a whole
        tree, as a teammate's every cycle asks."""
        self._refresh()
        for name, b in self.behaviors.items():
            yield name, b, _state(b, me)

    def _behavior(self, name: str) -> BehaviorNode:
        try:
            return self.behaviors[name]
        except KeyError:
            kind = "a goal node, not a behavior" if name in self.nodes else "not in the task tree"
            raise KeyError(f"{name!r} is {kind}") from None

    def __repr__(self) -> str:
        return f"TaskTree(root={self.root.name!r}, behaviors={len(self.behaviors)}, cycle={self._cycle})"


def _state(node: TreeNode, me: str) -> NodeState:
    """``node``'s state as teammate ``me`` reports it, the tree refreshed (``TaskTree.state_of``)."""
    if node._done:
        return "done"
    if not node.is_goal and node._working_by == me:  # type: ignore[attr-defined]  # not is_goal: a behavior
        return "working"
    return "active" if node.active else "inactive"


def _behaviors_under(node: TreeNode) -> Iterable[BehaviorNode]:
    stack = [node]
    while stack:
        n = stack.pop()
        if isinstance(n, BehaviorNode):
            yield n
        elif isinstance(n, GoalNode):
            stack.extend(reversed(n.children))
