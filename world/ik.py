"""Inverse kinematics for the scenario's arms, each of its model (``world.arms``), in a private DIRECT pybullet client
(no simulated world needed).

Shared by the world server's motion (``world.motion``) and the grasp modules' reachability filter, which build it
from a ``Scene`` or straight from a ``Scenario`` for a subset of the arms.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pybullet as p
import pybullet_data
from numpy.typing import ArrayLike, NDArray

from bus.messages import Pose
from scenarios.goals import lifted, rest_height
from scenarios.schema import Scenario
from world.arms import ArmModel, arm_model, load
from world.scene import TABLE_URDF, TABLE_URDF_TOP, Scene, collision_shape, offset_frame, start_base

POS_TOL = 0.001
ORN_TOL = 0.02
# An arm link this deep (m) in another object counts as hitting it; a graze of the object's rim (planned
# configurations are within millimetres of what the arm does) does not.
OBSTACLE_DEPTH = 0.01
# An object in a hand (``scenarios.goals.lifted``) is no obstacle, because it moves with that hand (which the arms'
# clearance rule keeps away); it is parked out of the way instead.
PARKED = (0.0, 0.0, -10.0)

DLS_DAMPING = 0.02  # keeps a step near a singularity (or out of reach) finite
DLS_MAX_STEP = 0.3  # rad: the largest joint move of one step, so a solution stays on the seed's branch
DLS_STEPS_PER_ITER = 3

Q = tuple[float, float, float, float]
Base = tuple[tuple[float, float, float], tuple[float, float, float, float]]


def orn_error(a: ArrayLike, b: ArrayLike) -> float:
    """The rotation angle (radians) between two quaternions."""
    dot = abs(float(np.dot(np.asarray(a), np.asarray(b))))
    return 2.0 * math.acos(min(1.0, dot))


def slerp(a: ArrayLike, b: ArrayLike, t: float) -> Q:
    qa, qb = np.asarray(a, float), np.asarray(b, float)
    d = float(np.dot(qa, qb))
    if d < 0:
        qb, d = -qb, -d
    if d > 0.9995:
        q = qa + t * (qb - qa)
    else:
        th = math.acos(d)
        q = (math.sin((1 - t) * th) * qa + math.sin(t * th) * qb) / math.sin(th)
    q /= np.linalg.norm(q)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _turn(aim: Sequence[float], now: Sequence[float]) -> Q:
    """The rotation taking orientation ``now`` to ``aim`` (world frame: aim * conj(now)), with w >= 0."""
    ax, ay, az, aw = aim
    bx, by, bz, bw = -now[0], -now[1], -now[2], now[3]
    x, y = aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx
    z, w = aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz
    return (-x, -y, -z, -w) if w < 0 else (x, y, z, w)


_DAMPING_6 = DLS_DAMPING**2 * np.eye(6)


@dataclass(frozen=True)
class _Chain:
    """What ``IKSolver.solve`` needs of a model on every call, worked out once: the arm joints, their columns in
    pybullet's Jacobian, every movable joint's rest position, and the inverse of the grasp frame's offset."""

    arm: list[int]
    columns: list[int]
    dofs: tuple[float, ...]
    zeros: list[float]
    inverse_offset: tuple[Sequence[float], Sequence[float]] | None

    @staticmethod
    def of(model: ArmModel) -> _Chain:
        dofs = model.dof_positions(model.home, model.max_opening)
        inverse = None if model.table.grasp_link else p.invertTransform(*model.frame_offset)
        return _Chain(list(model.arm_joints), [model.movable.index(j) for j in model.arm_joints], tuple(dofs),
                      [0.0] * len(dofs), inverse)


@dataclass(frozen=True)
class Contact:
    """What an arm configuration would hit: the table (wherever the objects stand), or the object ``name``."""

    kind: Literal["table", "object"]
    name: str | None = None


class IKSolver:
    """Inverse kinematics in its own DIRECT client holding only the arms (and the table, to spot collisions).

    pybullet's IK plateaus at a few millimetres; after a few plain iterations the target is shifted by the
    residual, which brings the grasp frame to well under a millimetre. Build it from a ``Scene`` (every arm
    where the scene mounted it) or from a ``Scenario`` (optionally only the arms named in ``robots``).
    """

    def __init__(self, source: Scene | Scenario, robots: Sequence[str] | None = None) -> None:
        scenario = source.scenario if isinstance(source, Scene) else source
        world = scenario.world
        self.client = p.connect(p.DIRECT)
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self.client)
        self.table = p.loadURDF(
            TABLE_URDF, world.table_position, useFixedBase=True,
            globalScaling=world.table_top / TABLE_URDF_TOP, physicsClientId=self.client,
        )
        self.table_top = self._measured_top()
        if isinstance(source, Scene):
            bases: dict[str, Base] = {n: (r.base_position, r.base_orientation) for n, r in source.robots.items()}
        else:
            bases = {t.name: start_base(scenario, t, self.table_top) for t in scenario.teammates}
        if robots is not None:
            bases = {n: bases[n] for n in robots}
        self.bases = bases
        models = {t.name: t.model for t in scenario.teammates}
        self.models: dict[str, ArmModel] = {n: arm_model(models[n]) for n in bases}
        self.bodies: dict[str, int] = {n: load(self.client, models[n], pos, orn) for n, (pos, orn) in bases.items()}
        self._chains = {name: _Chain.of(model) for name, model in self.models.items()}
        for name, body in self.bodies.items():
            model = self.models[name]
            for j, q in zip(model.gripper_joints, model.gripper_targets(model.max_opening), strict=True):
                p.resetJointState(body, j, q, physicsClientId=self.client)
        self._scenario = scenario
        self.obstacles: dict[str, int] = {}  # the scenario's objects as fixed collision bodies, where last placed

    def place_obstacles(
        self, poses: Mapping[str, tuple[Sequence[float], Sequence[float]]], carried_at_goal: bool = False,
        working_on: Collection[str] = (),
    ) -> dict[str, tuple[float, float, float]]:
        """Put the scenario's objects where ``poses`` (name -> position, orientation) has them, so ``collides``
        sees an arm reaching through another object, not only through the table; an object in a hand
        (``scenarios.goals.lifted``) is parked, or with ``carried_at_goal`` stands upright at its goal, where it
        is being carried (a grasp module planning put-downs that will happen after it lands), as does, with
        ``carried_at_goal``, an object an arm is ``working_on`` that has yet to leave the table (a frame takes
        seconds, and by the time its answers are used that object stands at its goal). Returns where each
        obstacle now stands."""
        placed: dict[str, tuple[float, float, float]] = {}
        for name, (pos, orn) in poses.items():
            spec = self._scenario.objects.get(name)
            if spec is None:
                continue
            if lifted(self._scenario, name, pos[2]) or (carried_at_goal and name in working_on):
                if carried_at_goal:
                    pos, orn = (spec.goal[0], spec.goal[1], rest_height(self._scenario, name)), (0.0, 0.0, 0.0, 1.0)
                else:
                    pos = PARKED
            if name not in self.obstacles:
                shape = collision_shape(self.client, spec)
                self.obstacles[name] = p.createMultiBody(0.0, shape, -1, list(pos), list(orn),
                                                         physicsClientId=self.client)
            else:
                p.resetBasePositionAndOrientation(self.obstacles[name], list(pos), list(orn),
                                                  physicsClientId=self.client)
            placed[name] = (float(pos[0]), float(pos[1]), float(pos[2]))
        return placed

    def _measured_top(self) -> float:
        top = p.getAABB(self.table, -1, physicsClientId=self.client)[1][2]
        for link in range(p.getNumJoints(self.table, physicsClientId=self.client)):
            top = max(top, p.getAABB(self.table, link, physicsClientId=self.client)[1][2])
        return float(top)

    def close(self) -> None:
        try:
            p.disconnect(self.client)
        except p.error:
            pass

    def move_base(self, robot: str, position: Sequence[float], orientation: Sequence[float]) -> None:
        """Put ``robot``'s arm base elsewhere (a mobile manipulator's, where its base has driven or will)."""
        pos = (float(position[0]), float(position[1]), float(position[2]))
        orn = (float(orientation[0]), float(orientation[1]), float(orientation[2]), float(orientation[3]))
        p.resetBasePositionAndOrientation(self.bodies[robot], pos, orn, physicsClientId=self.client)
        self.bases[robot] = (pos, orn)

    def seeds(self, robot: str) -> tuple[tuple[float, ...], ...]:
        """IK seeds for ``robot``'s model, its home first."""
        return self.models[robot].seeds

    def _set(self, robot: str, q: ArrayLike) -> None:
        body = self.bodies[robot]
        for j, v in zip(self.models[robot].arm_joints, np.asarray(q, dtype=float), strict=True):
            p.resetJointState(body, j, float(v), physicsClientId=self.client)

    def fk(self, robot: str, q: ArrayLike) -> tuple[NDArray[np.float64], Q]:
        """The grasp frame of ``robot`` at joints ``q``."""
        self._set(robot, q)
        model = self.models[robot]
        s = p.getLinkState(self.bodies[robot], model.frame_link, computeForwardKinematics=True,
                           physicsClientId=self.client)
        pos, orn = offset_frame(model, s[4], s[5])
        return np.asarray(pos, dtype=float), (orn[0], orn[1], orn[2], orn[3])

    def solve(
        self, robot: str, pos: ArrayLike, orn: ArrayLike, seeds: Sequence[ArrayLike], iters: int = 24,
        pos_tol: float = POS_TOL, orn_tol: float = ORN_TOL,
    ) -> NDArray[np.float64] | None:
        """Joint angles putting the grasp frame at ``pos``/``orn`` within the tolerances, trying each seed; or None.

        Damped least squares on pybullet's Jacobian, from the seed, at most ``DLS_STEPS_PER_ITER * iters`` steps;
        a joint at its limit that a step would push further is locked for that step (the arm goes on with the
        others, as pybullet's null-space IK does). A waypoint 1 cm from the last takes one or two steps of
        0.1 ms; pybullet's ``calculateInverseKinematics`` runs 50 iterations a call (0.37 ms) and plateaus millimetres
        short, so it took four or more calls per waypoint, and planning was a third of a grasp module's time."""
        body = self.bodies[robot]
        model = self.models[robot]
        cid = self.client
        target_pos = np.asarray(pos, dtype=float).reshape(3).tolist()
        target_orn = np.asarray(orn, dtype=float).reshape(4).tolist()
        chain = self._chains[robot]
        if chain.inverse_offset is not None:  # the frame link's pose that puts the grasp frame at the target
            target_pos, target_orn = (list(v) for v in p.multiplyTransforms(target_pos, target_orn,
                                                                            *chain.inverse_offset))
        tx, ty, tz = target_pos
        aim = tuple(target_orn)
        lower, upper, arm, link = model.lower, model.upper, chain.arm, model.frame_link
        n = len(arm)
        dofs, columns, zeros = list(chain.dofs), chain.columns, chain.zeros
        damping = _DAMPING_6
        half_tol = math.cos(orn_tol / 2.0)
        base = np.asarray(p.getMatrixFromQuaternion(self.bases[robot][1])).reshape(3, 3)
        to_world = np.zeros((6, 6))
        to_world[:3, :3] = to_world[3:, 3:] = base  # pybullet's Jacobian is in the base frame
        for seed in seeds:
            q = np.clip(np.asarray(seed, dtype=float)[:n], lower, upper)
            for _ in range(DLS_STEPS_PER_ITER * iters):
                joints = q.tolist()
                p.resetJointStatesMultiDof(body, arm, [[v] for v in joints], physicsClientId=cid)
                x, o = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=cid)[4:6]
                ex, ey, ez = tx - x[0], ty - x[1], tz - x[2]
                rx, ry, rz, rw = _turn(aim, o)
                if ex * ex + ey * ey + ez * ez < pos_tol * pos_tol and rw > half_tol:
                    return q
                s = math.sqrt(rx * rx + ry * ry + rz * rz)
                k = 2.0 * math.atan2(s, rw) / s if s > 1e-12 else 2.0
                error = np.array([ex, ey, ez, k * rx, k * ry, k * rz])
                for c, v in zip(columns, joints, strict=True):
                    dofs[c] = v
                lin, ang = p.calculateJacobian(body, link, [0.0, 0.0, 0.0], dofs, zeros, zeros, physicsClientId=cid)
                jac = to_world @ np.vstack([lin, ang])[:, columns]
                dq = jac.T @ np.linalg.solve(jac @ jac.T + damping, error)
                stuck = ((q <= lower) & (dq < 0)) | ((q >= upper) & (dq > 0))
                if stuck.any():
                    jac[:, stuck] = 0.0
                    dq = jac.T @ np.linalg.solve(jac @ jac.T + damping, error)
                largest = float(np.max(np.abs(dq)))
                if largest > DLS_MAX_STEP:
                    dq *= DLS_MAX_STEP / largest
                q = np.clip(q + dq, lower, upper)
        return None

    def collides(self, robot: str, q: ArrayLike, holding: str | None = None, objects: bool = True) -> bool:
        """Whether at joint configuration ``q`` any moving link beyond the shoulder penetrates the table, or (with
        ``objects``) the arm is more than ``OBSTACLE_DEPTH`` inside a placed object other than ``holding``."""
        return self.contact(robot, q, holding, objects) is not None

    def contact(
        self, robot: str, q: ArrayLike, holding: str | None = None, objects: bool = True
    ) -> Contact | None:
        """What the arm at ``q`` would hit (see ``collides``): the table first, else the first such object."""
        body = self.bodies[robot]
        self._set(robot, q)
        p.performCollisionDetection(physicsClientId=self.client)
        for c in p.getContactPoints(body, self.table, physicsClientId=self.client):
            if c[3] >= 2 and c[8] < -0.001:
                return Contact("table")
        for name, obstacle in self.obstacles.items() if objects else ():
            if name != holding and any(c[8] < -OBSTACLE_DEPTH for c in p.getClosestPoints(
                    body, obstacle, 0.0, physicsClientId=self.client)):
                return Contact("object", name)
        return None

    def path(
        self, robot: str, start: Pose, end: Pose, seed: ArrayLike, spacing: float = 0.01
    ) -> list[NDArray[np.float64]] | None:
        """Joint waypoints for a straight Cartesian line from ``start`` to ``end`` (orientation slerped)."""
        a, b = np.asarray(start.position), np.asarray(end.position)
        turn = orn_error(start.orientation, end.orientation)
        n = max(2, int(math.ceil(max(float(np.linalg.norm(b - a)) / spacing, turn / 0.05))))
        out: list[NDArray[np.float64]] = []
        q = np.asarray(seed, float)
        for i in range(1, n + 1):
            t = i / n
            sol = self.solve(robot, a + t * (b - a), slerp(start.orientation, end.orientation, t), [q], iters=12)
            if sol is None or float(np.max(np.abs(sol - q))) > 0.6:
                return None
            out.append(sol)
            q = sol
        return out
