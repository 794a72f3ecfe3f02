"""How a simulated person moves, chooses and answers: pure functions of the task tree, the policy and a seeded RNG.

Hand paths are human-like: a minimum-jerk (bell-shaped) speed profile along a curve that bulges sideways
(``curvature`` x length, random side), lifts over the table and comes down onto its end point, with a few
millimetres of smooth jitter and a duration drawn from distance / speed with timing noise. Choices follow the
task's constraints through the person's own ``TaskTree``; every random draw comes from the caller's generator.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from agents.tree import OrNode, TaskTree, ThenNode, TreeNode
from bus.vocabulary import Decision
from scenarios.schema import HumanPolicy, HumanStep

MIN_DURATION = 0.3
REACH_LIFT = 0.06
CARRY_LIFT = 0.12
REACH_RAMP = 0.35
CARRY_RAMP = 0.25
CLEARANCE = 0.03
JITTER_SD = 0.0015
JITTER_MODES = (2, 3, 4, 5)
DENSE = 400

__all__ = [
    "Choice",
    "Decision",
    "answer",
    "blocked",
    "carry_path",
    "choose",
    "clearance_lift",
    "enabled",
    "min_jerk",
    "reach_path",
    "reaction_delay",
]


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Fraction of the way covered at normalised time ``tau`` in [0, 1] by a minimum-jerk movement."""
    t = np.clip(tau, 0.0, 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t * t)


def _lift_profile(u: np.ndarray, ramp: float) -> np.ndarray:
    """0 at both ends, 1 in the middle: smoothstep ramps of width ``ramp`` (0.5 gives a single hump)."""
    x = np.clip(np.minimum(u, 1.0 - u) / ramp, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _human_path(
    start: ArrayLike, end: ArrayLike, speed: float, curvature: float, timing_noise: float,
    rng: np.random.Generator, rate_hz: float, lift: float, ramp: float,
) -> tuple[np.ndarray, float]:
    a, b = np.asarray(start, float), np.asarray(end, float)
    chord = b - a
    length = float(np.linalg.norm(chord))
    side = 1.0 if rng.random() < 0.5 else -1.0
    coeffs = rng.standard_normal((len(JITTER_MODES), 3)) * JITTER_SD
    noise = float(rng.standard_normal())
    if length < 1e-6:
        return np.vstack([a, b]), MIN_DURATION
    horiz = np.array([chord[0], chord[1], 0.0])
    if np.linalg.norm(horiz) < 1e-6:
        horiz = np.array([1.0, 0.0, 0.0])
    lateral = np.cross([0.0, 0.0, 1.0], horiz / np.linalg.norm(horiz))
    u = np.linspace(0.0, 1.0, DENSE)
    curve = a + np.outer(u, chord)
    curve += np.outer(np.sin(math.pi * u) * curvature * length * side, lateral)
    curve[:, 2] += lift * _lift_profile(u, ramp)
    for k, c in zip(JITTER_MODES, coeffs, strict=True):
        curve += np.outer(np.sin(k * math.pi * u), c / k)
    seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    duration = arc[-1] / speed * max(0.5, 1.0 + timing_noise * noise)
    duration = max(MIN_DURATION, duration)
    n = max(2, int(round(duration * rate_hz)) + 1)
    s = min_jerk(np.linspace(0.0, 1.0, n)) * arc[-1]
    uu = np.interp(s, arc, u)
    pts = np.column_stack([np.interp(uu, u, curve[:, k]) for k in range(3)])
    pts[0], pts[-1] = a, b
    return pts, float(duration)


def reach_path(
    start: ArrayLike, target: ArrayLike, speed: float, curvature: float, timing_noise: float,
    rng: np.random.Generator, rate_hz: float = 60.0, lift: float = REACH_LIFT,
) -> tuple[np.ndarray, float]:
    """A human-like reach from ``start`` to ``target`` (the hand's end point, just above the object): waypoints
    (N x 3, equally spaced in time at ``rate_hz``) and the duration in seconds. It rises by ``lift`` over the first
    third of the way and comes down onto the target over the last, so the hand approaches the object from above."""
    return _human_path(start, target, speed, curvature, timing_noise, rng, rate_hz, lift, REACH_RAMP)


def carry_path(
    start: ArrayLike, goal: ArrayLike, speed: float, curvature: float, timing_noise: float,
    rng: np.random.Generator, rate_hz: float = 60.0, lift: float = CARRY_LIFT,
) -> tuple[np.ndarray, float]:
    """Carrying a held object from ``start`` (the hand over it) to ``goal`` (the hand where the object sits just above
    the table at its goal): lift ``lift`` early, move across, lower at the end."""
    return _human_path(start, goal, speed, curvature, timing_noise, rng, rate_hz, lift, CARRY_RAMP)


def clearance_lift(
    start_z: float, end_z: float, obstacle_top: float, below: float, minimum: float, margin: float = CLEARANCE,
) -> float:
    """The lift a path needs so that, cruising, whatever hangs ``below`` the hand's centre passes ``margin`` over the
    highest obstacle top (absolute z), and never less than ``minimum``."""
    return max(minimum, obstacle_top + margin + below - max(start_z, end_z))


def reaction_delay(policy: HumanPolicy, rng: np.random.Generator) -> float:
    """Seconds a person takes to react before the next choice: normal(reaction_s, reaction_sd), never negative."""
    return max(0.0, float(rng.normal(policy.reaction_s, policy.reaction_sd)))


# ---------------------------------------------------------------------------------------------- choosing
Blocked = Literal["done", "excluded", "order"]


def blocked(tree: TaskTree, name: str) -> Blocked | None:
    """Why the task's constraints keep behavior ``name`` from starting now, ignoring who works on it: "done",
    "excluded" (another alternative of an enclosing OR has started) or "order" (a THEN predecessor is not done)."""
    node = tree.behaviors[name]
    if node.done:
        return "done"
    why: Blocked | None = None
    child: TreeNode = node
    parent = node.parent
    while parent is not None:
        if isinstance(parent, OrNode):
            alt = parent.started_alternative()
            if alt is not None and alt is not child:
                return "excluded"
        elif isinstance(parent, ThenNode):
            for c in parent.children:
                if c is child:
                    break
                if not c.done:
                    why = "order"
        child, parent = parent, parent.parent
    return why


def enabled(tree: TaskTree, name: str) -> bool:
    """The task's constraints allow ``name`` to start now (whoever may be working on it)."""
    return blocked(tree, name) is None


@dataclass(frozen=True)
class Choice:
    """The person's next behavior; ``step`` is the script step it came from (None: preference or chance)."""

    node: str
    object: str
    step: int | None = None
    wait_s: float = 0.0
    script: HumanStep | None = None


def _behavior_for(tree: TaskTree, obj: str) -> str | None:
    names = [n for n, b in tree.behaviors.items() if b.object == obj]
    for n in names:
        if blocked(tree, n) is None:
            return n
    for n in names:
        if blocked(tree, n) not in ("done", "excluded"):
            return n
    return names[0] if names else None


def choose(
    tree: TaskTree, policy: HumanPolicy, taken: Collection[str], rng: np.random.Generator, step: int = 0,
) -> Choice | None:
    """The person's next behavior, or None to wait for the task to move on.

    Script steps from index ``step`` come first: a step whose behavior is done, in ``taken`` or excluded is skipped.
    A scripted step is deliberate: the person goes for it even if a robot is seen working on it (that is how the
    script reproduces a conflict). While the next step waits for its THEN predecessors, or past the script's end,
    the person takes the first eligible behavior on a preferred object, else a seeded random eligible one (never
    one a robot is seen working on, nor one a later script step holds).
    """
    later: set[str] = set()
    for i in range(step, len(policy.script)):
        s = policy.script[i]
        node = _behavior_for(tree, s.object)
        if node is None or node in taken:
            continue
        why = blocked(tree, node)
        if why in ("done", "excluded"):
            continue
        if why == "order":
            later.update(n for n in (_behavior_for(tree, x.object) for x in policy.script[i:]) if n is not None)
            break
        return Choice(node, s.object, i, s.wait_s, s)
    eligible = [n for n in tree.eligible() if n not in taken and n not in later]
    if not eligible:
        return None
    for obj in policy.preferences:
        for n in eligible:
            if tree.behaviors[n].object == obj:
                return Choice(n, obj)
    n = eligible[int(rng.integers(len(eligible)))]
    return Choice(n, tree.behaviors[n].object)


def answer(policy: HumanPolicy, step_or_node: HumanStep | str | None, rng: np.random.Generator) -> Decision:
    """How the person answers "do you continue with this?": the script step's own answer first (a step, or the
    object / node name of one), else the policy's; "random" is a seeded coin."""
    step = step_or_node
    if isinstance(step, str):
        step = next((s for s in policy.script if step in (s.object, f"PLACE-{s.object}")), None)
    if step is not None and step.answer is not None:
        return step.answer
    if policy.answer == "random":
        return "continue" if rng.random() < 0.5 else "concede"
    return policy.answer
