"""Where an arm goes for one pick-and-place: joint waypoints for the approach, the lift, the carry and the
put-down, planned over an ``IKSolver`` alone (no physics stepping).

One planner for the arm that executes (``world.motion``) and for the grasp module's reachability filter
(``grasping.filters.Delivery``): a grasp the filter lets through is one the arm can carry out, because both
ask the same question with the same seeds. Poses follow the grasp-frame convention of ``world.geometry``
(each model's grasp frame, ``world.arms``: z = approach, y = closing axis).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bus.messages import Pose
from world.geometry import approach_axis, flipped, frame_quat, quat_to_matrix, yawed
from world.ik import Contact, IKSolver

APPROACH = 0.10
SIDE_APPROACH = 0.07
HOVER = 0.08
CARRY_CLEARANCE = 0.17
PLACE_GAP = 0.004
# Turns (rad) about a stood-up object's vertical tried for its put-down, in order: stood up, the hand often comes
# in sideways, and which side of the object an arm reaches at table height depends on where it stands.
STAND_UP_SPINS = tuple(math.radians(a) for a in (0, 90, -90, 180, 45, -45, 135, -135))


class MotionAbort(Exception):
    """A phase could not be planned or continued; carries the failure detail, and the objects the arm would have
    hit on some try (``blockers``): the answer holds for as long as they stand where they stand, whatever the
    other objects do (IK and the table refused the other tries)."""

    def __init__(self, detail: str, blockers: frozenset[str] = frozenset()) -> None:
        super().__init__(detail)
        self.blockers = blockers


def _blockers(*hits: Contact | None) -> frozenset[str]:
    return frozenset(h.name for h in hits if h is not None and h.name is not None)


@dataclass(frozen=True)
class Site:
    """What the planner needs of the world: the robot's base (x, y, z), the goal (x, y), the height at which
    the object's centre rests on the table, and, for an object lying on its side, the rotation (3x3, world
    frame, ``world.geometry.stand_up``) that stands it up: the hand turns it so as it carries it."""

    base: tuple[float, float, float]
    goal: tuple[float, float]
    rest_z: float
    stand_up: tuple[tuple[float, ...], ...] | None = None


@dataclass
class GraspPlan:
    grasp: Pose  # as it will be executed (the jaws maybe flipped half a turn)
    down: list[NDArray[np.float64]]  # sideways only: from the hover straight down to the pre-grasp
    approach: list[NDArray[np.float64]]  # the final straight move onto the object
    q_hover: NDArray[np.float64]


@dataclass
class PlacePlan:
    up: list[NDArray[np.float64]]
    carry: list[NDArray[np.float64]]
    lower: list[NDArray[np.float64]]
    # the put-down with the object held higher and lower (margin)
    spare: list[NDArray[np.float64]] = field(default_factory=list)
    spin: float = 0.0  # ``place_poses``' turn about the object at the goal


def checked(grasping: GraspPlan, placing: PlacePlan) -> list[NDArray[np.float64]]:
    """The configurations of a plan whose contact the planner checked: while they are clear of the objects where
    these now stand, the planner plans that pick-and-place again (IK and the table answer as before)."""
    return [grasping.approach[-1], grasping.down[-1] if grasping.down else grasping.q_hover, placing.lower[-1],
            *placing.spare]


def pose(pos: ArrayLike, orn: ArrayLike) -> Pose:
    """A ``Pose`` of any position and quaternion (arrays, tuples)."""
    x, y, z = (float(v) for v in np.asarray(pos, dtype=float).reshape(3))
    qx, qy, qz, qw = (float(v) for v in np.asarray(orn, dtype=float).reshape(4))
    return Pose(position=(x, y, z), orientation=(qx, qy, qz, qw))


def offset(p: Pose, dz: float = 0.0, along: float = 0.0) -> Pose:
    """``p`` moved ``along`` its approach axis and ``dz`` up."""
    z = approach_axis(p.orientation)
    return pose(np.asarray(p.position) + along * z + np.array([0.0, 0.0, dz]), p.orientation)


def sideways(rotation: NDArray[np.float64]) -> bool:
    """Whether a grasp frame (3x3, z = approach) approaches sideways rather than from above."""
    return abs(float(rotation[2, 2])) < 0.7


def pregrasp_distance(rotation: NDArray[np.float64]) -> float:
    """How far back along the approach the arm starts its final straight move onto the object."""
    return SIDE_APPROACH if sideways(rotation) else APPROACH


def place_poses(grasp: Pose, held_offset: NDArray[np.float64], site: Site, spin: float = 0.0
                ) -> tuple[Pose, Pose, Pose]:
    """Lift (straight up from the grasp), above the goal, and the put-down: the hand turned about the base as far
    as the object travels, so the grip relative to the robot stays as it was picked, and ``spin`` further about
    the object's vertical. An object lying on its side is first turned by ``site.stand_up`` (``ik.path`` slerps
    the turn over the carry)."""
    start_xy = np.asarray(grasp.position[:2]) - held_offset[:2]
    a0 = math.atan2(start_xy[1] - site.base[1], start_xy[0] - site.base[0])
    a1 = math.atan2(site.goal[1] - site.base[1], site.goal[0] - site.base[0])
    turn = a1 - a0 + spin
    held, hand = np.asarray(held_offset, dtype=float), grasp.orientation
    if site.stand_up is not None:
        righting = np.asarray(site.stand_up, dtype=float)
        turned_hand = righting @ quat_to_matrix(hand)
        held, hand = righting @ held, frame_quat(turned_hand[:, 0], turned_hand[:, 1], turned_hand[:, 2])
    c, s = math.cos(turn), math.sin(turn)
    turned = np.array([c * held[0] - s * held[1], s * held[0] + c * held[1], held[2]])
    orn = yawed(hand, turn)
    at = np.array([site.goal[0], site.goal[1], site.rest_z + PLACE_GAP]) + turned
    return offset(grasp, dz=CARRY_CLEARANCE), pose(at + np.array([0.0, 0.0, CARRY_CLEARANCE]), orn), pose(at, orn)


def plan_grasp(ik: IKSolver, robot: str, grasp: Pose, seed: ArrayLike, obj: str | None = None) -> GraspPlan:
    """The approach to ``grasp`` of object ``obj`` from IK seed ``seed``, either jaw flip; raises ``MotionAbort``."""
    side = sideways(quat_to_matrix(grasp.orientation))
    why = "IK unreachable: grasp"
    blockers: frozenset[str] = frozenset()
    for orn in (grasp.orientation, flipped(grasp.orientation)):
        g = pose(grasp.position, orn)
        pre = offset(g, along=-pregrasp_distance(quat_to_matrix(g.orientation)))
        hover = offset(pre, dz=HOVER) if side else pre
        q_grasp = ik.solve(robot, g.position, g.orientation, [seed])
        if q_grasp is None:
            continue
        q_pre = ik.solve(robot, pre.position, pre.orientation, [q_grasp, seed])
        q_hover = ik.solve(robot, hover.position, hover.orientation, [q_pre, seed]) if q_pre is not None else None
        if q_hover is None:
            continue
        down = ik.path(robot, hover, pre, q_hover) if side else []
        if down is None:
            continue
        approach = ik.path(robot, pre, g, down[-1] if down else q_hover, spacing=0.005)
        if approach is None:
            continue
        hit = ik.contact(robot, approach[-1], obj) or ik.contact(robot, down[-1] if down else q_hover, obj)
        if hit is not None:
            why, blockers = "arm would hit the table or another object at the grasp", blockers | _blockers(hit)
            continue
        return GraspPlan(g, down, approach, q_hover)
    raise MotionAbort(why, blockers)


def plan_place(
    ik: IKSolver, robot: str, grasp: Pose, held_offset: NDArray[np.float64], site: Site, seed: ArrayLike,
    obj: str | None = None,
) -> PlacePlan:
    """Lift, carry and put-down of ``obj`` from the grasp configuration ``seed``, an object lying on its side
    stood up at the first of ``STAND_UP_SPINS`` that plans; raises ``MotionAbort`` (the first spin's reason)."""
    first: MotionAbort | None = None
    for spin in STAND_UP_SPINS if site.stand_up is not None else (0.0,):
        try:
            return _plan_place(ik, robot, grasp, held_offset, site, seed, obj, spin)
        except MotionAbort as exc:
            first = first or exc
    assert first is not None
    raise first


def _plan_place(
    ik: IKSolver, robot: str, grasp: Pose, held_offset: NDArray[np.float64], site: Site, seed: ArrayLike,
    obj: str | None, spin: float,
) -> PlacePlan:
    lift, above, place = place_poses(grasp, held_offset, site, spin)
    up = ik.path(robot, grasp, lift, seed, spacing=0.01)
    if up is None:
        raise MotionAbort("IK unreachable: lift")
    carry = ik.path(robot, lift, above, up[-1], spacing=0.01)
    if carry is None:
        raise MotionAbort("IK unreachable: carry to the goal")
    lower = ik.path(robot, above, place, carry[-1], spacing=0.01)
    if lower is None:
        raise MotionAbort("IK unreachable: goal")
    hit = ik.contact(robot, lower[-1], obj)
    if hit is not None:
        raise MotionAbort("arm would hit the table or another object at the goal", _blockers(hit))
    return PlacePlan(up, carry, lower, spin=spin)


def _still_reached(ik: IKSolver, robot: str, target: Pose, q: NDArray[np.float64]) -> NDArray[np.float64]:
    """The configuration reaching ``target`` close to the planned ``q``, else ``MotionAbort``."""
    sol = ik.solve(robot, target.position, target.orientation, [q], iters=12)
    if sol is None or float(np.max(np.abs(sol - q))) > 0.6:
        raise MotionAbort("IK unreachable: no room to spare at the goal")
    return sol


def _room_at_goal(
    ik: IKSolver, robot: str, grasp: Pose, held_offset: NDArray[np.float64], site: Site, placing: PlacePlan,
    obj: str | None,
) -> NDArray[np.float64]:
    """Check that the carry's end above the goal and the put-down are still reached, continuing the planned
    ones, with the object held as ``held_offset`` says; that put-down's configuration, else ``MotionAbort``."""
    _, above, place = place_poses(grasp, held_offset, site, placing.spin)
    _still_reached(ik, robot, above, placing.carry[-1])
    sol = _still_reached(ik, robot, place, placing.lower[-1])
    hit = ik.contact(robot, sol, obj)
    if hit is not None:
        raise MotionAbort("arm would hit the table or another object at the goal, with no room to spare",
                          _blockers(hit))
    return sol


def plan_pick_place(
    ik: IKSolver, robot: str, grasp: Pose, held_offset: NDArray[np.float64], site: Site,
    seeds: Sequence[ArrayLike] | None = None, obj: str | None = None, margin: float = 0.0,
) -> tuple[GraspPlan, PlacePlan]:
    """The whole pick-and-place, trying each IK seed in turn until one plans every phase (a seed whose grasp
    configuration cannot carry to the goal is another arm posture, not a reason to give up); raises
    ``MotionAbort`` with the furthest phase's reason. Objects the solver has placed (``IKSolver.place_obstacles``)
    other than ``obj`` count as obstacles. With ``margin`` (m) the carry's end above the goal and the put-down
    must also be reached with the object held ``margin`` higher and lower in the hand: near the edge of the arm's
    reach the object's settling by half a millimetre decides, and a filter that offers such a grasp is
    contradicted by the arm."""
    why: MotionAbort | None = None
    blockers: frozenset[str] = frozenset()
    for seed in ik.seeds(robot) if seeds is None else seeds:
        try:
            g = plan_grasp(ik, robot, grasp, seed, obj)
        except MotionAbort as exc:
            why, blockers = why or exc, blockers | exc.blockers
            continue
        try:
            placing = plan_place(ik, robot, g.grasp, held_offset, site, g.approach[-1], obj)
            for dz in (margin, -margin) if margin > 0 else ():
                placing.spare.append(
                    _room_at_goal(ik, robot, g.grasp, held_offset + np.array([0.0, 0.0, dz]), site, placing, obj))
            return g, placing
        except MotionAbort as exc:
            why, blockers = exc, blockers | exc.blockers
    raise MotionAbort(str(why) if why is not None else "IK unreachable: grasp", blockers)
