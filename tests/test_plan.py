"""The pick-and-place planner shared by the executing arm and the grasp module's reachability filter."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest

from bus.messages import Pose
from grasping.filters import Delivery, Reachability
from grasping.nominal import box_orientation, nominal_grasp, snap_to_gripper
from scenarios.schema import load_scenario, resolve
from world.geometry import frame_quat, half_height, quat_to_matrix
from world.ik import IKSolver
from world.plan import MotionAbort, Site, plan_pick_place
from world.scene import Scene, build_scene

pytestmark = pytest.mark.timeout(120)
SCENARIO = load_scenario(resolve("paper-1"))


@pytest.fixture(scope="module")
def solvers() -> Iterator[tuple[Scene, IKSolver, IKSolver]]:
    """The world's solver (built from its scene) and a grasp module's (built from the scenario)."""
    client = p.connect(p.DIRECT)
    scene = build_scene(SCENARIO, client)
    world_ik, module_ik = IKSolver(scene), IKSolver(SCENARIO)
    try:
        yield scene, world_ik, module_ik
    finally:
        world_ik.close()
        module_ik.close()
        p.disconnect(client)


def _case(scene: Scene, robot: str, obj: str, goal: tuple[float, float] | None = None):
    pos, orn = p.getBasePositionAndOrientation(scene.objects[obj], physicsClientId=scene.client)
    team, spec = SCENARIO.robot(robot), SCENARIO.objects[obj]
    grasp = snap_to_gripper(nominal_grasp(pos, orn, spec, team.gripper, team.base, scene.table_top),
                            team.gripper, team.base, SCENARIO.world.table_top, box_orientation(spec, orn))
    gx, gy = goal or spec.goal
    return pos, orn, grasp, (gx, gy, SCENARIO.world.table_top + half_height(spec))


def _delivers(module_ik: IKSolver, robot: str, pos, orn, grasp, goal) -> bool:
    team = SCENARIO.robot(robot)
    d = Delivery(Reachability(module_ik, robot), team.gripper, team.base, SCENARIO.world.table_top, pos, goal, orn)
    return d.reachable(grasp.position, quat_to_matrix(grasp.orientation))


def _arm_plans(scene: Scene, world_ik: IKSolver, robot: str, grasp, pos, goal, settled: float = 0.0) -> bool:
    """The world's answer: whether the executing arm plans ``grasp`` of an object at ``pos`` (``settled`` m
    higher) to ``goal``, from its home joints first."""
    rest = goal[2] - SCENARIO.world.table_top + scene.table_top  # the arm rests objects on the measured table
    try:
        plan_pick_place(world_ik, robot, grasp, np.asarray(grasp.position) - np.asarray(pos) - [0.0, 0.0, settled],
                        Site(scene.robots[robot].base_position, goal[:2], rest),
                        [scene.robots[robot].home, *world_ik.seeds(robot)])
        return True
    except MotionAbort:
        return False


def test_a_goal_out_of_the_arms_reach_zeroes_a_grasp_the_arm_reaches(solvers) -> None:
    """pr2 reaches the cup, but not a goal beside baxter's base: the filter must refuse the behavior."""
    scene, _, module_ik = solvers
    pos, orn, grasp, goal = _case(scene, "pr2", "cup")
    assert Reachability(module_ik, "pr2").reachable(grasp.position, quat_to_matrix(grasp.orientation))
    assert _delivers(module_ik, "pr2", pos, orn, grasp, goal)
    far = _case(scene, "pr2", "cup", goal=(0.0, 0.40))[3]
    assert not _delivers(module_ik, "pr2", pos, orn, grasp, far)


@pytest.mark.parametrize("robot", ["pr2", "baxter"])
def test_the_filter_and_the_executing_arm_give_the_same_answer(solvers, robot: str) -> None:
    """For every object, the grasp module's answer (its own solver, the standard seeds) is the world's answer
    (the scene's solver, the arm's current joints tried first): a grasp let through is one the arm plans, and one
    refused is one the arm refuses too or plans only with no room to spare (the filter's ``PLAN_MARGIN``)."""
    from grasping.filters import PLAN_MARGIN

    scene, world_ik, module_ik = solvers

    def arm_plans(pos, grasp, goal, settled: float = 0.0) -> bool:
        return _arm_plans(scene, world_ik, robot, grasp, pos, goal, settled)

    answers = []
    for obj in SCENARIO.objects:
        pos, orn, grasp, goal = _case(scene, robot, obj)
        filtered, planned = _delivers(module_ik, robot, pos, orn, grasp, goal), arm_plans(pos, grasp, goal)
        answers.append((obj, filtered, planned))
        if filtered:
            assert planned, (obj, answers)
        elif planned:
            assert not all(arm_plans(pos, grasp, goal, s) for s in (-PLAN_MARGIN, PLAN_MARGIN)), (obj, answers)
    assert sum(f == a for _, f, a in answers) >= len(answers) - 1, answers
    assert any(planned for *_, planned in answers), answers


def test_the_filter_offers_no_hold_at_the_edge_of_the_arms_reach(solvers) -> None:
    """pr2 carrying paper-1's teapot to its goal, held ever higher up its side: near the arm's reach the object's
    settling by half a millimetre decides (a sweep run showed the arm refusing a grasp its module had offered).
    A hold the filter lets through (planned with its margin) is one the arm plans with the object 2 mm lower or
    higher; the highest holds the arm alone would just take are not offered."""
    scene, world_ik, module_ik = solvers
    pos, orn, _, goal = _case(scene, "pr2", "teapot", goal=(0.30, -0.02))  # that run's layout had it there
    q = np.array([-0.4854, 0.5141, 0.4854, 0.5141])  # the grasp of that run, 2 mm off the teapot's axis
    grasp = Pose(position=(0.0482, 0.219, 0.7004), orientation=tuple(q / np.linalg.norm(q)))
    team = SCENARIO.robot("pr2")
    rot = quat_to_matrix(grasp.orientation)

    def arm_plans(at: np.ndarray, settled: float) -> bool:
        return _arm_plans(scene, world_ik, "pr2", Pose(position=tuple(at), orientation=grasp.orientation), pos, goal,
                          settled)

    offered, arm_only = [], []
    for dz in np.arange(0.015, 0.0375, 0.0025):
        at = np.asarray(grasp.position) + [0.0, 0.0, dz]
        d = Delivery(Reachability(module_ik, "pr2"), team.gripper, team.base, SCENARIO.world.table_top, pos, goal, orn,
                     "teapot")
        if d.planned(at, rot) is not None:
            offered.append(dz)
            assert all(arm_plans(at, s) for s in (-0.002, 0.0, 0.002)), dz
        elif arm_plans(at, 0.0):
            arm_only.append(dz)
    assert offered and arm_only, (offered, arm_only)
    assert max(offered) < min(arm_only), (offered, arm_only)


def test_an_object_in_a_hand_is_no_obstacle_and_changes_no_kept_answer(solvers) -> None:
    """While the other arm carries an object, every frame sees it somewhere else; it must neither block the
    planner where it hangs nor invalidate the answers kept for the layout of the objects on the table."""
    scene, _, module_ik = solvers
    reach = Reachability(module_ik, "baxter")
    poses = {n: p.getBasePositionAndOrientation(b, physicsClientId=scene.client) for n, b in scene.objects.items()}
    try:
        reach.place_obstacles(poses)
        resting = reach.layout
        (x, y, z), orn = poses["cup"]
        carried = set()
        for lift in (0.10, 0.25):
            reach.place_obstacles({**poses, "cup": ((x + lift, y, z + lift), orn)})
            carried.add(reach.layout)
            where = p.getBasePositionAndOrientation(module_ik.obstacles["cup"], physicsClientId=module_ik.client)[0]
            assert where[2] < 0, where
        assert len(carried) == 1 and resting not in carried
        reach.place_obstacles({**poses, "cup": ((x + 0.10, y, z), orn)})
        assert reach.layout != resting and reach.layout not in carried
    finally:
        reach.place_obstacles({n: ((px, py, pz + 1.0), o) for n, ((px, py, pz), o) in poses.items()})


def test_an_object_an_arm_has_set_out_for_stands_at_its_goal_for_the_filter(solvers) -> None:
    """A grasp module's frame takes seconds, and by the time its answers are used the cup that baxter has set
    out for stands at its goal: the module's planner puts it there while it is still on the table (the world's
    planner, planning what happens next, keeps it where it stands). A sweep run had pr2 refused putting the sugar
    down beside the cup, on a score planned before the cup got there."""
    from bus.messages import EffectorState, WorldState
    from grasping.module import Frame, GraspScorer
    from scenarios.goals import rest_height
    from world.camera import render_head_camera

    scene, _, module_ik = solvers
    poses = {n: p.getBasePositionAndOrientation(b, physicsClientId=scene.client) for n, b in scene.objects.items()}
    start, goal = np.asarray(poses["cup"][0]), (*SCENARIO.objects["cup"].goal, rest_height(SCENARIO, "cup"))

    def cup() -> np.ndarray:
        pos, _ = p.getBasePositionAndOrientation(module_ik.obstacles["cup"], physicsClientId=module_ik.client)
        return np.asarray(pos)

    reach = Reachability(module_ik, "pr2")
    try:
        reach.place_obstacles(poses, carried_at_goal=True, working_on={"cup"})
        assert np.allclose(cup(), goal, atol=1e-6)
        reach.place_obstacles(poses, working_on={"cup"})
        assert np.allclose(cup(), start, atol=1e-6)
        reach.place_obstacles(poses, carried_at_goal=True)
        assert np.allclose(cup(), start, atol=1e-6)

        hand = Pose(position=(0.0, 0.0, 1.0), orientation=(0.0, 0.0, 0.0, 1.0))
        objects = {n: Pose(position=pos, orientation=orn) for n, (pos, orn) in poses.items()}
        effectors = {"pr2": EffectorState(pose=hand), "baxter": EffectorState(pose=hand, busy=True, working_on="cup")}
        world = WorldState(seq=1, sim_time=0.0, objects=objects, effectors=effectors)
        scorer = GraspScorer(SCENARIO, "pr2", Reachability(module_ik, "pr2"))
        scorer.score_frame(Frame(*render_head_camera(scene, "pr2", 1, 0.0)), world, only=["teapot"])
        assert np.allclose(cup(), goal, atol=1e-6)
    finally:
        reach.place_obstacles({n: ((px, py, pz + 1.0), o) for n, ((px, py, pz), o) in poses.items()})


def test_a_refused_grasp_is_not_planned_again_until_the_object_moves(solvers) -> None:
    """pr2 cannot carry the cup to a goal near baxter's base (within the wrist's reach, so it is planned): the
    first frame plans and refuses its grasps; the next frame, nothing having moved, plans none of those again
    and still scores 0; moved, it plans afresh."""
    from grasping.primitives import sample_object
    from grasping.score import score_object

    _, _, module_ik = solvers
    team, spec = SCENARIO.robot("pr2"), SCENARIO.objects["cup"]
    top = SCENARIO.world.table_top
    reach = Reachability(module_ik, "pr2")
    cloud, _ = sample_object(spec, 3000, np.random.default_rng(0), (0.0, -0.25, top + 0.045))

    def frame(shift: float, seed: int):
        centre = (0.0 + shift, -0.25, top + 0.045)
        delivery = Delivery(reach, team.gripper, team.base, top, centre, (0.0, 0.30, top + 0.045), None, "cup")
        before = reach.plans_made
        result = score_object(cloud + [shift, 0.0, 0.0], None, top, team.gripper, delivery, np.random.default_rng(seed))
        return result, reach.plans_made - before

    first, planned = frame(0.0, 1)
    assert first.raw_score > 50 and first.score == 0 and planned > 0
    again, replanned = frame(0.0, 2)
    assert again.score == 0 and replanned < planned, (planned, replanned)
    moved, fresh = frame(0.05, 3)
    assert moved.score == 0 and fresh > 0


def test_a_kept_answer_gives_the_grasp_that_was_planned_not_the_candidate_near_it(solvers) -> None:
    """Answers are kept to the centimetre; the arm must be sent the pose the planner accepted, not a neighbour
    that only shares its bucket (which the arm may fail to plan)."""
    scene, _, module_ik = solvers
    pos, orn, grasp, goal = _case(scene, "baxter", "cup", goal=(0.30, 0.14))  # a goal within baxter's reach
    team = SCENARIO.robot("baxter")
    d = Delivery(Reachability(module_ik, "baxter"), team.gripper, team.base, SCENARIO.world.table_top, pos, goal, orn,
                 "cup")
    rot = quat_to_matrix(grasp.orientation)
    first = d.planned(grasp.position, rot)
    assert first is not None and np.allclose(first[0], grasp.position)
    near = np.asarray(grasp.position) + [0.002, -0.002, 0.0]
    again = d.planned(near, rot)
    assert again is not None and np.allclose(again[0], grasp.position) and d.checks == 1


def test_the_executed_posture_levels_a_grasp_to_the_gripper() -> None:
    """Sideways: level, along the line from the base, closing horizontal, clear of the table; top-down:
    straight down across the perceived axis (to 15 degrees) for a round object, squared to a box's own axes;
    one pose and many give the same answer."""
    from bus.messages import Pose
    from grasping.nominal import snap_poses

    pr2, baxter = SCENARIO.robot("pr2"), SCENARIO.robot("baxter")
    top = SCENARIO.world.table_top
    rng = np.random.default_rng(3)
    tilt = np.radians(10.0)
    az = rng.uniform(-np.pi, np.pi, 20)
    z = np.column_stack([np.cos(az) * np.cos(tilt), np.sin(az) * np.cos(tilt), -np.full(20, np.sin(tilt))])
    y = np.column_stack([-np.sin(az), np.cos(az), np.zeros(20)])
    rot = np.stack([np.cross(y, z), y, z], axis=-1)
    pos = np.column_stack([rng.uniform(-0.3, 0.3, 20), rng.uniform(-0.2, 0.2, 20), np.full(20, top + 0.03)])
    p_s, r_s = snap_poses(pos, rot, pr2.gripper, pr2.base, top)
    radial = pos[:, :2] - np.asarray(pr2.base[:2])
    assert np.allclose(r_s[:, :2, 2], radial / np.linalg.norm(radial, axis=1, keepdims=True))
    assert np.allclose(r_s[:, 2, 2], 0) and np.allclose(r_s[:, 2, 1], 0)
    assert np.all(p_s[:, 2] >= top + 0.05 - 1e-9) and np.allclose(p_s[:, :2], pos[:, :2])

    down = np.stack([np.cross(y, [0, 0, -1.0]), y, np.broadcast_to([0, 0, -1.0], (20, 3))], axis=-1)
    _, r_round = snap_poses(pos, down, baxter.gripper, baxter.base, top)
    assert np.allclose(r_round[:, :, 2], [0, 0, -1.0])
    assert np.all(np.abs(np.einsum("kj,kj->k", r_round[:, :, 1], y)) >= np.cos(np.radians(7.5)) - 1e-9)
    box = (0.0, 0.0, np.sin(np.radians(15.0)), np.cos(np.radians(15.0)))
    _, r_box = snap_poses(pos, down, baxter.gripper, baxter.base, top, box)
    ax = np.array([np.cos(np.radians(30.0)), np.sin(np.radians(30.0)), 0.0])
    ay = np.array([-ax[1], ax[0], 0.0])
    assert np.allclose(np.maximum(np.abs(r_box[:, :, 1] @ ax), np.abs(r_box[:, :, 1] @ ay)), 1.0)
    for k in range(20):
        for team, rots, want in ((pr2, rot, r_s), (baxter, down, r_round)):
            grasp = Pose(position=tuple(pos[k]), orientation=frame_quat(*rots[k].T))
            one = snap_to_gripper(grasp, team.gripper, team.base, top)
            assert np.allclose(quat_to_matrix(one.orientation), want[k], atol=1e-6)


def test_a_goal_beyond_the_wrists_reach_costs_no_planning(solvers) -> None:
    """baxter cannot take paper-1's cup to its goal on pr2's side: the put-down fails the wrist-reach bound, so
    every candidate is refused without asking the planner (whose answer is the same), while pr2's pass it."""
    scene, world_ik, module_ik = solvers
    for robot, expect in (("baxter", False), ("pr2", True)):
        pos, orn, grasp, goal = _case(scene, robot, "cup")
        team = SCENARIO.robot(robot)
        d = Delivery(Reachability(module_ik, robot), team.gripper, team.base, SCENARIO.world.table_top, pos, goal, orn,
                     "cup")
        rot = quat_to_matrix(grasp.orientation)
        assert bool(d.within_reach(np.asarray([grasp.position]), rot[None])[0]) is expect, robot
        assert d.reachable(grasp.position, rot) is expect, robot



def test_kept_answers_follow_the_objects_in_the_arms_way(solvers) -> None:
    """A grasp module keeps planner answers across frames: a grasp let through while the configurations checked
    for contact stay clear, a refusal while the objects that were in the arm's way stay put, a refusal by IK or
    the table wherever the others stand. Each answer must be the one a planner with nothing kept gives, and an
    object moving out of the way changes no answer it had no part in."""
    scene, _, module_ik = solvers
    poses = {n: p.getBasePositionAndOrientation(b, physicsClientId=scene.client) for n, b in scene.objects.items()}
    team = SCENARIO.robot("pr2")
    pos, orn, grasp, goal = _case(scene, "pr2", "cup")
    far_goal = _case(scene, "pr2", "cup", goal=(0.0, 0.40))[3]
    rot = quat_to_matrix(grasp.orientation)
    kept = Reachability(module_ik, "pr2")

    def answers(layout: dict) -> tuple[bool, bool, bool, int]:
        """(kept answer, afresh answer, kept answer for the far goal, plans the kept one made)."""
        kept.place_obstacles(layout)
        before = kept.plans_made
        mine = Delivery(kept, team.gripper, team.base, SCENARIO.world.table_top, pos, goal, orn, "cup")
        afresh = Delivery(Reachability(module_ik, "pr2"), team.gripper, team.base, SCENARIO.world.table_top, pos, goal,
                          orn, "cup")
        far = Delivery(kept, team.gripper, team.base, SCENARIO.world.table_top, pos, far_goal, orn, "cup")
        a, b = mine.planned(grasp.position, rot) is not None, afresh.planned(grasp.position, rot) is not None
        return a, b, far.planned(grasp.position, rot) is not None, kept.plans_made - before

    def moved(layout: dict, name: str, x: float, y: float) -> dict:
        (_, _, z), o = layout[name]
        return {**layout, name: ((x, y, z), o)}

    try:
        assert answers(poses)[:3] == (True, True, False)
        elsewhere = moved(poses, "apple", -0.45, 0.30)  # far from pr2's reach for the cup
        assert answers(elsewhere) == (True, True, False, 0)  # neither answer planned again
        in_the_way = None
        for angle in np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False):  # the sugar beside the cup's goal
            trial = moved(elsewhere, "sugar", goal[0] + 0.075 * np.cos(angle), goal[1] + 0.075 * np.sin(angle))
            kept_answer, afresh, _, _ = answers(trial)
            assert kept_answer == afresh, angle
            if not afresh:
                in_the_way = trial
                break
        assert in_the_way is not None, "no spot beside the goal blocks the put-down"
        assert answers(moved(in_the_way, "apple", -0.45, 0.20)) == (False, False, False, 0)  # the apple had no part
        assert answers(moved(in_the_way, "sugar", *poses["sugar"][0][:2]))[:3] == (True, True, False)
    finally:
        module_ik.place_obstacles({n: ((px, py, pz + 1.0), o) for n, ((px, py, pz), o) in poses.items()})
