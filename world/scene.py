"""Builds the pybullet world of a scenario: floor, table, primitive objects and fixed-base arms of their models.

Pure pybullet and no bus, so the world server, the tests and the benchmarks share one scene definition.
Friction and solver settings follow the measured recipe in ``/work/shared/notes/pybullet.md``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import pybullet as p
import pybullet_data

from scenarios.schema import ObjectSpec, Scenario, TeammateSpec
from world.arms import MODELS, ArmModel, arm_model, load, through_offset

if TYPE_CHECKING:
    from world.mobile import MobileBase
from world.geometry import Quat, Vec3, half_height, yaw_quaternion

TIMESTEP = 1.0 / 240.0
# Bullet's constraint solver is three quarters of a step with the arms moving; 20 iterations hold a friction grasp as
# well as 50 did (bench/bench_execution.py: placed where scored 99.5 / 97.1 % against 99.0 / 97.1 %, baxter / pr2)
SOLVER_ITERATIONS = 20
TABLE_URDF = "table/table.urdf"
TABLE_URDF_TOP = 0.625
# Arm motors' position gain, every model: joints follow their waypoints without overshoot at the paces
# ``world.motion`` sets.
ARM_GAIN = 0.3

OBJECT_FRICTION = dict(lateralFriction=1.0, spinningFriction=0.001, rollingFriction=0.0005)
# Fruit is not a billiard ball: real apples and oranges stop within a centimetre or two of where they are set down.
ROUND_FRICTION = dict(lateralFriction=1.0, spinningFriction=0.01, rollingFriction=0.01)
FINGER_FRICTION = dict(lateralFriction=1.0, spinningFriction=0.001)
# An object at rest sleeps (Bullet's deactivation: not simulated until something touches it) once it has moved
# slower than this (m/s, rad/s) for two simulated seconds: resting objects were half of a step's cost, and a
# resting one no longer creeps by micrometres a second. Far below Bullet's default (0.22), so that an object
# sliding or rocking to a stop is simulated to the end.
SLEEP_THRESHOLD = 0.01


@dataclass
class Robot:
    """One arm in the scene: body id, its spec, its model (``world.arms``) and how wide (m) its jaws open."""

    name: str
    body: int
    spec: TeammateSpec
    base_position: tuple[float, float, float]
    base_orientation: tuple[float, float, float, float]
    model: ArmModel
    opening: float
    mobile: MobileBase | None = None  # a mobile manipulator's base (``world.mobile``); None for a fixed arm

    @property
    def arm_joints(self) -> tuple[int, ...]:
        return self.model.arm_joints

    @property
    def finger_joints(self) -> tuple[int, ...]:
        """Every joint of the gripper (driven and held), in the order the world publishes them."""
        return self.model.gripper_joints

    @property
    def pad_links(self) -> tuple[int, int]:
        return self.model.pad_links

    @property
    def hand_link(self) -> int:
        return self.model.hand_link

    @property
    def home(self) -> tuple[float, ...]:
        return self.model.home

    def grasp_frame(self, client: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The grasp frame (position, orientation quaternion) from the joints as they are now."""
        s = p.getLinkState(self.body, self.model.frame_link, computeForwardKinematics=True, physicsClientId=client)
        return offset_frame(self.model, s[4], s[5])


def offset_frame(model: ArmModel, position: Sequence[float], orientation: Sequence[float]
                 ) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The grasp frame of ``model`` given its frame link's pose (``world.arms.through_offset``)."""
    return through_offset(model.table, model.frame_offset, position, orientation)


@dataclass
class Scene:
    """Handles of a built scene: client, body ids by name and the scenario it came from."""

    client: int
    scenario: Scenario
    plane: int
    table: int
    table_top: float
    objects: dict[str, int] = field(default_factory=dict)
    robots: dict[str, Robot] = field(default_factory=dict)

    @property
    def object_names(self) -> list[str]:
        return list(self.objects)

    @property
    def robot_names(self) -> list[str]:
        return list(self.robots)

    def object_spec(self, name: str) -> ObjectSpec:
        return self.scenario.objects[name]

    def object_poses(self) -> dict[str, tuple[tuple[float, ...], tuple[float, ...]]]:
        """Each object's (position, orientation quaternion) as the simulation has it now."""
        return {name: p.getBasePositionAndOrientation(body, physicsClientId=self.client)
                for name, body in self.objects.items()}

    def grasp_frame(self, robot: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The arm's grasp frame (position, orientation quaternion), from its joints as they are now."""
        return self.robots[robot].grasp_frame(self.client)


def robot_base(spec: TeammateSpec, table_top: float) -> tuple[Vec3, Quat]:
    """Where a teammate's arm is mounted: its base frame at table height, yawed by ``base[2]`` degrees."""
    x, y, yaw = spec.base
    return (x, y, table_top), yaw_quaternion(yaw)


def start_base(scenario: Scenario, spec: TeammateSpec, table_top: float) -> tuple[Vec3, Quat]:
    """Where a teammate's arm base stands at the start: ``robot_base`` for a fixed arm, on its base's column
    where the scenario's ``base`` projects onto the ring for a mobile manipulator."""
    if MODELS[spec.model].mobile is None:
        return robot_base(spec, table_top)
    from world.mobile import start_arm_base

    return start_arm_base(scenario, spec, table_top)


def collision_shape(client: int, spec: ObjectSpec) -> int:
    """The object's collision shape (box, cylinder or sphere of its size, or its mesh's: one convex hull per part of
    the file, as pybullet loads a VHACD decomposition) in ``client``."""
    sx, sy, sz = spec.size
    geometry = spec.geometry
    if geometry is not None:
        mesh = geometry.collision
        return p.createCollisionShape(
            p.GEOM_MESH, fileName=str(mesh.path), meshScale=list(mesh.scale), collisionFramePosition=mesh.position,
            collisionFrameOrientation=mesh.orientation, physicsClientId=client,
        )
    if spec.shape == "box":
        return p.createCollisionShape(p.GEOM_BOX, halfExtents=[sx / 2, sy / 2, sz / 2], physicsClientId=client)
    if spec.shape == "cylinder":
        return p.createCollisionShape(p.GEOM_CYLINDER, radius=sx / 2, height=sz, physicsClientId=client)
    return p.createCollisionShape(p.GEOM_SPHERE, radius=sx / 2, physicsClientId=client)


def _object_shape(client: int, spec: ObjectSpec) -> tuple[int, int]:
    sx, sy, sz = spec.size
    color = list(spec.color)
    geometry = spec.geometry
    if geometry is not None:
        mesh = geometry.visual
        vis = p.createVisualShape(p.GEOM_MESH, fileName=str(mesh.path), meshScale=list(mesh.scale),
                                  visualFramePosition=mesh.position, visualFrameOrientation=mesh.orientation,
                                  rgbaColor=color, physicsClientId=client)
    elif spec.shape == "box":
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[sx / 2, sy / 2, sz / 2], rgbaColor=color,
                                  physicsClientId=client)
    elif spec.shape == "cylinder":
        vis = p.createVisualShape(p.GEOM_CYLINDER, radius=sx / 2, length=sz, rgbaColor=color, physicsClientId=client)
    else:
        vis = p.createVisualShape(p.GEOM_SPHERE, radius=sx / 2, rgbaColor=color, physicsClientId=client)
    return collision_shape(client, spec), vis


def wake(client: int, body: int) -> None:
    """Wake a sleeping object (``SLEEP_THRESHOLD``) that is about to be welded to a hand or moved by hand."""
    p.changeDynamics(body, -1, activationState=p.ACTIVATION_STATE_WAKE_UP, physicsClientId=client)


def restore(scene: Scene, state: int) -> None:
    """``p.restoreState`` for a scene whose objects may sleep: restoring does not restore who was awake, and an
    object left asleep by it may not wake when touched (bullet3 issue 3993), so every object is woken."""
    p.restoreState(state, physicsClientId=scene.client)
    for body in scene.objects.values():
        wake(scene.client, body)


def reset_arm(client: int, robot: Robot, joints: tuple[float, ...] | None = None) -> None:
    """Put an arm at ``joints`` (its home without) with open jaws and hold it there."""
    model = robot.model
    joints = model.home if joints is None else joints
    for j, q in zip(robot.arm_joints, joints, strict=False):
        p.resetJointState(robot.body, j, q, physicsClientId=client)
    fingers = model.gripper_targets(robot.opening)
    for j, q in zip(robot.finger_joints, fingers, strict=True):
        p.resetJointState(robot.body, j, q, physicsClientId=client)
    p.setJointMotorControlArray(
        robot.body, list(robot.arm_joints), p.POSITION_CONTROL, targetPositions=list(joints),
        forces=list(model.max_force), positionGains=[ARM_GAIN] * len(robot.arm_joints), physicsClientId=client,
    )
    hold_fingers(client, robot, robot.opening)


def hold_fingers(client: int, robot: Robot, opening: float) -> None:
    """Drive the gripper's joints towards jaws ``opening`` m apart, each at its description's force. (Capping them
    at the description's speed as well cost the xArm placed-where-scored, 97 -> 82 % in bench/bench_execution.py,
    9 of 68 grasps not made.)"""
    model = robot.model
    p.setJointMotorControlArray(
        robot.body, list(robot.finger_joints), p.POSITION_CONTROL, targetPositions=model.gripper_targets(opening),
        forces=list(model.gripper_force), physicsClientId=client,
    )


def build_scene(scenario: Scenario, client: int, settle_steps: int = 60,
                descriptions: Mapping[str, str] | None = None) -> Scene:
    """Populate an empty pybullet client with the scenario's world and let objects settle on the table (each arm
    from its model's description, or from ``descriptions[model]`` where given)."""
    p.resetSimulation(physicsClientId=client)
    p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    p.setPhysicsEngineParameter(
        fixedTimeStep=TIMESTEP, numSolverIterations=SOLVER_ITERATIONS, numSubSteps=0, physicsClientId=client
    )
    plane = p.loadURDF("plane.urdf", physicsClientId=client)
    world = scenario.world
    scale = world.table_top / TABLE_URDF_TOP
    table = p.loadURDF(
        TABLE_URDF, world.table_position, useFixedBase=True, globalScaling=scale, physicsClientId=client
    )
    table_top = p.getAABB(table, -1, physicsClientId=client)[1][2]
    for link in range(p.getNumJoints(table, physicsClientId=client)):
        table_top = max(table_top, p.getAABB(table, link, physicsClientId=client)[1][2])
    p.changeDynamics(table, -1, **OBJECT_FRICTION, physicsClientId=client)
    scene = Scene(client=client, scenario=scenario, plane=plane, table=table, table_top=table_top)

    for name, spec in scenario.objects.items():
        col, vis = _object_shape(client, spec)
        x, y = spec.start
        body = p.createMultiBody(
            baseMass=spec.mass, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
            basePosition=(x, y, table_top + half_height(spec) + 0.001), baseOrientation=yaw_quaternion(spec.start_yaw),
            physicsClientId=client,
        )
        friction = ROUND_FRICTION if spec.rolls else OBJECT_FRICTION
        p.changeDynamics(body, -1, **friction, activationState=p.ACTIVATION_STATE_ENABLE_SLEEPING,
                         sleepThreshold=SLEEP_THRESHOLD, physicsClientId=client)
        scene.objects[name] = body

    for team in scenario.teammates:
        pos, orn = robot_base(team, table_top)
        model = arm_model(team.model)
        body = load(client, team.model, pos, orn, (descriptions or {}).get(team.model))
        for link in (*model.finger_links[0], *model.finger_links[1]):
            p.changeDynamics(body, link, **FINGER_FRICTION, physicsClientId=client)
        robot = Robot(
            name=team.name, body=body, spec=team, base_position=pos, base_orientation=orn, model=model,
            opening=min(model.max_opening, team.gripper.max_opening),
        )
        scene.robots[team.name] = robot
        if model.table.mobile is not None:
            from world.mobile import add_base  # the base needs the scene built so far

            robot.mobile = add_base(scene, robot)
        reset_arm(client, robot)

    for _ in range(settle_steps):
        p.stepSimulation(physicsClientId=client)
    return scene
