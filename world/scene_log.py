"""The world's part of the run's rerun recording: the scene drawn once (table, objects, arms, hands) and then its
poses and joints sampled as the simulation runs, at a bounded rate whatever ``--speed`` is, so the viewer replays
what the physics did on the ``sim`` timeline.

Each object, arm link and hand is one entity whose shape is static and whose ``Transform3D`` is sampled; an arm
link's meshes sit under it (``.../links/<link>/visual/<i>``, at the visual's own frame), so the link's transform
moves them.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p

from bus.recording import (
    MESH_MEDIA_TYPES,
    WORLD_TABLE,
    Recording,
    joint_state,
    world_base,
    world_hand,
    world_link,
    world_object,
)
from scenarios.schema import HAND_SIZE, ObjectSpec
from world.hand import HAND_COLOR, HandController
from world.scene import Robot, Scene

# At most one sample per SAMPLE_SIM_S simulated seconds (smooth at --speed 1) and SAMPLE_HZ_WALL per wall second
# (at --speed 10: one a simulated second). A sample's poses and joints are held and sent every BATCH_WALL_S, one
# columnar send an entity (``Recording.later``): multi-robot-1 (7 objects, 2 arms, 49 rows a sample with everything
# moving) costs 0.28 ms a sample and 0.31 ms a sample to send, where logging a row at a time cost 5.6 ms a sample
# (115 us a row, rerun's Python side): at most 6 ms of CPU a wall second; a still pose or joint is not logged again.
SAMPLE_SIM_S = 0.05
SAMPLE_HZ_WALL = 10.0
# A pose that moved less than this (m, and quaternion component) since it was last logged is not logged again:
# the viewer holds an entity's latest transform, and an object rests most of a run.
STILL = 1e-5
# A visual mesh bigger than this is drawn with its link's collision mesh instead: the pybullet_data panda's visual
# meshes are 9 MB an arm, sent to the recorder for every arm of every run; its collision meshes 0.45 MB.
MESH_BYTES_MAX = 300_000
TABLE_COLOR = (150, 111, 73, 255)
BASE_COLOR = (60, 60, 60, 255)
BASE_MARKER_RADIUS = 0.03


def rgba8(color: tuple[float, ...]) -> tuple[int, int, int, int]:
    """A 0..1 RGBA colour as 0..255 integers (what the viewer takes, unambiguously)."""
    r, g, b, a = (max(0, min(255, round(255 * float(c)))) for c in color)
    return r, g, b, a


def object_shape(ra: Any, spec: ObjectSpec) -> Any:
    """The rerun archetype (built with ``ra``, ``bus.archetypes``) of an object's shape, centred on its body frame
    as pybullet's is: a mesh object as its visual mesh (``world.meshes``: the triangles, sent once in the static
    scene)."""
    sx, sy, sz = spec.size
    color = [rgba8(spec.color)]
    geometry = spec.geometry
    if geometry is not None:
        vertices, triangles = geometry.visual.triangles()
        return ra.Mesh3D(vertex_positions=vertices, triangle_indices=triangles, albedo_factor=color[0])
    if spec.shape == "box":
        return ra.Boxes3D(half_sizes=[[sx / 2, sy / 2, sz / 2]], colors=color)
    if spec.shape == "cylinder":
        return ra.Cylinders3D(lengths=[sz], radii=[sx / 2], colors=color)
    return ra.Ellipsoids3D(half_sizes=[[sx / 2, sy / 2, sz / 2]], colors=color)


@dataclass
class Visual:
    """One piece of a link's geometry: a mesh file, or a box, at ``position``/``orientation`` in the link's
    frame."""

    position: tuple[float, ...]
    orientation: tuple[float, ...]
    color: tuple[int, int, int, int]
    mesh: str | None = None
    scale: tuple[float, ...] = (1.0, 1.0, 1.0)
    half_sizes: tuple[float, ...] | None = None


def _mesh(path: bytes | str) -> str | None:
    """``path`` if the viewer can load it and it is small enough to send, else None."""
    name = path.decode() if isinstance(path, bytes) else path
    f = Path(name)
    if f.suffix.lower() not in MESH_MEDIA_TYPES or not f.is_file() or f.stat().st_size > MESH_BYTES_MAX:
        return None
    return name


def link_visuals(client: int, body: int, link: int, frame: tuple[tuple[float, ...], tuple[float, ...]]) -> list[Visual]:
    """What to draw for ``link`` of ``body`` (whose link frame is at ``frame`` in the world now): its visual meshes;
    or, when the viewer cannot load one of them or it is too big to send, the link's collision meshes; or else a
    box around the link's collision shapes (its AABB, in the link's frame)."""
    visuals = [v for v in p.getVisualShapeData(body, physicsClientId=client) if v[1] == link]
    drawn = [Visual(tuple(v[5]), tuple(v[6]), rgba8(tuple(v[7])), mesh=mesh, scale=tuple(v[3]))
             for v in visuals if v[2] == p.GEOM_MESH and (mesh := _mesh(v[4])) is not None]
    if len(drawn) == len(visuals):
        return drawn
    color = rgba8(tuple(visuals[0][7]))
    # a collision shape's frame is given relative to the link's inertial frame, not its link frame
    inertial = p.getDynamicsInfo(body, link, physicsClientId=client)[3:5]
    collisions = p.getCollisionShapeData(body, link, physicsClientId=client)
    meshes = [(c, mesh) for c in collisions if c[2] == p.GEOM_MESH and (mesh := _mesh(c[4])) is not None]
    if meshes and len(meshes) == len(collisions):
        out = []
        for c, mesh in meshes:
            pos, orn = p.multiplyTransforms(inertial[0], inertial[1], c[5], c[6])
            out.append(Visual(tuple(pos), tuple(orn), color, mesh=mesh, scale=tuple(c[3])))
        return out
    lo, hi = p.getAABB(body, link, physicsClientId=client)
    inv_pos, inv_orn = p.invertTransform(*frame)
    corners = np.array([p.multiplyTransforms(inv_pos, inv_orn, corner, (0, 0, 0, 1))[0]
                        for corner in itertools.product(*zip(lo, hi, strict=True))])
    a, b = corners.min(axis=0), corners.max(axis=0)
    half = np.maximum((b - a) / 2, 1e-3)
    return [Visual(tuple(map(float, (a + b) / 2)), (0.0, 0.0, 0.0, 1.0), color, half_sizes=tuple(map(float, half)))]


@dataclass
class JointSample:
    """An arm's joint positions at one sample: which had moved since the sample before, and which were logged."""

    values: np.ndarray
    sim_s: float
    moved: np.ndarray
    logged: np.ndarray


class SceneLog:
    """Logs ``scene`` (and the people's hands of ``hands``) into ``recording``: ``statics`` once, then ``sample``
    as often as the world likes; ``sample`` keeps itself to ``SAMPLE_SIM_S`` and ``SAMPLE_HZ_WALL``."""

    def __init__(self, scene: Scene, hands: HandController | None, recording: Recording,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.scene = scene
        self.clock = clock
        self.hands = hands
        self.recording = recording
        self.cid = scene.client
        self._last_sim = -math.inf
        self._last_wall = -math.inf
        self._logged: dict[str, np.ndarray] = {}  # each entity's last logged pose (x, y, z, qx, qy, qz, qw)
        self._still: dict[str, JointSample] = {}  # each arm's joints at the last sample
        # every robot's moving links (index, entity) and joints (index, entity), read once
        self._links: dict[str, list[tuple[int, str]]] = {}
        self._joints: dict[str, list[tuple[int, str]]] = {}
        for name, robot in scene.robots.items():
            info = [p.getJointInfo(robot.body, j, physicsClientId=self.cid)
                    for j in range(p.getNumJoints(robot.body, physicsClientId=self.cid))]
            self._links[name] = [(j, world_link(name, i[12].decode())) for j, i in enumerate(info)]
            self._joints[name] = [(j, joint_state(name, info[j][1].decode()))
                                  for j in (*robot.arm_joints, *robot.finger_joints)]

    def statics(self) -> None:
        """The table, every object's shape, each robot's base and its links' geometry, each hand's box."""
        rec = self.recording
        if not rec.on:
            return
        ra = rec.archetypes
        lo, hi = (np.array(v, float) for v in p.getAABB(self.scene.table, -1, physicsClientId=self.cid))
        for link in range(p.getNumJoints(self.scene.table, physicsClientId=self.cid)):
            a, b = p.getAABB(self.scene.table, link, physicsClientId=self.cid)
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)
        hi[2] = self.scene.table_top
        rec.log(WORLD_TABLE, ra.Boxes3D(centers=[(lo + hi) / 2], half_sizes=[(hi - lo) / 2], colors=[TABLE_COLOR]),
                static=True)
        for name in self.scene.objects:
            rec.log(world_object(name), object_shape(ra, self.scene.object_spec(name)), static=True)
        for name, robot in self.scene.robots.items():
            self._robot_statics(name, robot)
        if self.hands is not None:
            half = [[s / 2 for s in HAND_SIZE]]
            for person in self.hands.hands:
                rec.log(world_hand(person), ra.Boxes3D(half_sizes=half, colors=[rgba8(HAND_COLOR)]),
                        static=True)

    def _robot_statics(self, name: str, robot: Robot) -> None:
        rec, ra = self.recording, self.recording.archetypes
        base = ra.Transform3D(translation=robot.base_position, quaternion=robot.base_orientation)
        rec.log(world_base(name), base, ra.Points3D([[0, 0, 0]], radii=[BASE_MARKER_RADIUS], colors=[BASE_COLOR],
                                                    labels=[name]), static=True)
        base_link = world_link(name, p.getBodyInfo(robot.body, physicsClientId=self.cid)[0].decode())
        rec.log(base_link, base, static=True)  # a fixed base: its link never moves
        frames = {-1: (robot.base_position, robot.base_orientation)}
        states = p.getLinkStates(robot.body, [j for j, _ in self._links[name]], computeForwardKinematics=1,
                                 physicsClientId=self.cid)
        frames.update({j: (s[4], s[5]) for (j, _), s in zip(self._links[name], states, strict=True)})
        paths = {-1: base_link, **dict(self._links[name])}
        for link, path in paths.items():
            for i, v in enumerate(link_visuals(self.cid, robot.body, link, frames[link])):
                at = ra.Transform3D(translation=v.position, quaternion=v.orientation, scale=v.scale)
                if v.mesh is not None:
                    shape = ra.Asset3D(path=v.mesh, albedo_factor=v.color)
                else:
                    shape = ra.Boxes3D(half_sizes=[v.half_sizes], colors=[v.color])
                rec.log(f"{path}/visual/{i}", at, shape, static=True)

    def sample(self, sim_s: float) -> bool:
        """Log every pose and joint as it is now, stamped ``sim_s``, unless the last sample is too recent (in
        simulated or wall time); whether it logged."""
        if not self.recording.on or sim_s - self._last_sim < SAMPLE_SIM_S:
            return False
        wall = self.clock()
        if wall - self._last_wall < 1.0 / SAMPLE_HZ_WALL:
            return False
        self._last_sim, self._last_wall = sim_s, wall
        poses: list[tuple[str, tuple[float, ...], tuple[float, ...]]] = []
        for name, body in self.scene.objects.items():
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=self.cid)
            poses.append((world_object(name), pos, orn))
        if self.hands is not None:
            for person, hand in self.hands.hands.items():
                pos, orn = p.getBasePositionAndOrientation(hand.body, physicsClientId=self.cid)
                poses.append((world_hand(person), pos, orn))
        for name, robot in self.scene.robots.items():
            links = self._links[name]
            states = p.getLinkStates(robot.body, [j for j, _ in links], computeForwardKinematics=1,
                                     physicsClientId=self.cid)
            poses.extend((path, s[4], s[5]) for (_, path), s in zip(links, states, strict=True))
        rec = self.recording
        for path, pos, orn in poses:
            pose = np.array((*pos, *orn))
            last = self._logged.get(path)
            if last is not None and float(np.abs(pose - last).max()) < STILL:
                continue
            self._logged[path] = pose
            rec.later(path, "transform", (*pos, *orn), sim_s)
        for name, robot in self.scene.robots.items():
            self._sample_joints(name, robot, sim_s)
        return True

    def _sample_joints(self, name: str, robot: Robot, sim_s: float) -> None:
        """An arm's joint positions as scalars, but for joints that stand still: a still joint's plot gets the
        sample where it came to rest and the last one before it moves again, so that the line between is flat, as
        the joint was."""
        joints = self._joints[name]
        values = np.array([s[0] for s in p.getJointStates(robot.body, [j for j, _ in joints],
                                                           physicsClientId=self.cid)])
        last = self._still.get(name)
        if last is None:
            moved = np.ones(len(joints), bool)
            logged = moved
        else:
            moved = np.abs(values - last.values) >= STILL
            for k in np.flatnonzero(moved & ~last.logged):
                self.recording.later(joints[k][1], "scalar", (float(last.values[k]),), last.sim_s)
            logged = moved | last.moved
        for k in np.flatnonzero(logged):
            self.recording.later(joints[k][1], "scalar", (float(values[k]),), sim_s)
        self._still[name] = JointSample(values, sim_s, moved, logged)


__all__ = ["SAMPLE_HZ_WALL", "SAMPLE_SIM_S", "SceneLog", "link_visuals", "object_shape"]
