"""A render-only copy of the world, posed from the world server's ``WorldState``: what a simulated head camera sees.

Frames are rendered where they are used (a robot's grasp module, when it is ready for one) rather than in the
world server, whose one core steps the physics: pybullet holds the GIL while it renders, so a frame rendered in
the world is simulated time lost. The copy is never stepped. Arms are drawn with their collision meshes (3 % of
the visual meshes' triangles), the table as a plain box and no floor: a frame in a third of the time the world's
scene takes (100 to 33 ms), depth and segmentation of the table top and of everything on it as there. A depth
camera sees the shape the physics uses, and only depth and segmentation leave the camera.
"""

from __future__ import annotations

import functools
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data

from bus.messages import CameraHeader, WorldState
from perception.cloud import SensorNoise
from scenarios.schema import CameraSpec, DepthNoiseSpec, Scenario
from world.arms import MODELS
from world.camera import render_head_camera
from world.hand import add_hand
from world.mobile import place
from world.scene import Scene, build_scene

# Motion (m, or rad for joints and turns) below which a part of the scene counts as still: physics at rest jitters
# by micrometres, an arm that moves at all moves millimetres per frame.
STILL = 1e-4


@functools.cache
def collision_visuals(model: str = "panda") -> str:
    """A copy of a model's pybullet_data URDF whose links are drawn with their collision meshes (fingers keep
    theirs, a few hundred triangles that the grasp module's view of a grasped object depends on); its absolute
    path. A description without ``meshes/visual/`` files (an SDF, the xArm's) is drawn as it is."""
    description = MODELS[model].description
    source = Path(pybullet_data.getDataPath()) / description
    text = source.read_text()
    if not description.endswith(".urdf") or "meshes/visual/" not in text:
        return description
    meshes = source.parent / "meshes"

    def visual(block: re.Match[str]) -> str:
        inner = block.group(0)
        return inner if "finger" in inner else inner.replace("meshes/visual/", "meshes/collision/")

    text = re.sub(r"<visual>.*?</visual>", visual, text, flags=re.S)
    text = text.replace("package://meshes/", f"{meshes}/")
    out = Path(tempfile.mkdtemp(prefix="hrteam-mirror-")) / source.name
    out.write_text(text)
    return str(out)


def depth_noise(spec: CameraSpec, seed: int) -> SensorNoise | None:
    """The camera's seeded depth noise, None when its spec has none."""
    n = spec.noise
    return None if n == DepthNoiseSpec() else SensorNoise(n.sigma0, n.sigma2, n.dropout, seed)


class SceneMirror:
    """The scenario's table, objects, arms and hands in a private pybullet client, posed by ``pose`` from world
    states and rendered by ``render``; the simulation in it never runs."""

    def __init__(self, scenario: Scenario) -> None:
        self.client = p.connect(p.DIRECT)
        models = {t.model for t in scenario.teammates}
        self.scene: Scene = build_scene(scenario, self.client, settle_steps=0,
                                        descriptions={m: collision_visuals(m) for m in models})
        self.hands = {h.name: add_hand(self.scene, h).body for h in scenario.humans}
        self._plain_table()

    def _plain_table(self) -> None:
        """No floor (a textured plane, 40 % of a frame's cost, that no grasp looks at) and the table as one plain
        box of the table's bounds (its textured mesh, another 30 %): depth and segmentation of the table top, and
        of everything on it, are unchanged."""
        cid, scene = self.client, self.scene
        boxes = [p.getAABB(scene.table, link, physicsClientId=cid)
                 for link in range(-1, p.getNumJoints(scene.table, physicsClientId=cid))]
        lo = np.min([b[0] for b in boxes], axis=0)
        hi = np.max([b[1] for b in boxes], axis=0)
        hi[2] = scene.table_top
        p.removeBody(scene.plane, physicsClientId=cid)
        p.removeBody(scene.table, physicsClientId=cid)
        box = p.createVisualShape(p.GEOM_BOX, halfExtents=((hi - lo) / 2).tolist(), rgbaColor=[0.6, 0.5, 0.4, 1],
                                  physicsClientId=cid)
        scene.table = p.createMultiBody(baseMass=0, baseVisualShapeIndex=box, basePosition=((hi + lo) / 2).tolist(),
                                        physicsClientId=cid)
        scene.plane = -1

    def pose(self, state: WorldState) -> None:
        """Put every object, arm joint and hand where ``state`` has it."""
        cid = self.client
        for name, pose in state.objects.items():
            body = self.scene.objects.get(name)
            if body is not None:
                p.resetBasePositionAndOrientation(body, pose.position, pose.orientation, physicsClientId=cid)
        for name, effector in state.effectors.items():
            robot = self.scene.robots.get(name)
            if robot is None:
                continue
            if robot.mobile is not None and effector.base is not None:
                x, y, _ = effector.base.position
                place(self.scene, robot, robot.mobile, robot.mobile.ring.project(x, y))
            if not effector.joints:
                continue
            for j, q in zip((*robot.arm_joints, *robot.finger_joints), effector.joints, strict=False):
                p.resetJointState(robot.body, j, q, physicsClientId=cid)
        for name, pose in state.hands.items():
            body = self.hands.get(name)
            if body is not None:
                p.resetBasePositionAndOrientation(body, pose.position, pose.orientation, physicsClientId=cid)

    def render(
        self, robot: str, seq: int, state: WorldState, spec: CameraSpec, noise: SensorNoise | None = None,
    ) -> tuple[CameraHeader, np.ndarray, np.ndarray]:
        """``robot``'s head camera as the world stands in ``state``: header (stamped with the state's simulated
        time), metric depth (with the camera's noise, if any) and body-id segmentation."""
        self.pose(state)
        header, depth, seg = render_head_camera(self.scene, robot, seq, state.sim_time, spec)
        if noise is not None:
            depth = noise.apply(depth, header.far)
        return header, depth, seg

    def close(self) -> None:
        try:
            p.disconnect(self.client)
        except p.error:
            pass


def _parts(state: WorldState) -> Iterator[tuple[str, np.ndarray]]:
    for name, pose in state.objects.items():
        yield f"o:{name}", np.array([*pose.position, *pose.orientation])
    for name, effector in state.effectors.items():
        base = [] if effector.base is None else [*effector.base.position, *effector.base.orientation]
        yield f"a:{name}", np.array([*effector.pose.position, *effector.pose.orientation, *effector.joints, *base])
    for name, pose in state.hands.items():
        yield f"h:{name}", np.array([*pose.position, *pose.orientation])


def view_change(before: WorldState, after: WorldState) -> float:
    """The largest motion of any object, arm (grasp frame and joints) or hand between two states (inf when one
    has a part the other lacks): a camera whose last frame showed ``before`` need not render ``after`` below
    ``STILL``. Quaternions q and -q are one turn."""
    a, b = dict(_parts(before)), dict(_parts(after))
    if a.keys() != b.keys():
        return float("inf")
    largest = 0.0
    for key, x in a.items():
        y = b[key]
        if x.shape != y.shape:
            return float("inf")
        turn = min(float(np.abs(x[3:7] - y[3:7]).max()), float(np.abs(x[3:7] + y[3:7]).max()))
        rest = np.abs(np.concatenate([x[:3] - y[:3], x[7:] - y[7:]]))
        largest = max(largest, turn, float(rest.max(initial=0.0)))
    return largest
