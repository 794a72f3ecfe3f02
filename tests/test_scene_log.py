"""The world's part of the rerun recording (``world.scene_log``), written to a file and read back: shapes, poses
that follow pybullet's, every arm link and joint, and the sampling rate limits."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pybullet as p
import pytest

from bus.config import BusConfig
from bus.messages import PickPlace, Pose
from bus.recording import WORLD_TABLE, Recording, joint_state, world_hand, world_link, world_log, world_object
from bus.session import Bus
from scenarios.schema import load_scenario, resolve
from tests.rrd import entity_rows
from world import scene_log
from world.hand import HandController, build_hands
from world.motion import IKSolver
from world.scene import Scene, build_scene
from world.scene_log import SAMPLE_HZ_WALL, SAMPLE_SIM_S, SceneLog
from world.server import WorldServer

SHAPE = {"box": "Boxes3D", "cylinder": "Cylinders3D", "sphere": "Ellipsoids3D"}


class Clock:
    """A wall clock the test moves by hand."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(params=["multi-robot-1", "human-robot"])
def world(request: pytest.FixtureRequest) -> Iterator[tuple[Scene, HandController]]:
    client = p.connect(p.DIRECT)
    try:
        scene = build_scene(load_scenario(resolve(request.param)), client, settle_steps=10)
        yield scene, build_hands(scene)
    finally:
        p.disconnect(client)


def read(path: Path) -> dict[str, dict[str, list[Any]]]:
    """Every entity's columns (component or timeline name: values, row by row), over all its chunks."""
    out: dict[str, dict[str, list[Any]]] = defaultdict(lambda: defaultdict(list))
    for entity, rows in entity_rows(path).items():
        for row in rows:
            for name, value in row.items():
                out[entity][name].append(value)
    return out


def links(scene: Scene, robot: str) -> list[str]:
    body = scene.robots[robot].body
    names = [p.getBodyInfo(body, physicsClientId=scene.client)[0].decode()]
    names += [p.getJointInfo(body, j, physicsClientId=scene.client)[12].decode()
              for j in range(p.getNumJoints(body, physicsClientId=scene.client))]
    return names


def joints(scene: Scene, robot: str) -> list[str]:
    r = scene.robots[robot]
    return [p.getJointInfo(r.body, j, physicsClientId=scene.client)[1].decode() for j in (*r.arm_joints,
                                                                                           *r.finger_joints)]


def test_scene_is_recorded(world: tuple[Scene, HandController], tmp_path: Path) -> None:
    scene, hands = world
    cid = scene.client
    rrd = tmp_path / "part.rrd"
    recording = Recording("test-run", [str(rrd)], "world")
    clock = Clock()
    log = SceneLog(scene, hands, recording, clock=clock)
    log.statics()
    moved, body = next(iter(scene.objects.items()))
    robot, other = scene.robot_names[:2]
    r, still = scene.robots[robot], scene.robots[other]
    expected, turned, hand_at, sims = [], [], [], []
    for i in range(5):  # the object and the first arm move before every sample but the first, the other arm last
        if i:
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
            p.resetBasePositionAndOrientation(body, (pos[0] + 0.05, pos[1] - 0.02, pos[2] + 0.1), orn,
                                              physicsClientId=cid)
            p.resetJointState(r.body, r.arm_joints[0], 0.3 * i, physicsClientId=cid)
        if i == 4:
            p.resetJointState(still.body, still.arm_joints[0], 0.5, physicsClientId=cid)
        p.stepSimulation(physicsClientId=cid)
        sims.append(round((i + 1) * 2 * SAMPLE_SIM_S * 1e9))
        clock.t += 2 / SAMPLE_HZ_WALL
        assert log.sample(sims[-1] / 1e9)
        expected.append(p.getBasePositionAndOrientation(body, physicsClientId=cid)[0])
        turned.append(p.getJointState(r.body, r.arm_joints[0], physicsClientId=cid)[0])
        hand_at.append(p.getLinkState(r.body, r.hand_link, computeForwardKinematics=1, physicsClientId=cid)[4])
    recording.close()
    got = read(rrd)

    for name, spec in scene.scenario.objects.items():
        entity = got[world_object(name)]
        shape = SHAPE[spec.shape]
        assert entity[f"{shape}:colors"], f"{name} has no {shape}"
        assert entity["Transform3D:translation"], f"{name} has no pose"
    positions = [row[0] for row in got[world_object(moved)]["Transform3D:translation"]]
    assert len(positions) == len(expected)
    for logged, actual in zip(positions, expected, strict=True):
        assert logged == pytest.approx(actual, abs=1e-5)
    assert len({tuple(v) for v in positions}) == len(expected), "the moved object's pose did not change"
    assert got[world_object(moved)]["sim"] == sims

    centre, half = got[WORLD_TABLE]["Boxes3D:centers"][0][0], got[WORLD_TABLE]["Boxes3D:half_sizes"][0][0]
    assert centre[2] + half[2] == pytest.approx(scene.table_top, abs=1e-4)

    for name in scene.robot_names:
        for link in links(scene, name):
            assert got[world_link(name, link)]["Transform3D:translation"], f"{name} {link} has no transform"
        drawn = {path.split("/links/")[1].split("/")[0] for path, columns in got.items()
                 if path.startswith(f"world/robots/{name}/links/") and "/visual/" in path
                 and (columns["Asset3D:blob"] or columns["Boxes3D:half_sizes"])}
        assert {"panda_link0", "panda_link1", "panda_hand", "panda_leftfinger"} <= drawn
        for joint in joints(scene, name):
            assert got[joint_state(name, joint)]["Scalars:scalars"], f"{name} {joint} has no scalar"
    first = got[joint_state(robot, joints(scene, robot)[0])]
    assert [v[0] for v in first["Scalars:scalars"]] == pytest.approx(turned, abs=1e-6) and turned[-1] > 0.8
    assert first["sim"] == sims
    # the other arm, still until the last sample: where it came to rest and the last sample before it moved again
    assert got[joint_state(other, joints(scene, other)[0])]["sim"] == [sims[0], sims[1], sims[3], sims[4]]
    hand = [row[0] for row in got[world_link(robot, "panda_hand")]["Transform3D:translation"]]
    assert len(hand) == len(hand_at)
    for logged, actual in zip(hand, hand_at, strict=True):  # the link frame, where its meshes are drawn from
        assert logged == pytest.approx(actual, abs=1e-5)
    assert got[world_link(other, "panda_hand")]["sim"] == [sims[0], sims[4]], "a link that stood still was logged again"
    for person in hands.hands:
        assert got[world_hand(person)]["Boxes3D:half_sizes"] and got[world_hand(person)]["Transform3D:translation"]


def test_sampling_is_rate_limited(world: tuple[Scene, HandController], tmp_path: Path) -> None:
    scene, hands = world
    rrd = tmp_path / "part.rrd"
    recording = Recording("test-run", [str(rrd)], "world")
    clock = Clock()
    log = SceneLog(scene, hands, recording, clock=clock)
    name, body = next(iter(scene.objects.items()))
    calls = 0

    def sample(sim_s: float) -> bool:
        nonlocal calls
        calls += 1
        p.resetBasePositionAndOrientation(body, (0.001 * calls, 0, 1), (0, 0, 0, 1), physicsClientId=scene.client)
        return log.sample(sim_s)

    sim_fast = 0
    for k in range(40):  # four calls per SAMPLE_SIM_S, a wall second apart
        clock.t = float(k)
        sim_fast += sample(k * SAMPLE_SIM_S / 4)
    assert 9 <= sim_fast <= 11, "more than one sample per SAMPLE_SIM_S"
    wall_fast = 0
    for k in range(40):  # four calls per 1 / SAMPLE_HZ_WALL, a simulated second apart
        clock.t = 1000.0 + k / SAMPLE_HZ_WALL / 4
        wall_fast += sample(1000.0 + k)
    assert 9 <= wall_fast <= 11, "more than SAMPLE_HZ_WALL samples a wall second"
    recording.close()
    assert len(read(rrd)[world_object(name)]["Transform3D:translation"]) == sim_fast + wall_fast


def test_off_logs_nothing(world: tuple[Scene, HandController]) -> None:
    scene, hands = world
    log = SceneLog(scene, hands, Recording.off("world"))
    log.statics()
    assert not log.sample(1.0)


def test_world_server_records(tmp_path: Path) -> None:
    """The world server samples the scene as it publishes state and logs each command's outcome as a line."""
    client = p.connect(p.DIRECT)
    try:
        scene = build_scene(load_scenario(resolve("multi-robot-1")), client, settle_steps=10)
        ik = IKSolver(scene)
        rrd = tmp_path / "part.rrd"
        recording = Recording("test-run", [str(rrd)], "world")
        server = WorldServer(scene, ik, Bus(BusConfig(), "scenelog"), recording=recording)
        server.scene_log = SceneLog(scene, server.hands, recording)
        server.scene_log.statics()
        robot = scene.robot_names[0]
        grasp = Pose(position=(0.0, 0.0, 0.8), orientation=(0.0, 0.0, 0.0, 1.0))
        server.on_command(PickPlace(request_id="r-1", robot=robot, object="nothing", grasp=grasp, goal=(0, 0, 0.7)),
                          f"world/commands/{robot}")
        server.step(30)
        server._publish_state()
        ik.close()
    finally:
        p.disconnect(client)
    recording.close()
    got = read(rrd)
    lines = got[world_log()]["TextLog:text"]
    assert len(lines) == 1 and lines[0][0].startswith(f"r-1 {robot} nothing: rejected"), lines
    assert got[world_log()]["TextLog:level"][0][0] == "WARN"
    assert got[world_object(scene.object_names[0])]["sim"] == [round(30 * 1e9 / 240)]



def test_link_geometry(world: tuple[Scene, HandController], monkeypatch: pytest.MonkeyPatch) -> None:
    """A panda link is drawn with its visual mesh, or its collision mesh where the visual one is too big to send,
    or a box around it where no mesh will do."""
    scene, _ = world
    r = scene.robots[scene.robot_names[0]]
    state = p.getLinkState(r.body, 0, computeForwardKinematics=1, physicsClientId=scene.client)
    link1 = scene_log.link_visuals(scene.client, r.body, 0, (state[4], state[5]))
    assert [v.mesh is not None and v.mesh.endswith("collision/link1.obj") for v in link1] == [True]
    tip = p.getLinkState(r.body, r.finger_joints[0], computeForwardKinematics=1, physicsClientId=scene.client)
    finger = scene_log.link_visuals(scene.client, r.body, r.finger_joints[0], (tip[4], tip[5]))
    assert [v.mesh is not None and v.mesh.endswith("visual/finger.obj") for v in finger] == [True]
    monkeypatch.setattr(scene_log, "MESH_BYTES_MAX", 0)
    (box,) = scene_log.link_visuals(scene.client, r.body, 0, (state[4], state[5]))
    assert box.mesh is None and box.half_sizes is not None
    lo, hi = p.getAABB(r.body, 0, physicsClientId=scene.client)
    centre = p.multiplyTransforms(state[4], state[5], box.position, (0, 0, 0, 1))[0]
    assert centre == pytest.approx([(a + b) / 2 for a, b in zip(lo, hi, strict=True)], abs=1e-6)
    assert 0.03 < min(box.half_sizes) and max(box.half_sizes) < 0.3
