"""Builds the pybullet world of a scenario: floor, table, primitive objects and fixed-base panda arms.

Pure pybullet and no bus, so the world server, the tests and the benchmarks share one scene definition.
Friction and solver settings follow the measured recipe in ``/work/shared/notes/pybullet.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pybullet as p
import pybullet_data

from scenarios.schema import ObjectSpec, Scenario, TeammateSpec
from world.geometry import Quat, Vec3, half_height, yaw_quaternion

TIMESTEP = 1.0 / 240.0
# Bullet's constraint solver is three quarters of a step with the arms moving; 20 iterations hold a friction grasp as
# well as 50 did (bench/bench_execution.py: placed where scored 99.5 / 97.1 % against 99.0 / 97.1 %, baxter / pr2)
SOLVER_ITERATIONS = 20
PANDA_URDF = "franka_panda/panda.urdf"
TABLE_URDF = "table/table.urdf"
TABLE_URDF_TOP = 0.625

ARM_JOINTS: tuple[int, ...] = (0, 1, 2, 3, 4, 5, 6)
FINGER_JOINTS: tuple[int, int] = (9, 10)
HAND_LINK = 8
GRASP_LINK = 11
FINGER_MAX = 0.04
HOME: tuple[float, ...] = (0.0, -0.5, 0.0, -2.2, 0.0, 1.75, 0.785)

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
    """One arm in the scene: body id, its spec, and the widest finger target its jaws may open to."""

    name: str
    body: int
    spec: TeammateSpec
    base_position: tuple[float, float, float]
    base_orientation: tuple[float, float, float, float]
    finger_open: float
    arm_joints: tuple[int, ...] = ARM_JOINTS
    finger_joints: tuple[int, int] = FINGER_JOINTS
    hand_link: int = HAND_LINK
    grasp_link: int = GRASP_LINK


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
        r = self.robots[robot]
        s = p.getLinkState(r.body, r.grasp_link, computeForwardKinematics=True, physicsClientId=self.client)
        return s[4], s[5]


def robot_base(spec: TeammateSpec, table_top: float) -> tuple[Vec3, Quat]:
    """Where a teammate's panda is mounted: its base frame at table height, yawed by ``base[2]`` degrees."""
    x, y, yaw = spec.base
    return (x, y, table_top), yaw_quaternion(yaw)


def load_panda(client: int, position: Vec3, orientation: Quat, urdf: str = PANDA_URDF) -> int:
    """A fixed-base panda without self collision (link 6 touches the hand in sideways poses otherwise)."""
    p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
    return p.loadURDF(
        urdf, position, orientation, useFixedBase=True,
        flags=p.URDF_ENABLE_CACHED_GRAPHICS_SHAPES, physicsClientId=client,
    )


def collision_shape(client: int, spec: ObjectSpec) -> int:
    """The object's collision shape (box, cylinder or sphere of its size) in ``client``."""
    sx, sy, sz = spec.size
    if spec.shape == "box":
        return p.createCollisionShape(p.GEOM_BOX, halfExtents=[sx / 2, sy / 2, sz / 2], physicsClientId=client)
    if spec.shape == "cylinder":
        return p.createCollisionShape(p.GEOM_CYLINDER, radius=sx / 2, height=sz, physicsClientId=client)
    return p.createCollisionShape(p.GEOM_SPHERE, radius=sx / 2, physicsClientId=client)


def _object_shape(client: int, spec: ObjectSpec) -> tuple[int, int]:
    sx, sy, sz = spec.size
    color = list(spec.color)
    if spec.shape == "box":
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


def reset_arm(client: int, robot: Robot, joints: tuple[float, ...] = HOME) -> None:
    """Put an arm at ``joints`` with open fingers and hold it there."""
    for j, q in zip(robot.arm_joints, joints, strict=False):
        p.resetJointState(robot.body, j, q, physicsClientId=client)
    for j in robot.finger_joints:
        p.resetJointState(robot.body, j, robot.finger_open, physicsClientId=client)
    p.setJointMotorControlArray(
        robot.body, list(robot.arm_joints), p.POSITION_CONTROL, targetPositions=list(joints),
        forces=[87.0] * 4 + [12.0] * 3, positionGains=[0.3] * 7, physicsClientId=client,
    )
    p.setJointMotorControlArray(
        robot.body, list(robot.finger_joints), p.POSITION_CONTROL, targetPositions=[robot.finger_open] * 2,
        forces=[20.0, 20.0], physicsClientId=client,
    )


def build_scene(scenario: Scenario, client: int, settle_steps: int = 60, arm_urdf: str = PANDA_URDF) -> Scene:
    """Populate an empty pybullet client with the scenario's world and let objects settle on the table (the arms
    from ``arm_urdf``, a panda description)."""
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
        friction = ROUND_FRICTION if spec.shape == "sphere" else OBJECT_FRICTION
        p.changeDynamics(body, -1, **friction, activationState=p.ACTIVATION_STATE_ENABLE_SLEEPING,
                         sleepThreshold=SLEEP_THRESHOLD, physicsClientId=client)
        scene.objects[name] = body

    for team in scenario.teammates:
        pos, orn = robot_base(team, table_top)
        body = load_panda(client, pos, orn, arm_urdf)
        for link in FINGER_JOINTS:
            p.changeDynamics(body, link, **FINGER_FRICTION, physicsClientId=client)
        robot = Robot(
            name=team.name, body=body, spec=team, base_position=pos, base_orientation=orn,
            finger_open=min(FINGER_MAX, team.gripper.max_opening / 2.0),
        )
        reset_arm(client, robot)
        scene.robots[team.name] = robot

    for _ in range(settle_steps):
        p.stepSimulation(physicsClientId=client)
    return scene
