"""A person's hand in the simulation: a light, high-friction box tied to the world by a JOINT_FIXED constraint.

The constraint's pivot is moved every physics step (``changeConstraint``, force-limited), so the hand tracks its
commanded path smoothly and pushes objects through real contact. ``HandCommand`` semantics:

* ``move``: follow ``path`` over ``duration`` simulated seconds. Waypoint ``i`` of ``N`` is due at
  ``duration * i / (N - 1)`` (a single waypoint is reached from the current target at ``duration``); the target
  is interpolated per physics step, so the motion does not depend on the server's ``--speed``. The command
  completes when time is up and the hand has settled (within ``SETTLE_TOL``, at most ``SETTLE_MAX_SIM_S`` more).
  A new ``move`` supersedes a running one (which is answered ``ok=False``, "superseded").
* ``grasp``: weld ``object`` to the hand where it is, if its surface is within ``GRASP_REACH`` of the hand's.
* ``release``: remove the weld; the object falls the last few millimetres and rests where the hand put it.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike

from bus.messages import HandCommand, HandResult, HandSample, Pose
from scenarios.goals import rest_height, upright
from scenarios.schema import HAND_SIZE, HumanSpec
from world.geometry import yaw_quaternion
from world.scene import Scene, wake

HAND_MASS = 0.3
HAND_FORCE = 50.0
HAND_FRICTION = dict(lateralFriction=1.2, spinningFriction=0.002, rollingFriction=0.0005)
HAND_COLOR = (0.95, 0.75, 0.6, 1.0)
WELD_FORCE = 200.0
GRASP_REACH = 0.06
REST_INSET = 0.15
REST_HEIGHT = 0.12
SETTLE_TOL = 0.005
SETTLE_MAX_SIM_S = 0.5
# Samples of a hand's track repeated in every world state (0.5 s at 30 Hz): enough to bridge lost or late states.
TRACK_KEEP = 15


def rest_position(
    base: Sequence[float], table_min: ArrayLike, table_max: ArrayLike, table_top: float,
    inset: float = REST_INSET, height: float = REST_HEIGHT,
) -> tuple[float, float, float]:
    """Where a person's hand rests: on the line from their seat (x, y, yaw°) in the direction they face, ``inset``
    inside the table edge they sit at, ``height`` above the table top (``table_min``/``table_max``: its x, y extent)."""
    x, y, yaw = float(base[0]), float(base[1]), math.radians(float(base[2]))
    d = np.array([math.cos(yaw), math.sin(yaw)])
    lo, hi = np.asarray(table_min, float)[:2], np.asarray(table_max, float)[:2]
    start = np.array([x, y])
    enter = 0.0
    for k in range(2):
        if abs(d[k]) < 1e-9:
            continue
        t0, t1 = (lo[k] - start[k]) / d[k], (hi[k] - start[k]) / d[k]
        enter = max(enter, min(t0, t1))
    xy = start + d * (enter + inset)
    xy = np.clip(xy, lo + 0.02, hi - 0.02)
    return float(xy[0]), float(xy[1]), float(table_top + height)


@dataclass
class HandMove:
    """A running ``move``: its command, waypoints, when it started (simulated seconds) and tracking figures."""

    command: HandCommand
    path: np.ndarray
    start: float
    duration: float
    settle_from: float | None = None
    max_error: float = 0.0


@dataclass
class Hand:
    """One person's hand body, its constraint, what it holds, and the move it is executing."""

    human: str
    body: int
    constraint: int
    rest: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    target: np.ndarray
    holding: str | None = None
    weld: int | None = None
    ghost: str | None = None  # released, but not yet apart: no collision with it until then
    move: HandMove | None = None
    done: list[HandResult] = field(default_factory=list)


def _table_extent(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    cid = scene.client
    lo, hi = (np.array(v, float) for v in p.getAABB(scene.table, -1, physicsClientId=cid))
    for link in range(p.getNumJoints(scene.table, physicsClientId=cid)):
        a, b = p.getAABB(scene.table, link, physicsClientId=cid)
        lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    return lo, hi


def add_hand(scene: Scene, spec: HumanSpec) -> Hand:
    """Create ``spec``'s hand at its rest pose above the table, facing the way the person faces."""
    cid = scene.client
    lo, hi = _table_extent(scene)
    rest = rest_position(spec.base, lo, hi, scene.table_top)
    orn = yaw_quaternion(spec.base[2])
    half = [s / 2 for s in HAND_SIZE]
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=list(HAND_COLOR), physicsClientId=cid)
    body = p.createMultiBody(
        baseMass=HAND_MASS, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis, basePosition=rest,
        baseOrientation=orn, physicsClientId=cid,
    )
    p.changeDynamics(body, -1, **HAND_FRICTION, physicsClientId=cid)
    cons = p.createConstraint(
        body, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], rest, childFrameOrientation=orn, physicsClientId=cid,
    )
    p.changeConstraint(cons, rest, jointChildFrameOrientation=orn, maxForce=HAND_FORCE, physicsClientId=cid)
    return Hand(spec.name, body, cons, rest, orn, np.array(rest, float))


class HandController:
    """Executes every person's hand commands, one physics step at a time, inside the world server's step loop."""

    def __init__(self, scene: Scene, hands: dict[str, Hand], keep: int = TRACK_KEEP) -> None:
        self.scene = scene
        self.cid = scene.client
        self.hands = hands
        self._track: dict[str, deque[HandSample]] = {name: deque(maxlen=keep) for name in hands}

    def record(self, now: float) -> None:
        """One hand-tracker sample of every hand at simulated time ``now``."""
        for name, hand in self.hands.items():
            pos = p.getBasePositionAndOrientation(hand.body, physicsClientId=self.cid)[0]
            self._track[name].append(HandSample(t=now, position=tuple(pos)))

    def track(self) -> dict[str, list[HandSample]]:
        """Every hand's last samples, oldest first."""
        return {name: list(samples) for name, samples in self._track.items()}

    def pose(self, human: str) -> Pose:
        pos, orn = p.getBasePositionAndOrientation(self.hands[human].body, physicsClientId=self.cid)
        return Pose(position=tuple(pos), orientation=tuple(orn))

    def poses(self) -> dict[str, Pose]:
        return {name: self.pose(name) for name in self.hands}

    def _result(self, hand: Hand, cmd: HandCommand, ok: bool, detail: str) -> HandResult:
        return HandResult(
            request_id=cmd.request_id, human=hand.human, action=cmd.action, ok=ok, detail=detail,
            hand=self.pose(hand.human),
        )

    def command(self, cmd: HandCommand, now: float, busy_objects: Collection[str] = ()) -> list[HandResult]:
        """Start or execute one command; returns the results due right away (a superseded move, grasp, release)."""
        hand = self.hands.get(cmd.human)
        if hand is None:
            return [HandResult(request_id=cmd.request_id, human=cmd.human, action=cmd.action, ok=False,
                               detail=f"no hand for {cmd.human!r}")]
        out: list[HandResult] = []
        if cmd.action == "move":
            if not cmd.path:
                return [self._result(hand, cmd, False, "a move needs at least one waypoint")]
            if hand.move is not None:
                out.append(self._result(hand, hand.move.command, False, f"superseded by {cmd.request_id}"))
            path = np.asarray(cmd.path, float)
            if len(path) == 1:
                path = np.vstack([hand.target, path])
            hand.move = HandMove(cmd, path, now, float(cmd.duration))
            if cmd.duration <= 0:
                hand.target = path[-1].copy()
                self._pin(hand)
            return out
        if cmd.action == "hold":
            if hand.move is not None:
                out.append(self._result(hand, hand.move.command, False, f"superseded by {cmd.request_id}"))
                hand.move = None
            hand.target = np.asarray(p.getBasePositionAndOrientation(hand.body, physicsClientId=self.cid)[0], float)
            self._pin(hand)
            out.append(self._result(hand, cmd, True, "holding"))
            return out
        if cmd.action == "grasp":
            out.append(self._grasp(hand, cmd, busy_objects))
        else:
            out.append(self._release(hand, cmd))
        return out

    def _grasp(self, hand: Hand, cmd: HandCommand, busy_objects: Collection[str]) -> HandResult:
        if hand.holding is not None:
            return self._result(hand, cmd, False, f"already holding {hand.holding}")
        if cmd.object is None or cmd.object not in self.scene.objects:
            return self._result(hand, cmd, False, f"no object {cmd.object!r}")
        if cmd.object in busy_objects:
            return self._result(hand, cmd, False, f"{cmd.object} is being handled by a robot")
        for other in self.hands.values():
            if other.holding == cmd.object:
                return self._result(hand, cmd, False, f"{cmd.object} is held by {other.human}")
        obj = self.scene.objects[cmd.object]
        pts = p.getClosestPoints(hand.body, obj, GRASP_REACH, physicsClientId=self.cid)
        if not pts:
            hp, _ = p.getBasePositionAndOrientation(hand.body, physicsClientId=self.cid)
            op, _ = p.getBasePositionAndOrientation(obj, physicsClientId=self.cid)
            gap = float(np.linalg.norm(np.subtract(hp, op)))
            return self._result(hand, cmd, False, f"{cmd.object} out of reach: centres {gap * 100:.1f} cm apart, "
                                                  f"surfaces more than {GRASP_REACH * 100:.0f} cm")
        gap = min(pt[8] for pt in pts)
        p.setCollisionFilterPair(hand.body, obj, -1, -1, 0, physicsClientId=self.cid)
        if hand.ghost == cmd.object:
            hand.ghost = None
        righted = self._right(cmd.object)
        hp, ho = p.getBasePositionAndOrientation(hand.body, physicsClientId=self.cid)
        op, oo = p.getBasePositionAndOrientation(obj, physicsClientId=self.cid)
        ip, io = p.invertTransform(hp, ho)
        rel_pos, rel_orn = p.multiplyTransforms(ip, io, op, oo)
        wake(self.cid, obj)
        weld = p.createConstraint(
            hand.body, -1, obj, -1, p.JOINT_FIXED, [0, 0, 0], rel_pos, [0, 0, 0], parentFrameOrientation=rel_orn,
            physicsClientId=self.cid,
        )
        p.changeConstraint(weld, maxForce=WELD_FORCE, physicsClientId=self.cid)
        hand.weld, hand.holding = weld, cmd.object
        return self._result(hand, cmd, True, f"holding {cmd.object} ({max(gap, 0.0) * 1000:.0f} mm from the hand)"
                                             + (", stood it up" if righted else ""))

    def _right(self, name: str) -> bool:
        """A person who picks up a fallen object stands it up: the simulation rights it where it lies (keeping its
        heading) before the hand holds it; True if it had to."""
        obj = self.scene.objects[name]
        pos, orn = p.getBasePositionAndOrientation(obj, physicsClientId=self.cid)
        if upright(self.scene.scenario, name, orn):
            return False
        yaw = p.getEulerFromQuaternion(orn)[2]
        at = (pos[0], pos[1], rest_height(self.scene.scenario, name) + 0.002)
        p.resetBasePositionAndOrientation(obj, at, p.getQuaternionFromEuler((0.0, 0.0, yaw)), physicsClientId=self.cid)
        p.resetBaseVelocity(obj, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), physicsClientId=self.cid)
        return True

    def _release(self, hand: Hand, cmd: HandCommand) -> HandResult:
        if hand.holding is None:
            return self._result(hand, cmd, True, "nothing held")
        held = hand.holding
        self.drop(hand)
        return self._result(hand, cmd, True, f"released {held}")

    def drop(self, hand: Hand) -> None:
        """Remove the hand's weld, if any, and let it collide with what it held again."""
        if hand.weld is not None:
            p.removeConstraint(hand.weld, physicsClientId=self.cid)
        if hand.holding is not None:
            hand.ghost = hand.holding  # collides again once apart: an object stood up in the hand may overlap it
            self._unghost(hand)
        hand.weld, hand.holding = None, None

    def _unghost(self, hand: Hand) -> None:
        if hand.ghost is None:
            return
        obj = self.scene.objects[hand.ghost]
        if not p.getClosestPoints(hand.body, obj, 0.002, physicsClientId=self.cid):
            p.setCollisionFilterPair(hand.body, obj, -1, -1, 1, physicsClientId=self.cid)
            hand.ghost = None

    def _pin(self, hand: Hand) -> None:
        p.changeConstraint(
            hand.constraint, hand.target.tolist(), jointChildFrameOrientation=hand.orientation, maxForce=HAND_FORCE,
            physicsClientId=self.cid,
        )

    def advance(self, now: float) -> list[HandResult]:
        """Set every hand's target for simulated time ``now`` (before a physics step); returns completed moves."""
        out: list[HandResult] = []
        for hand in self.hands.values():
            self._unghost(hand)
            mv = hand.move
            if mv is None:
                continue
            t = now - mv.start
            actual = np.asarray(p.getBasePositionAndOrientation(hand.body, physicsClientId=self.cid)[0])
            if mv.settle_from is None:
                mv.max_error = max(mv.max_error, float(np.linalg.norm(actual - hand.target)))
            if t < mv.duration and len(mv.path) > 1:
                s = t / mv.duration * (len(mv.path) - 1)
                i = min(int(s), len(mv.path) - 2)
                f = s - i
                hand.target = mv.path[i] * (1.0 - f) + mv.path[i + 1] * f
                self._pin(hand)
                continue
            if mv.settle_from is None:
                mv.settle_from = now
                hand.target = mv.path[-1].copy()
                self._pin(hand)
            err = float(np.linalg.norm(actual - hand.target))
            if err <= SETTLE_TOL or now - mv.settle_from >= SETTLE_MAX_SIM_S:
                hand.move = None
                detail = (f"tracking error max {mv.max_error * 1000:.1f} mm, final {err * 1000:.1f} mm, "
                          f"settled in {(now - mv.settle_from) * 1000:.0f} ms")
                out.append(self._result(hand, mv.command, err <= 2 * SETTLE_TOL, detail))
        return out


def build_hands(scene: Scene) -> HandController:
    """A hand for each person of the scene's scenario, ready to be stepped by the world server."""
    return HandController(scene, {h.name: add_hand(scene, h) for h in scene.scenario.humans})


__all__ = [
    "GRASP_REACH", "HAND_SIZE", "Hand", "HandController", "REST_HEIGHT", "add_hand", "build_hands", "rest_position",
]
