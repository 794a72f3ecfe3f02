"""When one robot's grasp score of an object must be computed again, and when the kept one still holds.

A score depends on the object's own pose and view, on the bodies near enough to fall in its crop (other objects
and arms, as obstacles for the candidates) and on the objects standing in its arm's way (the planner's obstacles
between the arm's shoulder, the object and its goal). The world state gives all but the view exactly, so a score
is kept while none of them moved beyond noise and the camera shows the object no better than when it was scored;
pure state, no bus, no pybullet.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Vector = NDArray[np.float64]

# m: a resting object's world pose jitters by far less; the depth noise (1-2 mm at the table) is seen only through
# the crop, whose score this tolerance keeps. An object moved 2 cm is scored again.
MOVED_M = 0.005
TURNED_COS = math.cos(math.radians(3.0))  # an object tilted further than this since it was scored has moved
# m: a neighbour this much beyond the two bodies' radii is outside the crop's obstacle ball (``ObjectCrops``'s
# obstacle_margin 6 cm, plus slack for the crop centre's offset from the true one)
NEIGHBOUR_M = 0.08
# m: an effector moving within this of an object may bring its links into the crop or the view; an arm at work (busy
# with a pick-and-place) counts once it is done: its links pass through crops for seconds, a score taken then is of
# a view it spoils (the module keeps the better view's grasp meanwhile), and a knocked object is "moved" anyway
ARM_NEAR_M = 0.30
# m: an obstacle within this (plus its radius) of the segments shoulder-object and object-goal may stand in the
# planned path of the arm and of the object it carries
CORRIDOR_M = 0.15
BETTER_VIEW = 1.0 / 0.85  # a view with this share more pixels than the scored one (``OCCLUDED``'s inverse)
BETTER_VIEW_PIXELS = 30  # ... and at least this many more (an object hardly seen gains a few pixels by noise)
SETTLING_FRAMES = 3  # scorings in a row in one situation before its score is kept (the module's median window)
# score points: two scorings in one situation this close settle it. The median of three lies between the two others
# whatever the third gives, so the third would move the kept score by no more than this.
SETTLED_WITHIN = 5.0


@dataclass(frozen=True)
class Surroundings:
    """What one object's score depends on as of one frame (world frame, m): its pose (position and up axis), the
    pixels the camera sees of it, the other objects' true positions, where the planner's obstacles stand (an
    object in a hand stands at its goal there), where each arm's effector is and which arms are at work."""

    position: Vector
    up: Vector
    pixels: int
    others: Mapping[str, Vector]
    obstacles: Mapping[str, Vector]
    arms: Mapping[str, Vector]
    busy: frozenset[str] = frozenset()  # arms executing a command now


@dataclass(frozen=True)
class Reach:
    """The fixed geometry of one object for one robot: its bounding radius, its goal, the arm's shoulder."""

    radius: float
    goal: Vector
    shoulder: Vector


def _moved(before: Vector, now: Vector) -> bool:
    return float(np.linalg.norm(now - before)) > MOVED_M


def _segment_distance(point: Vector, a: Vector, b: Vector) -> float:
    ab = b - a
    t = float(np.clip((point - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(point - (a + t * ab)))


def change(
    before: Surroundings, now: Surroundings, reach: Reach, radii: Mapping[str, float]
) -> str | None:
    """Why a score computed in ``before`` no longer holds in ``now`` (a short reason), or None if it does.
    ``radii`` gives the other objects' bounding radii (m; 0 for one not given)."""
    if _moved(before.position, now.position) or float(before.up @ now.up) < TURNED_COS:
        return "moved"
    if now.pixels > max(before.pixels * BETTER_VIEW, before.pixels + BETTER_VIEW_PIXELS):
        return "seen better"
    here = now.position
    for name, at in now.others.items():
        was = before.others.get(name)
        if was is None or _moved(was, at):
            near = reach.radius + radii.get(name, 0.0) + NEIGHBOUR_M
            if was is None or min(float(np.linalg.norm(at - here)), float(np.linalg.norm(was - here))) < near:
                return f"{name} moved beside it"
    for name, at in now.arms.items():
        was = before.arms.get(name)
        if name in now.busy:
            continue
        if was is None or _moved(was, at):
            if was is None or min(float(np.linalg.norm(at - here)), float(np.linalg.norm(was - here))) < ARM_NEAR_M:
                return f"arm {name} moved near it"
    for name, at in now.obstacles.items():
        was = before.obstacles.get(name)
        if was is None or _moved(was, at):
            corridor = CORRIDOR_M + radii.get(name, 0.0)
            for where in (at,) if was is None else (at, was):
                if min(_segment_distance(where, reach.shoulder, here), _segment_distance(where, here, reach.goal)) \
                        < corridor:
                    return f"{name} moved in its arm's way"
    return None


@dataclass
class _Scored:
    anchor: Surroundings
    frames: int
    scores: list[float]

    def settled(self) -> bool:
        if self.frames >= SETTLING_FRAMES:
            return True
        return self.frames >= 2 and abs(self.scores[-1] - self.scores[-2]) <= SETTLED_WITHIN


@dataclass
class Rescoring:
    """Which objects one grasp module must score in a frame: those whose situation changed (``change``) since
    they were last scored, and those scored fewer than ``SETTLING_FRAMES`` times in the present one (so that the
    module's median over its last frames is of this situation only), unless its last two scores there agree
    within ``SETTLED_WITHIN``."""

    reach: Mapping[str, Reach]
    radii: Mapping[str, float]
    scored_in: dict[str, _Scored] = field(default_factory=dict)

    def due(self, name: str, now: Surroundings) -> str | None:
        """Why ``name`` must be scored in ``now`` (None: its kept score holds)."""
        kept = self.scored_in.get(name)
        if kept is None:
            return "never scored"
        reason = change(kept.anchor, now, self.reach[name], self.radii)
        if reason is not None:
            return reason
        return None if kept.settled() else "settling"

    def scored(self, name: str, now: Surroundings, score: float) -> None:
        """Record that ``name`` was scored ``score`` (that frame's own, before any smoothing) in ``now``."""
        kept = self.scored_in.get(name)
        if kept is None or change(kept.anchor, now, self.reach[name], self.radii) is not None:
            self.scored_in[name] = _Scored(now, 1, [score])
        else:
            kept.frames += 1
            kept.scores.append(score)

    def forget(self, name: str) -> None:
        """``name`` was not scored (in a hand, at its goal): its next scoring starts afresh."""
        self.scored_in.pop(name, None)
