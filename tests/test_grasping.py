"""The grasp pipeline on synthetic clouds of known shapes and on the shipped multi-robot-1 scene (ground-truth
surface samples of each object at its start pose, the other objects as obstacles, the real IK reachability)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from bus.messages import Pose
from grasping.candidates import GraspCandidates, HandModel, centre_on_chord, generate_candidates, surface_cloud
from grasping.filters import Reachability, chain, orientation_ok
from grasping.hands import hand_for
from grasping.nominal import quat_to_matrix
from grasping.primitives import sample_box, sample_cylinder, sample_object, sample_sphere
from grasping.quality import best_grasp, grasp_quality
from grasping.score import score_object
from scenarios.schema import GripperSpec, Scenario, load_scenario, resolve
from world.ik import IKSolver

SCENARIO: Scenario = load_scenario(resolve("multi-robot-1"))
ANY_65 = GripperSpec(orientation="any", max_opening=0.065)
ANY_80 = GripperSpec(orientation="any", max_opening=0.080)
SIDEWAYS = GripperSpec(orientation="sideways", max_opening=0.065)
TOP_DOWN = GripperSpec(orientation="top-down", max_opening=0.080)
TABLE = 0.626

SIDEWAYS_R = np.column_stack([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
TOP_DOWN_R = np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def _rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def _score(points: np.ndarray, gripper: GripperSpec, table_z: float | None = None, reach: Reachability | None = None):
    return score_object(points, None, table_z, gripper, reach, _rng(1))


@pytest.fixture(scope="module")
def ik() -> Iterator[IKSolver]:
    solver = IKSolver(SCENARIO)
    try:
        yield solver
    finally:
        solver.close()


@pytest.mark.timeout(20)
def test_cylinder_the_jaws_fit_scores_high() -> None:
    pts, _ = sample_cylinder(0.06, 0.09, 3000, _rng())
    result = _score(pts, ANY_65)
    assert result.score > 70.0
    assert result.candidates > 20
    assert result.grasp is not None


@pytest.mark.timeout(20)
def test_sphere_wider_than_the_jaws_has_no_grasp_but_fits_the_wider_gripper() -> None:
    pts, _ = sample_sphere(0.075, 3000, _rng())
    cloud = surface_cloud(pts)
    narrow = generate_candidates(cloud, hand_for(ANY_65), _rng(1))
    assert len(narrow) == 0
    assert narrow.rejected["too wide"] > 0
    assert _score(pts, ANY_65).score == 0.0
    assert _score(pts, ANY_80).score > 50.0


@pytest.mark.timeout(20)
@pytest.mark.parametrize(("opening", "graspable_axes"), [(0.065, {2}), (0.08, {1, 2}), (0.12, {0, 1, 2})])
def test_thin_box_grasps_close_across_exactly_the_extents_that_fit(opening: float, graspable_axes: set[int]) -> None:
    size = (0.10, 0.075, 0.04)
    pts, _ = sample_box(size, 3000, _rng())
    hand = HandModel(max_opening=opening)  # the panda hand's boxes, jaws as wide as the case asks
    cloud = surface_cloud(pts)
    cands = generate_candidates(cloud, hand, _rng(1), num_samples=160)
    scores = grasp_quality(cands, cloud, hand).scores
    closing = np.abs(cands.rotations[:, :, 1])
    best = {axis: float(scores[closing[:, axis] > 0.95].max(initial=0.0)) for axis in range(3)}
    assert {axis for axis, s in best.items() if s > 30.0} == graspable_axes, best
    assert np.all(cands.widths <= opening)


@pytest.mark.timeout(10)
def test_orientation_predicate() -> None:
    rots = np.stack([SIDEWAYS_R, TOP_DOWN_R])
    assert orientation_ok(rots, SIDEWAYS).tolist() == [True, False]
    assert orientation_ok(rots, TOP_DOWN).tolist() == [False, True]
    assert orientation_ok(rots, ANY_80).tolist() == [True, True]
    tilt = np.deg2rad(30.0)
    pitched = SIDEWAYS_R @ np.array([[np.cos(tilt), 0, np.sin(tilt)], [0, 1, 0], [-np.sin(tilt), 0, np.cos(tilt)]])
    assert orientation_ok(pitched[None], SIDEWAYS).tolist() == [False]
    kept = chain(np.array([50.0, 60.0, 70.0]), np.array([True, False, True]), np.array([True, True, False]))
    assert kept.tolist() == [50.0, 0.0, 0.0]


@pytest.mark.timeout(20)
def test_orientation_filter_picks_each_grippers_own_grasps_on_a_cylinder() -> None:
    pts, _ = sample_cylinder(0.05, 0.12, 3000, _rng())
    pts += np.array([0.0, 0.0, TABLE + 0.06])
    side = _score(pts, SIDEWAYS, TABLE)
    top = _score(pts, TOP_DOWN, TABLE)
    assert side.score > 0 and top.score > 0
    z_side = quat_to_matrix(side.grasp.orientation)[:, 2]
    z_top = quat_to_matrix(top.grasp.orientation)[:, 2]
    assert abs(z_side[2]) < np.sin(np.deg2rad(SIDEWAYS.max_tilt_deg)) + 1e-6
    assert z_top[2] < -np.cos(np.deg2rad(TOP_DOWN.max_tilt_deg)) + 1e-6


@pytest.mark.timeout(20)
def test_orientation_filter_zeroes_a_box_only_graspable_the_other_way() -> None:
    # 4 cm tall, wider than 6.5 cm both ways: only a vertical closing axis fits the narrow jaws
    pts, _ = sample_box((0.10, 0.075, 0.04), 3000, _rng())
    pts += np.array([0.0, 0.0, TABLE + 0.02])
    narrow_side = _score(pts, SIDEWAYS, None)
    assert narrow_side.raw_score > 0 and narrow_side.score == 0.0 and not narrow_side.orientation_ok
    assert _score(pts, TOP_DOWN, TABLE).score > 0


@pytest.mark.timeout(30)
def test_reachability_zeroes_a_grasp_out_of_reach(ik: IKSolver) -> None:
    spec = SCENARIO.objects["cup"]
    near, _ = sample_object(spec, 3000, _rng(), (0.0, 0.0, TABLE + 0.045))
    far = near + np.array([0.0, 1.6, 0.0])
    reach = Reachability(ik, "baxter")
    ok = score_object(near, None, TABLE, TOP_DOWN, reach, _rng(1))
    out = score_object(far, None, TABLE, TOP_DOWN, reach, _rng(1))
    assert ok.score > 50 and ok.reachable
    assert out.raw_score > 50 and out.score == 0.0 and not out.reachable and out.grasp is None


@pytest.mark.timeout(30)
def test_the_reach_bound_keeps_every_pose_the_arm_reaches(ik: IKSolver) -> None:
    reach = Reachability(ik, "pr2")
    rng = _rng(7)
    model = ik.models["pr2"]
    poses = [ik.fk("pr2", rng.uniform(model.lower, model.upper).tolist()) for _ in range(500)]
    positions = np.array([pos for pos, _ in poses])
    rotations = np.array([quat_to_matrix(orn) for _, orn in poses])
    assert reach.within_reach(positions, rotations).all()
    far = positions + np.array([0.0, 2.0, 0.0])
    assert not reach.within_reach(far, rotations).any()


class _RejectFirst(Reachability):
    """Reachability that refuses the first pose it is asked about and accepts every later one."""

    def __init__(self) -> None:
        self.checks = 0
        self.asked: list[np.ndarray] = []

    def within_reach(self, positions: np.ndarray, rotations: np.ndarray) -> np.ndarray:
        return np.ones(len(positions), dtype=bool)

    def reachable(self, position, rotation) -> bool:
        self.checks += 1
        self.asked.append(np.asarray(position, dtype=float))
        return self.checks > 1


@pytest.mark.timeout(20)
def test_the_score_is_the_best_filtered_grasp_not_the_first_feasible() -> None:
    pts, _ = sample_cylinder(0.06, 0.09, 3000, _rng())
    plain = score_object(pts, None, None, ANY_65, None, _rng(1))
    stub = _RejectFirst()
    filtered = score_object(pts, None, None, ANY_65, stub, _rng(1))
    assert filtered.raw_score == pytest.approx(plain.raw_score)
    assert filtered.ik_checks == 2
    assert 0 < filtered.score <= filtered.raw_score
    assert filtered.grasp != filtered.raw_grasp
    assert plain.grasp is not None and filtered.grasp is not None
    np.testing.assert_allclose(stub.asked[0], plain.grasp.position)
    np.testing.assert_allclose(stub.asked[1], filtered.grasp.position)

    cloud = surface_cloud(pts)
    hand = hand_for(ANY_65)
    cands = generate_candidates(cloud, hand, _rng(1))
    scores = grasp_quality(cands, cloud, hand).scores
    i = best_grasp(scores)
    assert i is not None and scores[i] == pytest.approx(plain.score)


def _scene_clouds() -> dict[str, np.ndarray]:
    rng = _rng(3)
    out = {}
    for name, spec in SCENARIO.objects.items():
        out[name] = sample_object(spec, 3000, rng, (*spec.start, TABLE + spec.size[2] / 2.0))[0]
    return out


@pytest.fixture(scope="module")
def scene_scores(ik: IKSolver) -> dict[str, dict[str, float]]:
    clouds = _scene_clouds()
    out: dict[str, dict[str, float]] = {}
    for mate in SCENARIO.teammates:
        reach = Reachability(ik, mate.name)
        out[mate.name] = {}
        for name, pts in clouds.items():
            others = np.concatenate([c for n, c in clouds.items() if n != name])
            out[mate.name][name] = score_object(pts, others, ik.table_top, mate.gripper, reach, _rng(1)).score
    return out


@pytest.mark.timeout(60)
def test_scene_sideways_pr2_cannot_grasp_the_wide_objects(scene_scores: dict[str, dict[str, float]]) -> None:
    pr2 = scene_scores["pr2"]
    assert all(pr2[o] < 5.0 for o in ("apple", "orange", "sandwich")), pr2
    assert all(pr2[o] > 30.0 for o in ("cup", "sugar", "teapot")), pr2


@pytest.mark.timeout(60)
def test_scene_top_down_baxter_grasps_everything(scene_scores: dict[str, dict[str, float]]) -> None:
    baxter = scene_scores["baxter"]
    assert all(s > 30.0 for s in baxter.values()), baxter


@pytest.mark.timeout(20)
def test_table_and_obstacles_reject_hands() -> None:
    pts, _ = sample_cylinder(0.06, 0.045, 2000, _rng())
    pts += np.array([0.0, 0.0, TABLE + 0.0225])
    hand = hand_for(ANY_65)
    cloud = surface_cloud(pts)
    free = generate_candidates(cloud, hand, _rng(1))
    on_table = generate_candidates(cloud, hand, _rng(1), table_z=TABLE)
    box_c, box_h = hand.boxes()

    def lowest(c: GraspCandidates) -> np.ndarray:
        approach = c.rotations[:, 2, :]
        return c.centres[:, 2] + np.min(box_c @ approach.T - (np.abs(approach) @ box_h.T).T, axis=0)

    assert np.any(lowest(free) < TABLE)  # without the table, hands reach under its top
    assert "below table" not in free.rejected
    # the same hands are tried with the table: each one is kept or rejected, and the table rejects some
    assert len(on_table) + sum(on_table.rejected.values()) == len(free) + sum(free.rejected.values())
    assert on_table.rejected["below table"] > 0 and len(on_table) < len(free)
    assert np.all(lowest(on_table) >= TABLE)
    wall, _ = sample_box((0.01, 0.2, 0.2), 3000, _rng())
    crowded = generate_candidates(cloud, hand, _rng(1), obstacles=wall + np.array([0.045, 0.0, TABLE + 0.1]))
    assert crowded.rejected.get("collides with obstacle", 0) > 0 and len(crowded) < len(free)


@pytest.mark.timeout(20)
def test_pose_round_trip_of_best_grasp() -> None:
    pts, _ = sample_cylinder(0.06, 0.09, 2000, _rng())
    base = Pose(position=(1.0, -0.5, 0.626), orientation=(0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)))
    local = score_object(pts, None, None, ANY_65, None, _rng(1))
    moved = score_object(pts, None, None, ANY_65, None, _rng(1), base=base)
    r = quat_to_matrix(base.orientation)
    assert moved.grasp is not None and local.grasp is not None
    at = r @ np.asarray(local.grasp.position) + np.asarray(base.position)
    np.testing.assert_allclose(np.asarray(moved.grasp.position), at, atol=1e-9)
    np.testing.assert_allclose(quat_to_matrix(moved.grasp.orientation), r @ quat_to_matrix(local.grasp.orientation),
                               atol=1e-9)


@pytest.mark.timeout(90)
async def test_grasp_module_process_scores_the_latest_camera_frame(router, router_endpoint: str, procs) -> None:
    import asyncio
    import signal

    import pybullet as p

    from bus.messages import GraspScores, encode_frame
    from world.camera import render_head_camera
    from world.scene import build_scene

    client = p.connect(p.DIRECT)
    try:
        scene = build_scene(SCENARIO, client)
        frames = [encode_frame(*render_head_camera(scene, "pr2", seq, 0.1 * seq)) for seq in range(1, 4)]
    finally:
        p.disconnect(client)

    received: list[GraspScores] = []
    alive: set[str] = set()
    router.subscribe(router.keys.grasp_scores("pr2"), GraspScores, lambda msg, _key: received.append(msg))
    router.watch_alive(lambda agent, up: alive.add(agent) if up else alive.discard(agent))
    proc = procs.python(
        "-m", "cli", "grasp", "pr2", str(resolve("multi-robot-1")), "--connect", router_endpoint, "--team", "test",
        "--camera", "bus",
    )
    loop = asyncio.get_running_loop()
    deadline = loop.time() + 60
    while "grasp-pr2" not in alive:
        assert proc.poll() is None, proc.stderr.read()
        assert loop.time() < deadline
        await asyncio.sleep(0.1)
    await asyncio.sleep(0.5)
    for payload in frames:
        router.publish_bytes(router.keys.camera("pr2"), payload)
    while not received or received[-1].frame_seq != 3:
        assert proc.poll() is None, proc.stderr.read()
        assert loop.time() < deadline, [m.frame_seq for m in received]
        await asyncio.sleep(0.1)

    assert len(received) <= 2
    msg = received[-1]
    assert msg.robot == "pr2" and set(msg.objects) == set(SCENARIO.objects)
    assert [m.seq for m in received] == list(range(1, len(received) + 1))
    for name in ("apple", "orange", "sandwich"):
        assert msg.objects[name].score < 10.0, msg.objects[name]
    for name in ("cup", "sugar"):
        g = msg.objects[name]
        assert g.score > 30.0 and g.grasp is not None and g.reachable and g.orientation_ok, g
        assert abs(quat_to_matrix(g.grasp.orientation)[2, 2]) < 0.35
        assert g.position is not None
        assert np.linalg.norm(np.asarray(g.position[:2]) - np.asarray(SCENARIO.objects[name].start)) < 0.03

    proc.send_signal(signal.SIGTERM)
    assert await loop.run_in_executor(None, proc.wait, 20) == 0
    while "grasp-pr2" in alive:
        assert loop.time() < deadline
        await asyncio.sleep(0.05)


def test_the_planner_sees_an_object_in_a_hand_standing_at_its_goal(ik: IKSolver) -> None:
    """A grasp module plans other objects' put-downs around an object being carried as if it already stood at
    its goal (it soon will); resting objects stay where the world has them, and names it does not know are
    ignored. The world's own planner (the default) parks a carried object instead."""
    import pybullet as p

    from scenarios.goals import rest_height

    cup, sugar = SCENARIO.objects["cup"], SCENARIO.objects["sugar"]
    carried = (0.05, 0.10, rest_height(SCENARIO, "cup") + 0.20)
    resting = (sugar.start[0], sugar.start[1], rest_height(SCENARIO, "sugar"))
    level = (0.0, 0.0, 0.0, 1.0)
    poses = {"cup": (carried, (0.3, 0.0, 0.0, 0.954)), "sugar": (resting, level), "ghost": ((0.0, 0.0, 1.0), level)}
    try:
        placed = ik.place_obstacles(poses, carried_at_goal=True)
        assert set(placed) == {"cup", "sugar"}
        x, y, z = placed["cup"]
        assert (x, y) == tuple(cup.goal) and z == pytest.approx(rest_height(SCENARIO, "cup"))
        orn = p.getBasePositionAndOrientation(ik.obstacles["cup"], physicsClientId=ik.client)[1]
        assert np.allclose(orn, level)
        assert np.allclose(placed["sugar"], resting)
        assert ik.place_obstacles(poses)["cup"][2] < 0  # parked
    finally:
        ik.place_obstacles({n: ((px, py, pz + 1.0), o) for n, ((px, py, pz), o) in poses.items()})


def test_a_grasp_is_centred_on_the_chord_across_its_own_closing_axis() -> None:
    """A 6 cm cylinder leaves a 6.5 cm jaw 2.5 mm a side: a grasp centred 15 mm off across its closing axis is
    moved onto the axis (along the closing axis only); one whose pads would hold nothing stays where it is."""
    pts, _ = sample_cylinder(0.06, 0.09, 4000, _rng())
    pts = pts + np.array([0.2, 0.1, TABLE + 0.045])
    hand = hand_for(SIDEWAYS)
    rot = SIDEWAYS_R  # approach +y, closing +x, level
    off = np.array([0.2 + 0.015, 0.1, TABLE + 0.05])
    centred = centre_on_chord(pts, off, rot, hand)
    assert np.allclose(centred, [0.2, 0.1, TABLE + 0.05], atol=0.0015)
    far = np.array([0.6, 0.1, TABLE + 0.05])
    assert np.array_equal(centre_on_chord(pts, far, rot, hand), far)


@pytest.mark.timeout(120)
def test_the_executed_grasp_is_centred_on_the_object_it_perceived(ik: IKSolver) -> None:
    """The whole module pipeline on pr2's rendered view of multi-robot-1: each published grasp, turned to the
    posture the arm executes, has its jaws within 3 mm of the object's true axis (pr2's jaws open 2.5 mm a side
    wider than the cup; before centring the published grasps were 4-6 mm off, and the fingers pushed the object)."""
    import pybullet as p

    from bus.messages import EffectorState, WorldState
    from grasping.module import Frame, GraspScorer
    from grasping.nominal import snap_poses
    from world.camera import render_head_camera
    from world.scene import build_scene

    client = p.connect(p.DIRECT)
    try:
        scene = build_scene(SCENARIO, client)
        objects = {n: Pose(position=pos, orientation=orn) for n, b in scene.objects.items()
                   for pos, orn in [p.getBasePositionAndOrientation(b, physicsClientId=client)]}
        parked = EffectorState(pose=Pose(position=(0, 0, 1), orientation=(0, 0, 0, 1)), busy=False)
        state = WorldState(seq=1, sim_time=0.0, objects=objects, effectors={n: parked for n in scene.robots})
        team = SCENARIO.robot("pr2")
        scorer = GraspScorer(SCENARIO, "pr2", Reachability(ik, "pr2"), seed=1)
        for i in range(2):
            scores = scorer.score_frame(Frame(*render_head_camera(scene, "pr2", i + 1, 0.0)), state)
        published = {n: g for n, g in scores.objects.items() if g.score > 0 and g.grasp is not None}
        assert {"cup", "sugar"} <= set(published), scores.objects
        for name, g in published.items():
            assert g.grasp is not None
            pos, rot = snap_poses(np.asarray([g.grasp.position]), quat_to_matrix(g.grasp.orientation)[None],
                                  team.gripper, team.base, SCENARIO.world.table_top)
            axis = np.asarray(objects[name].position)
            assert abs(float((pos[0] - axis) @ rot[0][:, 1])) < 0.003, name
    finally:
        p.disconnect(client)
