"""A grasp module scores again only what changed: the pure decision (``grasping.rescoring``) and the module using it
on rendered frames of a still and of a disturbed table."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest

from bus.messages import Pose, WorldState
from grasping.rescoring import SETTLED_WITHIN, SETTLING_FRAMES, Reach, Rescoring, Surroundings, change
from perception.cloud import SensorNoise, depth_to_points
from perception.detect import detect_objects, visible_pixels
from scenarios.schema import load_scenario, resolve
from world.camera import render_head_camera
from world.scene import Scene, build_scene

CUP = np.array([0.0, 0.0, 0.67])
REACH = Reach(radius=0.06, goal=np.array([0.3, 0.0, 0.67]), shoulder=np.array([0.0, -0.6, 0.9]))
RADII = {"sugar": 0.05, "apple": 0.05}


def _around(cup: np.ndarray = CUP, pixels: int = 400, sugar: tuple[float, ...] = (-0.3, 0.2, 0.67),
            apple: tuple[float, ...] = (0.3, 0.4, 0.67), arm: tuple[float, ...] = (0.0, -0.6, 1.2),
            up: tuple[float, ...] = (0.0, 0.0, 1.0)) -> Surroundings:
    others = {"sugar": np.array(sugar), "apple": np.array(apple)}
    return Surroundings(position=np.asarray(cup, dtype=float), up=np.array(up), pixels=pixels, others=others,
                        obstacles=dict(others), arms={"pr2": np.array(arm)})


def test_a_still_table_with_sensor_and_physics_jitter_scores_nothing_again() -> None:
    rng = np.random.default_rng(0)
    rescoring = Rescoring({"cup": REACH}, RADII)
    first = _around()
    assert rescoring.due("cup", first) == "never scored"
    for _ in range(SETTLING_FRAMES):
        rescoring.scored("cup", first, 90.0)
    for _ in range(50):
        jitter = CUP + rng.normal(0.0, 0.0005, 3)
        now = _around(jitter, pixels=int(400 * rng.uniform(0.9, 1.1)), sugar=(-0.3, 0.2 + 0.001, 0.67))
        assert rescoring.due("cup", now) is None


def test_an_object_is_scored_a_few_frames_in_a_new_situation_before_it_is_kept() -> None:
    """Scores that disagree take the median's whole window; two that agree settle it at once (the third could
    move the median of three only between them)."""
    rescoring = Rescoring({"cup": REACH}, RADII)
    for score in (90.0, 60.0):  # a noisy frame flips the grasp found
        rescoring.scored("cup", _around(), score)
    assert rescoring.due("cup", _around()) == "settling"
    rescoring.scored("cup", _around(), 88.0)
    assert rescoring.due("cup", _around()) is None
    rescoring.forget("cup")
    assert rescoring.due("cup", _around()) == "never scored"
    rescoring.scored("cup", _around(), 90.0)
    assert rescoring.due("cup", _around()) == "settling"
    rescoring.scored("cup", _around(), 90.0 + SETTLED_WITHIN)
    assert rescoring.due("cup", _around()) is None


def test_an_object_moved_two_centimetres_or_tipped_is_scored_again() -> None:
    assert change(_around(), _around(CUP + [0.02, 0.0, 0.0]), REACH, RADII) == "moved"
    assert change(_around(), _around(up=(0.0, 0.2, 0.98)), REACH, RADII) == "moved"
    assert change(_around(), _around(CUP + [0.002, 0.0, 0.0]), REACH, RADII) is None


def test_a_neighbour_moved_into_the_arms_path_or_beside_it_rescores_and_one_moved_elsewhere_does_not() -> None:
    on_the_way = tuple(0.5 * (CUP + REACH.shoulder))  # between the shoulder and the cup, away from the cup
    reason = change(_around(), _around(sugar=on_the_way), REACH, RADII)
    assert reason is not None and "arm's way" in reason
    beside = change(_around(), _around(sugar=(0.12, 0.0, 0.67)), REACH, RADII)
    assert beside is not None and "beside" in beside
    assert change(_around(), _around(apple=(0.5, 0.5, 0.67)), REACH, RADII) is None  # far from cup, arm and goal
    left = change(_around(sugar=on_the_way), _around(), REACH, RADII)  # leaving the path frees it too
    assert left is not None and "arm's way" in left


def test_an_arm_moving_near_the_object_or_a_much_better_view_rescores_it() -> None:
    near = change(_around(), _around(arm=(0.0, -0.1, 0.8)), REACH, RADII)
    assert near is not None and "arm" in near
    assert change(_around(), _around(arm=(0.0, -0.6, 1.1)), REACH, RADII) is None  # moving, but far off
    assert change(_around(pixels=200), _around(pixels=400), REACH, RADII) == "seen better"
    assert change(_around(pixels=400), _around(pixels=250), REACH, RADII) is None  # hidden: the kept view is better


def test_an_arm_at_work_near_the_object_rescores_it_once_it_is_done() -> None:
    """Its links pass through the crop while it works: the score waits until it is done, then counts where it is."""
    import dataclasses

    working = dataclasses.replace(_around(arm=(0.0, -0.1, 0.8)), busy=frozenset({"pr2"}))
    assert change(_around(), working, REACH, RADII) is None
    assert change(_around(), _around(arm=(0.0, -0.1, 0.8)), REACH, RADII) is not None, "parked near it"
    back = dataclasses.replace(_around(), busy=frozenset())
    assert change(_around(), back, REACH, RADII) is None, "back where it was scored"
    knocked = dataclasses.replace(_around(cup=CUP + [0.03, 0.0, 0.0]), busy=frozenset({"pr2"}))
    assert change(_around(), knocked, REACH, RADII) == "moved", "a knocked object is scored again at once"


SCENARIO = load_scenario(resolve("multi-robot-1"))


@pytest.fixture(scope="module")
def scene() -> Iterator[Scene]:
    client = p.connect(p.DIRECT)
    try:
        yield build_scene(SCENARIO, client)
    finally:
        p.disconnect(client)


def test_visible_pixels_counts_what_detection_counts(scene: Scene) -> None:
    header, depth, seg = render_head_camera(scene, "baxter", 1, 0.0)
    depth = SensorNoise(seed=1).apply(depth, header.far)
    points, index = depth_to_points(depth, header.view_matrix, header.proj_matrix, header.near, header.far)
    detected = detect_objects(points, index, seg, header.labels, min_points=0)
    counts = visible_pixels(depth, seg, header.labels, header.near, header.far)
    assert counts == {name: d.pixels for name, d in detected.items()}
    assert sum(counts.values()) > 1000


@pytest.mark.timeout(120)
def test_the_module_republishes_a_still_table_and_rescores_only_the_object_moved(scene: Scene) -> None:
    from grasping.module import Frame, GraspScorer

    cid = scene.client
    poses = {n: p.getBasePositionAndOrientation(b, physicsClientId=cid) for n, b in scene.objects.items()}
    world = WorldState(seq=1, sim_time=0.0, effectors={},
                       objects={n: Pose(position=pos, orientation=orn) for n, (pos, orn) in poses.items()})
    scorer = GraspScorer(SCENARIO, "baxter", reach=None, seed=3)
    noise = SensorNoise(seed=2)

    def frame(seq: int) -> Frame:
        header, depth, seg = render_head_camera(scene, "baxter", seq, 0.0)
        return Frame(header, noise.apply(depth, header.far), seg)

    only = ["burger", "teapot", "orange"]  # far enough apart that moving the burger affects no other
    settled = [scorer.score_frame(frame(i + 1), world, only) for i in range(SETTLING_FRAMES)]
    built = scorer.crops.centres.copy()
    skipped = scorer.skipped
    still = [scorer.score_frame(frame(10 + i), world, only) for i in range(3)]
    assert scorer.skipped - skipped == 3 * len(only)  # nothing scored again
    assert all(s.objects == settled[-1].objects for s in still)
    assert scorer.crops.centres.keys() == built.keys()

    name = "burger"
    (x, y, z), orn = poses[name]
    p.resetBasePositionAndOrientation(scene.objects[name], (x + 0.02, y, z), orn, physicsClientId=cid)
    try:
        moved = world.model_copy(update={"objects": {**world.objects, name: Pose(position=(x + 0.02, y, z),
                                                                                   orientation=orn)}})
        skipped = scorer.skipped
        after = scorer.score_frame(frame(20), moved, only)
        rescored = len(only) - (scorer.skipped - skipped)
        assert rescored == 1
        assert after.objects[name] != settled[-1].objects[name]
        assert all(after.objects[n] == settled[-1].objects[n] for n in only if n != name)
    finally:
        p.resetBasePositionAndOrientation(scene.objects[name], (x, y, z), orn, physicsClientId=cid)


@pytest.mark.timeout(120)
def test_a_frame_is_needed_only_when_a_score_could_change(scene: Scene) -> None:
    """Judged from the world state before rendering: a settled table needs none, an arm at work far off none, an
    object moved 2 cm or a hand that moved does."""
    from bus.messages import EffectorState
    from grasping.module import Frame, GraspScorer

    cid = scene.client
    poses = {n: p.getBasePositionAndOrientation(b, physicsClientId=cid) for n, b in scene.objects.items()}
    objects = {n: Pose(position=pos, orientation=orn) for n, (pos, orn) in poses.items()}
    away = EffectorState(pose=Pose(position=(0.0, 0.9, 1.3), orientation=(0, 0, 0, 1)), busy=True)
    world = WorldState(seq=1, sim_time=0.0, objects=objects, effectors={"pr2": away})
    scorer = GraspScorer(SCENARIO, "baxter", reach=None, seed=3)
    assert scorer.frame_needed(world), "nothing scored yet"
    for i in range(SETTLING_FRAMES):
        scorer.score_frame(Frame(*render_head_camera(scene, "baxter", i + 1, 0.0)), world)
    assert not scorer.frame_needed(world)
    moving = EffectorState(pose=Pose(position=(0.1, 0.9, 1.2), orientation=(0, 0, 0, 1)), busy=True)
    assert not scorer.frame_needed(world.model_copy(update={"effectors": {"pr2": moving}}))
    x, y, z = objects["burger"].position
    pushed = {**objects, "burger": Pose(position=(x + 0.02, y, z), orientation=objects["burger"].orientation)}
    assert scorer.frame_needed(world.model_copy(update={"objects": pushed}))
    hand = Pose(position=(0.0, 0.0, 1.0), orientation=(0, 0, 0, 1))
    with_hand = world.model_copy(update={"hands": {"human": hand}})
    scorer.score_frame(Frame(*render_head_camera(scene, "baxter", 9, 0.0)), with_hand)
    moved = Pose(position=(0.05, 0.0, 1.0), orientation=(0, 0, 0, 1))
    assert scorer.frame_needed(with_hand.model_copy(update={"hands": {"human": moved}}))
