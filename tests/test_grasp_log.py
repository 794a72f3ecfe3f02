"""A grasp module's part of the run's recording (``grasping.grasp_log``), without processes: pr2's rendered view of
multi-robot-1 scored once through ``GraspModule``'s own path, logged into a file and read back; and with the
recording off, nothing kept or logged at all."""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, cast

import numpy as np
import pybullet as p
import pytest

from bus.messages import EffectorState, Pose, WorldState
from bus.recording import Recording, camera_image, crop_cloud, grasp_candidates, grasp_log, grasp_score, published_grasp
from bus.session import Bus
from grasping import grasp_log as grasp_log_module
from grasping import module as grasp_module
from grasping.filters import Reachability
from grasping.grasp_log import CLOUD_POINTS, IMAGE_STRIDE, TOP_CANDIDATES, GraspLog, gripper_outlines
from grasping.hands import hand_for
from grasping.module import Frame, GraspModule, GraspScorer
from scenarios.schema import load_scenario, resolve
from tests.rrd import entity_rows
from world.camera import render_head_camera
from world.geometry import quat_to_matrix
from world.ik import IKSolver
from world.scene import build_scene

SCENARIO = load_scenario(resolve("multi-robot-1"))
ROBOT = "pr2"
SIM_S = 2.5
HELD = "apple"  # up in a hand in the world state the frame is scored with


@pytest.fixture(scope="module")
def view() -> Iterator[tuple[Frame, WorldState]]:
    """pr2's head-camera frame of multi-robot-1 as it starts, and the world state (``HELD`` lifted)."""
    client = p.connect(p.DIRECT)
    try:
        scene = build_scene(SCENARIO, client)
        objects = {n: Pose(position=pos, orientation=orn) for n, b in scene.objects.items()
                   for pos, orn in [p.getBasePositionAndOrientation(b, physicsClientId=client)]}
        x, y, z = objects[HELD].position
        objects[HELD] = objects[HELD].model_copy(update={"position": (x, y, z + 0.2)})
        parked = EffectorState(pose=Pose(position=(0, 0, 1), orientation=(0, 0, 0, 1)), busy=False)
        state = WorldState(seq=1, sim_time=SIM_S, objects=objects, effectors={n: parked for n in scene.robots})
        yield Frame(*render_head_camera(scene, ROBOT, 1, SIM_S)), state
    finally:
        p.disconnect(client)


@pytest.fixture(scope="module")
def ik() -> Iterator[IKSolver]:
    solver = IKSolver(SCENARIO, robots=[ROBOT])
    try:
        yield solver
    finally:
        solver.close()


def _module(ik: IKSolver, recording: Recording) -> GraspModule:
    """The grasp module as ``grasping.module.run`` builds it, without a bus (scoring a frame uses none)."""
    scorer = GraspScorer(SCENARIO, ROBOT, Reachability(ik, ROBOT), seed=1)
    return GraspModule(cast(Bus, None), scorer, ThreadPoolExecutor(max_workers=1), None, recording)


def _read(path: Path) -> dict[str, list[dict[str, Any]]]:
    """Entity path -> its rows (component columns, and ``sim`` in seconds), from a recording file."""
    return {entity: [{**{k: v for k, v in row.items() if ":" in k and v is not None},
                      "sim": row["sim"] / 1e9 if row.get("sim") is not None else None} for row in rows]
            for entity, rows in entity_rows(path).items()}


def test_a_scored_pass_and_its_frame_go_into_the_recording(
    view: tuple[Frame, WorldState], ik: IKSolver, tmp_path: Path,
) -> None:
    """Each object seen has its crop's points where it stands, its best candidates, its published grasp and its
    two score series (the filtered one what the message said); each object at 0 the filter that zeroed it; the
    frame's depth and segmentation at half resolution."""
    frame, state = view
    file = tmp_path / "part.rrd"
    recording = Recording("test-run", [str(file)], f"grasp-{ROBOT}")
    module = _module(ik, recording)
    scores = module._score(frame, state)
    passed = dict(module.scorer.passed)
    module.worker.shutdown(wait=True)  # the pass is logged in the worker, after the scores are handed back
    recording.close()
    rows = _read(file)

    assert set(passed) == set(SCENARIO.objects) and passed[HELD].status == "held"
    zeroed = {n for n, g in scores.objects.items() if g.score <= 0}
    assert {n for n, g in scores.objects.items() if g.score > 0} >= {"cup", "sugar"} and zeroed - {HELD}, scores
    lines = [r["TextLog:text"][0] for r in rows.get(grasp_log(ROBOT), [])]
    hand = hand_for(SCENARIO.robot(ROBOT).gripper)
    for name, g in scores.objects.items():
        filtered, raw = rows[grasp_score(ROBOT, name, "filtered")], rows[grasp_score(ROBOT, name, "raw")]
        assert [r["Scalars:scalars"] for r in filtered] == [[g.score]] and filtered[0]["sim"] == SIM_S, name
        assert [r["Scalars:scalars"] for r in raw] == [[g.raw_score]], name
        true = np.asarray(state.objects[name].position)
        if name == HELD:
            for path in (crop_cloud(ROBOT, name), grasp_candidates(ROBOT, name), published_grasp(ROBOT, name)):
                assert rows[path] == [{"Clear:is_recursive": [False], "sim": SIM_S}], path
            assert f"{name}: held: up in a hand, not scored" in lines
            continue
        cloud = np.asarray(rows[crop_cloud(ROBOT, name)][0]["Points3D:positions"])
        assert 30 <= len(cloud) <= CLOUD_POINTS, name
        assert np.linalg.norm(np.median(cloud, axis=0)[:2] - true[:2]) < 0.04, name  # seen from one side
        assert np.linalg.norm(cloud - true, axis=1).max() < 0.15, name
        if g.raw_score > 0:
            strips = rows[grasp_candidates(ROBOT, name)][0]["LineStrips3D:strips"]
            assert 1 <= len(strips) <= TOP_CANDIDATES and all(len(s) == 7 for s in strips), name
            assert np.linalg.norm(np.asarray(strips[0]).mean(axis=0) - true) < 0.2, name
        published = rows[published_grasp(ROBOT, name)][0]
        if g.score > 0:
            assert g.grasp is not None
            fingertips = np.asarray(published["LineStrips3D:strips"][0])[[0, -1]]
            approach = quat_to_matrix(g.grasp.orientation)[:, 2]
            assert np.allclose(fingertips.mean(axis=0), np.add(g.grasp.position, hand.fingertip * approach),
                               atol=1e-5), name
        else:
            assert published["Clear:is_recursive"] == [False], name
            assert [line for line in lines if line.split(":")[0] == name and line.split(":")[1].strip() in (
                "orientation", "reachability", "quality")], (name, lines)
    assert any(": orientation:" in line for line in lines), lines  # pr2's sideways jaws cannot take the burger
    h, w = frame.depth.shape
    for kind in ("depth", "segmentation"):
        [image] = [r for r in rows[camera_image(ROBOT, kind)] if any(k.endswith(":format") for k in r)]
        [shape] = next(v for k, v in image.items() if k.endswith(":format"))
        assert (shape["width"], shape["height"]) == (w // IMAGE_STRIDE, h // IMAGE_STRIDE), kind
        assert image["sim"] == SIM_S, kind
    assert rows[camera_image(ROBOT, "depth")][0]["DepthImage:meter"] == [1.0]
    labels = [r for r in rows[camera_image(ROBOT, "segmentation")] if "AnnotationContext:context" in r]
    assert labels and labels[0]["sim"] is None  # static: the classes' names, once


def test_with_the_recording_off_nothing_is_kept_or_logged(
    view: tuple[Frame, WorldState], ik: IKSolver, monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Off, the module has no logger, the scorer keeps no candidates nor passes, and nothing is sent to log."""
    frame, state = view
    keeps: list[int] = []
    score_object = grasp_module.score_object

    def counted(*args: Any, **kw: Any) -> Any:
        keeps.append(kw["keep"])
        return score_object(*args, **kw)

    def never(*_args: Any, **_kw: Any) -> None:
        raise AssertionError("logged with the recording off")

    monkeypatch.setattr(grasp_module, "score_object", counted)
    for method in ("images", "series", "scored"):
        monkeypatch.setattr(GraspLog, method, never)
    module = _module(ik, Recording.off(f"grasp-{ROBOT}"))
    monkeypatch.setattr(module.worker, "submit", never)
    scores = module._score(frame, state)
    module.worker.shutdown(wait=True)
    assert module.grasp_log is None and module.scorer.keep == 0 and module.scorer.passed == {}
    assert keeps and set(keeps) == {0} and any(g.score > 0 for g in scores.objects.values())


def test_a_gripper_outline_is_the_fingers_and_palm_of_the_grasp() -> None:
    """The outline's ends are the fingertips, ``fingertip`` beyond the centre along the approach and half the
    opening either side along the closing axis; its middle runs back along the approach."""
    hand = hand_for(SCENARIO.robot(ROBOT).gripper)
    rotation = np.column_stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # closing x, approach y
    centre = np.array([0.3, -0.1, 0.7])
    [strip] = gripper_outlines(hand, centre[None], rotation[None], np.array([0.05]))
    assert np.allclose(strip[0], centre + [0.025, hand.fingertip, 0.0])
    assert np.allclose(strip[-1], centre + [-0.025, hand.fingertip, 0.0])
    assert np.allclose(strip[3], centre + [0.0, -hand.palm_front - grasp_log_module.STEM, 0.0])
