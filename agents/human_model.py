"""A robot's simulated copy of one person's task tree, updated only from what the robot observes (Section 2.3).

People don't speak the claim protocol, so each robot keeps, per person, a ``TaskTree`` whose state follows
the person's recognised intent (``perception.intent``) and the objects seen at their goals: a recognised
intent makes that behavior the person's *working* node (the paper's "active" human node — the person has
already started, so robots treat it exactly like a peer's working node), idling releases it, a placement
marks it done. The model answers the robot's peer checks the way a robot peer would (``answer_claim``)
and reports its changes (``changes``) so the robot can publish them as model NodeEvents. Pure: no I/O.

The model records every recognised intent on an unfinished behavior, even one the task order or another
teammate's work would forbid: the person is not bound by the protocol, and a robot must not collide with
what the person is actually doing (a clash is resolved by the dialog, not by ignoring the person).
"""

from __future__ import annotations

from agents.claims import Answer
from agents.tree import NodeState, TaskTree

__all__ = ["HumanModel", "node_for_object"]


def node_for_object(tree: TaskTree, obj: str) -> str | None:
    """The behavior a person reaching for ``obj`` is taken to pursue: the first (tree order) unfinished one on
    that object that is eligible, else the first unfinished one, else None (no behavior, or all done)."""
    fallback: str | None = None
    for name, b in tree.behaviors.items():
        if b.object != obj or b.done:
            continue
        if tree.is_eligible(name):
            return name
        if fallback is None:
            fallback = name
    return fallback


class HumanModel:
    """The simulated task tree of person ``human``: which behavior they work on (since when) and what is done."""

    __slots__ = ("human", "tree", "_working", "_since", "_reported")

    def __init__(self, human: str, tree: TaskTree) -> None:
        self.human = human
        self.tree = tree
        self._working: str | None = None
        self._since: float | None = None
        self._reported: dict[str, NodeState] = {n: tree.state_of(n, human) for n in tree.behaviors}

    # ------------------------------------------------------------------ observations
    def on_intent(self, node: str, t: float) -> bool:
        """The person was seen going for behavior ``node`` at time ``t``: it becomes their working node and any
        earlier unfinished one is released. False (no change) if it is done or already their node."""
        b = self.tree.behaviors.get(node)
        if b is None:
            raise KeyError(f"{node!r} is not a behavior of the task")
        if b.done or (self._working == node and b.working_by == self.human):
            return False
        self._release()
        self.tree.set_working(node, self.human)
        self._working, self._since = node, float(t)
        return True

    def on_object_intent(self, obj: str, t: float) -> str | None:
        """``on_intent`` for the behavior ``node_for_object`` picks for ``obj``; returns that node (None: no
        unfinished one)."""
        node = self._working if self._working is not None and self.tree.behaviors[self._working].object == obj else None
        node = node or node_for_object(self.tree, obj)
        if node is not None:
            self.on_intent(node, t)
        return node

    def on_object_placed(self, node: str, by: str | None = None) -> bool:
        """The object of ``node`` was seen at its goal: done (by ``by``, default the person), and no longer their
        working node. False if it was already done."""
        if self._working == node:
            self._working, self._since = None, None
        return self.tree.set_done(node, by or self.human)

    def on_idle(self) -> str | None:
        """The hand is at rest or retracted with no intent: the person's unfinished node is released; returns it."""
        return self._release()

    def _release(self) -> str | None:
        node = self._working
        if node is None:
            return None
        self._working, self._since = None, None
        self.tree.clear_working(node, self.human)
        return node

    # ------------------------------------------------------------------ queries
    def working_on(self) -> str | None:
        """The behavior the person is judged to be working on, or None."""
        return self._working

    def active_since(self, node: str) -> float | None:
        """When ``node`` became the person's node (None unless it is now): a robot whose claim check started
        after this time met an already active human node (case b), one that started before it did not (case c)."""
        return self._since if node == self._working else None

    def state_of(self, node: str) -> NodeState:
        """``node`` as the person's model reports it: done, working (the person's node), active or inactive."""
        return self.tree.state_of(node, self.human)

    def answer_claim(self, node: str) -> Answer:
        """How the person's model answers a robot's claim on ``node``, as a robot peer would: deny "done" if done,
        "working" if it is the person's node, "excluded" if the person works on or has done an alternative it
        excludes (``TaskTree.conflicting``); else grant ("free")."""
        b = self.tree.behaviors.get(node)
        if b is None:
            raise KeyError(f"{node!r} is not a behavior of the task")
        if b.done:
            return False, "done"
        if b.working_by == self.human:
            return False, "working"
        for other in self.tree.conflicting(node):
            o = self.tree.behaviors[other]
            if o.done or o.working_by == self.human:
                return False, "excluded"
        return True, "free"

    def changes(self) -> dict[str, NodeState]:
        """Behaviors whose model state changed since the last call (or since the model was made), in tree order,
        with their new state: what the robot publishes as this model's NodeEvents."""
        out: dict[str, NodeState] = {}
        for name in self.tree.behaviors:
            state = self.tree.state_of(name, self.human)
            if self._reported.get(name) != state:
                self._reported[name] = state
                out[name] = state
        return out

    def __repr__(self) -> str:
        return f"HumanModel({self.human!r}, working_on={self._working!r}, since={self._since!r})"
