"""A mobile manipulator's base in the world: the Husky from its description, a column up to table height carrying
the arm, and driving it along ``world.base_path``'s ring one simulation step at a time.

The base is driven kinematically along its planned path at its speed (each step the chassis, column and arm base
are set where the path has them and the wheels turned by the distance): the path keeps it clear of the table and
the other bases, so no contact with them is simulated, and the arm's and objects' physics are unaffected.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Generator, Sequence
from dataclasses import dataclass, field

import numpy as np
import pybullet as p
import pybullet_data

from bus.messages import WorldState
from scenarios.schema import Scenario, TeammateSpec, WorldSpec
from world.arms import MODELS, ArmModel, arm_model
from world.base_path import REACH_SHARE, Disc, Footprint, Rect, Ring, Station, arm_at, drive, ring_for, station
from world.geometry import yaw_quaternion
from world.scene import TIMESTEP, Robot, Scene

# of the base's top speed it drives at (as the arms move at a share of theirs)
SPEED_SHARE = 0.83
COLUMN_SIDE = 0.16  # m, the column's square section
FIXED_BASE_RADIUS = 0.15  # m: a fixed arm's base as another base sees it (its link 0, with clearance)
TABLE_HALF = (0.75, 0.5)  # the table URDF's half extents (m) at its native height TABLE_URDF_TOP


@dataclass(frozen=True, slots=True)
class HuskyGeometry:
    """What the base's description says: its footprint, the height of its top, its wheel joints and radius."""

    footprint: Footprint
    top: float
    wheels: tuple[int, ...]
    wheel_radius: float


@functools.cache
def base_geometry(description: str) -> HuskyGeometry:
    """Measure a base's description (cached)."""
    cid = p.connect(p.DIRECT)
    try:
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=cid)
        body = p.loadURDF(description, [0.0, 0.0, 0.0], useFixedBase=True, physicsClientId=cid)
        links = range(-1, p.getNumJoints(body, physicsClientId=cid))
        lo = np.min([p.getAABB(body, j, physicsClientId=cid)[0] for j in links], axis=0)
        hi = np.max([p.getAABB(body, j, physicsClientId=cid)[1] for j in links], axis=0)
        wheels = tuple(j for j in links if j >= 0 and p.getJointInfo(body, j, physicsClientId=cid)[2]
                       == p.JOINT_REVOLUTE)
        radius = float(np.mean([(lambda b: (b[1][2] - b[0][2]) / 2)(p.getAABB(body, j, physicsClientId=cid))
                                for j in wheels])) if wheels else 0.1
        chassis = [j for j in links if j >= 0 and p.getJointInfo(body, j, physicsClientId=cid)[12] == b"base_link"]
        top = float(p.getAABB(body, chassis[0], physicsClientId=cid)[1][2]) if chassis else float(hi[2])
        return HuskyGeometry(Footprint(float(max(-lo[0], hi[0])), float(max(-lo[1], hi[1]))), top, wheels, radius)
    finally:
        p.disconnect(cid)


def table_footprint(world: WorldSpec) -> Rect:
    """The table's footprint (its URDF's extents at the scenario's scale) in the world."""
    s = world.table_top / 0.625
    x, y = world.table_position[0], world.table_position[1]
    return Rect(float(x), float(y), TABLE_HALF[0] * s, TABLE_HALF[1] * s)


@dataclass
class MobileBase:
    """One robot's base in a scene: its bodies, the ring it drives on and where on it it is (arc length ``u``)."""

    robot: str
    chassis: int
    column: int
    ring: Ring
    geometry: HuskyGeometry
    speed: float
    mount: tuple[float, float]
    u: float
    wheel_turn: float = 0.0
    driven_m: float = field(default=0.0)

    def arm_base(self, table_top: float, u: float | None = None) -> tuple[tuple[float, float, float],
                                                                            tuple[float, float, float, float]]:
        """The arm's base pose with the base at ``u`` (now by default)."""
        return arm_base_at(self.ring, self.mount, self.u if u is None else u, table_top)


def mobile_ring(scenario: Scenario, footprint: Footprint) -> Ring:
    return ring_for(table_footprint(scenario.world), footprint)


def ring_of(scenario: Scenario, spec: TeammateSpec) -> tuple[Ring, HuskyGeometry, tuple[float, float]]:
    """A mobile teammate's ring, its base's geometry and the arm's mount on it."""
    mobile = MODELS[spec.model].mobile
    assert mobile is not None, f"{spec.name} is not a mobile manipulator"
    geometry = base_geometry(mobile.description)
    return mobile_ring(scenario, geometry.footprint), geometry, mobile.mount


def arm_base_at(ring: Ring, mount: tuple[float, float], u: float, table_top: float
                ) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """The arm's base pose with the base at ``u``: on the column at table height, facing across the base towards
    the table."""
    x, y = arm_at(ring, u, mount)
    q = yaw_quaternion(math.degrees(ring.at(u)[2]) + 90.0)
    return (x, y, table_top), (q[0], q[1], q[2], q[3])


def start_arm_base(scenario: Scenario, spec: TeammateSpec, table_top: float
                   ) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """Where a mobile teammate's arm base stands at the start (its scenario ``base`` projected onto the ring)."""
    ring, _, mount = ring_of(scenario, spec)
    return arm_base_at(ring, mount, ring.project(spec.base[0], spec.base[1]), table_top)


def add_base(scene: Scene, robot: Robot) -> MobileBase:
    """Load ``robot``'s base and column where its scenario ``base`` projects onto the ring, and put the arm on
    it; the robot's base pose becomes the arm's on the column."""
    mobile = robot.model.table.mobile
    assert mobile is not None, f"{robot.name} is not a mobile manipulator"
    cid = scene.client
    ring, geometry, _ = ring_of(scene.scenario, robot.spec)
    u = ring.project(robot.spec.base[0], robot.spec.base[1])
    chassis = p.loadURDF(mobile.description, [0.0, 0.0, 0.0], useFixedBase=True, physicsClientId=cid)
    height = scene.table_top - geometry.top
    half = [COLUMN_SIDE / 2, COLUMN_SIDE / 2, height / 2]
    column = p.createMultiBody(
        0.0, p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid),
        p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.25, 0.25, 0.25, 1], physicsClientId=cid),
        [0.0, 0.0, 0.0], physicsClientId=cid)
    base = MobileBase(robot.name, chassis, column, ring, geometry, mobile.speed * SPEED_SHARE, mobile.mount, u)
    place(scene, robot, base, u)
    return base


def place(scene: Scene, robot: Robot, base: MobileBase, u: float) -> None:
    """Put the base, its column and the arm at arc length ``u``, wheels turned by the distance from the last."""
    cid = scene.client
    x, y, heading = base.ring.at(u)
    moved = abs(u - base.u) if abs(u - base.u) < base.ring.length / 2 else 0.0
    base.u = u
    base.driven_m += moved
    p.resetBasePositionAndOrientation(base.chassis, [x, y, 0.0], yaw_quaternion(math.degrees(heading)),
                                      physicsClientId=cid)
    base.wheel_turn += moved / base.geometry.wheel_radius
    for j in base.geometry.wheels:
        p.resetJointState(base.chassis, j, base.wheel_turn, physicsClientId=cid)
    (ax, ay, az), orn = base.arm_base(scene.table_top, u)
    column_z = base.geometry.top + (scene.table_top - base.geometry.top) / 2
    p.resetBasePositionAndOrientation(base.column, [ax, ay, column_z], orn, physicsClientId=cid)
    p.resetBasePositionAndOrientation(robot.body, [ax, ay, az], orn, physicsClientId=cid)
    robot.base_position, robot.base_orientation = (ax, ay, az), orn


def others(scene: Scene, robot: str) -> list[Disc]:
    """Every other robot's base as a disc: a fixed arm's base, or a mobile base's footprint where it stands."""
    out = []
    for name, r in scene.robots.items():
        if name == robot:
            continue
        if r.mobile is not None:
            x, y, _ = r.mobile.ring.at(r.mobile.u)
            out.append(base_disc(x, y, r.mobile.geometry.footprint))
        else:
            out.append(base_disc(r.base_position[0], r.base_position[1], None))
    return out


def reach_of(model: ArmModel) -> float:
    """The horizontal distance the arm leaves a station to an object or goal (``base_path.REACH_SHARE``)."""
    return REACH_SHARE * model.wrist_reach


def base_disc(x: float, y: float, footprint: Footprint | None) -> Disc:
    """A base as another base keeps clear of it: a mobile one's footprint by its half diagonal, a fixed arm's
    base as ``FIXED_BASE_RADIUS``."""
    radius = FIXED_BASE_RADIUS if footprint is None else math.hypot(footprint.half_length, footprint.half_width)
    return Disc(x, y, radius)


def plan_drive(scene: Scene, robot: Robot, obj: Sequence[float], goal: Sequence[float]) -> list[float] | None:
    """Arc lengths from where the base is to the station that reaches ``obj`` and ``goal``; None if none does."""
    base = robot.mobile
    assert base is not None
    stop = station(base.ring, base.geometry.footprint, base.mount, reach_of(robot.model), obj, goal, base.u,
                   others(scene, robot.name))
    if stop is None:
        return None
    return drive(base.ring, base.u, stop.u, base.geometry.footprint, others(scene, robot.name))


def driving(scene: Scene, robot: Robot, path: Sequence[float]) -> Generator[None, None, None]:
    """Drive along ``path`` at the base's speed, one ``yield`` per simulation step."""
    base = robot.mobile
    assert base is not None
    per_step = base.speed * TIMESTEP
    start, end = path[0], path[-1]
    n = max(1, int(math.ceil(abs(end - start) / per_step)))
    for i in range(1, n + 1):
        place(scene, robot, base, start + (end - start) * i / n)
        yield



class Stations:
    """A mobile teammate's stations as the robot and its grasp module see them from world states: where its base
    stands now (the state's ``base``, else its start), the other bases, and per object the station the world would
    drive it to (``plan_drive``'s rule), kept while nothing it depends on has moved by a centimetre."""

    def __init__(self, scenario: Scenario, robot: str) -> None:
        self.robot = robot
        self.spec = scenario.robot(robot)
        self.table_top = scenario.world.table_top
        self.ring, self.geometry, self.mount = ring_of(scenario, self.spec)
        self.reach = reach_of(arm_model(self.spec.model))
        self.start = self.ring.project(self.spec.base[0], self.spec.base[1])
        self.fixed = [base_disc(t.base[0], t.base[1], None) for t in scenario.teammates
                      if t.name != robot and MODELS[t.model].mobile is None]
        self.moving: dict[str, Footprint] = {}  # other mobile teammates -> their footprints
        for t in scenario.teammates:
            mobile = MODELS[t.model].mobile
            if t.name != robot and mobile is not None:
                self.moving[t.name] = base_geometry(mobile.description).footprint
        self.kept: dict[tuple[object, ...], Station | None] = {}

    def now(self, world: WorldState | None) -> float:
        """Where the base stands (arc length) in ``world``."""
        effector = world.effectors.get(self.robot) if world is not None else None
        if effector is None or effector.base is None:
            return self.start
        return self.ring.project(effector.base.position[0], effector.base.position[1])

    def others(self, world: WorldState | None) -> list[Disc]:
        """Every other base in ``world``: fixed arms where the scenario mounts them, mobile ones where they stand."""
        out = list(self.fixed)
        for name, footprint in self.moving.items():
            effector = world.effectors.get(name) if world is not None else None
            if effector is not None and effector.base is not None:
                out.append(base_disc(effector.base.position[0], effector.base.position[1], footprint))
        return out

    def find(self, world: WorldState | None, obj: Sequence[float], goal: Sequence[float]) -> Station | None:
        """The station for taking ``obj`` (x, y) to ``goal`` (x, y) with the bases as in ``world``."""
        now, others = self.now(world), self.others(world)
        key = (round(now, 2), round(obj[0], 2), round(obj[1], 2), round(goal[0], 2), round(goal[1], 2),
               *((round(d.x, 2), round(d.y, 2)) for d in others))
        if key not in self.kept:
            if len(self.kept) > 4096:
                self.kept.clear()
            self.kept[key] = station(self.ring, self.geometry.footprint, self.mount, self.reach, obj, goal, now,
                                     others)
        return self.kept[key]

    def arm_base(self, u: float) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        """The arm's base pose with the base at station ``u``."""
        return arm_base_at(self.ring, self.mount, u, self.table_top)

    def base_triple(self, u: float) -> tuple[float, float, float]:
        """The arm's base at ``u`` as a scenario writes one: x, y, yaw in degrees."""
        (x, y, _), _ = self.arm_base(u)
        return x, y, math.degrees(self.ring.at(u)[2]) + 90.0
