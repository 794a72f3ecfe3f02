"""The paper's two zeroing filters on grasp scores: first reachability (the arm reaches the grasp without touching
the table; ``Delivery``: the arm's planner carries it through to the goal), then orientation (the approach lies in
the gripper's allowed range).

``orientation_ok`` is a pure vectorised predicate; ``Reachability`` wraps an ``IKSolver`` client and checks
world-frame poses one at a time (IK is the expensive step, so callers check only their best candidates).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable, Mapping, Sequence
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from grasping.nominal import snap_poses
from scenarios.schema import GripperSpec
from world.geometry import frame_quat, quat_to_matrix
from world.ik import IKSolver
from world.plan import MotionAbort, Site, checked, plan_pick_place, pose, pregrasp_distance

UP = np.array([0.0, 0.0, 1.0])
POS_TOL = 0.005
ORN_TOL_DEG = 5.0
IK_ITERS = 12
GOAL_SLACK = 0.01
PLAN_CACHE = 4096
PLAN_KEY_M = 0.01
PLAN_KEY_ROT = 0.05
REFUSALS_KEPT = 256
STANDS_KEPT = 16  # arm bases (a mobile manipulator's stations) whose planner answers are kept
# m: the put-down the filter plans must also be reached with the object held this much higher and lower
# (``plan_pick_place``'s margin), so that the arm, planning the same grasp where the object has settled since,
# does not refuse it.
PLAN_MARGIN = 0.003


def orientation_ok(rotations: np.ndarray, gripper: GripperSpec, up: np.ndarray = UP) -> np.ndarray:
    """Which grasps (rotations Kx3x3, columns x, y = closing, z = approach; world or any gravity-aligned frame)
    the gripper may take: ``sideways`` needs the approach and the closing axis each within ``max_tilt_deg`` of
    horizontal, ``top-down`` the approach within ``max_tilt_deg`` of straight down, ``any`` accepts all."""
    rot = np.asarray(rotations, dtype=float).reshape(-1, 3, 3)
    tilt = math.radians(gripper.max_tilt_deg)
    approach_up = rot[:, :, 2] @ up
    if gripper.orientation == "sideways":
        closing_up = rot[:, :, 1] @ up
        return (np.abs(approach_up) <= math.sin(tilt) + 1e-9) & (np.abs(closing_up) <= math.sin(tilt) + 1e-9)
    if gripper.orientation == "top-down":
        return approach_up <= -math.cos(tilt) + 1e-9
    return np.ones(len(rot), dtype=bool)


class ArmReach(Protocol):
    """What ``score_object`` asks of a reachability filter: ``Reachability`` for the grasp alone, ``Delivery`` for
    the whole pick and place."""

    def executed(self, positions: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def within_reach(self, positions: np.ndarray, rotations: np.ndarray) -> np.ndarray: ...

    def refused(self) -> list[tuple[np.ndarray, np.ndarray]]: ...

    def planned(self, position: ArrayLike, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None: ...

    def reachable(self, position: ArrayLike, rotation: np.ndarray) -> bool: ...


def within_payload(mass_kg: float, payload_kg: float) -> bool:
    """The payload filter: an arm lifts an object no heavier than its model's payload (``ArmModel.payload_kg``);
    a heavier one scores 0 for it, whatever its grasps, beside the reachability and orientation filters."""
    return mass_kg <= payload_kg


class Reachability:
    """Whether one robot's arm reaches a grasp: IK within ``pos_tol``/``orn_tol_deg`` at the grasp and at its
    pre-grasp (either jaw flip, as motion tries both), and no arm link in the table at either configuration."""

    def __init__(
        self, ik: IKSolver, robot: str, pos_tol: float = POS_TOL, orn_tol_deg: float = ORN_TOL_DEG,
        seeds: Sequence[Sequence[float]] | None = None, iters: int = IK_ITERS,
    ) -> None:
        self.ik = ik
        self.robot = robot
        self.pos_tol = pos_tol
        self.orn_tol = math.radians(orn_tol_deg)
        self.seeds: list[tuple[float, ...]] = [tuple(s) for s in (ik.seeds(robot) if seeds is None else seeds)]
        self.iters = iters
        self.checks = 0
        self.plans: dict[tuple, tuple] = {}  # grasps Delivery let through: (grasp, its checked configurations, layout)
        self.plans_made = 0  # how many of them had to be planned (not kept)
        self.refusals: dict[tuple, list[tuple[np.ndarray, np.ndarray, tuple]]] = {}  # Delivery.refused, per situation
        self.unplannable: dict[tuple, tuple] = {}  # Delivery's refused grasps -> where the objects in the way stood
        self.layout: tuple[int, ...] = ()  # where the objects stood when last placed as obstacles (to PLAN_KEY_M)
        self._stands: dict[tuple, tuple[dict, dict, dict]] = {}  # other arm bases -> their kept answers
        self.placed: dict[str, np.ndarray] = {}  # the same, per object (m)
        base_pos, base_orn = ik.bases[robot]
        model = ik.models[robot]
        self.shoulder = np.asarray(base_pos, dtype=float) + quat_to_matrix(base_orn) @ np.asarray(model.shoulder)
        self.wrist_back = model.wrist_back
        self.wrist_reach = model.wrist_reach

    def move_base(self, position: Sequence[float], orientation: Sequence[float]) -> None:
        """Judge from another arm base (a mobile manipulator's station): the answers kept from the last one go."""
        pos = tuple(float(v) for v in position)
        orn = tuple(float(v) for v in orientation)
        here = self.ik.bases[self.robot]
        if (pos, orn) == here:
            return
        # each stand keeps its own answers: a mobile base judging several objects stands at several stations
        self._stands[here] = (self.plans, self.refusals, self.unplannable)
        if len(self._stands) > STANDS_KEPT:
            self._stands.pop(next(iter(self._stands)))
        self.plans, self.refusals, self.unplannable = self._stands.pop((pos, orn), ({}, {}, {}))
        self.ik.move_base(self.robot, pos, orn)
        model = self.ik.models[self.robot]
        self.shoulder = np.asarray(pos, dtype=float) + quat_to_matrix(orn) @ np.asarray(model.shoulder)

    def place_obstacles(
        self, poses: Mapping[str, tuple[Sequence[float], Sequence[float]]], carried_at_goal: bool = False,
        working_on: Collection[str] = (),
    ) -> None:
        """Make the objects at ``poses`` obstacles for every later check (``IKSolver.place_obstacles``; planner
        answers are kept per layout, which an object's moving in a hand does not change)."""
        placed = self.ik.place_obstacles(poses, carried_at_goal, working_on)
        self.placed = {name: np.asarray(at, dtype=float) for name, at in placed.items()}
        where = np.asarray(list(placed.values()), dtype=float).ravel()
        self.layout = tuple(np.round(where / PLAN_KEY_M).astype(int).tolist())

    def standing(self, names: Iterable[str]) -> tuple:
        """Where the named obstacles stand (to ``PLAN_KEY_M``), as last placed."""
        return tuple((n, *np.round(self.placed[n] / PLAN_KEY_M).astype(int).tolist()) for n in sorted(names)
                     if n in self.placed)

    def still_standing(self, where: tuple) -> bool:
        """Whether the obstacles of ``where`` (a ``standing`` answer) still stand there."""
        return self.standing(name for name, *_ in where) == where

    def executed(self, positions: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The poses the arm goes to for these grasps: themselves (``Delivery`` snaps them to the gripper)."""
        return np.asarray(positions, dtype=float), np.asarray(rotations, dtype=float)

    def within_reach(self, positions: np.ndarray, rotations: np.ndarray) -> np.ndarray:
        """A necessary condition, vectorised: the wrist point (``ArmModel.wrist_back`` behind each grasp along its
        approach) lies within the model's ``wrist_reach`` of the shoulder (the farthest it gets over random joint
        configurations), so poses failing it are unreachable without asking IK."""
        wrist = np.asarray(positions, dtype=float) - self.wrist_back * np.asarray(rotations, dtype=float)[:, :, 2]
        return np.linalg.norm(wrist - self.shoulder, axis=1) <= self.wrist_reach

    def _solve(self, position: np.ndarray, rotation: np.ndarray, seeds: Sequence[ArrayLike]) -> np.ndarray | None:
        orn = frame_quat(rotation[:, 0], rotation[:, 1], rotation[:, 2])
        return self.ik.solve(
            self.robot, position, orn, seeds, iters=self.iters, pos_tol=self.pos_tol, orn_tol=self.orn_tol
        )

    def refused(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Grasps (position, approach) refused so far that ``score_object`` need not ask about again: this
        frame's only (the answer depends on nothing kept)."""
        return []

    def planned(self, position: ArrayLike, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The grasp to publish for this candidate if it is reachable (itself: nothing is kept), else None."""
        if not self.reachable(position, rotation):
            return None
        return np.asarray(position, dtype=float), np.asarray(rotation, dtype=float)

    def reachable(self, position: ArrayLike, rotation: np.ndarray) -> bool:
        """Whether the grasp at world ``position`` with world ``rotation`` (3x3, grasp-frame columns) is reachable."""
        self.checks += 1
        pos = np.asarray(position, dtype=float)
        rot = np.asarray(rotation, dtype=float)
        flip = np.column_stack([-rot[:, 0], -rot[:, 1], rot[:, 2]])
        back = pos - pregrasp_distance(rot) * rot[:, 2]
        for r in (rot, flip):
            q = self._solve(pos, r, self.seeds)
            if q is None or self.ik.collides(self.robot, q, objects=False):
                continue
            q_pre = self._solve(back, r, [q, *self.seeds])
            if q_pre is None or self.ik.collides(self.robot, q_pre, objects=False):
                continue
            return True
        return False


def chain(raw: np.ndarray, reachable: np.ndarray, oriented: np.ndarray) -> np.ndarray:
    """The paper's filter chain on raw scores: zero where unreachable, then zero where wrongly oriented."""
    after_reach = np.where(reachable, raw, 0.0)
    return np.where(oriented, after_reach, 0.0)


class Delivery:
    """Reachability of the whole behavior for one object: the grasp as the arm will execute it (snapped to the
    gripper's posture), planned through to the put-down at the object's goal by the arm's own planner.

    It stands in for ``Reachability`` in ``score_object``, so an arm that can take an object but not put it
    where it belongs scores 0 on it, as the paper's filter would for a grasp it cannot reach.
    """

    def __init__(
        self, reach: Reachability, gripper: GripperSpec, base: Sequence[float], table_top: float,
        centre: ArrayLike, goal: ArrayLike, square_to: Sequence[float] | None = None,
        name: str | None = None, stand_up: np.ndarray | None = None,
    ) -> None:
        self.reach = reach
        self.name = name  # the object, which the arm may touch
        self.gripper = gripper
        self.base = base
        self.table_top = table_top
        self.centre = np.asarray(centre, dtype=float)
        self.goal = np.asarray(goal, dtype=float)
        self.square_to = square_to  # a box's orientation (``snap_to_gripper``)
        # an object lying on its side: the turn that stands it up as it is carried (``world.plan.Site``)
        self.stand_up = None if stand_up is None else tuple(map(tuple, np.asarray(stand_up, dtype=float).tolist()))
        self.checks = 0

    def within_reach(self, positions: np.ndarray, rotations: np.ndarray) -> np.ndarray:
        """``Reachability.within_reach`` at the grasp and at the put-down: the object, held as grasped, standing at
        its goal with the hand's approach turned as the arm carries it (sideways: along the line from the base to
        the goal; else as grasped). A goal out of reach then costs no planning at all (``GOAL_SLACK`` absorbs the
        millimetres by which the put-down's turn moves a hold that is not quite centred)."""
        pos = np.asarray(positions, dtype=float)
        rot = np.asarray(rotations, dtype=float)
        if self.stand_up is not None:  # stood up at the goal, the hand may end on any side of it
            return self.reach.within_reach(pos, rot)
        place = np.broadcast_to(self.goal, pos.shape).copy()
        place[:, 2] += pos[:, 2] - self.centre[2]
        approach = rot[:, :, 2]
        if self.gripper.orientation == "sideways":
            radial = self.goal[:2] - np.asarray(self.base[:2], dtype=float)
            radial = radial / max(float(np.linalg.norm(radial)), 1e-9)
            approach = np.broadcast_to([radial[0], radial[1], 0.0], pos.shape)
        wrist = place - self.reach.wrist_back * approach
        at_goal = np.linalg.norm(wrist - self.reach.shoulder, axis=1) <= self.reach.wrist_reach + GOAL_SLACK
        return self.reach.within_reach(pos, rot) & at_goal

    def executed(self, positions: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The poses (Kx3, Kx3x3, world) the arm will actually go to for these grasps (``snap_poses``)."""
        return snap_poses(positions, rotations, self.gripper, self.base, self.table_top, self.square_to)

    def _refusals(self) -> list[tuple[np.ndarray, np.ndarray, tuple]]:
        """This object's refused grasps while it and its goal stand where they stand now (to ``PLAN_KEY_M``)."""
        where = np.round(np.concatenate([self.centre, self.goal]) / PLAN_KEY_M).astype(int).tolist()
        situation = (self.name, *where)
        refusals = self.reach.refusals
        if situation not in refusals and len(refusals) > PLAN_CACHE:
            refusals.clear()
        kept = refusals.setdefault(situation, [])
        del kept[:-REFUSALS_KEPT]
        return kept

    def refused(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Grasps (position, approach) refused for this object while it and its goal stood where they stand now
        and the objects that were in the arm's way still stand where they stood (IK and the table refuse the same
        grasp wherever the others stand), kept across frames: ``score_object`` does not plan one like them again
        (it spends its planning on new candidates; only a refusal is carried over, never a grasp let through)."""
        return [(at, approach) for at, approach, blockers in self._refusals() if self.reach.still_standing(blockers)]

    def reachable(self, position: ArrayLike, rotation: np.ndarray) -> bool:
        """Whether the arm's own planner (``world.plan``, the one the executing arm runs, same seeds) plans this
        grasp's whole pick-and-place: approach, lift, carry and put-down at the goal, clear of the table and of
        the other objects where they stand (``place_obstacles``)."""
        return self.planned(position, rotation) is not None

    def planned(self, position: ArrayLike, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The grasp to publish for this candidate if the planner plans it (see ``reachable``), else None.
        Answers are kept per executed pose, object and goal (to ``PLAN_KEY_M`` and ``PLAN_KEY_ROT`` in each
        rotation entry), across frames: a grasp let through for as long as the configurations the planner checked
        for contact (``world.plan.checked``) stay clear of the objects where they now stand, a refusal for as long
        as the objects that were in the arm's way stay where they stood (``MotionAbort.blockers``). An object at
        rest keeps asking about nearly the same grasps, and the layout changes with every pick and place. A
        kept answer returns the very grasp that was planned, not the candidate near it, so that what the arm is
        sent is what the planner accepted."""
        positions, rotations = self.executed(np.asarray([position], dtype=float),
                                             np.asarray(rotation, dtype=float)[None])
        pos, rot = positions[0], rotations[0]
        anywhere = tuple(np.round(np.concatenate([pos, self.centre, self.goal]) / PLAN_KEY_M).astype(int).tolist()
                         ) + tuple(np.round(rot.ravel() / PLAN_KEY_ROT).astype(int).tolist()) + (self.name,) + (
                             () if self.stand_up is None else tuple(
                                 np.round(np.ravel(self.stand_up) / PLAN_KEY_ROT).astype(int).tolist()))
        blockers = self.reach.unplannable.get(anywhere)
        if blockers is not None and self.reach.still_standing(blockers):
            return None
        cache = self.reach.plans
        kept = cache.get(anywhere)
        if kept is not None:
            chosen, configurations, layout = kept
            if layout == self.reach.layout or not any(
                    self.reach.ik.contact(self.reach.robot, q, self.name) for q in configurations):
                cache[anywhere] = (chosen, configurations, self.reach.layout)
                return chosen
            del cache[anywhere]
        self.checks += 1
        self.reach.plans_made += 1
        grasp = pose(pos, frame_quat(rot[:, 0], rot[:, 1], rot[:, 2]))
        bx, by, bz = (float(v) for v in self.reach.ik.bases[self.reach.robot][0])
        site = Site((bx, by, bz), (float(self.goal[0]), float(self.goal[1])), float(self.goal[2]), self.stand_up)
        try:
            grasping, placing = plan_pick_place(self.reach.ik, self.reach.robot, grasp, pos - self.centre, site,
                                                self.reach.seeds, self.name, margin=PLAN_MARGIN)
        except MotionAbort as exc:
            unplannable = self.reach.unplannable
            if len(unplannable) > PLAN_CACHE:
                unplannable.clear()
            unplannable[anywhere] = self.reach.standing(exc.blockers)
            self._refusals().append((np.asarray(position, dtype=float).copy(),
                                     np.asarray(rotation, dtype=float)[:, 2].copy(), unplannable[anywhere]))
            return None
        if len(cache) > PLAN_CACHE:
            cache.clear()
        chosen = (np.asarray(position, dtype=float).copy(), np.asarray(rotation, dtype=float).copy())
        cache[anywhere] = (chosen, checked(grasping, placing), self.reach.layout)
        return chosen
