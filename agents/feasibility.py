"""Whether the team can still complete its task, judged from one robot's tree and what it sees: no I/O.

A pending behavior cannot be done when its object fell off the table, or when no person is on the team and every
live robot either gave up on it or, with ``distance-and-grasp``, has scored it under ``min_grasp_score`` for
``ZEROED_SIM_S`` of a table at rest. An object tipped over is no exception: an arm that can stand it up takes it
(``world.plan.Site.stand_up``; its grasp module scores it so), one that cannot is refused it or scores it 0, and a
person stands it up. The tree decides what that means for the task: a THEN or AND needs every unfinished child
possible, an OR one possible alternative (only the started one, once one has started). Done behaviors count as
possible, and so does anything but a fallen object while someone works on it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from agents.tree import BehaviorNode, GoalNode, OrNode, TaskTree, TreeNode
from scenarios.goals import at_goal, lifted, tilt_deg, upright
from scenarios.schema import Scenario

__all__ = ["OFF_TABLE_M", "STILL_M", "ZEROED_SIM_S", "Blocked", "Stillness", "TableView", "Verdict", "ZeroClock",
           "judge"]

# An object whose centre is this far (m) below the table top has left the table.
OFF_TABLE_M = 0.1
# Scored under the threshold by every live robot for this long (simulated s), on a table at rest: nobody can grasp it.
ZEROED_SIM_S = 4.0
# An object or effector that moved less than this (m) holds still: nothing a grasp score depends on changed.
STILL_M = 0.005

Vec = Sequence[float]


@dataclass(frozen=True)
class ObjectPose:
    position: Vec
    orientation: Vec


@dataclass(frozen=True)
class TableView:
    """What one robot sees: object poses, the live robots (itself included) with the simulated seconds each has
    scored each object under threshold (robots without scores yet are absent: they might grasp anything) and the
    behaviors each has given up after its last try (known for itself), and whether any person is on the team."""

    objects: Mapping[str, ObjectPose]
    robots: frozenset[str]
    zeroed_for: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    gave_up: Mapping[str, frozenset[str]] = field(default_factory=dict)
    people: bool = False
    grasp_mode: bool = False


@dataclass(frozen=True)
class Blocked:
    """One pending behavior nobody on the team can do, and why."""

    behavior: str
    object: str
    why: str


@dataclass(frozen=True)
class Verdict:
    possible: bool
    blocked: tuple[Blocked, ...] = ()

    def message(self) -> str:
        """One line naming each object and why, for the launcher's summary."""
        return "; ".join(f"{b.object} {b.why} ({b.behavior} cannot be done)" for b in self.blocked)


def judge(tree: TaskTree, scenario: Scenario, view: TableView) -> Verdict:
    """Whether ``tree``'s task can still complete given ``view``; if not, the behaviors that make it impossible."""
    blocked = _judge(tree.root, scenario, view)
    return Verdict(True) if blocked is None else Verdict(False, tuple(blocked))


def _judge(node: TreeNode, scenario: Scenario, view: TableView) -> list[Blocked] | None:
    """None when ``node`` can still be done; otherwise the blocked behaviors under it that prevent it."""
    if node.done:
        return None
    if isinstance(node, BehaviorNode):
        why = _why_not(node, scenario, view)
        return None if why is None else [Blocked(node.name, node.object, why)]
    assert isinstance(node, GoalNode)
    if isinstance(node, OrNode):
        chosen = node.started_alternative()
        verdicts = [_judge(c, scenario, view) for c in ((chosen,) if chosen is not None else node.children)]
        if any(v is None for v in verdicts):
            return None
    else:
        verdicts = [_judge(c, scenario, view) for c in node.children if not c.done]
    out = [b for v in verdicts if v is not None for b in v]
    return out or None


def _why_not(b: BehaviorNode, scenario: Scenario, view: TableView) -> str | None:
    """Why nobody on the team can do pending behavior ``b`` now, or None if someone may."""
    pose = view.objects.get(b.object)
    if pose is None or b.object not in scenario.objects:
        return None
    z = float(pose.position[2])
    if z < scenario.world.table_top - OFF_TABLE_M:
        return "fell off the table"
    if view.people or lifted(scenario, b.object, z):
        return None
    if b.working_by is not None or not view.robots or at_goal(scenario, b.object, pose.position, pose.orientation):
        return None
    unable = [_unable(r, b, scenario, view) for r in sorted(view.robots)]
    if not all(unable):
        return None
    tilt = tilt_deg(pose.orientation)
    tipped = "" if upright(scenario, b.object, pose.orientation) else f"tipped over ({tilt:.0f} deg), "
    return f"{tipped}is beyond every live robot ({'; '.join(str(u) for u in unable)})"


def _unable(robot: str, b: BehaviorNode, scenario: Scenario, view: TableView) -> str | None:
    """Why ``robot`` will not do ``b``: it gave up on it, or (grasp score mode) it has no grasp of its object."""
    if b.name in view.gave_up.get(robot, frozenset()):
        return f"{robot} gave up on it"
    zeroed = view.zeroed_for.get(robot, {}).get(b.object)
    if view.grasp_mode and zeroed is not None and zeroed >= ZEROED_SIM_S:
        return f"{robot} scored it under {scenario.metric.min_grasp_score:g} for {ZEROED_SIM_S:g} s simulated"
    return None


class ZeroClock:
    """Since when (the simulated time of their frames) each robot has scored each object under ``threshold``."""

    def __init__(self, threshold: float) -> None:
        self.threshold = threshold
        self._since: dict[str, dict[str, float]] = {}
        self._latest: dict[str, float] = {}

    def observe(self, robot: str, sim_time: float, scores: Mapping[str, float], objects: Iterable[str]) -> None:
        """Take one robot's scores from the frame at ``sim_time``; an object missing from ``scores`` scores 0."""
        if not math.isfinite(sim_time) or sim_time < self._latest.get(robot, -math.inf):
            return
        self._latest[robot] = sim_time
        since = self._since.setdefault(robot, {})
        for obj in objects:
            score = scores.get(obj, 0.0)
            if score > 0 and score >= self.threshold:
                since.pop(obj, None)
            else:
                since.setdefault(obj, sim_time)

    def forget(self, robot: str) -> None:
        self._since.pop(robot, None)
        self._latest.pop(robot, None)

    def zeroed_for(self, robots: Iterable[str], not_before: float) -> dict[str, dict[str, float]]:
        """Per robot with scores, how long (simulated s, up to its latest frame) each object has been under threshold,
        counted from ``not_before`` at the earliest: a zero before the table came to rest may since have changed."""
        out: dict[str, dict[str, float]] = {}
        for r in robots:
            if r not in self._latest:
                continue
            latest = self._latest[r]
            out[r] = {obj: max(0.0, latest - max(t, not_before)) for obj, t in self._since.get(r, {}).items()}
        return out


class Stillness:
    """The simulated time the table last changed: anything moving more than ``STILL_M``, or anyone working."""

    def __init__(self) -> None:
        self.since = 0.0
        self._seen: dict[str, Vec] = {}

    def observe(self, sim_time: float, positions: Mapping[str, Vec], busy: bool = False) -> None:
        moved = busy or set(positions) != set(self._seen) or any(
            not math.dist(p, self._seen[k]) < STILL_M for k, p in positions.items()
        )
        if moved:
            self.since = sim_time
            self._seen = dict(positions)
